"""The C target's plan linearization in vector lanes (idmpc.nmpc.ctarget.lanes) against the
scalar code it replaces: the same bits.

The sines and cosines in lanes equal idmpc.nmpc.trig.sincos (run by Python, the reference
both compiled targets follow) bit for bit over a dense grid, the quadrant edges and the
angles that leave the fast path (tiny, huge, infinite, NaN), also when only one lane does.
The plan's linearization two stages at a time (and four, in a build for this machine where
it has AVX) equals the scalar loop's bit for bit, with a horizon that leaves stages to the
scalar code and stages whose angle is zero, for
plants with trigonometry, a mass-matrix solve, an Arrhenius exponential and the
operations that have no vector form (min, max, atan2, powers, if_else: lane by lane); and
both equal CasADi's evaluation of the RK4 map's Jacobians to rounding (independent of the
translation).
"""

from __future__ import annotations

import ctypes
import importlib.util

import casadi as ca
import numpy as np
import pytest

from idmpc.nmpc import trig
from idmpc.nmpc.codegen import plant_module_source
from idmpc.nmpc.ctarget.build import c_compiler, compile_shared, load_shared, native_flags, native_macros
from idmpc.nmpc.ctarget.c_types import F64, HELPERS, I64, TYPES, ArrayType
from idmpc.nmpc.ctarget.lanes import LANES, WIDE_LANES, plan_linearization
from idmpc.nmpc.ctarget.translate import Translator
from idmpc.nmpc.discretize import rk4_sensitivities
from idmpc.plants import Plant, cart_pole, exothermic_cstr, reaction_wheel_pendulum, two_link_arm

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler")

_FA1, _FA2, _FA3 = ArrayType("f", 1), ArrayType("f", 2), ArrayType("f", 3)
_LIN_STAGES = (_FA2, _FA2, I64, F64, _FA3, _FA3, _FA2, _FA1)
_DP = ctypes.POINTER(ctypes.c_double)

_WRAPPER = r"""
void test_lin(double *X, double *U, int64_t T, double dt, double *A, double *B, double *c, double *P,
              int64_t n, int64_t m, int64_t npar)
{
    idmpc_fa Xv = {X, {T + 1, n, 1}}, Uv = {U, {T, m, 1}}, Av = {A, {T, n, n}}, Bv = {B, {T, n, m}};
    idmpc_fa cv = {c, {T, n, 1}}, Pv = {P, {npar, 1, 1}};
    t_lin_stages(Xv, Uv, T, dt, Av, Bv, cv, Pv);
}
"""

_SINCOS_WRAPPER = r"""
void test_sincos(const double *x, double *s, double *co, int64_t count)
{
#ifdef t_LANES
    for (int64_t i = 0; i + t_LANES <= count; i += t_LANES) {
        t_vf v, vs, vc;
        for (int j = 0; j < t_LANES; j++) v[j] = x[i + j];
        t_vsincos(v, &vs, &vc);
        for (int j = 0; j < t_LANES; j++) { s[i + j] = vs[j]; co[i + j] = vc[j]; }
    }
#else
    (void)x; (void)s; (void)co; (void)count;
#endif
}
"""

#: The builds: portable (two lanes), and for this machine (four where it has AVX).
WIDTHS = [LANES, pytest.param(WIDE_LANES, id="wide")]


def _flags(width: int) -> tuple:
    """The flags of a build with ``width`` lanes (skips where this machine has no such build)."""
    if width == LANES:
        return ()
    flags = native_flags(c_compiler())
    if not flags or "__AVX__" not in native_macros(c_compiler()):
        pytest.skip("this machine has no AVX build")
    return flags


def _module(plant, tmp, substeps=2):
    src, key = plant_module_source(plant, substeps, "")
    path = tmp / f"{plant.name}_{key}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(f"lanes_{plant.name}_{key}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return src, vars(module)


def _library(plant, tmp, *, lanes: bool, width: int = LANES):
    src, mod = _module(plant, tmp)
    tr = Translator(src, mod, prefix="t_")
    tr.specialize("lin_stages", _LIN_STAGES)
    decl, defs = plan_linearization(tr)
    assert decl and defs, "the plant's lin has a lanes rendering"
    public = frozenset({"lin_stages"})
    text = "\n".join([*([] if lanes else ["#define t_NO_LANES"]), TYPES, tr.header(public), HELPERS, decl,
                      tr.source(public), defs, _WRAPPER, _SINCOS_WRAPPER if "t_vsincos" in defs else ""])
    lib = load_shared(compile_shared(text, f"lanes_{plant.name}_{'v' if lanes else 's'}", _flags(width)))
    lib.test_lin.argtypes = [_DP, _DP, ctypes.c_int64, ctypes.c_double, _DP, _DP, _DP, _DP,
                             ctypes.c_int64, ctypes.c_int64, ctypes.c_int64]
    if "t_vsincos" in defs:
        lib.test_sincos.argtypes = [_DP, _DP, _DP, ctypes.c_int64]
    return lib


def _p(a):
    return a.ctypes.data_as(_DP)


def _linearize(lib, plant, X, U, dt):
    T, n, m = U.shape[0], plant.n, plant.m
    A, B, c = np.full((T, n, n), np.nan), np.full((T, n, m), np.nan), np.full((T, n), np.nan)
    P = np.array([float(v) for v in plant.parameters.values()])
    lib.test_lin(_p(X), _p(U), T, dt, _p(A), _p(B), _p(c), _p(P), n, m, P.size)
    return A, B, c


# ------------------------------------------------------------------------ sincos in lanes
def _angles():
    rng = np.random.default_rng(7)
    dense = np.linspace(-20.0, 20.0, 40001)
    edges = np.array([j * np.pi / 4 for j in range(-40, 41)])
    near = np.concatenate([np.nextafter(edges, np.inf), np.nextafter(edges, -np.inf), edges])
    special = np.array([0.0, -0.0, 1e-300, -1e-300, trig.TINY, -trig.TINY, np.nextafter(trig.TINY, 0),
                        trig.REDUCTION_LIMIT, np.nextafter(trig.REDUCTION_LIMIT, 0), -trig.REDUCTION_LIMIT,
                        1e300, -1e300, np.inf, -np.inf, np.nan, 5e5, -5e5])
    wide = rng.uniform(-1e6, 1e6, 4000) * rng.choice([1.0, 1e-3, 1e-6], 4000)
    x = np.concatenate([dense, near, special, wide])
    # every special angle beside a fast-path one in both lane orders (one lane falls back)
    pairs = np.column_stack([special, np.full(special.size, 0.7)])
    return np.concatenate([x, pairs.ravel(), pairs[:, ::-1].ravel()])


@pytest.mark.parametrize("width", WIDTHS)
def test_vector_sincos_equals_the_scalar_reference_bit_for_bit(width, tmp_path):
    lib = _library(two_link_arm(), tmp_path, lanes=True, width=width)
    x = _angles()
    x = x[: x.size - x.size % WIDE_LANES]
    s, c = np.empty_like(x), np.empty_like(x)
    lib.test_sincos(_p(x), _p(s), _p(c), x.size)
    scalar = getattr(trig.sincos, "py_func", trig.sincos)
    finite = np.isfinite(x)          # (sin and cos of ±inf and NaN are NaN; Python's raise)
    ref = np.array([scalar(float(v)) if ok else (np.nan, np.nan) for v, ok in zip(x, finite, strict=True)])
    for got, want, what in ((s, ref[:, 0], "sin"), (c, ref[:, 1], "cos")):
        bad = np.flatnonzero(finite & (got.view(np.int64) != want.view(np.int64)))
        assert bad.size == 0, f"{what} differs at {x[bad[:5]]}: {got[bad[:5]]} vs {want[bad[:5]]}"
        assert np.all(np.isnan(got[~finite]))


# ------------------------------------------------------------------------ lin in lanes
def _piecewise_plant():
    def f(x, u, p):
        drag = ca.fmax(x[1], 0.0) ** 1.5 - ca.fmin(x[1], 0.0) ** 2
        lift = ca.if_else(x[0] > p["a"], ca.atan2(x[0], 1.0 + x[1] ** 2), ca.tanh(x[0]))
        return [x[1], u[0] - p["k"] * drag + lift + ca.sqrt(1.0 + x[0] ** 2) + ca.exp(-x[0] ** 2)]
    return Plant("piecewise", ("q", "v"), ("F",), f, {"a": 0.2, "k": 0.4}, ((-5.0,), (5.0,)))


PLANTS = {"arm": two_link_arm, "pendulum": reaction_wheel_pendulum, "cart_pole": cart_pole,
          "cstr": exothermic_cstr, "piecewise": _piecewise_plant}


def _points(plant, T, rng):
    if plant.name == "exothermic_cstr":
        X = np.column_stack([rng.uniform(0.1, 0.9, T + 1), rng.uniform(300.0, 400.0, T + 1)])
        U = rng.uniform(280.0, 320.0, (T, plant.m))
    else:
        X = rng.normal(size=(T + 1, plant.n)) * 2.0
        X[::3] = 0.0               # angles of zero: one lane on sincos's scalar path
        U = rng.normal(size=(T, plant.m))
    return X, U


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("name", sorted(PLANTS))
def test_lin_in_lanes_equals_the_scalar_loop_and_casadi(name, width, tmp_path):
    plant = PLANTS[name]()
    vec = _library(plant, tmp_path, lanes=True, width=width)
    sca = _library(plant, tmp_path, lanes=False)
    rng = np.random.default_rng(3)
    dt = 0.05
    X, U = _points(plant, 11, rng)          # (11 stages: groups of two or four, and some left over)
    got = _linearize(vec, plant, X, U, dt)
    want = _linearize(sca, plant, X, U, dt)
    for g, w, what in zip(got, want, "ABc", strict=True):
        assert np.array_equal(g.view(np.int64), w.view(np.int64)), f"{name}: {what} differs in lanes"
    params = {k: float(v) for k, v in plant.parameters.items()}
    x, u, xn, Ax, Bu = rk4_sensitivities(plant, dt, 2, params)
    F = ca.Function("F", [x, u], [xn, Ax, Bu])
    for k in range(U.shape[0]):
        f, a, b = (np.asarray(v, float) for v in F(X[k], U[k]))
        np.testing.assert_allclose(got[0][k], a, rtol=1e-12, atol=1e-12 * (1 + np.abs(a).max()))
        np.testing.assert_allclose(got[1][k], b, rtol=1e-12, atol=1e-12 * (1 + np.abs(b).max()))
        cref = f.ravel() - a @ X[k] - b @ U[k]
        np.testing.assert_allclose(got[2][k], cref, rtol=1e-10, atol=1e-10 * (1 + np.abs(f).max()))
