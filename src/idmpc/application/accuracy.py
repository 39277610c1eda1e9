"""How good is a Hessian estimate? Classification agreement (thesis (4.4)) and d = 2 contours."""

from __future__ import annotations

import io as _io

import numpy as np

from idmpc import _checks
from idmpc.application.hessian import evaluate_batch
from idmpc.io import atomic_write_bytes

__all__ = ["classification_agreement", "contour_figure", "contour_grid"]


def classification_agreement(cost, hessian, gamma: float, *, theta0=None, n_points: int = 400,
                             band: float = 0.05, radius: float = 1.5, seed=None,
                             jobs: int = 1) -> dict:
    """Fraction of sampled points that ½ΔᵀV''Δ and the true V_app classify alike.

    Points are drawn uniformly in the ellipsoid ``radius`` × E_app of the
    estimate; a point is "inside" when its value is below (1 − band)/γ and
    "outside" above (1 + band)/γ; points in the band by either measure are left
    out (thesis (4.4)).

    Parameters
    ----------
    cost : ApplicationCost
        The true V_app.
    hessian : array_like, shape (d, d)
        The V''_app estimate under test.
    gamma : float
        Accuracy γ (the set V_app ≤ 1/γ).
    theta0 : array_like, optional
        Centre (default ``cost.theta0``).
    n_points : int
        Sampled points.
    band : float
        Relative band around 1/γ left out of the comparison (points too close to call).
    radius : float
        The sampling ellipsoid's size relative to the estimated E_app.
    seed : seed
    jobs : int
        Processes for the V_app evaluations.

    Returns
    -------
    dict
        agreement, its Monte Carlo standard error, counts.
    """
    gamma = _checks.positive(gamma, "gamma")
    H = np.asarray(hessian.matrix if hasattr(hessian, "matrix") else hessian, dtype=float)
    th0 = _checks.vector(theta0 if theta0 is not None else cost.theta0, "theta0")
    d = th0.size
    w, V = np.linalg.eigh(H)
    w = np.maximum(w, 1e-12 * max(w.max(), 1e-300))
    semi = np.sqrt(2.0 / (gamma * w))  # semi-axes of E_app
    rng = _checks.rng(seed)
    xi = rng.standard_normal((n_points, d))
    xi *= (rng.uniform(size=(n_points, 1)) ** (1.0 / d)) / np.linalg.norm(xi, axis=1, keepdims=True)
    D = radius * (xi * semi) @ V.T
    true = evaluate_batch(cost, th0 + D, jobs)
    quad = 0.5 * np.einsum("ni,ij,nj->n", D, H, D)
    lo, hi = (1 - band) / gamma, (1 + band) / gamma
    clear = ((true < lo) | (true > hi)) & ((quad < lo) | (quad > hi))
    agree = (true[clear] < lo) == (quad[clear] < lo)
    n = int(clear.sum())
    frac = float(agree.mean()) if n else float("nan")
    return {"agreement": frac, "stderr": float(np.sqrt(frac * (1 - frac) / n)) if n else float("nan"),
            "points": n, "excluded": int(n_points - n), "band": band}


def contour_grid(cost, theta0, half_widths, *, n: int = 41, jobs: int = 1):
    """V_app on an n × n grid around θ₀ (d = 2): (X, Y, V).

    Parameters
    ----------
    cost : callable
        θ ↦ V_app(θ).
    theta0 : array_like, shape (2,)
        The centre.
    half_widths : array_like, shape (2,)
        Half the grid's extent per parameter.
    n : int
        Points per axis.
    jobs : int
        Workers of the evaluations.

    Returns
    -------
    X, Y, V : ndarray, shape (n, n)
    """
    th0 = _checks.vector(theta0, "theta0", length=2)
    hw = _checks.vector(half_widths, "half_widths", length=2)
    xs = th0[0] + np.linspace(-hw[0], hw[0], n)
    ys = th0[1] + np.linspace(-hw[1], hw[1], n)
    X, Y = np.meshgrid(xs, ys)
    vals = evaluate_batch(cost, np.column_stack([X.ravel(), Y.ravel()]), jobs).reshape(X.shape)
    return X, Y, vals


def contour_figure(path, grid, estimates, gamma: float, theta0, *, names=("θ1", "θ2")):
    """Save the true contour V_app = 1/γ against each estimate's ellipse (PNG or SVG).

    Parameters
    ----------
    path : path
        The file (.png or .svg).
    grid : tuple
        (X, Y, V) of :func:`contour_grid`.
    estimates : sequence of HessianEstimate
        Each draws the ellipse (γ/2) δᵀ V'' δ = 1 of its matrix, labelled by its method.
    gamma : float
        The accuracy γ (the contour is V_app = 1/γ).
    theta0 : array_like, shape (2,)
        θ₀.
    names : tuple of str
        The axes' labels.

    Returns
    -------
    Path
        The file written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    X, Y, V = grid
    fig, ax = plt.subplots(figsize=(5, 4.2))
    Vp = np.where(np.isfinite(V), V, np.nanmax(V[np.isfinite(V)]) * 10)
    ax.contour(X, Y, Vp, levels=[1.0 / gamma], colors="k", linewidths=2)
    ax.plot([], [], "k", lw=2, label="true V_app = 1/γ")
    t = np.linspace(0, 2 * np.pi, 300)
    th0 = np.asarray(theta0, dtype=float)
    for k, est in enumerate(estimates):
        H = est.matrix
        w, U = np.linalg.eigh(H)
        w = np.maximum(w, 1e-300)
        circle = np.column_stack([np.cos(t), np.sin(t)]) * np.sqrt(2.0 / (gamma * w))
        pts = th0 + circle @ U.T
        ax.plot(pts[:, 0], pts[:, 1], "--", color=f"C{k}", label=f"{est.method} ({est.evaluations} evals)")
    ax.plot(*th0, "k+", ms=10)
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"application set, γ = {gamma:g}")
    fig.tight_layout()
    buf = _io.BytesIO()
    fmt = "svg" if str(path).endswith(".svg") else "png"
    fig.savefig(buf, format=fmt, dpi=120)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
