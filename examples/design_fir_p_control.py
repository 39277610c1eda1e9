"""Least-costly experiment for a P controller on an FIR model (theory §9's oracle).

V_app is the stationary relative error of the closed loop; its Hessian is c·11ᵀ, so
the cheapest input is a DC level and white noise needs nb = 3 times more power.
Run: python examples/design_fir_p_control.py
"""

import numpy as np

import idmpc
from idmpc.application import ApplicationCost, central_difference_hessian
from idmpc.design import ApplicationEllipsoid, Experiment, PartialCorrelation, design_input

model = idmpc.fir([0.5, 0.3, 0.2])                       # θ₀
cost = ApplicationCost(model, idmpc.PController(1.0), np.ones(50), semantics="model",
                       metric="stationary")
hessian = central_difference_hessian(cost, gamma=100, richardson=True)
design = design_input(model, Experiment(N=500, lambda0=0.1), PartialCorrelation(3),
                      [ApplicationEllipsoid(hessian.matrix, gamma=100, alpha=0.95)])
print("V''_app eigenvalues:", np.round(hessian.eigenvalues, 6))
print(f"designed power {design.input_power:.5f}, white noise needs {design.white_noise_power:.5f} "
      f"(ratio {design.power_ratio:.3f})")
print("designed correlations R(0..2):", np.round(design.correlations[:3], 5))
u = design.realize(500, method="periodic").values          # a constant: the DC level
print("realized input: mean", round(float(u.mean()), 5), "std", round(float(u.std()), 8))
