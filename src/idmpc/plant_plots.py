"""Figures of a plant identified from measured data (computing is elsewhere; these only draw)."""

from __future__ import annotations

from idmpc.plotting import pyplot, save_figure

__all__ = ["plant_validation_figure"]


def plant_validation_figure(path, result, *, title: str = ""):
    """Measured and simulated outputs on the validation record, the physical model beside the
    linear one, one panel per output; the initial-state window (excluded from the errors)
    shaded.

    Parameters
    ----------
    path : path
        The PNG to write.
    result : PlantIdentification
        :func:`~idmpc.studies.identify_plant_data.identify_plant_data`'s result.
    title : str
        Figure title.

    Returns
    -------
    Path
        The file written.
    """
    plt = pyplot()
    v, rec = result.validation, result.record
    ny = rec.ny
    t = rec.time
    fig, axes = plt.subplots(ny, 1, figsize=(8, 2.3 * ny + 0.6), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.axvspan(t[0], t[min(v.window, t.size - 1)], color="0.92", lw=0, label=f"x̂(0) window ({v.window})")
        ax.plot(t, rec.Y[:, i], color="0.3", lw=1.0, label="measured")
        ax.plot(t, v.y_sim[:, i], color="C0", lw=1.0,
                label=f"{result.estimate.model.plant.name} (RMS {v.rms[i]:.3g}, fit {v.fit[i]:.1f} %)")
        if result.linear is not None and result.linear_y_sim is not None:
            lin = result.linear
            ax.plot(t, result.linear_y_sim[:, i], color="C1", lw=0.8, ls="--",
                    label=f"linear {lin['structure']} (RMS {lin['rms'][i]:.3g}, "
                    f"fit {lin['fit_percent'][i]:.1f} %)")
        ax.set_ylabel(rec.output_names[i])
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
