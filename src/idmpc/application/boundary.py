"""Points on the boundary of the true application set {θ : V_app(θ) ≤ 1/γ}.

Where V_app is far from quadratic (a constrained MPC whose constraints switch on
inside the set), E_app from a Hessian can stick out of the true set. Boundary
points give the scenario form of the application constraint (theory §2, issue
"scenario form"): each boundary point Δᵢ must lie outside E_SI,
(N/λ₀) Δᵢᵀ I Δᵢ ≥ χ²_α — E_SI inside the true set along every sampled ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.application.hessian import Ray
from idmpc.parallel import parallel_map

__all__ = ["ApplicationBoundary", "application_boundary"]


@dataclass(frozen=True, eq=False)
class ApplicationBoundary:
    """Boundary points Δᵢ (rows) with V_app(θ₀ + Δᵢ) = 1/γ, and the evaluations spent."""

    deltas: np.ndarray
    evaluations: int
    directions: int
    missed: int


def application_boundary(cost, hessian, gamma: float, *, n_directions: int = 48, seed=None,
                         jobs: int = 1) -> ApplicationBoundary:
    """Boundary points along ± rays uniform in the coordinates whitened by ``hessian``.

    Rays on which V_app stays below 1/γ (an unbounded set in that direction, e.g. the
    directions a static-gain requirement ignores) are counted in ``missed``.
    """
    gamma = _checks.positive(gamma, "gamma")
    H = np.asarray(hessian, dtype=float)
    th0 = np.asarray(cost.theta0, dtype=float)
    d = th0.size
    w, U = np.linalg.eigh(0.5 * (H + H.T))
    w = np.maximum(w, 1e-6 * max(w.max(), 1e-300))
    whiten = U @ np.diag(np.sqrt(2.0 / (gamma * w))) @ U.T
    rng = _checks.rng(seed)
    dirs = rng.standard_normal((n_directions, d))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs = np.vstack([dirs, -dirs]) @ whiten.T
    out = parallel_map(Ray(cost, th0, 1.0 / gamma, 0.8), list(dirs), jobs=jobs)
    s = np.array([o[0] for o in out])
    ok = np.isfinite(s)
    return ApplicationBoundary(s[ok, None] * dirs[ok], int(sum(o[1] for o in out)), int(dirs.shape[0]),
                               int((~ok).sum()))
