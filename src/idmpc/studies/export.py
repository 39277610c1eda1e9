"""``idmpc export c``: an MPC scenario's controller as a folder of C, built and timed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from idmpc.nmpc.ctarget.build import c_compiler
from idmpc.nmpc.ctarget.library import CExport, bench_export, build_export, check_c_name, export_c
from idmpc.scenario.mpc import MPCScenario
from idmpc.scenario.plant_spec import build_plant

__all__ = ["export_scenario"]


def export_scenario(sc: MPCScenario, folder, *, name: str = "idmpc_mpc", force: bool = False,
                    build: bool | None = None, bench: int = 0, estimator: bool = True) -> CExport:
    """Export a scenario's MPC as C (:func:`idmpc.nmpc.ctarget.library.export_c`), with the
    task's start and duration as the example's and the harness's closed loop.

    Parameters
    ----------
    sc : MPCScenario
        The scenario (its [plant], [mpc] and [task] tables).
    folder : str or Path
        The folder to write.
    name : str
        The library's name (a C identifier).
    force : bool
        Replace an existing folder.
    build : bool, optional
        Compile the example and the harness (default: when a C compiler exists).
    bench : int
        Closed loops the harness times (0: none; needs the build).
    estimator : bool
        Export the scenario's [estimator] (the compiled EKF) too, when it has one.

    Returns
    -------
    CExport
        With ``bench`` the harness's JSON when it ran.
    """
    check_c_name(name, "--name")
    plant = build_plant(sc.plant)
    settings = sc.mpc.settings
    steps = max(1, round(sc.task.duration / sc.mpc.settings.Ts))
    ekf = sc.estimator_for(plant) if estimator else None
    ex = export_c(plant, settings, Path(folder), name=name, force=force, x0=np.asarray(sc.task.x0, float),
                  steps=steps, source=f"scenario {sc.name!r}", estimator=ekf)
    if build is None:
        build = c_compiler() is not None
    if build:
        build_export(ex.folder, name)
        if bench:
            return CExport(ex.folder, ex.name, ex.files, ex.workspace_bytes, bench_export(ex.folder, bench))
    return ex
