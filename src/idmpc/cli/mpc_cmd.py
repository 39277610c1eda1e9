"""``idmpc mpc SCENARIO``: run a nonlinear MPC scenario and write its results."""

from __future__ import annotations

import time
from pathlib import Path

from idmpc import mpc_plots
from idmpc._output import RunFolder
from idmpc._provenance import provenance
from idmpc.cli.jobs import check_jobs
from idmpc.errors import InputError
from idmpc.identification import load_estimate
from idmpc.io import atomic_write_text, write_json
from idmpc.nmpc.engines import check_engine_name
from idmpc.report import write_report
from idmpc.scenario.kinds import load_any
from idmpc.scenario.mpc import MPCScenario
from idmpc.scenario.mpcx_plant import MPCXPlantScenario
from idmpc.scenario.overrides import parse_overrides
from idmpc.studies.mpc import run_mpc, with_identified_model
from idmpc.studies.mpcx import run_mpcx
from idmpc.studies.replay import replay_scenario


def run(args) -> int:
    if args.steps is not None and args.steps < 1:
        raise InputError(f"--steps must be ≥ 1, got {args.steps}", field="--steps")
    if args.engine is not None:
        check_engine_name(args.engine, "--engine")
    if args.engine is not None and args.method == "nmpc":
        raise InputError("--engine applies to --method slmpc or slmpc-lti (the QP engine); nmpc is "
                         "solved by IPOPT: drop --engine", field="--engine")
    t0 = time.perf_counter()
    overrides = parse_overrides(args.overrides)
    sc = load_any(args.scenario, overrides=overrides, command="mpc")
    if not isinstance(sc, MPCScenario):          # an MPC with excitation (kind = "mpcx")
        if args.model:
            raise InputError("--model applies to an mpc scenario (an mpcx scenario identifies its own model "
                             "as it runs)", field="--model")
        if getattr(args, "replay", None):
            raise InputError("--replay applies to an mpc scenario (an mpcx scenario excites its plant as it "
                             "runs: it has no controller to replay alone)", field="--replay")
        return _run_mpcx(args, sc, overrides, t0)
    estimate = None
    if args.model:
        estimate = load_estimate(args.model)
        sc = with_identified_model(sc, estimate)
    if args.jobs != 1:
        raise InputError("--jobs applies to the Monte Carlo of an mpcx scenario; an MPC run is one "
                         "closed loop: drop --jobs", field="--jobs")
    if getattr(args, "replay", None):
        return _run_replay(args, sc, overrides, t0)
    out = Path(args.out or f"results/{sc.name}-{args.method}")
    with RunFolder(out) as folder:
        result = run_mpc(sc, method=args.method, steps=args.steps, engine=args.engine, progress=True)
        error, res = result.error, result.to_dict()
        run_, settings, plant = result.run, result.settings, result.plant
        res["provenance"] = provenance(overrides=overrides, seed=sc.simulation.seed, steps=res["steps"])
        if estimate is not None:
            free = estimate.model.free
            res["identified_model"] = {"source": str(args.model),
                                       "theta": dict(zip(free, estimate.theta.tolist(), strict=True)),
                                       "std": dict(zip(free, estimate.std.tolist(), strict=True)),
                                       "truth": {n: sc.simulation.mismatch[n] for n in free}}
        written = [_trajectory_csv(out / "trajectory.csv", plant, run_)]
        if run_.u.shape[0]:
            written.append(mpc_plots.trajectory_figure(out / "trajectory.png", plant, run_, settings,
                                                       title=f"{sc.name} ({args.method})"))
            if not args.no_animation and error is None:
                written.append(mpc_plots.animation(out / "animation.gif", plant, run_,
                                                   target=settings.target))
        written.append(write_json(out / "result.json", res))
        # the animation is embedded too unless it is large (a report should stay mailable)
        figs = [w for w in written if w is not None and (w.suffix == ".png" or
                (w.suffix == ".gif" and w.stat().st_size < 8e6))]
        written.append(write_report(out / "report.html", res, figs, title=f"{sc.name} ({args.method})"))
        folder.finish([w for w in written if w is not None])
    if error is not None:
        error.hint = (f"the {res['steps_done']} samples done are in {out}/trajectory.csv "
                      f"(status {str(res['status'])!r})")
        raise error
    _print_summary(sc, args, res, estimate)
    print(f"  wrote {out}/result.json in {time.perf_counter() - t0:.1f} s")
    return 0  # a completed run; whether the goal was reached is in the output and result.json


def _print_summary(sc, args, res: dict, estimate) -> None:
    """The run's lines on stdout: goal, cost, step time, engine, bounds, estimator."""
    sm = res["step_ms"]
    goal = "reached" if res["goal_reached"] else "NOT reached"
    print(f"{sc.name} [{args.method}, {res['engine']}]: goal {goal}, "
          f"closed-loop cost {res['closed_loop_cost']:.6g}, step {sm['median']:.3f} ms median "
          f"({sm['p95']:.3f} p95), QP failures {res['qp_failures']} (recovered), max constraint "
          f"violation {res['max_constraint_violation']:.2g}")
    if res.get("engine_note"):
        print(f"  engine: {res['engine']} ({res['engine_note']})")
    if estimate is not None:
        im = res["identified_model"]
        print(f"  controller's model: {args.model}: " + ", ".join(
            f"{n} = {v:.6g} ± {im['std'][n]:.2g} (truth {im['truth'][n]:.6g})"
            for n, v in im["theta"].items()))
    kind = "hard" if res.get("state_bounds") == "hard" else "soft"
    for key, what, per in (("max_state_bound_violation", "state", "state"),
                           ("max_output_bound_violation", "output", "output")):
        if res.get(key) is not None:
            v = ", ".join(f"{x:.3g}" for x in res[key])
            soft = res.get("softened_steps")
            # a bound asked hard that had to be softened is a warning, with its count and excess
            print(("  warning: " if soft and kind == "hard" else "  ") + f"{kind} {what} bounds: largest "
                  f"excess per {per} [{v}]" + (f"; softened at {soft} of {res['steps_done']} samples (no "
                                               "input met them)" if soft else ""))
    if res.get("relinearized_steps"):
        print(f"  LTI variant: {res['relinearized_steps']} of {res['steps_done']} samples strayed more than "
              f"lti_tolerance from the nonlinear model and were solved linearized along the trajectory")
    if res.get("estimation_rmse") is not None:
        v = ", ".join(f"{x:.3g}" for x in res["estimation_rmse"])
        em = res.get("estimator_ms") or {}
        print(f"  estimator: {res['estimator']} (output feedback, {em.get('median', float('nan')):.3f} ms "
              f"median per update); RMSE of the estimate per state [{v}]")


def _run_mpcx(args, sc, overrides, t0) -> int:
    """``idmpc mpc`` of a ``kind = "mpcx"`` scenario: the loop with and without excitation, a
    separate experiment, the Monte Carlo; result.json, figures, report.html."""
    import numpy as np

    if args.method != "slmpc" or args.engine is not None or args.steps is not None:
        raise InputError("an mpcx scenario runs its own excitation MPC: --method, --engine and --steps do "
                         "not apply (set operation.steps with --set)", field="--method")
    jobs = check_jobs(args.jobs)
    nonlinear = isinstance(sc, MPCXPlantScenario)
    out = Path(args.out or f"results/{sc.name}")
    with RunFolder(out) as folder:
        result = run_mpcx(sc, progress=True, jobs=jobs)
        res, on, off = result.to_dict(), result.with_excitation, result.without_excitation
        res["provenance"] = provenance(overrides=overrides, seed=sc.seed, steps=sc.operation.steps)
        if nonlinear:
            plant = sc.build_plant()
            names = [*plant.states, *plant.inputs]
            head = ["t", *names, *(f"{c}_without_excitation" for c in names)]
            t = np.arange(on.u.shape[0]) * sc.mpc.settings.Ts
            body = np.column_stack([t, on.x[:-1], on.u, off.x[:-1], off.u])
            rows = [",".join(head)] + [",".join(f"{v:.10g}" for v in row) for row in body]
        else:
            rows = ["t,r,y,u,y_without_excitation,u_without_excitation"] + [
                ",".join(f"{v:.10g}" for v in row)
                for row in zip(np.arange(on.y.size), on.r, on.y, on.u, off.y, off.u, strict=True)]
        written = [atomic_write_text(out / "trajectory.csv", "\n".join(rows) + "\n")]
        figure = mpc_plots.plant_excitation_figure if nonlinear else mpc_plots.excitation_figure
        written.append(figure(out / "excitation.png", sc, res, on, off))
        written.append(write_json(out / "result.json", res))
        written.append(write_report(out / "report.html", res, [written[1]], title=sc.name))
        folder.finish(written)
    rid, ex = res["reidentification"], res["excitation"]
    print(f"{sc.name}: with excitation the re-identified model meets V_app ≤ 1/γ after "
          f"{rid['samples_to_requirement']} samples (final: {'ok' if rid['application_ok'] else 'NOT ok'}); "
          f"without: {rid['without_excitation']['samples_to_requirement']}")
    print(f"  tracking cost {ex['tracking_cost']:.4g} with excitation, {ex['tracking_cost_without']:.4g} "
          f"without (excitation cost {ex['cost']:.4g}); over the first window (the data of the first "
          f"re-identification) {ex['tracking_cost_first_window']:.4g}, against "
          f"{res['separate_experiment']['tracking_cost']:.4g} for stopping to run a PRBS experiment of "
          "the same information")
    if nonlinear:
        print(f"  {ex['windows_met']} of {ex['windows_checked']} windows met the requirement; input rms "
              f"{ex['input_rms']:.3g}; {ex['step_ms_median']:.2f} ms median per MPC step")
    v = res.get("validation")
    if v:
        print(f"  Monte Carlo, {v['runs']} runs: first window good enough in "
              f"{v['fraction_first_window_ok']:.3f} ± {v['stderr']:.3f} with excitation, "
              f"{v['fraction_first_window_ok_without_excitation']:.3f} without (α = {sc.application.alpha})")
        verdict = {True: "meets α", False: "does NOT meet α",
                   None: f"no verdict on α (at least {v['runs_for_a_verdict']} runs give one)"}
        print(f"  with excitation: {verdict[v['meets_alpha']]} (within 3 standard errors)")
        if nonlinear:
            print(f"  a model good enough in ≥ α of runs (within 3 standard errors) after "
                  f"{v['samples_to_alpha']} samples of operation")
            print(f"  the final model good enough in {v['fraction_ok_at_end']:.3f} ± "
                  f"{v['stderr_at_end']:.3f} of runs; windows meeting the requirement: "
                  f"{v['windows_met_fraction']:.3f}")
    print(f"  wrote {out}/result.json in {time.perf_counter() - t0:.1f} s")
    return 0


def _run_replay(args, sc, overrides, t0) -> int:
    """--replay: the scenario's controller along a record (idmpc.studies.replay)."""
    import numpy as np

    out = Path(args.out or f"results/{sc.name}-replay")
    with RunFolder(out) as folder:
        rep, plant, ctrl = replay_scenario(sc, args.replay, method=args.method, engine=args.engine,
                                           steps=args.steps)
        res = {"scenario": sc.name, "method": args.method, "engine": getattr(ctrl, "engine", args.method),
               "record": str(args.replay), **rep.to_dict()}
        res["provenance"] = provenance(overrides=overrides, seed=sc.simulation.seed, steps=rep.steps_done)
        header = ["t", *(f"{u}_recorded" for u in plant.inputs), *(f"{u}_mpc" for u in plant.inputs),
                  *(f"{x}_hat" for x in plant.states)]
        rows = np.column_stack([rep.t, rep.u_recorded, rep.u, rep.x_hat])
        csv = "\n".join([",".join(header)] + [",".join(f"{v:.10g}" for v in r) for r in rows]) + "\n"
        written = [atomic_write_text(out / "replay.csv", csv),
                   mpc_plots.replay_figure(out / "replay.png", plant, rep, title=f"{sc.name}: replay of "
                                           f"{Path(args.replay).name}"),
                   write_json(out / "result.json", res)]
        written.append(write_report(out / "report.html", res, [written[1]], title=f"{sc.name} (replay)"))
        folder.finish(written)
    if rep.error is not None:
        rep.error.hint = f"the {rep.steps_done} samples replayed are in {out}/replay.csv"
        raise rep.error
    st = res["step_seconds"]
    print(f"{sc.name} replayed along {args.replay} ({rep.steps_done} samples, {res['engine']}): step "
          f"{1e3 * st['median']:.3f} ms median ({1e3 * st['p95']:.3f} p95), {rep.fallbacks} fallbacks, "
          f"{rep.softened} softened")
    for row in res["inputs"]:
        print(f"  {row['name']}: the MPC's input differs from the recorded one by "
              f"{row['rms_difference']:.4g} RMS ({row['max_difference']:.4g} at most; the recorded "
              f"input's RMS {row['recorded_rms']:.4g})")
    print(f"  wrote {out}/result.json in {time.perf_counter() - t0:.1f} s")
    return 0


def _trajectory_csv(path, plant, run):
    import numpy as np

    header = ["t", *plant.states, *plant.inputs]
    u = np.vstack([run.u, np.full((1, plant.m), np.nan)])
    rows = np.column_stack([run.t, run.x, u])
    lines = [",".join(header)] + [",".join(f"{v:.10g}" for v in r) for r in rows]
    return atomic_write_text(path, "\n".join(lines) + "\n")
