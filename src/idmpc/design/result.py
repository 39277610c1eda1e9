"""The result of an input design: the spectrum, the numbers, and what it promises."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc.design.realization import realize_design
from idmpc.status import Status

__all__ = ["DesignResult"]


@dataclass(frozen=True, eq=False)
class DesignResult:
    """An optimal input design.

    Attributes
    ----------
    family : str
        "partial_correlation", "moving_average" or "multisine".
    order : int
        M (correlations) or the number of grid lines.
    parameters : ndarray, shape (K,)
        c: correlations R(0…M−1) or line powers a_j.
    frequencies : ndarray or None
        The line frequencies (multisine).
    spectrum : MovingAverageSpectrum, AutoregressiveSpectrum or LineSpectrum
        The designed spectrum (of the input, or of the reference in closed loop).
    objective : str
        What was optimized, and ``objective_value`` its optimal value.
    input_power, output_power, reference_power : float
        Powers at the optimum (reference power is None in open loop).
    information : ndarray, shape (d, d)
        Per-sample information I(Φ) at the optimum.
    white_noise_power : float or None
        Power of the white input (reference, in closed loop) that optimizes the same
        objective under the same constraints.
    white_objective_value : float or None
        That white design's objective value (power objectives only).
    active : list of str
        Constraint groups that hold with equality at the optimum.
    slacks : dict
        Normalized slack of each constraint group (0 = active).
    solver, status : str
    seconds : float
    N, lambda0 : experiment
    notes : list of str
        Anything the user should know (dropped constraints in the white reference, …).
    closed_loop : bool
        Whether the design is of a closed-loop experiment's reference.
    period : int or None
        Period of a multisine design [samples].
    """

    family: str
    order: int
    parameters: np.ndarray
    frequencies: np.ndarray | None
    spectrum: object
    objective: str
    objective_value: float
    input_power: float
    output_power: float
    reference_power: float | None
    information: np.ndarray
    white_noise_power: float | None
    active: list
    slacks: dict
    solver: str
    status: Status
    seconds: float
    N: int
    lambda0: float
    closed_loop: bool = False
    notes: list = field(default_factory=list)
    white_objective_value: float | None = None
    period: int | None = None

    @property
    def designed_power(self) -> float:
        """The power of the designed signal (reference in closed loop, else input)."""
        return self.reference_power if self.closed_loop else self.input_power

    @property
    def power_ratio(self) -> float | None:
        """White design's objective / this design's objective (> 1: the design saves).

        For the default objective (input power, open loop) this is the white-noise
        power over the designed power.
        """
        if self.white_objective_value is None or self.objective_value <= 0:
            return None
        return float(self.white_objective_value / self.objective_value)

    @property
    def covariance(self) -> np.ndarray:
        """λ₀ (N I)⁻¹ (pseudo-inverse for a singular design)."""
        return self.lambda0 * np.linalg.pinv(self.N * self.information, rcond=1e-12)

    @property
    def correlations(self) -> np.ndarray:
        """R(0 … max(M, 8)−1) of the designed spectrum."""
        n = max(self.order, 8) if self.family != "multisine" else 8
        return np.asarray(self.spectrum.correlation(np.arange(n)))

    def realize(self, n: int, *, seed=None, period: int | None = None, method: str = "filter"):
        """A signal of length n with the designed spectrum (see :func:`idmpc.design.realize_parameters`).

        Parameters
        ----------
        n : int
            Length [samples].
        seed : int or numpy.random.Generator, optional
            The random draw of the realization.
        period : int, optional
            The period of a periodic realization (default: the design's own).
        method : {"filter", "periodic"}
            See :func:`idmpc.design.realize_parameters`.

        Returns
        -------
        Signal
            The input signal.
        """
        return realize_design(self, n, seed=seed, period=period or self.period, method=method)

    def summary(self) -> dict:
        """The design as JSON-ready data.

        Returns
        -------
        dict
            The family and its parameters, the powers, the objective, the active constraints
            and their slacks, the solver's status and time.
        """
        return {
            "family": self.family, "order": self.order, "objective": self.objective,
            "objective_value": self.objective_value, "designed_power": self.designed_power,
            "input_power": self.input_power,
            "output_power": self.output_power, "reference_power": self.reference_power,
            "white_noise_power": self.white_noise_power,
            "white_objective_value": self.white_objective_value, "power_ratio": self.power_ratio,
            "parameters": self.parameters, "frequencies": self.frequencies, "period": self.period,
            "correlations": self.correlations, "active_constraints": self.active,
            "slacks": self.slacks, "solver": self.solver, "status": self.status,
            "seconds": self.seconds, "N": self.N, "lambda0": self.lambda0,
            "closed_loop": self.closed_loop, "information": self.information, "notes": self.notes,
        }

    def plot(self, ax=None, *, n_grid: int = 512):
        """Plot the designed spectrum with the white-noise level; returns the axis.

        A density (MA, AR) is a curve over ω; a line spectrum (a multisine design, or the
        lines a singular correlation design realizes as) is drawn as stems of each line's
        power on a logarithmic frequency axis (a line at ω = 0 sits at the axis' left end,
        marked), so lines decades apart stay visible.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Where to draw (default: the current axis).
        n_grid : int
            Frequencies of a density's curve.

        Returns
        -------
        matplotlib.axes.Axes
            The axis.
        """
        import matplotlib.pyplot as plt

        ax = plt.gca() if ax is None else ax
        lines = None
        if self.family == "multisine":
            lines = (np.asarray(self.frequencies, float), np.asarray(self.parameters, float))
        elif not hasattr(self.spectrum, "powers"):
            w = np.linspace(0, np.pi, n_grid)
            ax.plot(w, self.spectrum.density(w), label="designed Φ(ω)")
            ax.set_xlabel("ω [rad/sample]")
            ax.set_ylabel("Φ(ω) [power per rad/sample]")
        else:
            lines = (np.asarray(self.spectrum.frequencies, float), np.asarray(self.spectrum.powers, float))
        if lines is not None:
            w, a = lines
            # lines below 1e-6 of the largest are the SDP solver's zeros, not excitation
            keep = a > 1e-6 * max(float(a.max(initial=0.0)), 1e-300)
            w, a = w[keep], a[keep]
            pos = w[w > 0]
            left = float(pos.min()) / 3 if pos.size else 1e-3
            at_dc = w <= 0
            wx = np.where(at_dc, left, w)
            if wx.size:
                ax.stem(wx, a, basefmt=" ", label=f"line power a_j ({wx.size} lines)")
            if np.any(at_dc):
                ax.plot(wx[at_dc], a[at_dc], "s", color="C3", ms=6, label="line at ω = 0 (DC)")
            ax.set_xscale("log")
            ax.set_xlim(left / 1.5, np.pi * 1.2)
            ax.set_xlabel("ω [rad/sample] (log scale)")
            ax.set_ylabel("line power [signal units²]")
        if self.white_noise_power is not None and np.isfinite(self.white_noise_power):
            label = (f"white noise, same guarantee (total power {self.white_noise_power:.3g})"
                     if lines is not None else
                     f"white noise, same guarantee ({self.white_noise_power:.3g})")
            level = self.white_noise_power if lines is None else self.white_noise_power / max(
                len(lines[0]), 1)
            ax.axhline(level, color="C1", ls="--",
                       label=label + (" spread over the lines" if lines is not None else ""))
        ax.legend(fontsize=8)
        return ax
