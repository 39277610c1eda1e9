"""From a design to a (stand-in) rig and back, with the idmpc commands a user runs.

1. design the experiment for the FIR model under its MPC (fir-mpc-unconstrained);
2. write exactly the validated input for the lab (signal design --from);
3. "run the rig": here a stand-in, a true system b = (1.03, 0.47) that differs from the
   design's model b = (1.0, 0.5), with its own noise — replace this step by your rig;
4. identify the model from the rig's data file (identify --data), with its residual tests;
5. check it against the application (check): is it good enough for the MPC?

Usage: python examples/design_to_experiment.py [OUTPUT_FOLDER]   (default results/experiment)
"""

import json
import sys
from pathlib import Path

import numpy as np

import idmpc
from idmpc.cli import main

out = Path(sys.argv[1] if len(sys.argv) > 1 else "results/experiment")
scenario = "fir-mpc-unconstrained"


def run(*args):
    print("$ idmpc " + " ".join(args))
    code = main(list(args))
    if code != 0:
        sys.exit(code)


run("design", scenario, "--mc", "500", "--out", str(out / "design"))
run("signal", "design", "--from", str(out / "design" / "result.json"), "--out", str(out / "input.csv"))

# --- the rig (stand-in): read the lab file, apply it, record u and y -------------------
u = idmpc.load_data(out / "input.csv", y="u").u
rng = np.random.default_rng(2026)
y = idmpc.fir([1.03, 0.47]).simulate(u, np.sqrt(0.5) * rng.standard_normal(u.size))
(out / "rig.csv").write_text("sample,u,y\n" + "\n".join(
    f"{i},{a!r},{b!r}" for i, (a, b) in enumerate(zip(u.tolist(), y.tolist(), strict=True))) + "\n")
print(f"(the rig wrote {out / 'rig.csv'}: {u.size} samples)")
# ----------------------------------------------------------------------------------------

run("identify", "--data", str(out / "rig.csv"), "--model", "fir(nb=2)", "--detrend", "none",
    "--out", str(out / "identify"))
run("check", "--estimate", str(out / "identify" / "result.json"), "--scenario", scenario,
    "--out", str(out / "check"))
verdict = json.loads((out / "check" / "result.json").read_text())["check"]
print(f"verdict {verdict['verdict']}: P(V_app ≤ 1/γ) = {verdict['probability']['value']:.3f}")
