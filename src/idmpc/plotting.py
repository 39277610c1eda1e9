"""Figures of the design pipeline (computing is elsewhere; these only draw)."""

from __future__ import annotations

import io

import numpy as np

from idmpc.application.accuracy import contour_grid
from idmpc.application.hessian import evaluate_batch
from idmpc.io import atomic_write_bytes

__all__ = ["ellipses_figure", "hessian_figure", "mimo_compare_figure", "singular_value_figure",
           "spectrum_figure"]


def save_figure(fig, path):
    """Write ``fig`` to ``path`` atomically (PNG, or SVG by the suffix) and close it.

    Parameters
    ----------
    fig : matplotlib Figure
    path : path
        The file.

    Returns
    -------
    Path
        The file written.
    """
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fmt = "svg" if str(path).endswith(".svg") else "png"
    fig.savefig(buf, format=fmt, dpi=120)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend (loaded on first use).

    Returns
    -------
    module
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _planes(result):
    """[(V (d, 2), axis labels)] to draw: the one plane for d = 2; for d > 2 the plane of the
    two leading eigenvectors of V''_app (the directions the application cares most about)
    followed by every pair of coordinates (a corner plot)."""
    names = list(result.model.names)
    th0 = np.asarray(result.model.theta, dtype=float)
    d = th0.size

    def lab(i):
        v = f"{th0[i]:.4g}" if th0[i] >= 0 else f"({th0[i]:.4g})"
        return f"Δ{names[i]} = {names[i]} − {v}"

    if d == 2:
        return [(np.eye(2), [lab(0), lab(1)])]
    _w, V = np.linalg.eigh(result.hessian_matrix)
    out = [(V[:, ::-1][:, :2], ["v₁ᵀ(θ − θ₀) (V''_app's first eigenvector)", "v₂ᵀ(θ − θ₀)"])]
    # pairs of at most four coordinates: those the design leaves the most uncertain (relative)
    keep = list(range(d))
    if d > 4:
        info = np.asarray(result.design.information, dtype=float)
        std = np.sqrt(np.maximum(np.diag(np.linalg.pinv(info)), 0.0))
        rel = std / np.maximum(np.abs(th0), 1e-12)
        keep = sorted(np.argsort(rel)[::-1][:4].tolist())
    for a, i in enumerate(keep):
        for j in keep[a + 1:]:
            E = np.zeros((d, 2))
            E[i, 0] = E[j, 1] = 1.0
            out.append((E, [lab(i), lab(j)]))
    return out


def _shadow(M, V):
    """The 2 × 2 matrix of the projection (shadow) of {x : xᵀMx ≤ c} on the plane V (d, 2),
    orthonormal columns: {y : yᵀ (Vᵀ M⁻¹ V)⁻¹ y ≤ c}. The clouds of θ̂ are projections, so
    the ellipsoids are drawn the same way. A singular M (an application blind to some
    directions) has an unbounded shadow: its section through θ₀ is drawn instead."""
    M = 0.5 * (M + M.T)
    w = np.linalg.eigvalsh(M)
    if w[0] <= 1e-12 * max(w[-1], 1e-300):
        return V.T @ M @ V, False
    return np.linalg.inv(V.T @ np.linalg.inv(M) @ V), True


def _conic(ax, M, level, V, extent, **kw):
    """Draw {y : yᵀ A y = level} in the plane, A the shadow (or section) of M on V."""
    A, _ = _shadow(M, V)
    xs = np.linspace(-extent[0], extent[0], 241)
    ys = np.linspace(-extent[1], extent[1], 241)
    X, Y = np.meshgrid(xs, ys)
    Z = A[0, 0] * X**2 + 2 * A[0, 1] * X * Y + A[1, 1] * Y**2
    ax.contour(X, Y, Z, levels=[level], **kw)


def _ellipse_panel(ax, result, V, labels, legend: bool):
    th0 = np.asarray(result.model.theta)
    s = result.scenario.experiment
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
    # a plant design's noise scale is 1 (its σ are in the measured quantities' own units)
    lam, N = getattr(result.scenario.model, "lambda0", 1.0), s.N
    # E_app: ½ΔᵀHΔ = 1/γ ; E_SI: (N/λ₀)ΔᵀIΔ = χ²
    wH = np.linalg.eigvalsh(_shadow(H, V)[0])
    wI = np.linalg.eigvalsh(_shadow(I, V)[0])
    r_app = np.sqrt(2.0 / (s.gamma * max(wH[0], 1e-300)))
    r_si = np.sqrt(result.quantile * lam / (N * max(wI[0], 1e-300)))
    ext = min(max(r_app, r_si) * 1.4, 1e6)
    if pts:
        allp = np.vstack(pts)
        ext = max(np.percentile(np.abs(allp), 99.5) * 1.3, ext if np.isfinite(ext) else 0)
        ext = min(ext, np.percentile(np.abs(allp), 99.5) * 3)
    extent = (ext, ext)
    _conic(ax, H, 2.0 / s.gamma, V, extent, colors="k", linewidths=2)
    bpts = getattr(result, "boundary_points", None)
    if bpts is not None and len(bpts):
        # the application set as the design used it: points of the true V_app = 1/γ, projected
        B = np.asarray(bpts, dtype=float) @ V
        ax.plot(B[:, 0], B[:, 1], "x", color="C4", ms=4, mew=1,
                label=f"true V_app = 1/γ ({len(B)} boundary points the design used)")
    _conic(ax, I, result.quantile * lam / N, V, extent, colors="C2", linewidths=1.5, linestyles="--")
    ax.plot(0.0, 0.0, "k+", ms=8, label="θ₀")
    ax.plot([], [], "k", lw=2, label="E_app: ½ΔᵀV''Δ = 1/γ (quadratic)"
            + ("" if _shadow(H, V)[1] else ", section"))
    ax.plot([], [], "C2--", lw=1.5, label=f"E_SI (designed I), α = {s.alpha}")
    ax.set_xlim(-ext, ext)
    ax.set_ylim(-ext, ext)
    ax.set_xlabel(labels[0], fontsize=8)
    ax.set_ylabel(labels[1], fontsize=8)
    ax.ticklabel_format(style="sci", scilimits=(-2, 2))
    ax.tick_params(labelsize=7)
    ax.xaxis.get_offset_text().set_fontsize(7)
    ax.yaxis.get_offset_text().set_fontsize(7)
    ax.locator_params(nbins=5)
    if legend:
        ax.legend(fontsize=7, loc="upper right")


def ellipses_figure(path, result):
    """E_app and E_SI with the θ̂ clouds of the designed and the white input: one plane for
    two parameters; for more, the leading eigen-plane of V''_app and every coordinate pair.
    Projections (shadows) of the ellipsoids, as the clouds are projections of the estimates."""
    plt = pyplot()
    planes = _planes(result)
    k = len(planes)
    cols = 1 if k == 1 else min(3, k)
    rows = -(-k // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 if k == 1 else 4.2 * cols,
                                                  4.4 if k == 1 else 3.8 * rows), squeeze=False)
    for n_, (ax, (V, labels)) in enumerate(zip(axes.flat, planes, strict=False)):
        _ellipse_panel(ax, result, V, labels, legend=n_ == 0)
    for ax in list(axes.flat)[k:]:
        ax.set_visible(False)
    note = ""
    if getattr(result.scenario.design, "application_set", "ellipsoid") in ("boundary", "both"):
        note = " — the design also used boundary points of the true set (×)"
    if result.model.n_params > 4:
        note += f"; pairs of the 4 (of {result.model.n_params}) parameters the design leaves most uncertain"
    fig.suptitle(f"{result.scenario.name}: projections on parameter planes{note}", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def spectrum_figure(path, result):
    """The designed spectrum with the white-noise level."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    result.design.plot(ax)
    ax.set_title(f"{result.scenario.name}: {result.design.family}, power "
                 f"{result.design.designed_power:.4g}", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def hessian_figure(path, result, *, n: int = 25, jobs: int = 1):
    """Accuracy of V''_app: true V_app against ½ΔᵀV''Δ along each eigenvector, and for
    d = 2 the true contour V_app = 1/γ against the estimated ellipse."""
    plt = pyplot()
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
        true = evaluate_batch(cost, pts, jobs)
        quad = 0.5 * (s * radius) ** 2 * w[i]
        ax.plot(s, true * gamma, "-", color=f"C{i}", label=f"true, v{i + 1}")
        ax.plot(s, quad * gamma, "--", color=f"C{i}")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("step along eigenvector (units of the E_app radius)")
    ax.set_ylabel("γ · V_app  (dashed: ½ΔᵀV''Δ)")
    ax.set_ylim(0, 3)
    ax.legend(fontsize=7)
    if d == 2:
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
        ax2.plot(*th0, "k+", ms=8, label="θ₀")
        ax2.set_xlabel(result.model.names[0])
        ax2.set_ylabel(result.model.names[1])
        ax2.set_title("the set V_app ≤ 1/γ: true against the quadratic estimate", fontsize=9)
        ax2.legend(fontsize=7)
    ax.set_title("V_app along the eigenvectors of V''_app", fontsize=9)
    method = getattr(result.hessian, "method", "given")
    fig.suptitle(f"{result.scenario.name}: accuracy of V''_app ({method})", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plant_experiment_figure(path, result):
    """A plant design's experiment: the excitation (segments shaded and labelled), the applied
    input with its bounds, and each measured quantity, against time [s]."""
    plt = pyplot()
    model, d = result.model, result.design
    plant = model.plant
    u = d.excitation
    Ts = model.Ts
    Y, _, ua = model.simulate(u, jacobian=True)
    t = np.arange(u.shape[0]) * Ts
    ny = Y.shape[1]
    fig, axes = plt.subplots(2 + ny, 1, figsize=(7.5, 2.0 * (2 + ny)), sharex=True)
    iu = plant.input_units or ("",) * plant.m
    for j in range(plant.m):
        axes[0].plot(t, u[:, j], lw=0.8, label=f"excitation {plant.inputs[j]}")
        axes[1].plot(t, ua[:, j], lw=0.8, label=f"applied {plant.inputs[j]}")
    lo, hi = (np.asarray(b, float) for b in plant.u_bounds)
    for j in range(plant.m):
        for b in (lo[j], hi[j]):
            if np.isfinite(b):
                axes[1].axhline(b, color="k", ls=":", lw=0.8)
    axes[1].plot([], [], "k:", lw=0.8, label="input bounds")
    start = 0
    for n_, (seg, n) in enumerate(zip(d.family.segments, d.lengths, strict=True)):
        if n <= 0:
            continue
        axes[0].axvspan(start * Ts, (start + n) * Ts, color=f"C{n_ % 10}", alpha=0.08)
        axes[0].text((start + 0.5 * n) * Ts, 0.92, seg.label, transform=axes[0].get_xaxis_transform(),
                     fontsize=6, ha="center", va="top", rotation=0, clip_on=True)
        start += n
    names = model.measured if model.measured != "output" else tuple(f"y{j + 1}" for j in range(ny))
    for j in range(ny):
        ax = axes[2 + j]
        ax.plot(t, Y[:, j], lw=0.8, color="C2", label=f"{names[j]} (noise-free)")
        if model.measured != "output":
            i = plant.states.index(names[j])
            ax.set_ylabel(plant.state_label(i), fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    unit = iu[0] if len(set(iu)) == 1 else ""
    axes[0].set_ylabel(f"r [{unit}]" if unit else "r", fontsize=8)
    axes[1].set_ylabel(f"u [{unit}]" if unit else "u", fontsize=8)
    for ax in axes[:2]:
        ax.legend(fontsize=7, loc="lower right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{result.scenario.name}: designed experiment, N = {u.shape[0]} samples, power "
                 f"{d.power:.3g} ({d.power_key.replace('_', ' ')})", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def mimo_compare_figure(path, validation, *, title: str = ""):
    """Measured, simulated and k-step-predicted outputs of a multivariable model, one panel
    per output, each with its fit.

    Parameters
    ----------
    path : path
        The PNG to write.
    validation : MIMOValidation
        :func:`~idmpc.identification.validate_mimo.validate_mimo`'s result.
    title : str
        Figure title (the data's source).

    Returns
    -------
    Path
        The file written.
    """
    plt = pyplot()
    ny = len(validation.output_names)
    fig, axes = plt.subplots(ny, 1, figsize=(8, 2.3 * ny + 0.6), sharex=True, squeeze=False)
    t = validation.time
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(t, validation.y[:, i], color="0.3", lw=1.0, label="measured")
        ax.plot(t, validation.y_sim[:, i], color="C0", lw=1.0,
                label=f"simulated (fit {validation.simulation_fit[i]:.1f} %)")
        ax.plot(t, validation.y_pred[:, i], color="C1", lw=0.8, ls="--",
                label=f"{validation.horizon}-step ahead (fit {validation.prediction_fit[i]:.1f} %)")
        white = "white" if validation.whiteness_p[i] >= 1 - validation.level else "NOT white"
        ax.set_ylabel(validation.output_names[i])
        ax.set_title(f"{validation.output_names[i]}: residuals {white} (p = {validation.whiteness_p[i]:.3g})",
                     fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def singular_value_figure(path, subspace):
    """The subspace method's singular values (canonical correlations) on a log scale with
    the order used and the suggested one marked: where they fall off is the order.

    Parameters
    ----------
    path : path
        The PNG to write.
    subspace : SubspaceResult
        :func:`~idmpc.identification.subspace.n4sid`'s result.

    Returns
    -------
    Path
        The file written.
    """
    plt = pyplot()
    sv = np.asarray(subspace.singular_values)
    k = np.arange(1, sv.size + 1)
    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.semilogy(k, sv, "o-", color="C0", ms=4)
    ax.axvline(subspace.order + 0.5, color="C3", ls="--", lw=1, label=f"order used: {subspace.order}")
    if subspace.suggested_order != subspace.order:
        ax.axvline(subspace.suggested_order + 0.5, color="0.5", ls=":", lw=1,
                   label=f"suggested: {subspace.suggested_order}")
    ax.set_xlabel("index k")
    ax.set_ylabel("singular value σ_k")
    ax.set_title("subspace order: the singular values fall off after the order", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
