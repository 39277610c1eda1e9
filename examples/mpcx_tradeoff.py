"""Trade-off of an MPC with excitation: window length and margin against tracking cost.

For each window length W and margin κ, over RUNS noise realizations of the built-in
`mpcx-linear` scenario: how often the first model re-identified from operating data is good
enough for the application, what that window cost in tracking (mean squared error), and what
stopping for a separate PRBS experiment of the same information would have cost instead.

    python examples/mpcx_tradeoff.py [RUNS]          (default 20; about 1 s per run and setting)
"""

import sys

import numpy as np

from idmpc.scenario.kinds import load_any as load
from idmpc.sim.excitation_loop import run_excitation_loop
from idmpc.studies.mpcx import _application, _separate_experiment


def main(runs: int = 20) -> list[dict]:
    rows = []
    for window in (100, 200, 300):
        for kappa in (1.0, 1.5):
            s = load("mpcx-linear", overrides={"mpc.window": window, "application.kappa": kappa,
                                     "operation.steps": 150 + window, "validation.runs": 0})
            truth, initial, cost, _, R, _ = _application(s)
            ok, first_cost = [], []
            for seed in range(runs):
                run = run_excitation_loop(truth, initial, reference=1.0, steps=150 + window, warmup=150,
                                          lambda0=s.model.lambda0, cost=cost, gamma=s.application.gamma,
                                          requirement=R, horizon=10, window=window, reidentify_every=50,
                                          u_bounds=(-3.0, 3.0), seed=seed)
                ok.append(run.samples_to_requirement == window)
                first_cost.append(float(np.mean((run.y[150:] - 1.0) ** 2)))
            p = float(np.mean(ok))
            rows.append({"window": window, "kappa": kappa, "fraction_ok": p,
                         "stderr": float(np.sqrt(p * (1 - p) / runs)),
                         "tracking_cost": float(np.median(first_cost)),
                         "separate_prbs_cost": _separate_experiment(s, truth, initial, R)["tracking_cost"]})
            r = rows[-1]
            print(f"W = {window:3d}, κ = {kappa:.1f}: good enough after one window in {p:.3f} ± "
                  f"{r['stderr']:.3f}; tracking cost {r['tracking_cost']:.4f} (a separate PRBS: "
                  f"{r['separate_prbs_cost']:.4f})")
    return rows


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
