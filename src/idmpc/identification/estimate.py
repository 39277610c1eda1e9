"""Estimates with honest uncertainty: θ̂, λ̂, cov(θ̂) and confidence ellipsoids."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from idmpc import _checks
from idmpc.errors import DimensionError, InputError
from idmpc.identification.plant import PlantModel, plant_model_from_dict, plant_model_to_dict
from idmpc.io import write_json
from idmpc.models.spec import model_from_dict, model_to_dict

__all__ = ["ConfidenceEllipsoid", "Estimate", "load_estimate"]


@dataclass(frozen=True, eq=False)
class ConfidenceEllipsoid:
    """E = {θ : (θ − c)ᵀ S⁻¹ (θ − c) ≤ χ²_α(dof)} for a covariance ``S``.

    With S = λ₀ (N I)⁻¹ this is theory §2's E_SI: since V''_SI = 2I,
    (θ − θ₀)ᵀ V''_SI (θ − θ₀) ≤ 2 λ₀ χ²_α(d) / N is the same set.

    Attributes
    ----------
    center : ndarray, shape (d,)
    covariance : ndarray, shape (d, d)
        Positive definite.
    alpha : float
        Confidence level in (0, 1).
    dof : int
        Degrees of freedom of the χ² quantile (d by default).
    """

    center: np.ndarray
    covariance: np.ndarray
    alpha: float = 0.95
    dof: int | None = None

    def __post_init__(self):
        c = _checks.vector(self.center, "center", min_length=1)
        S = _checks.matrix(self.covariance, "covariance", shape=(c.size, c.size))
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "covariance", 0.5 * (S + S.T))
        object.__setattr__(self, "alpha", _checks.probability(self.alpha, "alpha"))
        dof = c.size if self.dof is None else _checks.integer(self.dof, "dof", minimum=1)
        object.__setattr__(self, "dof", dof)
        if np.linalg.eigvalsh(self.covariance)[0] <= 0:
            raise InputError("covariance must be positive definite for a bounded ellipsoid")

    @property
    def radius2(self) -> float:
        """χ²_α(dof), the squared Mahalanobis radius."""
        return float(chi2.ppf(self.alpha, self.dof))

    def mahalanobis2(self, theta) -> np.ndarray:
        """(θ − c)ᵀ S⁻¹ (θ − c) for θ of shape (d,) or (n, d).

        Parameters
        ----------
        theta : array_like, shape (d,) or (n, d)
            Parameter vectors.

        Returns
        -------
        float or ndarray, shape (n,)
            The squared Mahalanobis distances.
        """
        th = np.asarray(theta, dtype=float)
        if th.shape[-1] != self.center.size:
            raise DimensionError(f"theta must have {self.center.size} columns, got shape {th.shape}")
        delta = th - self.center
        sol = np.linalg.solve(self.covariance, delta.T if delta.ndim > 1 else delta)
        return np.einsum("ni,in->n", delta, sol) if delta.ndim > 1 else float(delta @ sol)

    def contains(self, theta) -> np.ndarray | bool:
        """Whether θ (shape (d,) or (n, d)) lies in the ellipsoid.

        Parameters
        ----------
        theta : array_like, shape (d,) or (n, d)
            Parameter vectors.

        Returns
        -------
        bool or ndarray of bool, shape (n,)
            Inside (or on) the ellipsoid.
        """
        m = self.mahalanobis2(theta)
        return m <= self.radius2

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Semi-axis lengths (ascending) and directions (columns).

        Returns
        -------
        lengths : ndarray, shape (d,)
            The semi-axes' lengths.
        directions : ndarray, shape (d, d)
            Their unit directions.
        """
        vals, vecs = np.linalg.eigh(self.covariance)
        return np.sqrt(vals * self.radius2), vecs

    def projection(self, i: int, j: int) -> ConfidenceEllipsoid:
        """The shadow of the ellipsoid on coordinates (i, j) (same χ²(dof) radius).

        Parameters
        ----------
        i, j : int
            The coordinates.

        Returns
        -------
        ConfidenceEllipsoid
            The 2-D ellipsoid.
        """
        idx = [i, j]
        return ConfidenceEllipsoid(self.center[idx], self.covariance[np.ix_(idx, idx)],
                                   self.alpha, self.dof)

    def boundary(self, n_points: int = 200) -> np.ndarray:
        """Points on the boundary of a 2-D ellipsoid, shape (n_points, 2).

        Parameters
        ----------
        n_points : int
            Points along the ellipse.

        Returns
        -------
        ndarray, shape (n_points, 2)
            The boundary, closed (its first and last points coincide).
        """
        if self.center.size != 2:
            raise DimensionError("boundary() needs a 2-D ellipsoid; use projection(i, j) first")
        t = np.linspace(0.0, 2.0 * np.pi, n_points)
        L = np.linalg.cholesky(self.covariance * self.radius2)
        return self.center + np.column_stack((np.cos(t), np.sin(t))) @ L.T

    def plot(self, ax=None, dims: tuple[int, int] = (0, 1), **kwargs):
        """Draw the (projected) ellipse on a matplotlib axis and return the axis.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Where to draw (default: the current axis).
        dims : (int, int)
            The coordinates to project on (an ellipsoid of more than two dimensions).
        kwargs
            Passed to ``ax.plot``.

        Returns
        -------
        matplotlib.axes.Axes
            The axis.
        """
        import matplotlib.pyplot as plt

        ax = plt.gca() if ax is None else ax
        ell = self if self.center.size == 2 else self.projection(*dims)
        pts = ell.boundary()
        ax.plot(pts[:, 0], pts[:, 1], **kwargs)
        return ax


@dataclass(frozen=True, eq=False)
class Estimate:
    """The result of identifying a model from data.

    Attributes
    ----------
    model : model object
        The model structure at θ̂.
    theta : ndarray, shape (d,)
        θ̂.
    lambda_hat : float
        Noise variance estimate V_N(θ̂) · N / (N − d).
    information : ndarray, shape (d, d)
        Sample per-sample information Î = (1/N) Σ ψψᵀ at θ̂.
    covariance : ndarray, shape (d, d)
        cov(θ̂) ≈ λ̂ (N Î)⁻¹ (pseudo-inverse when ``rank`` < d).
    n_samples : int
        N used in the criterion.
    loss : float
        V_N(θ̂) = (1/N) Σ ε².
    method : str
        "least-squares", "pem", or for a plant "oe-nls" (output error) and "ms+oe-nls" (multiple
        shooting, then output error).
    rank : int
        Numerical rank of Î (d unless a minimum-norm estimate was allowed).
    converged : bool
        Whether the optimizer reported convergence (always True for least squares).
    iterations : int
        Optimizer iterations (0 for least squares).
    residuals : ndarray, shape (N,)
        ε(t, θ̂).
    y_variance : float or None
        Variance of the output in the criterion (for ``fit_percent``).
    minima : tuple of (float, ndarray)
        A multi-start search's local minima: (loss, θ) of every start that converged, best
        first (empty for a single start): how many reached the best, and where the others
        stopped.
    """

    model: object
    theta: np.ndarray
    lambda_hat: float
    information: np.ndarray
    covariance: np.ndarray
    n_samples: int
    loss: float
    method: str
    rank: int
    converged: bool = True
    iterations: int = 0
    residuals: np.ndarray | None = None
    y_variance: float | None = None
    minima: tuple = ()

    @property
    def n_params(self) -> int:
        """d."""
        return int(self.theta.size)

    @property
    def std(self) -> np.ndarray:
        """Standard deviations of θ̂, shape (d,)."""
        return np.sqrt(np.diag(self.covariance))

    def ellipsoid(self, alpha: float = 0.95, *, dof: int | None = None) -> ConfidenceEllipsoid:
        """The α confidence ellipsoid centred at θ̂.

        Parameters
        ----------
        alpha : float
            The confidence level.
        dof : int, optional
            χ² degrees of freedom (default: d).

        Returns
        -------
        ConfidenceEllipsoid
            Centre θ̂, covariance cov θ̂.
        """
        if self.rank < self.n_params:
            raise InputError(
                f"the information matrix has rank {self.rank} < d = {self.n_params}: the "
                "confidence region is unbounded along the unexcited directions"
            )
        return ConfidenceEllipsoid(self.theta, self.covariance, alpha, dof)

    @property
    def fit_percent(self) -> float:
        """100 (1 − ‖ε‖/‖y − ȳ‖) of the one-step prediction."""
        if self.y_variance is None or self.y_variance == 0:
            return float("nan")
        return float(100.0 * (1.0 - np.sqrt(self.loss / self.y_variance)))

    @property
    def fpe(self) -> float:
        """Akaike's final prediction error V_N (1 + d/N)/(1 − d/N)."""
        N, d = self.n_samples, self.n_params
        return float(self.loss * (1 + d / N) / (1 - d / N))

    @property
    def aic(self) -> float:
        """N log V_N + 2d."""
        return float(self.n_samples * np.log(self.loss) + 2 * self.n_params)

    @property
    def bic(self) -> float:
        """Schwarz's criterion N log V_N + d log N."""
        return float(self.n_samples * np.log(self.loss) + self.n_params * np.log(self.n_samples))

    def to_dict(self) -> dict:
        """Everything needed to use the estimate again: :meth:`summary`, the model with θ̂,
        the covariance and the information (JSON-ready; :func:`load_estimate` reads it).

        Returns
        -------
        dict
            JSON-ready.
        """
        plant = isinstance(self.model, PlantModel)
        model = plant_model_to_dict(self.model) if plant else model_to_dict(self.model)
        return {**self.summary(), "model": model, "theta": self.theta.tolist(),
                "names": list(self._names()), "covariance": self.covariance.tolist(),
                "information": self.information.tolist()}

    def save(self, path):
        """Write :meth:`to_dict` as JSON to ``path``, atomically; returns the path.

        Parameters
        ----------
        path : str or Path
            The JSON file to write.

        Returns
        -------
        Path
            ``path``.
        """
        return write_json(path, {"estimate": self.to_dict()})

    def _names(self) -> tuple[str, ...]:
        return tuple(getattr(self.model, "names", tuple(f"theta{i}" for i in range(self.n_params))))

    def summary(self) -> dict:
        """A JSON-ready summary.

        Returns
        -------
        dict
            The structure, θ̂ with standard errors, λ̂, loss, fit, FPE, AIC and BIC.
        """
        names = getattr(self.model, "names", tuple(f"theta{i}" for i in range(self.n_params)))
        return {
            "method": self.method,
            "parameters": {n: float(v) for n, v in zip(names, self.theta, strict=True)},
            "std": {n: float(v) for n, v in zip(names, self.std, strict=True)},
            "lambda_hat": self.lambda_hat,
            "loss": self.loss,
            "fit_percent": self.fit_percent,
            "fpe": self.fpe,
            "aic": self.aic,
            "bic": self.bic,
            "n_samples": self.n_samples,
            "rank": self.rank,
            "converged": self.converged,
            "iterations": self.iterations,
        }


def load_estimate(path) -> Estimate:
    """An :class:`Estimate` from a file :meth:`Estimate.save` or ``idmpc identify --data`` wrote.

    The model comes back with θ̂ and its sampling period, with the covariance, λ̂, N and
    the information; residuals are not stored.

    Parameters
    ----------
    path : str or Path
        The JSON file.

    Returns
    -------
    Estimate
        With its model (structure, θ̂, Ts) restored.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror or exc})", field="estimate") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not JSON ({exc})", field="estimate") from None
    e = data.get("estimate", data) if isinstance(data, dict) else None
    if not isinstance(e, dict) or "covariance" not in e or "model" not in e:
        raise InputError(f"{path}: no estimate with a model and a covariance (write it with "
                         "Estimate.save or idmpc identify --data)", field="estimate")
    where = f"{path}: estimate.model"
    is_plant = isinstance(e["model"], dict) and e["model"].get("structure") == "plant"
    model = (plant_model_from_dict if is_plant else model_from_dict)(e["model"], where=where)
    theta = np.asarray(e["theta"], dtype=float)
    d = theta.size
    cov = np.asarray(e["covariance"], dtype=float)
    if cov.shape != (d, d):
        raise InputError(f"{path}: the covariance has shape {cov.shape}, θ has {d} entries", field="estimate")
    info = np.asarray(e.get("information", np.linalg.pinv(cov) * e["lambda_hat"] / e["n_samples"]))
    return Estimate(model=model, theta=theta, lambda_hat=float(e["lambda_hat"]), information=info,
                    covariance=cov, n_samples=int(e["n_samples"]), loss=float(e["loss"]),
                    method=e.get("method", "pem"), rank=int(e.get("rank", d)),
                    converged=bool(e.get("converged", True)), iterations=int(e.get("iterations", 0)))
