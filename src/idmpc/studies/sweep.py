"""Trade-off sweeps: the design (and optionally its validation) over a grid of scenario fields.

Every grid point is a scenario with overrides (``experiment.gamma=30`` …). Each finished
point is appended to ``points.jsonl`` in the output folder as one line (a single
``write`` on an O_APPEND file, flushed and fsynced), so an interrupted sweep keeps what
it finished; ``resume=True`` skips those points. The first line records a hash of the
scenario and the grid; resuming with anything else is refused.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import time
from pathlib import Path

import numpy as np

from idmpc import _interrupt
from idmpc.design import InfeasibleDesignError
from idmpc.errors import SolverError, UnstableClosedLoopError
from idmpc.io import append_record, atomic_write_text, read_records, write_json
from idmpc.plotting import pyplot, save_figure
from idmpc.scenario.base import ScenarioError
from idmpc.scenario.kinds import load_scenario, parse_scenario
from idmpc.scenario.plant_design import PlantDesignScenario
from idmpc.scenario.schema import Scenario
from idmpc.status import Status
from idmpc.studies.design import design_experiment

__all__ = ["sweep"]

def _hash(scenario, grid, runs) -> str:
    blob = json.dumps({"scenario": scenario.to_dict(), "grid": grid, "runs": runs}, sort_keys=True,
                      default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _point(scenario, overrides: dict, runs: int, jobs: int) -> dict:
    t0 = time.perf_counter()
    row = {"point": overrides}
    try:
        # the least-white-power search multiplies a point's cost several times: a sweep runs
        # it only where the grid asks (validation.power_runs among its keys)
        extra = {} if "validation.power_runs" in overrides else {"validation.power_runs": 0}
        sc = parse_scenario(scenario.to_dict(), overrides={**extra, **overrides})
        r = design_experiment(sc, runs=runs, jobs=jobs)
    except (InfeasibleDesignError, SolverError, UnstableClosedLoopError) as exc:
        row.update(status=Status.FAILED, error=str(exc), seconds=time.perf_counter() - t0)
        return row
    d, v = r.design, r.validation
    row.update(status=Status.OK, input_power=d.input_power, designed_power=d.designed_power,
               white_noise_power=d.white_noise_power, power_ratio=d.power_ratio,
               active=d.active, seconds=time.perf_counter() - t0)
    if v is not None:
        row.update(runs=v.runs, fraction_app_ok=v.fraction_app_ok,
                   fraction_in_si_ellipsoid=v.fraction_in_si_ellipsoid,
                   white_fraction_app_ok=v.white_fraction_app_ok,
                   stderr_app_ok=v.stderr.get("fraction_app_ok"))
        for kind, e in r.empirical_power.items():
            row[f"{kind}_power_for_alpha"] = e.value
    return row


def sweep(scenario, grid: dict[str, list], out, *, runs: int = 0, jobs: int = 1,
          resume: bool = False, progress=None) -> list[dict]:
    """Run the grid (cartesian product) and write points.jsonl, sweep.csv, sweep.json, figures.

    Parameters
    ----------
    scenario : Scenario, str or path
        The design scenario.
    grid : dict
        Dotted field → values (:func:`idmpc.scenario.overrides.parse_grid`).
    out : path
        The results folder.
    runs : int
        Monte Carlo runs per point (0: none).
    jobs : int
        Workers.
    resume : bool
        Continue the points recorded in ``out``.
    progress : callable, optional
        Called after each point.

    Returns
    -------
    list of dict
        One row per point (status, powers, ratios).
    """
    if not isinstance(scenario, Scenario | PlantDesignScenario):
        scenario = load_scenario(scenario)
    keys = list(grid)
    points = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]
    for p in points:   # every point is a valid scenario before any runs (a typo fails at once)
        try:
            parse_scenario(scenario.to_dict(), overrides=p)
        except ScenarioError as exc:
            raise ScenarioError(f"--grid point {p}: {exc}", field=exc.field) from None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "points.jsonl"
    key = _hash(scenario, grid, runs)
    done = read_records(log)
    if done and not resume:
        raise ScenarioError(f"{log} exists: pass --resume to continue it, or choose another --out")
    if done and done[0].get("hash") != key:
        raise ScenarioError(f"{log} belongs to another sweep (scenario or grid changed: hash "
                            f"{done[0].get('hash')} ≠ {key}); refusing to resume into it")
    if not done:
        append_record(log, {"hash": key, "scenario": scenario.name, "grid": grid, "runs": runs})
    finished = {json.dumps(r["point"], sort_keys=True) for r in done[1:] if "point" in r}
    for i, p in enumerate(points):
        _interrupt.check(f"{i} of {len(points)} points (kept in {log})")
        if json.dumps(p, sort_keys=True) in finished:
            if progress:
                progress(1)
            continue
        append_record(log, _point(scenario, p, runs, jobs))
        if progress:
            progress(1)
    rows = [r for r in read_records(log)[1:] if "point" in r]
    _tables(out, rows, keys)
    _figures(out, rows, keys)
    return rows


def _cell(v) -> str:
    if v is None:
        return ""
    return f"{v:.10g}" if isinstance(v, float) else str(v).replace(",", ";")


def _tables(out: Path, rows: list[dict], keys: list[str]) -> None:
    cols = ["status", "input_power", "designed_power", "white_noise_power", "power_ratio",
            "fraction_app_ok", "stderr_app_ok", "white_fraction_app_ok", "fraction_in_si_ellipsoid",
            "seconds", "error"]
    lines = [",".join(keys + cols)]
    for r in rows:
        vals = [str(r["point"][k]) for k in keys] + [_cell(r.get(c)) for c in cols]
        lines.append(",".join(vals))
    atomic_write_text(out / "sweep.csv", "\n".join(lines) + "\n")
    write_json(out / "sweep.json", {"keys": keys, "rows": rows})


def _figures(out: Path, rows: list[dict], keys: list[str]) -> None:
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return
    plt = pyplot()
    for axis_key, name in (("experiment.gamma", "power_vs_gamma.png"), ("experiment.N", "power_vs_N.png")):
        if axis_key not in keys:
            continue
        others = [k for k in keys if k != axis_key]
        fig, ax = plt.subplots(figsize=(5.2, 4.0))
        groups = {}
        for r in ok:
            g = tuple((k, r["point"][k]) for k in others)
            groups.setdefault(g, []).append(r)
        for i, (g, rs) in enumerate(sorted(groups.items(), key=lambda kv: str(kv[0]))):
            rs = sorted(rs, key=lambda r: r["point"][axis_key])
            x = [r["point"][axis_key] for r in rs]
            label = ", ".join(f"{k.split('.')[-1]}={v}" for k, v in g) or "design"
            ax.loglog(x, [r["designed_power"] for r in rs], "o-", color=f"C{i}", label=label)
            ax.loglog(x, [r["white_noise_power"] for r in rs], "s--", color=f"C{i}", alpha=0.6)
        ax.set_xlabel(axis_key.split(".")[-1])
        ax.set_ylabel("power (solid: designed, dashed: white)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        save_figure(fig, out / name)
    if "experiment.alpha" in keys and any(r.get("fraction_app_ok") is not None for r in ok):
        fig, ax = plt.subplots(figsize=(5.2, 4.0))
        rs = sorted((r for r in ok if r.get("fraction_app_ok") is not None),
                    key=lambda r: r["point"]["experiment.alpha"])
        a = np.array([r["point"]["experiment.alpha"] for r in rs])
        f = np.array([r["fraction_app_ok"] for r in rs])
        se = np.array([r.get("stderr_app_ok") or 0.0 for r in rs])
        ax.errorbar(a, f, yerr=3 * se, fmt="o", capsize=3, label="V_app(θ̂) ≤ 1/γ (±3 s.e.)")
        ax.plot([a.min(), a.max()], [a.min(), a.max()], "k:", label="α")
        ax.set_xlabel("α")
        ax.set_ylabel("validated fraction")
        ax.legend(fontsize=7)
        fig.tight_layout()
        save_figure(fig, out / "fraction_vs_alpha.png")
