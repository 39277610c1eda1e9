"""Figures of the design pipeline (computing is elsewhere; these only draw)."""

from __future__ import annotations

import io

import numpy as np

__all__ = ["ellipses_figure", "hessian_figure", "spectrum_figure"]


def _save(fig, path):
    import matplotlib.pyplot as plt

    from idmpc.io import atomic_write_bytes

    buf = io.BytesIO()
    fmt = "svg" if str(path).endswith(".svg") else "png"
    fig.savefig(buf, format=fmt, dpi=120)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plane(result):
    """Orthonormal basis V (d, 2) and axis labels: the coordinates for d = 2, else the two
    leading eigenvectors of V''_app (the directions the application cares most about)."""
    d = result.model.n_params
    names = list(result.model.names)
    if d == 2:
        return np.eye(2), [f"{names[0]} − θ₀", f"{names[1]} − θ₀"]
    _w, V = np.linalg.eigh(result.hessian_matrix)
    return V[:, ::-1][:, :2], ["v₁ᵀ(θ − θ₀)", "v₂ᵀ(θ − θ₀)"]


def _conic(ax, M, level, V, extent, **kw):
    """Draw {x : xᵀ(VᵀMV)x = level} in the plane (a section; a slab when singular)."""
    A = V.T @ M @ V
    xs = np.linspace(-extent[0], extent[0], 241)
    ys = np.linspace(-extent[1], extent[1], 241)
    X, Y = np.meshgrid(xs, ys)
    Z = A[0, 0] * X**2 + 2 * A[0, 1] * X * Y + A[1, 1] * Y**2
    ax.contour(X, Y, Z, levels=[level], **kw)


def ellipses_figure(path, result):
    """E_app and E_SI with the θ̂ clouds of the designed and the white input."""
    plt = _plt()
    V, labels = _plane(result)
    th0 = np.asarray(result.model.theta)
    s = result.scenario.experiment
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    pts = []
    val = result.validation
    if val is not None:
        for est, name, color in ((val.white_estimates, "white input, same power", "C3"),
                                 (val.estimates, "designed input", "C0")):
            if est is None:
                continue
            P = (est - th0) @ V
            P = P[np.all(np.isfinite(P), axis=1)]
            pts.append(P)
            ax.plot(P[:, 0], P[:, 1], ".", ms=2.5, alpha=0.4, color=color, label=f"θ̂: {name}")
    H, I = result.hessian_matrix, result.design.information
    lam, N = result.scenario.model.lambda0, s.N
    # E_app: ½ΔᵀHΔ = 1/γ ; E_SI: (N/λ₀)ΔᵀIΔ = χ²
    wH = np.linalg.eigvalsh(V.T @ H @ V)
    wI = np.linalg.eigvalsh(V.T @ I @ V)
    r_app = np.sqrt(2.0 / (s.gamma * max(wH[0], 1e-300)))
    r_si = np.sqrt(result.quantile * lam / (N * max(wI[0], 1e-300)))
    ext = min(max(r_app, r_si) * 1.4, 1e6)
    if pts:
        allp = np.vstack(pts)
        ext = max(np.percentile(np.abs(allp), 99.5) * 1.3, ext if np.isfinite(ext) else 0)
        ext = min(ext, np.percentile(np.abs(allp), 99.5) * 3)
    extent = (ext, ext)
    _conic(ax, H, 2.0 / s.gamma, V, extent, colors="k", linewidths=2)
    _conic(ax, I, result.quantile * lam / N, V, extent, colors="C2", linewidths=1.5, linestyles="--")
    ax.plot([], [], "k", lw=2, label="E_app: V_app ≈ 1/γ")
    ax.plot([], [], "C2--", lw=1.5, label=f"E_SI (designed I), α = {s.alpha}")
    ax.set_xlim(-ext, ext)
    ax.set_ylim(-ext, ext)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.ticklabel_format(style="sci", scilimits=(-3, 3))
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{result.scenario.name}: sections through θ₀", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def spectrum_figure(path, result):
    """The designed spectrum with the white-noise level."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    result.design.plot(ax)
    ax.set_title(f"{result.scenario.name}: {result.design.family}, power "
                 f"{result.design.designed_power:.4g}", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def hessian_figure(path, result, *, n: int = 25, jobs: int = 1):
    """Accuracy of V''_app: true V_app against ½ΔᵀV''Δ along each eigenvector, and for
    d = 2 the true contour V_app = 1/γ against the estimated ellipse."""
    from idmpc.application.hessian import _batch

    plt = _plt()
    cost, H = result.cost, result.hessian_matrix
    gamma = result.scenario.experiment.gamma
    th0 = np.asarray(result.model.theta, dtype=float)
    d = th0.size
    w, V = np.linalg.eigh(H)
    ncols = 2 if d == 2 else 1
    fig, axes = plt.subplots(1, ncols, figsize=(5.2 * ncols, 4.0))
    axes = np.atleast_1d(axes)
    ax = axes[0]
    s = np.linspace(-1.5, 1.5, 21)
    for i in range(d):
        radius = np.sqrt(2.0 / (gamma * max(w[i], 1e-12 * max(w.max(), 1e-300))))
        radius = min(radius, 10 * np.max(np.abs(th0)) + 1e-9)
        pts = th0 + np.outer(s * radius, V[:, i])
        true = _batch(cost, pts, jobs)
        quad = 0.5 * (s * radius) ** 2 * w[i]
        ax.plot(s, true * gamma, "-", color=f"C{i}", label=f"true, v{i + 1}")
        ax.plot(s, quad * gamma, "--", color=f"C{i}")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("step along eigenvector (units of the E_app radius)")
    ax.set_ylabel("γ · V_app  (dashed: ½ΔᵀV''Δ)")
    ax.set_ylim(0, 3)
    ax.legend(fontsize=7)
    if d == 2:
        from idmpc.application.accuracy import contour_grid

        semi = np.sqrt(2.0 / (gamma * np.maximum(w, 1e-300))).max() * 1.6
        X, Y, Z = contour_grid(cost, th0, [semi, semi], n=n, jobs=jobs)
        ax2 = axes[1]
        Zp = np.where(np.isfinite(Z), Z, np.nanmax(Z[np.isfinite(Z)]) * 10)
        ax2.contour(X, Y, Zp, levels=[1.0 / gamma], colors="k", linewidths=2)
        t = np.linspace(0, 2 * np.pi, 300)
        circ = np.column_stack([np.cos(t), np.sin(t)]) * np.sqrt(2.0 / (gamma * np.maximum(w, 1e-300)))
        e = th0 + circ @ V.T
        method = getattr(result.hessian, "method", "given")
        ax2.plot(e[:, 0], e[:, 1], "C1--", label=f"½ΔᵀV''Δ = 1/γ ({method})")
        ax2.plot([], [], "k", lw=2, label="true V_app = 1/γ")
        ax2.plot(*th0, "k+")
        ax2.set_xlabel(result.model.names[0])
        ax2.set_ylabel(result.model.names[1])
        ax2.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)
