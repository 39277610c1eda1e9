"""Scenario files: TOML parsed into frozen settings dataclasses.

One source of defaults and of error messages for the library, the CLI and the
files: each section is a dataclass; its ``__post_init__`` validates; unknown
keys, wrong types and bad values raise :class:`ScenarioError` naming the key,
what was expected and, for a typo, the nearest valid key.
"""

from __future__ import annotations

import dataclasses
import difflib
import typing
from dataclasses import dataclass, field

import numpy as np

import idmpc
from idmpc.application.hessian_settings import HessianSettings
from idmpc.models.dcmotor import DCMotorParameters
from idmpc.scenario.application_table import CONTROLLERS, ApplicationSpec
from idmpc.scenario.base import (
    as_table,
    check_fields,
    check_header,
    fail,
    reject_unused,
)
from idmpc.scenario.design_tables import DesignSpec
from idmpc.scenario.monte_carlo import MonteCarloSpec

__all__ = [
    "CONTROLLERS",
    "ApplicationSpec",
    "DesignSpec",
    "ExperimentSpec",
    "ModelSpec",
    "MonteCarloSpec",
    "Scenario",
]


_STRUCTURES = ("fir", "arx", "oe", "armax", "bj", "dcmotor")


@dataclass(frozen=True)
class ModelSpec:
    """[model]: the true system θ₀ and its noise variance λ₀."""

    structure: str = "fir"
    a: tuple[float, ...] = ()
    b: tuple[float, ...] = ()
    c: tuple[float, ...] = ()
    d: tuple[float, ...] = ()
    f: tuple[float, ...] = ()
    nk: int = 1
    lambda0: float = 0.1
    Ts: float = 0.05                      # dcmotor only [s]
    free: tuple[str, ...] = ("kS", "fS", "J2", "ka")  # dcmotor only
    parametrization: str = "greybox"      # dcmotor: "greybox", "oe" or "oe-integrator"

    _USES: typing.ClassVar[dict] = {"fir": {"b", "nk"}, "arx": {"a", "b", "nk"}, "oe": {"b", "f", "nk"},
             "armax": {"a", "b", "c", "nk"}, "bj": {"b", "c", "d", "f", "nk"},
             "dcmotor": {"Ts", "free", "parametrization"}}

    def unused_fields(self) -> set[str]:
        """Fields the chosen structure does not read."""
        return ({"a", "b", "c", "d", "f", "nk", "Ts", "free", "parametrization"}
                - self._USES.get(self.structure, set()))

    @property
    def n_params(self) -> int:
        """The number of parameters θ of the chosen structure."""
        if self.structure == "dcmotor":
            return len(self.free)
        return sum(len(getattr(self, k)) for k in self._USES[self.structure] if k != "nk")

    def __post_init__(self):
        w = "model"
        if self.structure not in _STRUCTURES:
            fail(f"{w}.structure", f"must be one of {_STRUCTURES}, got {self.structure!r}")
        check_fields(self, w)
        reject_unused(self, w, f"to structure {self.structure!r}")
        if self.nk < 0:
            fail(f"{w}.nk", f"must be ≥ 0 (the input delay in samples), got {self.nk}")
        if self.structure == "dcmotor":
            known = [f.name for f in dataclasses.fields(DCMotorParameters)]
            for i, name in enumerate(self.free):
                if name not in known:
                    near = difflib.get_close_matches(name, known, n=1)
                    fail(f"{w}.free[{i}]", f"unknown DC-motor parameter {name!r}"
                          + (f"; did you mean {near[0]!r}?" if near else f"; known: {', '.join(known)}"))
            if len(set(self.free)) != len(self.free) or not self.free:
                fail(f"{w}.free", "must name each free parameter once (at least one), got "
                      f"{list(self.free)}")
            if not self.Ts > 0:
                fail(f"{w}.Ts", f"must be > 0 (the sample time in s), got {self.Ts}")
        if self.structure in ("oe", "bj") and not self.f:
            fail(f"{w}.f", f"is required for structure {self.structure!r} (without F the model is "
                  f"{'FIR' if self.structure == 'oe' else 'an ARMAX-like noise model'}: use that structure)")
        if self.lambda0 <= 0:
            fail(f"{w}.lambda0", f"must be > 0 (a noise variance), got {self.lambda0}")
        if self.structure != "dcmotor" and not self.b:
            fail(f"{w}.b", "is required (the B polynomial coefficients)")
        if self.structure in ("arx", "armax") and not self.a:
            fail(f"{w}.a", f"is required for structure {self.structure!r}")
        if self.parametrization not in ("greybox", "oe", "oe-integrator"):
            fail(f"{w}.parametrization",
                  f"must be 'greybox', 'oe' or 'oe-integrator', got {self.parametrization!r}")

    def build(self):
        """The idmpc model at θ₀."""
        s = self.structure
        try:
            if s == "fir":
                return idmpc.fir(self.b, nk=self.nk)
            if s == "arx":
                return idmpc.arx(self.a, self.b, nk=self.nk)
            if s == "oe":
                return idmpc.output_error(self.b, self.f, nk=self.nk)
            if s == "armax":
                return idmpc.armax(self.a, self.b, self.c, nk=self.nk)
            if s == "bj":
                return idmpc.box_jenkins(self.b, self.c, self.d, self.f, nk=self.nk)
            gb = idmpc.dc_motor(Ts=self.Ts, free=self.free)
            if self.parametrization == "greybox":
                return gb
            (num, den), _ = gb.discretize().transfer_functions()
            import numpy as np

            nk = int(np.argmax(np.abs(num) > 1e-14 * np.max(np.abs(num))))
            if self.parametrization == "oe":
                return idmpc.output_error(num[nk:], den[1:], nk=nk)
            # the motor's integrator known: den = F (1 − q⁻¹), θ = (b, f) of the rest
            from numpy.polynomial import polynomial as P

            f, rest = P.polydiv(den, [1.0, -1.0])
            if np.max(np.abs(rest)) > 1e-9 * np.max(np.abs(den)):
                fail("model.parametrization", "'oe-integrator' needs a pole at z = 1 (an "
                      f"integrating plant); this transfer function's denominator is {den}")
            return idmpc.output_error(num[nk:], f[1:], nk=nk, integrators=1)
        except (ValueError, TypeError) as exc:
            fail("model", str(exc))


@dataclass(frozen=True)
class ExperimentSpec:
    """[experiment]: length, confidence, accuracy and loop of the identification experiment."""

    N: int = 500
    alpha: float = 0.95
    gamma: float = 100.0
    dof: str = "full"
    loop: str = "open"
    controller_num: tuple[float, ...] = (0.0,)
    controller_den: tuple[float, ...] = (1.0,)

    def unused_fields(self) -> set[str]:
        return {"controller_num", "controller_den"} if self.loop == "open" else set()

    def __post_init__(self):
        w = "experiment"
        check_fields(self, w)
        if self.N < 2:
            fail(f"{w}.N", f"must be an integer ≥ 2, got {self.N}")
        if not 0 < self.alpha < 1:
            fail(f"{w}.alpha", f"must lie in (0, 1), got {self.alpha}")
        if self.gamma <= 0:
            fail(f"{w}.gamma", f"must be > 0, got {self.gamma}")
        if self.dof not in ("full", "rank"):
            fail(f"{w}.dof", f"must be 'full' or 'rank', got {self.dof!r}")
        if self.loop not in ("open", "closed"):
            fail(f"{w}.loop", f"must be 'open' or 'closed', got {self.loop!r}")
        reject_unused(self, w, "to an open-loop experiment (loop = 'open')")
        if not self.controller_den or self.controller_den[0] == 0:
            fail(f"{w}.controller_den", "must start with a nonzero coefficient, got "
                  f"{list(self.controller_den)}")
        if not self.controller_num:
            fail(f"{w}.controller_num", "must have at least one coefficient")


@dataclass(frozen=True)
class Scenario:
    """A whole scenario: one per section, plus a name, a description and the seed.

    Attributes
    ----------
    name, description : str
    kind : str
        "design".
    seed : int
        The root of every random draw.
    model, application, experiment, hessian, design, validation
        The sections' settings.
    """

    name: str = "scenario"
    description: str = ""
    kind: str = "design"
    seed: int = 0
    model: ModelSpec = field(default_factory=ModelSpec)
    application: ApplicationSpec = field(default_factory=ApplicationSpec)
    experiment: ExperimentSpec = field(default_factory=ExperimentSpec)
    hessian: HessianSettings = field(default_factory=HessianSettings)
    design: DesignSpec = field(default_factory=DesignSpec)
    validation: MonteCarloSpec = field(default_factory=MonteCarloSpec)

    def __post_init__(self):
        check_header(self, "design", "a design scenario")
        d = self.design
        if d.family == "multisine" and d.frequencies is not None:
            P = d.period or self.experiment.N     # the realized multisine repeats every P samples
            k = np.asarray(d.frequencies, float) * P / (2 * np.pi)
            off = np.flatnonzero(np.abs(k - np.rint(k)) > 1e-7)
            if off.size:
                grid = "design.period" if d.period else "experiment.N"
                fail(f"design.frequencies[{off[0]}]", f"must be a multiple of 2π/{P} = {2 * np.pi / P:.6g} "
                     f"rad/sample (the DFT grid of {grid} = {P}: the realized multisine is exactly "
                     f"periodic), got {d.frequencies[off[0]]}")
        m, ex, d, app = self.model, self.experiment, self.design, self.application
        k = m.n_params
        if d.family == "partial_correlation" and m.structure != "fir":
            fail("design.family", f"'partial_correlation' is exact only for FIR models (their "
                  f"information depends on R(0…nb−1) alone); use 'moving_average' or 'multisine' "
                  f"for structure {m.structure!r}")
        if ex.N <= k:
            fail("experiment.N", f"must exceed the number of parameters ({k} for this model) to "
                  f"identify them, got {ex.N}")
        if d.family != "multisine" and d.order >= ex.N:
            fail("design.order", f"must be < experiment.N = {ex.N} (correlations up to lag order "
                  f"need more samples than lags), got {d.order}")
        if (app.controller == "mpc" and app.settings.estimator == "state"
                and m.structure not in ("fir", "arx")):
            fail("application.estimator", f"'state' needs a FIR or ARX model, whose state is measured "
                  f"signals; a {m.structure} model's state has coordinates that depend on θ: use "
                  "'observer'")
        if app.controller == "none":
            if d.application_set != "ellipsoid":
                fail("design.application_set", "'boundary' and 'both' need a controller to simulate; "
                      "with application.controller = 'none' there is no application set")
            if d.objective in ("input_power", "output_power", "reference_power", "weighted") \
                    and not d.constraints:
                fail("design.constraints", "with no application (application.controller = 'none') "
                      "and a power objective nothing asks for information, so the least power is zero: "
                      "add constraints (a variance bound, a minimum power, an excitation floor) or use "
                      "an A-, D- or E-optimal objective with design.power_budget")
        if app.controller == "hessian":
            shape = (len(app.hessian), len(app.hessian[0]) if app.hessian else 0)
            if shape != (k, k):
                fail("application.hessian", f"must be {k}×{k} for this model "
                      f"({m.structure}, {k} parameters), got {shape[0]}×{shape[1]}")
            if all(v == 0 for row in app.hessian for v in row) and not d.constraints:
                fail("application.hessian", "is zero: no accuracy is required, so the least power "
                      "is zero; give a nonzero V''_app or an extra constraint (design.constraints)")
            if d.application_set != "ellipsoid":
                fail("design.application_set", "does not apply with a given Hessian (application.controller "
                      "= 'hessian'): 'boundary' and 'both' need a controller to simulate; use 'ellipsoid'")

    def to_dict(self, used_only: bool = False) -> dict:
        """The scenario as a dictionary; ``used_only`` drops the fields the chosen structure,
        controller and family do not read (a result reports what it used).

        Parameters
        ----------
        used_only : bool
            Only the fields the scenario reads.

        Returns
        -------
        dict
        """
        return as_table(self, used_only)
