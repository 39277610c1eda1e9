"""An MPC scenario run in closed loop: the controller its [mpc] table builds, the simulation,
the goal and the numbers of result.json."""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass

import numpy as np

from idmpc.errors import InputError
from idmpc.identification.plant import PlantModel
from idmpc.nmpc import IpoptMPC, KernelUnsupported, make_controller
from idmpc.nmpc.delay import DelayCompensatedMPC
from idmpc.nmpc.settings import wrap_angle
from idmpc.scenario.base import fail
from idmpc.scenario.kinds import load_mpc_scenario
from idmpc.scenario.mpc import MPCScenario, controller_settings, library_fail
from idmpc.scenario.plant_spec import build_plant
from idmpc.sim.nonlinear import bound_excess, simulate_mpc

__all__ = ["MPCRunResult", "build_controller", "run_mpc", "with_identified_model"]


def build_controller(sc: MPCScenario, method: str, engine: str | None = None):
    """The plant and the controller of an MPC scenario.

    Parameters
    ----------
    sc : MPCScenario
        The scenario.
    method : str
        ``"slmpc"``, ``"slmpc-lti"`` or ``"nmpc"`` (the CasADi + IPOPT reference).
    engine : str, optional
        The QP engine of slmpc (a name of :data:`idmpc.nmpc.engines.ENGINES` or ``"auto"``);
        default the scenario's ``mpc.engine``.

    Returns
    -------
    plant : Plant
    controller : object
        The controller (its ``settings`` are the scenario's).
    """
    plant = build_plant(sc.plant)
    if method not in ("slmpc", "slmpc-lti", "nmpc"):
        fail("method", f"must be 'slmpc', 'slmpc-lti' or 'nmpc', got {method!r}")
    settings = controller_settings(sc, method)
    if method == "nmpc":
        try:
            if any(settings.delay):     # (the reference, like every engine, behind the predictor)
                return plant, DelayCompensatedMPC(lambda s: IpoptMPC(plant, s), plant, settings)
            return plant, IpoptMPC(plant, settings)
        except (TypeError, ValueError) as exc:
            library_fail(exc, settings)
    try:
        return plant, make_controller(plant, settings, engine or sc.mpc.engine)
    except KernelUnsupported as exc:
        fail("mpc.engine", str(exc))
    except (TypeError, ValueError) as exc:
        library_fail(exc, settings)


@dataclass(frozen=True, eq=False)
class MPCRunResult:
    """An MPC scenario's closed loop, run.

    Attributes
    ----------
    summary : dict
        result.json's numbers (JSON-ready: status, goal, cost, step times, violations …).
    run : MPCRun
        The trajectories (the samples done, when the loop stopped early).
    settings : NMPCSettings
        The controller's settings.
    plant : Plant
        The controller's plant.
    error : IdmpcError or None
        What stopped the loop early (a solver failure, a divergence, an interrupt), else None.
    """

    summary: dict
    run: object
    settings: object
    plant: object
    error: Exception | None = None

    @property
    def ok(self) -> bool:
        """True when the loop ran every sample."""
        return self.error is None

    def raise_for_status(self) -> None:
        """Raise :attr:`error` (the failure that stopped the loop), if any."""
        if self.error is not None:
            raise self.error

    def to_dict(self) -> dict:
        """result.json's content (a copy of :attr:`summary`).

        Returns
        -------
        dict
        """
        return dict(self.summary)


def run_mpc(scenario, *, method: str = "slmpc", steps: int | None = None, engine: str | None = None,
            progress: bool = False) -> MPCRunResult:
    """Run an MPC scenario in closed loop.

    Parameters
    ----------
    scenario : MPCScenario, str or path
        The scenario, a TOML file or a built-in name.
    method : str
        ``"slmpc"``, ``"slmpc-lti"`` or ``"nmpc"`` (the CasADi + IPOPT reference).
    steps : int, optional
        Samples to simulate (default: the task's duration).
    engine : str, optional
        The QP engine of slmpc (default: the scenario's ``mpc.engine``).
    progress : bool
        A bar on stderr while the closed loop runs (a plain line every ~10 % when stderr
        is not a terminal).

    Returns
    -------
    MPCRunResult
        The numbers, the run, and the failure that stopped the loop early if one did (a
        partial run is returned, not raised: :meth:`MPCRunResult.raise_for_status`).
    """
    sc = scenario if isinstance(scenario, MPCScenario) else load_mpc_scenario(scenario)
    t0 = time.perf_counter()
    plant, ctrl = build_controller(sc, method, engine)
    x0 = np.asarray(sc.task.x0, float)
    if x0.size != plant.n:
        fail("task.x0", f"must have {plant.n} entries for plant {plant.name}, got {x0.size}")
    true_plant = build_plant(sc.plant, **sc.simulation.mismatch) if sc.simulation.mismatch else plant
    K = steps or round(sc.task.duration / sc.mpc.settings.Ts)
    bar = _loop_bar(progress, K, sc.name)
    try:
        run = simulate_mpc(plant, ctrl, x0, K, true_plant=true_plant, substeps=sc.simulation.substeps,
                           noise=sc.simulation.noise, seed=sc.simulation.seed,
                           divergence_bound=sc.simulation.divergence_bound,
                           estimator=sc.estimator_for(plant), input_disturbance=sc.disturbance.input,
                           process_noise=sc.simulation.process_noise, input_delay=sc.true_delay(),
                           progress=None if bar is None else bar.update, on_failure="return")
    finally:
        if bar is not None:
            bar.close()
    goal = _goal(sc, plant, ctrl.settings, run) if run.status == "completed" else {"reached": False}
    eng = ctrl.engine
    xb, yb = ctrl.settings.x_bounds, ctrl.settings.output_bounds
    xviol, yviol = bound_excess(plant, run, xb, yb)
    res = {"scenario": sc.to_dict(used_only=True), "plant": plant.name, "method": method, "engine": eng,
           "status": run.status, "reason": run.reason,
           "engine_note": ctrl.engine_note,
           "engine_load_seconds": ctrl.load_seconds,
           "capped_steps": ctrl.stats.get("capped", 0), "softened_steps": run.softened,
           "relinearized_steps": ctrl.stats.get("relinearized", 0),
           "dt": sc.mpc.settings.Ts,
           "horizon": sc.mpc.settings.horizon, "steps": K, "steps_done": int(run.u.shape[0]),
           "step_ms": run.step_ms(),
           "closed_loop_cost": run.closed_loop_cost, "goal_reached": goal["reached"],
           "goal": goal, "max_constraint_violation": run.max_constraint_violation,
           "max_state_bound_violation": xviol, "max_output_bound_violation": yviol,
           "estimator": sc.estimator.kind, "estimation_rmse": run.estimation_rmse(),
           "estimator_ms": run.estimate_ms(),
           "steady_state_offset": dict(zip(plant.states, run.steady_state_offset(
               ctrl.settings.target, ctrl.settings.wrap).tolist(), strict=True))
           if run.x.shape[0] > 1 and ctrl.settings.target is not None else None,
           "disturbance_estimate": None if run.d_hat is None or not run.d_hat.size else run.d_hat[-1],
           "state_bounds": None if xb is None and yb is None else ctrl.settings.state_bound_penalty,
           "qp_failures": run.qp_failures, "recovered_qp_failures": run.fallbacks,
           "final_state": run.x[-1],
           "total_seconds": time.perf_counter() - t0}
    return MPCRunResult(res, run, ctrl.settings, plant, run.error)


def _loop_bar(progress: bool, steps: int, name: str):
    """A bar over the closed loop's samples (None without ``progress``; plain lines every
    ~10 % when stderr is not a terminal)."""
    if not progress:
        return None
    from tqdm import tqdm  # lazy: only a run with progress shows a bar

    tty = sys.stderr.isatty()
    return tqdm(total=steps, desc=f"{name}: closed loop", unit="sample", mininterval=0.5 if tty else 30.0,
                ascii=not tty)


def _goal(sc, plant, settings, run) -> dict:
    t = sc.task
    n_hold = max(1, round(t.hold / sc.mpc.settings.Ts))
    if t.reference == "circle":
        n_per = max(1, round(t.period / sc.mpc.settings.Ts))
        tail = slice(max(0, run.x.shape[0] - n_per), run.x.shape[0])
        y = plant.output_trajectory(run.x, run.u)[tail]
        yr = np.array([settings.output_reference(tt) for tt in run.t[tail]])
        rms = float(np.sqrt(np.mean(np.sum((y - yr) ** 2, axis=1))))
        return {"reached": rms <= t.track_tolerance, "tracking_rms_m": rms}
    err = run.x[-n_hold:] - settings.target
    for i in settings.wrap:
        err[:, i] = wrap_angle(err[:, i])
    tol = np.asarray(t.tolerance, float) if t.tolerance else np.full(plant.n, np.inf)
    worst = np.max(np.abs(err), axis=0)
    return {"reached": bool(np.all(worst <= tol)), "max_error_over_hold": worst}


def with_identified_model(sc: MPCScenario, estimate) -> MPCScenario:
    """The scenario with its controller's plant at an identified θ̂, the simulated plant kept
    at the scenario's values (the truth the estimate stands in for).

    Parameters
    ----------
    sc : MPCScenario
    estimate : Estimate
        Of a :class:`~idmpc.identification.plant.PlantModel` of the scenario's plant
        (``idmpc identify --plant``'s model.json, read by ``load_estimate``).

    Returns
    -------
    MPCScenario
        ``plant.parameters`` hold θ̂; ``simulation.mismatch`` the true values of the
        identified parameters (with any mismatch the scenario had).
    """
    model = estimate.model
    if not isinstance(model, PlantModel):
        raise InputError("--model: the estimate is a linear model's; the MPC's controller model is a "
                         "plant (idmpc identify --plant writes one)", field="--model")
    truth = build_plant(sc.plant, **sc.simulation.mismatch)
    if model.plant.name != truth.name:
        raise InputError(f"--model: the estimate is of plant {model.plant.name!r}, scenario {sc.name!r} "
                         f"controls {truth.name!r}", field="--model")
    theta = dict(zip(model.free, (float(v) for v in estimate.theta), strict=True))
    plant = dataclasses.replace(sc.plant, parameters={**sc.plant.parameters, **theta})
    mismatch = {**sc.simulation.mismatch, **{n: float(truth.parameters[n]) for n in model.free}}
    # the controller takes the model's input delays; the simulated plant keeps the scenario's
    simulation = dataclasses.replace(sc.simulation, mismatch=mismatch, input_delay=sc.true_delay())
    mpc = dataclasses.replace(sc.mpc, settings=dataclasses.replace(sc.mpc.settings, delay=tuple(model.delay)))
    return dataclasses.replace(sc, plant=plant, simulation=simulation, mpc=mpc)
