"""The filters' model of the plant: the plant augmented with constant input disturbances
(offset-free estimation), and the EKF's linearized one-sample prediction by RK4, by the exact
ZOH of the linearization, or by CVODES (:mod:`idmpc.nmpc.estimate`)."""

from __future__ import annotations

import numpy as np

from idmpc.errors import InputError
from idmpc.nmpc.discretize import INTEGRATORS, Linearizer, cvodes_function
from idmpc.plants import Plant

__all__ = ["input_disturbance_plant", "linearized_prediction", "sensitivity_linearizer"]


def input_disturbance_plant(plant):
    """``plant`` augmented with constant input disturbances: states (x, d), ẋ = f(x, u + d),
    ḋ = 0 (d named ``d_<input>``, its scale the input's half range, or 1 when unbounded)."""
    n, m = plant.n, plant.m
    lo, hi = plant.u_bounds
    half = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (np.asarray(hi) - np.asarray(lo)), 1.0)

    def dynamics(x, u, p, f=plant.dynamics, n=n, m=m):
        import casadi as ca

        xs = ca.vertcat(*[x[i] for i in range(n)])
        us = ca.vertcat(*[u[a] + x[n + a] for a in range(m)])
        fx = f(xs, us, p)
        fx = list(fx) if isinstance(fx, list | tuple) else [fx[i] for i in range(n)]
        return [*fx, *([0.0 * x[0]] * m)]

    output = plant.output      # h reads the plant's own states, the first n
    if plant.output_reads_input:

        def output(x, u, p, h=plant.output, m=m, n=n):      # the input the plant sees: u + d
            import casadi as ca

            return h(x, ca.vertcat(*[u[a] + x[n + a] for a in range(m)]), p)

    return Plant(f"{plant.name}_input_disturbance", (*plant.states, *(f"d_{a}" for a in plant.inputs)),
                 plant.inputs, dynamics, dict(plant.parameters), plant.u_bounds,
                 x_scale=(*np.asarray(plant.x_scale, float), *half), output=output)


def linearized_prediction(plant, Ts: float, substeps: int, integrator: str, compiled):
    """The EKF's linearized one-sample map (x, u) ↦ (A, B, c), and whether the update may
    run compiled (the compiled update predicts by RK4 or the exact ZOH)."""
    if integrator not in INTEGRATORS:
        raise InputError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}",
                         field="integrator")
    if integrator in ("rk4", "zoh"):      # (both compiled where the update is)
        return Linearizer(plant, Ts, method=integrator, substeps=substeps, horizon=1, jit=False), compiled
    if compiled is True:
        raise InputError("compiled: the compiled update predicts by RK4 or the exact ZOH; integrator = "
                         "'cvodes' runs in Python (compiled = 'auto' or False)", field="compiled")
    return sensitivity_linearizer(cvodes_function(plant, Ts)), False


def sensitivity_linearizer(F):
    """(x, u) ↦ (A, B, c) of shapes (1, n, n), (1, n, m), (1, n) with F(x, u) = A x + B u + c at
    the point, from a CasADi one-sample map F (its forward sensitivities)."""
    import casadi as ca

    x, u = ca.MX.sym("x", F.size1_in(0)), ca.MX.sym("u", F.size1_in(1))
    xf = F(x, u)
    J = ca.Function("F_jac", [x, u], [xf, ca.jacobian(xf, x), ca.jacobian(xf, u)])

    def linearize(X, U):
        f, A, B = (np.asarray(v) for v in J(X[0], U[0]))
        return A[None], B[None], (f.ravel() - A @ X[0] - B @ U[0])[None]

    return linearize
