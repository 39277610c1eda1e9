"""The quadruple tank identified from rig-like data, black box and grey box.

The nonlinear process (Johansson 2000, its non-minimum-phase point) is simulated as the rig:
two pumps driven by a Hadamard-modulated PRBS of ±0.3 V around v⁰ (bits held 5 samples of
2 s), the two lower levels measured in volts with 0.01 V noise. Estimation and validation
records are written as CSV files the way a data logger would (absolute values, a time
column with its unit), read back, shifted to the operating point, and identified:

* black box: subspace (order from the singular values), then prediction error in the
  canonical form;
* grey box: the valve ratios γ₁, γ₂ and pump gains k₁, k₂ of the linearized physics.

Printed: the order, each output's simulation fit on the validation record, the estimated
physical parameters with standard errors against the true ones, and the transmission zeros
(the non-minimum-phase zero lies outside the unit circle).
"""

import sys
from pathlib import Path

import numpy as np

import idmpc
from idmpc.nmpc.discretize import rk4_function
from idmpc.plants.quadtank import OPERATING_POINTS, quadtank_equilibrium
from idmpc.signals.multichannel import multichannel_signal

POINT = "non-minimum-phase"
TS, N, NOISE = 2.0, 2000, 0.01


def rig_record(path: Path, seed: int) -> None:
    plant = idmpc.quadruple_tank(POINT)
    op = OPERATING_POINTS[POINT]
    v0, h0 = np.array(op["v0"]), quadtank_equilibrium(plant.parameters, op["v0"])
    step = rk4_function(plant, TS, substeps=10)
    U = v0 + multichannel_signal("prbs", N, 2, combination="hadamard", power=0.3**2, hold=5,
                                 seed=seed).values
    rng = np.random.default_rng(seed)
    x, Y = h0.copy(), np.empty((N, 2))
    for t in range(N):
        Y[t] = plant.parameters["kc"] * x[:2] + NOISE * rng.standard_normal(2)
        x = np.asarray(step(x, U[t])).ravel()
    rows = [",".join(repr(float(v)) for v in (TS * t, *U[t], *Y[t])) for t in range(N)]
    path.write_text("time [s],v1 [V],v2 [V],level1 [V],level2 [V]\n" + "\n".join(rows) + "\n")


def main(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name, seed in (("estimation", 1), ("validation", 2)):
        rig_record(folder / f"{name}.csv", seed)
    plant = idmpc.quadruple_tank(POINT)
    op = OPERATING_POINTS[POINT]
    y0 = plant.parameters["kc"] * quadtank_equilibrium(plant.parameters, op["v0"])[:2]

    def load(name):
        d = idmpc.load_data(folder / f"{name}.csv", u="v1,v2", y="level1,level2")
        return d.remove_levels(op["v0"], y0)     # the rig's rest levels

    est, val = load("estimation"), load("validation")
    sub = idmpc.n4sid(est)
    print(f"subspace order {sub.suggested_order} (singular values "
          f"{', '.join(f'{s:.3f}' for s in sub.singular_values[:6])} …)")
    start, _ = idmpc.canonical_form(sub.model)
    black = idmpc.pem_ss(start, est, x0="zero")
    grey = idmpc.pem_ss(idmpc.quadtank_greybox(POINT, Ts=TS), est, x0="zero")
    for label, model in (("black box", black), ("grey box", grey)):
        v = idmpc.validate_mimo(model, val)
        fits = ", ".join(f"{n} {f:.1f} %" for n, f in zip(v.output_names, v.simulation_fit, strict=True))
        zeros = ", ".join(f"{abs(z):.4f}" for z in sorted(model.model.zeros(), key=abs))
        print(f"{label}: validation simulation fit {fits}; |zeros| {zeros}")
    true = [op["gamma1"], op["gamma2"], op["k1"], op["k2"]]
    for name, value, std, t in zip(grey.structure.names, grey.theta, grey.std, true, strict=True):
        print(f"  {name} = {value:.4f} ± {std:.4f} (true {t})")
    true_zero = max(abs(z) for z in idmpc.quadtank_greybox(POINT, Ts=TS).matrices().zeros())
    print(f"true non-minimum-phase zero |z| = {true_zero:.4f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results/quadtank-identification"))
