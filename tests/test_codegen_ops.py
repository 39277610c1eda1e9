"""Every CasADi operation the kernel generator writes, compiled by numba and evaluated against
CasADi's own evaluation of the same graph: piecewise plants (fmax, fmin, if_else, comparisons,
logic) go through the compiled engine as smooth ones do."""

import math

import casadi as ca
import numba
import numpy as np

from idmpc.nmpc.codegen import function_source
from idmpc.nmpc.trig import sincos


def _expressions(a, b):
    """One expression per operation; arguments kept inside each function's domain."""
    pos = ca.fabs(a) + 0.5
    unit = ca.tanh(a)                     # in (−1, 1)
    return [a + b, a - b, a * b, a / pos, pos ** b, a ** 3, ca.atan2(a, b), ca.fmin(a, b),
            ca.fmax(a, b), ca.hypot(a, b), ca.sign(a) * ca.fabs(b), ca.fmod(a, pos),
            a < b, a <= b, a == b, a != b, ca.logic_and(a > 0, b > 0), ca.logic_or(a > 0, b > 0),
            ca.if_else(a > b, a * b, a - b), ca.logic_not(a > 0), -a, a ** 2, 2 * a, 1 / pos,
            ca.sqrt(pos), ca.sin(a), ca.cos(a), ca.tan(unit), ca.asin(unit), ca.acos(unit),
            ca.atan(a), ca.sinh(a), ca.cosh(a), ca.tanh(a), ca.asinh(a), ca.acosh(pos + 1),
            ca.atanh(0.5 * unit), ca.exp(unit), ca.log(pos), ca.fabs(a), ca.floor(a), ca.ceil(a),
            ca.erf(a), ca.sign(a), ca.expm1(unit), ca.log1p(pos),
            # a derivative of a piecewise function: what the linearization writes
            ca.jacobian(ca.sqrt(ca.fmax(a, 0) + 1) * ca.fmin(b, 1), ca.vertcat(a, b)).T]


def test_every_operation_compiles_and_equals_casadi():
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    out = ca.vertcat(*_expressions(a, b))
    fun = ca.Function("ops", [ca.vertcat(a, b)], [out])
    src = function_source(fun, "ops", ("x", "y"), ("x[{i}]",), ("y[{r}]",))
    scope = {"math": math, "sincos": sincos}     # (the generated module's own, idmpc.nmpc.trig)
    exec(src, scope)
    compiled = numba.njit(scope["ops"])
    rng = np.random.default_rng(0)
    points = np.vstack([rng.uniform(-2, 2, (200, 2)), [[0.0, 0.0], [1.0, 1.0], [-1.0, 1.0], [0.3, 0.3]]])
    for x in points:
        got = np.empty(out.shape[0])
        compiled(x, got)
        want = np.asarray(fun(x)).ravel()
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=f"at {x}")
