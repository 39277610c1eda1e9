"""The application check: is an identified model good enough for its application?

The design promised: with probability α the estimate θ̂ satisfies V_app(θ̂) ≤ 1/γ. Once a
real experiment has produced θ̂ and its covariance P, the check asks the same question from
the data's side. The true θ₀ is unknown, so the application is built on the estimate (the
MPC or P controller of θ̂ on the plant θ̂ is the reference performance), and:

* the design's own test, applied to P: the confidence ellipsoid
  E = {θ : (θ − θ̂)ᵀ P⁻¹ (θ − θ̂) ≤ χ²_α} lies in the application set. For the quadratic
  set {θ : (γ/2)(θ − θ̂)ᵀ V''_app (θ − θ̂) ≤ 1} this is λ_max(χ²_α (γ/2) V''_app P) ≤ 1
  (``ellipsoid_ratio``); for the set given by boundary points θ̂ + δᵢ of the true
  V_app = 1/γ it is δᵢᵀ P⁻¹ δᵢ ≥ χ²_α for every i (``boundary_ratio`` = max χ²_α/δᵢᵀP⁻¹δᵢ);
* the probability that V_app(θ) ≤ 1/γ for θ ~ N(θ̂, P), by simulating the closed loop at
  ``samples`` draws (``probability`` with its standard error), and the same for the
  quadratic approximation (``quadratic_probability``).

The verdict is yes when the sampled probability reaches α. Near θ₀, V_app(θ; θ̂) ≈
V_app(θ̂; θ₀), so this estimates the probability the design promised; the ellipsoid test is
the design's sufficient condition and is reported beside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc.application.boundary import application_boundary
from idmpc.application.hessian import central_difference_hessian
from idmpc.design.constraints import chi2_quantile
from idmpc.errors import InputError
from idmpc.identification.estimate import ConfidenceEllipsoid

__all__ = ["ApplicationCheck", "application_check"]


@dataclass(frozen=True, eq=False)
class ApplicationCheck:
    """The result of :func:`application_check`.

    Attributes
    ----------
    theta : ndarray, shape (d,)
        θ̂.
    covariance : ndarray, shape (d, d)
        P = cov(θ̂).
    gamma, alpha : float
        The requirement V_app ≤ 1/γ with probability α.
    chi2_quantile : float
        χ²_α of the design's degrees of freedom.
    hessian : ndarray, shape (d, d)
        V''_app at θ̂.
    ellipsoid_ratio : float
        λ_max(χ²_α (γ/2) V''_app P); ≤ 1 means E ⊆ the quadratic application set.
    boundary_ratio : float or None
        max_i χ²_α / (δᵢᵀ P⁻¹ δᵢ) over boundary points; ≤ 1 means none lies inside E.
    test : str
        The design's application set: "ellipsoid", "boundary" or "both".
    contained : bool
        The design's test passes.
    probability, probability_stderr : float
        P(V_app(θ) ≤ 1/γ) for θ ~ N(θ̂, P), sampled, and its binomial standard error.
    quadratic_probability : float
        The same for (1/2)(θ − θ̂)ᵀ V''_app (θ − θ̂) ≤ 1/γ.
    samples : int
    ok : bool
        The verdict: ``probability ≥ alpha``.
    notes : list of str
    data_factor : float or None
        When the design's test fails: how many times the data's information must grow for
        it to pass (the covariance scales as 1/(N · power) at a fixed spectrum shape: this
        many times the samples at the same input power, or the power at the same length);
        None when the test passes.
    sampled_theta, sampled_value : ndarray or None
        The drawn θ (samples, d) and their V_app (for :meth:`plot`).
    boundary_points : ndarray or None
        δᵢ of the boundary points found (boundary test), for :meth:`plot`.
    """

    theta: np.ndarray
    covariance: np.ndarray
    gamma: float
    alpha: float
    chi2_quantile: float
    hessian: np.ndarray
    ellipsoid_ratio: float
    boundary_ratio: float | None
    test: str
    contained: bool
    probability: float
    probability_stderr: float
    quadratic_probability: float
    samples: int
    ok: bool
    notes: list = field(default_factory=list)
    sampled_theta: np.ndarray | None = field(default=None, repr=False)
    sampled_value: np.ndarray | None = field(default=None, repr=False)
    boundary_points: np.ndarray | None = field(default=None, repr=False)
    data_factor: float | None = None

    def plot(self, ax=None, dims: tuple[int, int] = (0, 1), names=None):
        """The estimate's confidence ellipse, the application set and the sampled models
        (good: V_app ≤ 1/γ, bad: above), projected on parameters ``dims``; returns the axis.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Where to draw (default: the current axis).
        dims : (int, int)
            The parameters to project on.
        names : sequence of str, optional
            The axes' labels (default: the model's parameter names).

        Returns
        -------
        matplotlib.axes.Axes
        """
        import matplotlib.pyplot as plt

        ax = plt.gca() if ax is None else ax
        i, j = dims
        names = names or [f"θ{k + 1}" for k in range(self.theta.size)]
        if self.sampled_theta is not None:
            good = np.isfinite(self.sampled_value) & (self.sampled_value <= 1.0 / self.gamma)
            pts = self.sampled_theta
            ax.plot(pts[good, i], pts[good, j], ".", ms=3, color="C2", alpha=0.6,
                    label="sampled θ: V_app ≤ 1/γ")
            ax.plot(pts[~good, i], pts[~good, j], "x", ms=4, color="C3", label="sampled θ: V_app > 1/γ")
        E = ConfidenceEllipsoid(self.theta, self.covariance, self.alpha)
        E.plot(ax, dims=dims, color="C0", label=f"confidence ellipsoid (α = {self.alpha})")
        if np.linalg.eigvalsh(self.hessian).min() > 0:
            Q = np.linalg.inv(self.gamma / 2.0 * self.hessian)   # {δ : δᵀ Q⁻¹ δ ≤ 1}
            t = np.linspace(0.0, 2.0 * np.pi, 200)
            Lq = np.linalg.cholesky(Q[np.ix_([i, j], [i, j])])   # its shadow on (i, j)
            ring = self.theta[[i, j]] + np.column_stack((np.cos(t), np.sin(t))) @ Lq.T
            ax.plot(ring[:, 0], ring[:, 1], color="C1", ls="--", label="application set (quadratic)")
        if self.boundary_points is not None and self.boundary_points.size:
            b = self.theta + self.boundary_points
            ax.plot(b[:, i], b[:, j], "s", ms=3, color="C1", label="V_app = 1/γ (boundary points)")
        ax.plot(self.theta[i], self.theta[j], "k+", ms=10, label="θ̂")
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.set_title(f"P(V_app ≤ 1/γ) = {self.probability:.3f} → {'yes' if self.ok else 'no'}", fontsize=10)
        ax.legend(fontsize=7, loc="best")
        return ax

    def summary(self) -> dict:
        """The check as JSON-ready data.

        Returns
        -------
        dict
            The verdict, γ, α, the test and its ratios, the Monte Carlo probability with its
            standard error.
        """
        return {
            "ok": self.ok, "verdict": "yes" if self.ok else "no",
            "gamma": self.gamma, "alpha": self.alpha, "chi2_quantile": self.chi2_quantile,
            "test": self.test, "contained": self.contained, "ellipsoid_ratio": self.ellipsoid_ratio,
            "boundary_ratio": self.boundary_ratio, "data_factor": self.data_factor,
            "probability": {"value": self.probability, "stderr": self.probability_stderr,
                            "samples": self.samples},
            "quadratic_probability": self.quadratic_probability,
            "hessian": self.hessian, "theta": self.theta, "notes": self.notes,
        }


def application_check(estimate, cost, *, gamma: float, alpha: float = 0.95, dof: str = "full",
                      hessian=None, application_set: str = "ellipsoid", boundary_directions: int = 48,
                      samples: int = 1000, seed=0, jobs: int = 1) -> ApplicationCheck:
    """Check an estimate against an application (see the module docstring).

    Parameters
    ----------
    estimate : Estimate
        θ̂ and its covariance (``identify`` or ``load_estimate``).
    cost : ApplicationCost
        V_app with the plant and the reference controller at θ̂ (``cost.theta0`` = θ̂).
    gamma, alpha : float
        Accuracy γ and probability α of the requirement.
    dof : {"full", "rank"}
        χ² degrees of freedom, as in the design.
    hessian : array_like, shape (d, d), optional
        V''_app at θ̂; default: central differences of ``cost``.
    application_set : {"ellipsoid", "boundary", "both"}
        The design's test.
    samples : int
        Draws θ ~ N(θ̂, P) for the sampled probability (0: skip it; the verdict then
        falls back on the design's test).
    seed : seed
        Of the draws and the boundary rays.
    jobs : int
        Processes for the simulations.
    boundary_directions : int
        ± direction pairs of the boundary search (application_set 'boundary' or 'both').

    Returns
    -------
    ApplicationCheck
        The verdict, the sampled probability P(V_app(θ) ≤ 1/γ), the containment test and V''_app at θ̂.
    """
    gamma = _checks.positive(gamma, "gamma")
    alpha = _checks.probability(alpha, "alpha")
    samples = _checks.integer(samples, "samples", minimum=0)
    if application_set not in ("ellipsoid", "boundary", "both"):
        raise InputError("application_set must be 'ellipsoid', 'boundary' or 'both', got "
                         f"{application_set!r}", field="application_set")
    theta = np.asarray(estimate.theta, dtype=float)
    P = np.asarray(estimate.covariance, dtype=float)
    if not np.allclose(np.asarray(cost.theta0, float), theta, rtol=0, atol=1e-12 * (1 + np.abs(theta).max())):
        raise InputError("the application cost must be built on the estimate (cost.theta0 = θ̂): the "
                         "estimate stands in for the unknown true system", field="cost")
    if getattr(estimate, "rank", theta.size) < theta.size:
        raise InputError(f"the estimate's information has rank {estimate.rank} < d = {theta.size}: its "
                         "confidence region is unbounded, no application can be guaranteed; excite "
                         "more parameter directions", field="estimate")
    notes = []
    if hessian is None:
        H = central_difference_hessian(cost, gamma=gamma, jobs=jobs).matrix
    else:
        H = _checks.matrix(hessian, "hessian", shape=(theta.size, theta.size))
    H = 0.5 * (H + H.T)
    w, U = np.linalg.eigh(H)
    if w.min() < -1e-8 * max(abs(w).max(), 1e-300):
        notes.append(f"V''_app at θ̂ had a negative eigenvalue {w.min():.3g}; projected onto the PSD cone")
    H = (U * np.maximum(w, 0.0)) @ U.T
    q, _ = chi2_quantile(alpha, dof, H)
    L = np.linalg.cholesky(0.5 * (P + P.T))
    ratio_e = float(np.linalg.eigvalsh(q * gamma / 2.0 * (L.T @ H @ L)).max())
    ratio_b, bpoints = None, None
    rng = np.random.default_rng(_checks.seed_sequence(seed, "seed"))
    if application_set in ("boundary", "both"):
        b = application_boundary(cost, H, gamma, n_directions=boundary_directions, seed=rng, jobs=jobs)
        bpoints = b.deltas
        if b.deltas.shape[0]:
            m2 = np.einsum("ij,ij->i", b.deltas, np.linalg.solve(P, b.deltas.T).T)
            ratio_b = float(np.max(q / m2))
        if b.missed:
            notes.append(f"{b.missed} of {b.rays} boundary rays never left the application set")
    contained = {"ellipsoid": ratio_e <= 1.0, "boundary": ratio_b is None or ratio_b <= 1.0,
                 "both": ratio_e <= 1.0 and (ratio_b is None or ratio_b <= 1.0)}[application_set]
    z = rng.standard_normal((max(samples, 2000), theta.size))
    quad = float(np.mean(0.5 * np.einsum("ij,jk,ik->i", z @ L.T, H, z @ L.T) <= 1.0 / gamma))
    thetas, v, prob, se, ok = _sampled(cost, theta, z, L, samples, gamma, alpha, contained, jobs, notes)
    return ApplicationCheck(theta, P, gamma, alpha, q, H, ratio_e, ratio_b, application_set, bool(contained),
                            prob, se, quad, samples, bool(ok), notes, thetas, v, bpoints,
                            _data_factor(application_set, ratio_e, ratio_b, contained))


def _data_factor(application_set, ratio_e, ratio_b, contained):
    """How many times the information must grow for the design's test to pass (None when it
    passes): the test's ratios scale with P, so the largest ratio that fails."""
    if contained:
        return None
    used = {"ellipsoid": [ratio_e], "boundary": [ratio_b], "both": [ratio_e, ratio_b]}[application_set]
    factor = max((r for r in used if r is not None), default=None)
    return None if factor is None else float(factor)


def _sampled(cost, theta, z, L, samples, gamma, alpha, contained, jobs, notes):
    """The probability that V_app(θ) ≤ 1/γ for θ ~ N(θ̂, L Lᵀ), by simulating ``samples`` draws
    (the containment test's verdict where there are none), with its standard error."""
    thetas = v = None
    if samples:
        thetas = theta + z[:samples] @ L.T
        v = cost.evaluate_many(thetas, jobs=jobs)
        good = np.isfinite(v) & (v <= 1.0 / gamma)
        prob = float(np.mean(good))
        se = float(np.sqrt(max(prob * (1 - prob), 1.0 / samples) / samples))
        if np.any(~np.isfinite(v)):
            notes.append(f"{int(np.sum(~np.isfinite(v)))} of {samples} sampled models gave an unstable or "
                         "failed closed loop (counted as not good enough)")
        ok = prob >= alpha
        if ok != contained:
            notes.append("the sampled probability and the design's containment test disagree: "
                         + ("the test is conservative here (the set is larger than its quadratic or "
                            "boundary approximation)" if ok else
                            "the quadratic approximation of V_app is optimistic at this uncertainty"))
    else:
        prob, se, ok = float("nan"), float("nan"), contained
        notes.append("no sampled probability (samples = 0): the verdict is the design's containment test")
    return thetas, v, prob, se, ok
