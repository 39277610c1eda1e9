"""An MPC scenario's controller replayed along a record of the rig (``idmpc mpc SCENARIO
--replay DATA``): the scenario's controller and estimator, the record read by the names of
the plant's inputs and measured quantities, and :func:`~idmpc.sim.replay.replay_mpc`."""

from __future__ import annotations

import numpy as np

from idmpc.errors import InputError
from idmpc.identification.data import load_data
from idmpc.scenario.mpc import MPCScenario
from idmpc.sim.replay import MPCReplay, replay_channels, replay_mpc
from idmpc.studies.mpc import build_controller

__all__ = ["replay_scenario"]


def replay_scenario(sc: MPCScenario, data, *, method: str = "slmpc", engine: str | None = None,
                    steps: int | None = None, progress=None):
    """Replay a scenario's MPC (and its estimator) along a record.

    Parameters
    ----------
    sc : MPCScenario
        The scenario: its controller, its ``[estimator]`` (none: the record holds every state)
        and its task's x0 as the estimator's prior.
    data : str, path or IOData
        The record (.csv, .npz, .mat or a DataFrame): columns named by the plant's inputs and
        the measured quantities (:func:`~idmpc.sim.replay.replay_channels`), sampled at the
        MPC's Ts.
    method, engine : str
        As for :func:`~idmpc.studies.mpc.run_mpc`.
    steps : int, optional
        Replay only the first ``steps`` samples.
    progress : callable, optional
        Called with the samples done.

    Returns
    -------
    (MPCReplay, Plant, controller)
    """
    plant, ctrl = build_controller(sc, method, engine)
    estimator = sc.estimator_for(plant)
    inputs, measured = replay_channels(plant, estimator)
    if not hasattr(data, "U"):
        try:
            data = load_data(data, u=list(inputs), y=list(measured))
        except InputError as exc:   # the file's own error, under the option that named it
            raise InputError(f"--replay: {exc} (the replay reads the plant's inputs {', '.join(inputs)} and "
                             f"the measured {', '.join(measured)})", field="--replay") from None
    if steps is not None:
        data = data[: int(steps)]
    x0 = np.asarray(sc.task.x0, float)
    rep: MPCReplay = replay_mpc(plant, ctrl, data, estimator=estimator, x0_estimate=x0, progress=progress)
    return rep, plant, ctrl
