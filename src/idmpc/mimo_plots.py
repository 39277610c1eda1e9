"""Figures of a multivariable design (drawing only): the designed matrix spectrum and the
Monte Carlo estimates against the application ellipsoid."""

from __future__ import annotations

import numpy as np

from idmpc.plotting import pyplot, save_figure

__all__ = ["mimo_estimates_figure", "mimo_spectrum_figure"]


def mimo_spectrum_figure(path, result, *, n_omega: int = 512):
    """The designed input spectrum matrix: each channel's spectrum and the cross-spectrum's
    magnitude (the correlated design and, dashed, the uncorrelated one), and the coherence
    |Φ₁₂|² / (Φ₁₁ Φ₂₂) between the channels.

    Parameters
    ----------
    path : path
        The PNG to write.
    result : MIMODesignResult
    n_omega : int
        Frequencies on (0, π).

    Returns
    -------
    Path
    """
    plt = pyplot()
    w = np.linspace(np.pi / n_omega, np.pi, n_omega)
    fig, (ax, axc) = plt.subplots(2, 1, figsize=(7.5, 6.2), sharex=True,
                                  gridspec_kw={"height_ratios": [2, 1]})
    white = result.white_power / 2
    designs = [("correlated", result.design, "-")]
    if result.diagonal is not None:
        designs.append(("uncorrelated", result.diagonal, "--"))
    for label, d, ls in designs:
        S = d.spectrum(w)
        for (i, j), color in (((0, 0), "C0"), ((1, 1), "C1"), ((0, 1), "C2")):
            if i != j and label == "uncorrelated":
                continue
            name = f"Φ{i + 1}{j + 1}" if i == j else "|Φ12|"
            ax.semilogy(w, np.maximum(np.abs(S[:, i, j]), 1e-300), color=color, ls=ls, lw=1.2,
                        label=f"{name} {label} (power {d.total_power:.3g})" if i == 0 and j == 0 else
                        f"{name} {label}")
        if label == "correlated":
            coh = np.abs(S[:, 0, 1]) ** 2 / np.maximum(S[:, 0, 0].real * S[:, 1, 1].real, 1e-300)
            axc.plot(w, coh, color="C2")
    ax.axhline(white, color="0.5", ls=":", lw=1.0,
               label=f"white, same guarantee (per channel, total {result.white_power:.3g})")
    ax.set_ylabel("spectrum [input units² · sample]")
    ax.set_title(f"{result.scenario.name}: designed input spectrum matrix", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    axc.set_ylim(0, 1.05)
    axc.set_ylabel("coherence")
    axc.set_xlabel("ω [rad/sample]")
    fig.tight_layout()
    return save_figure(fig, path)


def mimo_estimates_figure(path, result):
    """The Monte Carlo estimates θ̂ of the design and of white noise of the same power in the
    plane of the two valve ratios and the plane of the two pump gains (for the quadruple tank;
    generally parameters 1–2 and 3–4), with the application ellipsoid's slice through θ₀.

    Parameters
    ----------
    path : path
        The PNG to write.
    result : MIMODesignResult
        With a validation.

    Returns
    -------
    Path
    """
    plt = pyplot()
    v, th0 = result.validation, np.asarray(result.structure.theta, dtype=float)
    H, gamma = result.hessian_matrix, result.scenario.experiment.gamma
    d = th0.size
    pairs = [(0, 1), (2, 3)] if d >= 4 else [(0, min(1, d - 1))]
    names = list(result.structure.names)
    fig, axes = plt.subplots(1, len(pairs), figsize=(5.2 * len(pairs), 4.6), squeeze=False)
    t = np.linspace(0, 2 * np.pi, 200)
    for ax, (i, j) in zip(axes[0], pairs, strict=True):
        if v.white_estimates is not None:
            ax.plot(v.white_estimates[:, i], v.white_estimates[:, j], ".", ms=2, color="0.6",
                    label=f"white, same power (V_app ok {v.white_fraction_app_ok:.2f})")
        ax.plot(v.estimates[:, i], v.estimates[:, j], ".", ms=2, color="C0",
                label=f"design (V_app ok {v.fraction_app_ok:.2f})")
        # the slice of E_app = {½ Δᵀ H Δ ≤ 1/γ} through θ₀ in this plane (its 2×2 block of H):
        # directions the application does not care about make the shadow unbounded
        vals, vecs = np.linalg.eigh(H[np.ix_([i, j], [i, j])])
        if np.all(vals > 0):
            circle = np.vstack([np.cos(t), np.sin(t)]) * np.sqrt(2 / (gamma * vals))[:, None]
            ell = vecs @ circle
            ax.plot(th0[i] + ell[0], th0[j] + ell[1], color="C3", lw=1.2, label="E_app (slice through θ₀)")
        cloud = v.estimates[:, [i, j]] - th0[[i, j]]
        reach = 1.6 * np.nanmax(np.abs(cloud), axis=0)
        if np.all(np.isfinite(reach)) and np.all(reach > 0):
            ax.set_xlim(th0[i] - reach[0], th0[i] + reach[0])
            ax.set_ylim(th0[j] - reach[1], th0[j] + reach[1])
        ax.plot(th0[i], th0[j], "k+", ms=10)
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{result.scenario.name}: {v.runs} Monte Carlo estimates", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
