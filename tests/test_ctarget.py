"""The C target: the compiled engine's Python translated to C, the 'c' engine and `idmpc export c`.

Independent truth: Python itself for the translated semantics (%, //, min/max on ties, a
loop variable after its loop, tuple swaps), and the numba engine for the whole step —
the same algorithm compiled by another compiler from the same source: inputs to 1e-10
over whole closed loops, the same statuses and working sets. The exported folder is
compiled with -std=c99 -O2 -fno-fast-math -Wall -Wextra -Werror (and run under
AddressSanitizer and UBSan where the compiler has them).
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from idmpc.errors import InputError, OutputPathError, UnsupportedError
from idmpc.nmpc.ctarget.build import c_compiler, compile_c, compile_shared, load_shared
from idmpc.nmpc.ctarget.c_types import F64, HELPERS, I64, TYPES, ArrayType, TranslationError
from idmpc.nmpc.ctarget.translate import Translator

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler")


# ----------------------------------------------------------------- the translation
SEMANTICS = '''
import math

LIMIT = 3


def pymod(a, b):
    return a % b


def pyfloordiv(a, b):
    return a // b


def fmod_(a, b):
    return a % b


def ties(a, b):
    return min(a, b) - max(a, b) + min(a, b, 0.5)


def last_counter(n):
    for i in range(n):
        if i == LIMIT:
            break
    return i


def swap_sum(x):
    a, b = x[0], x[1]
    a, b = b, a
    x[0], x[1] = a, b
    return x[-1] + 10.0 * x[0]


def countdown(x):
    s = 0.0
    for k in range(x.shape[0] - 1, -1, -2):
        s = s * 2.0 + x[k]
    return s, k
'''


def _compile_semantics(tmp_path, entries):
    mod = {}
    exec(SEMANTICS, mod)
    tr = Translator(SEMANTICS, mod, prefix="t_")
    specs = {name: tr.specialize(name, args) for name, args in entries.items()}
    src = "\n".join([TYPES, tr.header(frozenset(entries)), HELPERS, tr.source(frozenset(entries))])
    lib = load_shared(compile_shared(src, "semantics"))
    return lib, specs, tr


@pytest.fixture(scope="module")
def semantics(tmp_path_factory):
    fa1 = ArrayType("f", 1)
    entries = {"pymod": (I64, I64), "pyfloordiv": (I64, I64), "fmod_": (F64, F64), "ties": (F64, F64),
               "last_counter": (I64,), "swap_sum": (fa1,), "countdown": (fa1,)}
    lib, specs, tr = _compile_semantics(tmp_path_factory.mktemp("sem"), entries)
    for name in ("pymod", "pyfloordiv", "last_counter"):
        getattr(lib, f"t_{name}").restype = ctypes.c_int64
        getattr(lib, f"t_{name}").argtypes = [ctypes.c_int64] * len(entries[name])
    for name in ("fmod_", "ties"):
        getattr(lib, f"t_{name}").restype = ctypes.c_double
        getattr(lib, f"t_{name}").argtypes = [ctypes.c_double] * 2
    return lib, specs, tr


class _FA(ctypes.Structure):
    _fields_ = [("d", ctypes.POINTER(ctypes.c_double)), ("n", ctypes.c_int64 * 3)]


def _fa(a):
    return _FA(a.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), (ctypes.c_int64 * 3)(a.size, 1, 1))


@settings(max_examples=200, deadline=None)
@given(st.integers(-10**6, 10**6), st.integers(-1000, 1000).filter(lambda b: b != 0))
def test_integer_division_and_remainder_round_as_python(semantics, a, b):
    lib = semantics[0]
    assert lib.t_pymod(a, b) == a % b
    assert lib.t_pyfloordiv(a, b) == a // b


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e6, 1e6), st.floats(-1e3, 1e3).filter(lambda b: abs(b) > 1e-6))
def test_float_remainder_and_ties_as_python(semantics, a, b):
    lib = semantics[0]
    assert lib.t_fmod_(a, b) == a % b
    assert lib.t_ties(a, a) == min(a, a) - max(a, a) + min(a, a, 0.5)
    assert lib.t_ties(a, b) == min(a, b) - max(a, b) + min(a, b, 0.5)


def test_loop_variables_tuples_and_negative_indices_as_python(semantics):
    lib, specs, tr = semantics
    mod = {}
    exec(SEMANTICS, mod)
    for n in (1, 3, 7):
        assert lib.t_last_counter(n) == mod["last_counter"](n)   # break at 3, or the last value
    f = lib.t_swap_sum
    f.restype, f.argtypes = ctypes.c_double, [_FA]
    x = np.array([1.0, 2.0, 5.0])
    y = x.copy()
    assert f(_fa(x)) == mod["swap_sum"](y) and np.array_equal(x, y)
    # a tuple of (float, int) returned as a struct; a range with a negative step
    ret = tr.tuple_name(specs["countdown"].ret)
    assert specs["countdown"].ret.items == (F64, I64) and ret.startswith("t_tup")


@pytest.mark.parametrize("body, what", [
    ("def f(x):\n    return x[1:]\n", "slicing"),
    ("import numpy as np\ndef f(x):\n    y = np.empty(3)\n    return 0\n", "np.empty"),
    ("def f(x):\n    y = [1, 2]\n    return 0\n", "List"),
    ("def f(x):\n    return sorted(x)\n", "'sorted'"),
    ("def f(x):\n    for i in x:\n        pass\n    return 0\n", "range"),
])
def test_constructs_outside_the_subset_are_refused_with_function_and_line(body, what):
    with pytest.raises(TranslationError, match=r"f, line \d+: .* is not translated to C") as exc:
        Translator(textwrap.dedent(body), {}).specialize("f", (ArrayType("f", 1),))
    assert what in str(exc.value)


# ------------------------------------------------------------- the 'c' engine = numba
def _closed_loops(plant, settings_, x0, steps):
    """The numba and C engines' closed loops on the same plant and settings, sample by
    sample: (inputs, statuses, working sets) of each."""
    from idmpc.nmpc.discretize import rk4_function
    from idmpc.nmpc.engines import make_controller

    out = []
    for engine in ("kernel", "c"):
        ctrl = make_controller(plant, settings_, engine)
        assert ctrl.engine == engine
        state = ctrl.initial_state(x0)
        F = rk4_function(plant, settings_.Ts, 10)
        x = np.asarray(x0, float)
        us, sts, ws = [], [], []
        for _ in range(steps):
            u, state, rec = ctrl.step(state, x)
            us.append(u.copy())
            sts.append((rec.status, rec.qp_iterations, rec.fallback, rec.softened))
            ws.append(state.working_set.copy())
            x = np.asarray(F(x, u)).reshape(-1)
        out.append((np.array(us), sts, np.array(ws)))
    return out


def _scenario(name):
    from idmpc.scenario.kinds import load_mpc_scenario
    from idmpc.scenario.plant_spec import build_plant

    sc = load_mpc_scenario(name)
    plant = build_plant(sc.plant)
    return plant, sc.mpc.settings, np.asarray(sc.task.x0, float), round(
        sc.task.duration / sc.mpc.settings.Ts)


# (the arm, the wheel limit's interior point and the two carts below compile a numba kernel each,
# 30–60 s of CPU in a fresh cache: slow, outside the CI suite; the swing-up and the balance run in it)
@pytest.mark.parametrize("name, steps", [("pendulum-swingup", 300), ("pendulum-balance", 100),
                                         pytest.param("arm-reach", 150, marks=pytest.mark.slow),
                                         pytest.param("arm-track", 200, marks=pytest.mark.slow),
                                         pytest.param("pendulum-swingup-wheel-limit", 120,
                                                      marks=pytest.mark.slow)])
def test_c_engine_equals_the_numba_engine_over_closed_loops(name, steps):
    plant, s, x0, K = _scenario(name)
    (u_k, st_k, w_k), (u_c, st_c, w_c) = _closed_loops(plant, s, x0, min(steps, K))
    assert np.max(np.abs(u_c - u_k)) <= 1e-10 * (1 + np.max(np.abs(u_k)))
    assert st_c == st_k                         # statuses, QP iterations, fallbacks, softening
    assert np.array_equal(w_c, w_k)             # the same active sets


@pytest.mark.parametrize("name, steps", [("pendulum-balance", 100),
                                         pytest.param("pendulum-swingup-wheel-limit", 120,
                                                      marks=pytest.mark.slow)])
def test_c_engine_equals_the_numba_engine_with_the_exact_zoh(name, steps):
    """discretization = "zoh": the matrix exponential (Padé, scaling and squaring, a pivoted
    solve of our own) is translated like the rest; the same inputs, statuses and working
    sets over the closed loop (the wheel limit: the interior point's ZOH step)."""
    plant, s, x0, _ = _scenario(name)
    s = dataclasses.replace(s, discretization="zoh")
    (u_k, st_k, w_k), (u_c, st_c, w_c) = _closed_loops(plant, s, x0, steps)
    assert np.max(np.abs(u_c - u_k)) <= 1e-10 * (1 + np.max(np.abs(u_k)))
    assert st_c == st_k and np.array_equal(w_c, w_k)


@pytest.mark.parametrize("name", ["pendulum-swingup",
                                  pytest.param("pendulum-swingup-wheel-limit", marks=pytest.mark.slow)])
def test_c_engine_runs_the_whole_closed_loop_in_c_as_numba_does(name):
    """closed_loop on the c engine (the closed-loop template translated too, one ctypes call
    per loop): the numba engine's loop to rounding (measured 3e-12 in u, 6e-11 in x), the
    same statuses, and a true plant of other parameters reaches the C plant simulation."""
    from idmpc.nmpc.engines import make_controller

    plant, s, x0, K = _scenario(name)
    ker, cc = make_controller(plant, s, "kernel"), make_controller(plant, s, "c")
    truth = plant.with_parameters(m=plant.parameters["m"] * 1.1)
    for true_plant in (None, truth):
        a = ker.closed_loop(x0, K, true_plant=true_plant)
        b = cc.closed_loop(x0, K, true_plant=true_plant)
        assert a.status == b.status
        assert np.max(np.abs(b.u - a.u)) <= 1e-9 * (1 + np.max(np.abs(a.u)))
        assert np.max(np.abs(b.x - a.x)) <= 1e-8 * (1 + np.max(np.abs(a.x)))
    assert np.max(np.abs(b.x - cc.closed_loop(x0, K).x)) > 1e-3      # the true plant's parameters count


def test_c_engine_refuses_what_the_numba_engine_refuses():
    """A measurement of the wrong size or with a NaN, and a state of another horizon: the same
    errors on both engines (the C binding keeps arrays of its own, and answers a misfit with
    the step's statuses rather than a TypeError)."""
    from idmpc.errors import DimensionError, NotFiniteError
    from idmpc.nmpc.engines import make_controller

    plant, s, x0, _ = _scenario("pendulum-swingup")
    other = make_controller(plant, dataclasses.replace(s, horizon=s.horizon + 5), "kernel")
    for engine in ("kernel", "c"):
        ctrl = make_controller(plant, s, engine)
        with pytest.raises(NotFiniteError):          # a bad first call leaves the controller usable
            ctrl.step(ctrl.initial_state(x0), np.zeros(plant.n - 1))
        _, state, _ = ctrl.step(ctrl.initial_state(x0), x0)
        for bad in (np.zeros(plant.n - 1), np.r_[x0[:-1], np.nan], np.zeros(plant.n + 1, np.int64)):
            with pytest.raises(NotFiniteError):
                ctrl.step(state, bad)
        with pytest.raises(DimensionError):
            ctrl.step(other.initial_state(x0), x0)
        _, _, rec = ctrl.step(state, list(x0))        # (a list: converted, then solved)
        assert rec.status == "solved"


@pytest.mark.slow
def test_c_engine_on_the_cart_riding_its_hard_track_bound():
    from idmpc.bench.cart import _starts, cart_on_track, cart_settings

    plant, s = cart_on_track(), cart_settings()
    (u_k, st_k, w_k), (u_c, st_c, w_c) = _closed_loops(plant, s, _starts(1, 0)[0], 100)
    assert np.max(np.abs(u_c - u_k)) <= 1e-10 * (1 + np.max(np.abs(u_k)))
    assert st_c == st_k and np.array_equal(w_c, w_k)


@pytest.mark.slow
def test_c_engine_on_a_user_plant_with_a_bounded_position():
    """A cart-pole written here with the Plant API, |p| ≤ 2 m hard, input and rate bounds."""
    from idmpc.nmpc import NMPCSettings
    from idmpc.plants import Plant

    def f(x, u, p):
        import casadi as ca

        s, c = ca.sin(x[2]), ca.cos(x[2])
        den = p["M"] + p["m"] * s**2
        acc = (u[0] + p["m"] * s * (p["l"] * x[3] ** 2 + p["g"] * c)) / den
        alpha = -(u[0] * c + p["m"] * p["l"] * x[3] ** 2 * c * s + (p["M"] + p["m"]) * p["g"] * s) / (
            p["l"] * den)
        return [x[1], acc, x[3], alpha]

    plant = Plant("test_cartpole", ("p", "v", "th", "w"), ("F",), f,
                  {"M": 1.0, "m": 0.2, "l": 0.6, "g": 9.81}, ((-15.0,), (15.0,)), x_scale=(1, 2, 3, 5))
    inf = np.inf
    s = NMPCSettings(Ts=0.05, horizon=30, state_weight=[1.0, 0.1, 2.0, 0.1], input_weight=[0.01],
                     target=[0.0, 0.0, np.pi, 0.0], wrap=(2,), du_bounds=[4.0],
                     x_bounds=([-2.0, -inf, -inf, -inf], [2.0, inf, inf, inf]), state_bound_penalty="hard")
    (u_k, st_k, w_k), (u_c, st_c, w_c) = _closed_loops(plant, s, np.array([0.5, 0, 0.2, 0]), 80)
    assert np.max(np.abs(u_c - u_k)) <= 1e-10 * (1 + np.max(np.abs(u_k)))
    assert st_c == st_k and np.array_equal(w_c, w_k)


# ------------------------------------------------------------------ `idmpc export c`
@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from idmpc.nmpc.ctarget.library import build_export, export_c

    plant, s, x0, _ = _scenario("pendulum-swingup")
    d = tmp_path_factory.mktemp("export") / "swingup"
    ex = export_c(plant, s, d, x0=x0, steps=60, name="pend")
    build_export(d, "pend", ("-fPIC",))     # (PIC objects: the tests link a shared library from them)
    return plant, s, x0, ex


def test_export_is_deterministic_and_complete(exported, tmp_path):
    from idmpc.nmpc.ctarget.library import export_files

    plant, s, x0, ex = exported
    again = export_files(plant, s, x0=x0, steps=60, name="pend")
    assert sorted(again) == sorted(ex.files)
    for name, text in again.items():
        assert (ex.folder / name).read_text() == text        # byte-identical
    assert {"pend.h", "pend.c", "pend_kernel.h", "pend_kernel.c", "main.c", "bench.c", "Makefile",
            "CMakeLists.txt", "README.md"} == set(ex.files)
    kernel = (ex.folder / "pend_kernel.c").read_text()
    for word in ("malloc", "calloc", "free(", "#include <stdlib.h>", "idmpc_k_"):
        assert word not in kernel            # no allocation; every symbol under the library's name


def test_exported_example_follows_the_python_closed_loop(exported):
    """main.c's loop (its own RK4 of the plant) against simulate_mpc on the numba engine:
    the same inputs to the integrators' rounding (1e-8: two RK4 codes summing in other orders)."""
    from idmpc.nmpc.engines import make_controller
    from idmpc.sim.nonlinear import simulate_mpc

    plant, s, x0, ex = exported
    out = subprocess.run([str(ex.folder / "main")], capture_output=True, text=True, check=True).stdout
    rows = np.array([[float(v) for v in line.split(",")] for line in out.splitlines()[1:]])
    run = simulate_mpc(plant, make_controller(plant, s, "kernel"), x0, 60, substeps=20)
    n, m = plant.n, plant.m
    assert rows.shape == (60, 1 + n + m + 1)
    assert np.max(np.abs(rows[:, 1 + n:1 + n + m] - run.u)) <= 1e-8
    assert np.max(np.abs(rows[:, 1:1 + n] - run.x[:60])) <= 1e-8
    assert np.all(rows[:, -1] == 0)


def test_exported_output_reference_over_time_follows_the_python_loop(tmp_path):
    """arm-track: the tip follows a circle (a reference over time). main.c sets the reference
    window before each step from its table; the Python loop fills the same window from the
    scenario's function. Their inputs agree to the integrators' rounding, on the c engine
    (equal to the numba engine's, test above), and the C setter is what moves them: the
    loop with the first window held gives inputs apart by more than 0.1."""
    from idmpc.nmpc.ctarget.library import build_export, export_c
    from idmpc.nmpc.engines import make_controller
    from idmpc.sim.nonlinear import simulate_mpc

    plant, s, x0, _ = _scenario("arm-track")
    K = 80
    ex = export_c(plant, s, tmp_path / "track", x0=x0, steps=K, name="track")
    header = (ex.folder / "track.h").read_text()
    assert "void track_set_output_reference(track_workspace *w, const double yref[(TRACK_T + 1) * TRACK_NOUT]);" \
        in header
    build_export(ex.folder, "track")
    out = subprocess.run([str(ex.folder / "main")], capture_output=True, text=True, check=True).stdout
    rows = np.array([[float(v) for v in line.split(",")] for line in out.splitlines()[1:]])
    run = simulate_mpc(plant, make_controller(plant, s, "c"), x0, K, substeps=20)
    n, m = plant.n, plant.m
    assert rows.shape == (K, 1 + n + m + 1) and np.all(rows[:, -1] == 0)
    assert np.max(np.abs(rows[:, 1 + n:1 + n + m] - run.u)) <= 1e-8
    assert np.max(np.abs(rows[:, 1:1 + n] - run.x[:K])) <= 1e-8
    y0 = np.asarray(s.output_reference(0.0 * np.arange(s.horizon + 1)), float)
    held = dataclasses.replace(s, output_reference=lambda t: y0[0] + 0.0 * np.asarray(t)[..., None])
    frozen = simulate_mpc(plant, make_controller(plant, held, "c"), x0, K, substeps=20)
    assert np.max(np.abs(frozen.u - run.u)) > 0.1


@pytest.mark.parametrize("name, delay, steps", [("pendulum-balance", (3,), 120), ("arm-reach", (1, 3), 80)])
def test_exported_input_delays_follow_the_python_compensation(tmp_path, name, delay, steps):
    """Input delays on the target: the exported step predicts through the inputs in flight
    and holds each channel to the largest delay, as DelayCompensatedMPC does around the c
    engine; main.c simulates the delayed plant. The sent inputs and the states agree with
    simulate_mpc's delayed loop to the integrators' rounding, per channel at its own delay
    (the arm's (1, 3)), and the workspace's sizeof counts the inputs in flight. Exporting
    a filter with the delay is refused by name."""
    from idmpc.nmpc.ctarget.library import build_export, export_c
    from idmpc.nmpc.engines import make_controller
    from idmpc.sim.nonlinear import simulate_mpc

    plant, s, x0, _ = _scenario(name)
    s = dataclasses.replace(s, delay=delay)
    ex = export_c(plant, s, tmp_path / "d", x0=x0, steps=steps, name="dl")
    build_export(ex.folder, "dl")
    out = subprocess.run([str(ex.folder / "main")], capture_output=True, text=True, check=True).stdout
    rows = np.array([[float(v) for v in line.split(",")] for line in out.splitlines()[1:]])
    ctrl = make_controller(plant, s, "c")
    assert ctrl.horizon_delay == max(delay)
    run = simulate_mpc(plant, ctrl, x0, steps, substeps=20, input_delay=delay)
    n, m = plant.n, plant.m
    assert rows.shape == (steps, 1 + n + m + 1) and np.all(rows[:, -1] == 0)
    assert np.max(np.abs(rows[:, 1 + n:1 + n + m] - run.u)) <= 1e-8
    assert np.max(np.abs(rows[:, 1:1 + n] - run.x[:steps])) <= 1e-8
    undelayed = simulate_mpc(plant, make_controller(plant, dataclasses.replace(s, delay=0), "c"), x0, steps,
                             substeps=20, input_delay=delay)
    assert np.max(np.abs(undelayed.u - run.u)) > 1e-3          # the compensation is what agrees
    bench = subprocess.run([str(ex.folder / "bench"), "1"], capture_output=True, text=True, check=True).stdout
    assert json.loads(bench)["workspace_bytes"] == ex.workspace_bytes
    from idmpc.nmpc.estimate import ExtendedKalmanFilter

    ekf = ExtendedKalmanFilter(plant, s.Ts, tuple(range(n)), [1e-3] * n)
    with pytest.raises(UnsupportedError, match="input delays") as err:
        export_c(plant, s, tmp_path / "e", estimator=ekf)
    assert err.value.field == "estimator" and not (tmp_path / "e").exists()


def test_exported_lti_check_relinearizes_where_the_numba_engine_does(tmp_path):
    """The swing-up on the LTI variant with lti_tolerance = 0.05: a large motion, where the
    held model strays and the sample is solved again along the trajectory. The example loop
    equals simulate_mpc on the numba engine (whose check is the same compiled rollout) to
    the integrators' rounding, and the harness counts as many relinearized samples as the
    engine (48 of 300 when measured; at least one, or the test tests nothing); so does the c
    engine's loop from Python."""
    from idmpc.nmpc.ctarget.library import build_export, export_c
    from idmpc.nmpc.engines import make_controller
    from idmpc.sim.nonlinear import simulate_mpc

    plant, s, x0, K = _scenario("pendulum-swingup")
    s = dataclasses.replace(s, linearization="lti", lti_tolerance=0.05)
    ex = export_c(plant, s, tmp_path / "lti", x0=x0, steps=K, name="lti")
    build_export(ex.folder, "lti")
    out = subprocess.run([str(ex.folder / "main")], capture_output=True, text=True, check=True).stdout
    rows = np.array([[float(v) for v in line.split(",")] for line in out.splitlines()[1:]])
    ctrl = make_controller(plant, s, "kernel")
    run = simulate_mpc(plant, ctrl, x0, K, substeps=20)
    n, m = plant.n, plant.m
    assert np.max(np.abs(rows[:, 1 + n:1 + n + m] - run.u)) <= 1e-8
    bench = json.loads(subprocess.run([str(ex.folder / "bench"), "1"], capture_output=True, text=True,
                                      check=True).stdout)
    assert bench["relinearized"] == ctrl.stats["relinearized"] >= 1
    # the c engine from Python checks it too (by CasADi's rollout of the same RK4): the same
    # samples solved again, the same inputs
    cctrl = make_controller(plant, s, "c")
    crun = simulate_mpc(plant, cctrl, x0, K, substeps=20)
    assert cctrl.stats["relinearized"] == ctrl.stats["relinearized"]
    assert np.max(np.abs(crun.u - run.u)) <= 1e-8


@pytest.mark.skipif(shutil.which("cmake") is None, reason="no cmake")
def test_exported_folder_builds_with_cmake_too(exported, tmp_path):
    """The folder's CMakeLists.txt builds the same library and example as its Makefile: the
    example's trajectory is the make-built one's (to 1e-12: other optimization flags)."""
    ex = exported[3]
    build = tmp_path / "build"
    for cmd in (["cmake", "-S", str(ex.folder), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"],
                ["cmake", "--build", str(build)]):
        subprocess.run(cmd, capture_output=True, text=True, check=True)
    rows = [np.array([[float(v) for v in line.split(",")] for line in out.splitlines()[1:]])
            for out in (subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
                        for exe in (build / "main", ex.folder / "main"))]
    assert rows[0].shape == rows[1].shape and np.max(np.abs(rows[0] - rows[1])) <= 1e-12
    assert (build / "libpend.a").exists() and (build / "bench").exists()


def test_a_build_for_this_machine_gives_the_same_bits(exported, tmp_path):
    """Built for this machine's own vector instructions (``native=True``: ``make
    ARCH=-march=native``, the c engine's build) and with the portable defaults, the example
    loop prints the same trajectory to the last digit: no fused multiply-adds, each lane
    and each instruction set rounding the same operations."""
    from idmpc.nmpc.ctarget.build import native_flags
    from idmpc.nmpc.ctarget.library import build_export

    if not native_flags(c_compiler()):
        pytest.skip("the compiler takes no -march=native here")
    ex = exported[3]
    folder = tmp_path / "native"
    shutil.copytree(ex.folder, folder)
    for f in folder.glob("*.o"):
        f.unlink()
    build_export(folder, ex.name, native=True)
    outs = [subprocess.run([str(d / "main")], capture_output=True, text=True, check=True).stdout
            for d in (ex.folder, folder)]
    assert len(outs[0].splitlines()) > 10 and outs[0] == outs[1]


def test_exported_interface_resets_steps_and_refuses_a_bad_measurement(exported):
    """Through the library's own interface (ctypes): the workspace's size is the header's,
    the steps equal the numba engine's, and a NaN measurement changes nothing."""
    from idmpc.nmpc.discretize import rk4_function
    from idmpc.nmpc.engines import make_controller

    plant, s, x0, ex = exported
    d = ex.folder
    lib = load_shared(compile_c([d / "pend.o", d / "pend_kernel.o"], d / "libpend.so", shared=True))
    bench = subprocess.run([str(d / "bench"), "1"], capture_output=True, text=True, check=True).stdout
    assert json.loads(bench)["workspace_bytes"] == ex.workspace_bytes     # sizeof, as C counts it
    w = ctypes.create_string_buffer(ex.workspace_bytes)
    u = np.zeros(plant.m)
    ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
    lib.pend_init(w)
    assert lib.pend_reset(w, ptr(np.array([np.nan, 0, 0, 0])), None) == 4
    assert lib.pend_reset(w, ptr(x0), None) == 0
    ctrl = make_controller(plant, s, "kernel")
    state = ctrl.initial_state(x0)
    F = rk4_function(plant, s.Ts, 10)
    x = x0.copy()
    for _ in range(30):
        st = lib.pend_step(w, ptr(x), ptr(u), None)
        uk, state, _ = ctrl.step(state, x)
        assert st == 0 and abs(u[0] - uk[0]) <= 1e-10 * (1 + abs(uk[0]))
        x = np.asarray(F(x, u)).reshape(-1)
    before = bytes(w.raw)
    u_before = u.copy()
    assert lib.pend_step(w, ptr(np.full(plant.n, np.nan)), ptr(u), None) == 4
    assert np.array_equal(u, u_before)
    assert bytes(w.raw) == before        # (the check runs first: nothing of the workspace changed)



def test_exported_parameters_and_target_make_the_new_models_controller(exported):
    """NAME_set_parameters and NAME_set_target recompute the "dare" terminal weight of the
    changed model (its equilibrium input at the target, its discretization, the DARE by
    doubling, in C): the weight of a new Python controller (scipy's DARE) to 1e-10, and
    the steps after it a new numba controller's to 1e-9 (the two DARE methods agree to
    about 1e-14). A target off every equilibrium (the pendulum tilted 0.3 rad: a
    least-squares input), a model the input no longer moves (k = 0: no stabilizing
    solution, the weight is Q as in Python, NO_DARE), and values that are not finite
    (NOT_FINITE, the workspace unchanged)."""
    from idmpc.nmpc.discretize import rk4_function
    from idmpc.nmpc.engines import make_controller
    from idmpc.nmpc.settings import terminal_weight, weight_matrix

    plant, s, x0, ex = exported
    d = ex.folder
    lib = load_shared(compile_c([d / "pend.o", d / "pend_kernel.o"], d / "libpend_tw.so", shared=True))
    w = ctypes.create_string_buffer(ex.workspace_bytes)
    ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
    a = make_controller(plant, s, "kernel").step_arguments()     # (where the views are)
    fb = np.frombuffer(w, dtype=float, count=a["fb"].size)
    n, nx, T = plant.n, a["nx"], s.horizon
    PT = lambda: fb[a["offsets"]["PT"]:a["offsets"]["PT"] + n * n].reshape(n, n).copy()  # noqa: E731
    QT = lambda: fb[a["offsets"]["Q"] + T * nx * nx:][:nx * nx].reshape(nx, nx)[:n, :n].copy()  # noqa: E731

    def vector(p):
        return np.array([p.parameters[k] for k in plant.parameters])

    lib.pend_init(w)
    changed = plant.with_parameters(J=plant.parameters["J"] * 1.25, k=plant.parameters["k"] * 0.8)
    tilted = np.array([np.pi - 0.3, 0.0, 0.0, 0.0])
    cases = [(lib.pend_set_parameters, vector(changed), changed, s),
             (lib.pend_set_target, tilted, changed, dataclasses.replace(s, target=tilted))]
    for setter, value, model, settings_ in cases:
        before = PT()
        assert setter(w, ptr(value)) == 0
        ref = terminal_weight(model, settings_)
        assert np.max(np.abs(PT() - ref)) <= 1e-10 * np.max(np.abs(ref))
        assert np.max(np.abs(before - ref)) > 1e-3 * np.max(np.abs(ref))     # (it did change)
        assert np.array_equal(QT(), 2.0 * PT())
    # the steps of the changed model and target: a new numba controller's
    ctrl = make_controller(changed, dataclasses.replace(s, target=tilted), "kernel")
    state = ctrl.initial_state(x0)
    assert lib.pend_reset(w, ptr(x0), None) == 0
    F = rk4_function(changed, s.Ts, 10)
    x, u = x0.copy(), np.zeros(plant.m)
    for _ in range(25):
        assert lib.pend_step(w, ptr(x), ptr(u), None) == 0
        uk, state, _ = ctrl.step(state, x)
        assert abs(u[0] - uk[0]) <= 1e-9 * (1 + abs(uk[0]))
        x = np.asarray(F(x, u)).reshape(-1)
    # a model the input does not move: no stabilizing solution, Q
    dead = changed.with_parameters(k=0.0)
    Q = weight_matrix(s.Q, s.state_weight, n)
    assert np.array_equal(terminal_weight(dead, dataclasses.replace(s, target=tilted)), Q)   # (Python's)
    assert lib.pend_set_parameters(w, ptr(vector(dead))) == 7           # PEND_NO_DARE
    assert np.array_equal(PT(), Q)
    # not finite: refused, nothing changed
    before = bytes(w.raw)
    assert lib.pend_set_parameters(w, ptr(np.full(len(plant.parameters), np.nan))) == 4
    assert lib.pend_set_target(w, ptr(np.array([np.inf, 0, 0, 0]))) == 4
    assert bytes(w.raw) == before


@pytest.fixture
def sanitizer_flags(tmp_path):
    """The flags of an ASan/UBSan build, where the compiler has a working one (else skip)."""
    from idmpc.nmpc.ctarget.build import compile_c

    probe = tmp_path / "probe.c"
    probe.write_text("int main(void) { return 0; }\n")
    flags = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g", "-O1")
    try:
        compile_c([probe], tmp_path / "probe", flags)
        subprocess.run([str(tmp_path / "probe")], check=True, capture_output=True)
    except (UnsupportedError, subprocess.CalledProcessError):
        pytest.skip("the compiler has no working ASan/UBSan here")
    return flags


@pytest.mark.skipif(sys.platform != "linux", reason="sanitizers: Linux gcc/clang")
def test_exported_code_is_clean_under_address_and_undefined_sanitizers(exported, tmp_path, sanitizer_flags):
    """The example loop, and a driver of the setters (the terminal weight's recomputation)."""
    from idmpc.nmpc.ctarget.build import compile_c

    plant, s, x0, ex = exported
    d = ex.folder
    flags = sanitizer_flags
    _setters_driver(tmp_path / "setters.c", "pend", plant, s, x0)
    for src in ("main.c", tmp_path / "setters.c"):
        exe = compile_c([d / src, d / "pend.c", d / "pend_kernel.c"], tmp_path / "san", (*flags, f"-I{d}"))
        r = subprocess.run([str(exe)], capture_output=True, text=True)
        assert r.returncode == 0 and "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr, \
            r.stderr



def test_exported_terminal_weight_follows_the_exact_zoh_and_the_interior_point(tmp_path):
    """The wheel limit's hard bound (the interior point) with the exact ZOH: after
    NAME_set_parameters the terminal weight is that of a new Python controller of the
    changed model (scipy's DARE of its ZOH discretization) to 1e-10."""
    from idmpc.nmpc.ctarget.library import build_export, export_c
    from idmpc.nmpc.engines import make_controller
    from idmpc.nmpc.settings import terminal_weight

    plant, s, x0, _ = _scenario("pendulum-swingup-wheel-limit")
    s = dataclasses.replace(s, discretization="zoh")
    ex = export_c(plant, s, tmp_path / "pz", x0=x0, steps=10, name="pz")
    build_export(ex.folder, "pz", ("-fPIC",))
    d = ex.folder
    lib = load_shared(compile_c([d / "pz.o", d / "pz_kernel.o"], d / "libpz.so", shared=True))
    w = ctypes.create_string_buffer(ex.workspace_bytes)
    a = make_controller(plant, s, "c").step_arguments()
    fb = np.frombuffer(w, dtype=float, count=a["fb"].size)
    lib.pz_init(w)
    changed = plant.with_parameters(Jr=plant.parameters["Jr"] * 1.5, m=plant.parameters["m"] * 0.9)
    par = np.array([changed.parameters[k] for k in plant.parameters])
    assert lib.pz_set_parameters(w, par.ctypes.data_as(ctypes.c_void_p)) == 0
    n = plant.n
    got = fb[a["offsets"]["PT"]:a["offsets"]["PT"] + n * n].reshape(n, n)
    ref = terminal_weight(changed, s)
    assert np.max(np.abs(got - ref)) <= 1e-10 * np.max(np.abs(ref))
    assert np.max(np.abs(terminal_weight(plant, s) - ref)) > 1e-3 * np.max(np.abs(ref))   # (it changed)


def _setters_driver(path, name: str, plant, s, x0) -> None:
    """A C program that changes the exported model's parameters (×1.2) and target (the first
    state moved by 0.1) and steps it: exit status 0 when every call returns 0."""
    lit = lambda v: ", ".join(repr(float(x)) for x in v)  # noqa: E731
    par = [1.2 * plant.parameters[p] for p in plant.parameters]
    target = np.asarray(s.target, float) + np.eye(plant.n)[0] * 0.1
    N = name.upper()
    path.write_text(textwrap.dedent(f"""\
        #include "{name}.h"
        static {name}_workspace w;
        int main(void)
        {{
            double par[] = {{{lit(par)}}}, target[] = {{{lit(target)}}}, x[] = {{{lit(x0)}}}, u[{N}_M];
            int bad = 0, k;
            {name}_init(&w);
            bad |= {name}_set_parameters(&w, par) | {name}_set_target(&w, target) | {name}_reset(&w, x, 0);
            for (k = 0; k < 5; k++) bad |= {name}_step(&w, x, u, 0) > {N}_CAPPED;
            return bad;
        }}
        """))


@pytest.mark.skipif(sys.platform != "linux", reason="sanitizers: Linux gcc/clang")
def test_every_optional_part_together_is_warning_free_and_clean_under_sanitizers(tmp_path, sanitizer_flags):
    """The optional parts at once, where they meet: arm-track's output reference over time
    with input delays (1, 2), the exact ZOH and the LTI check; and the interior point (the
    wheel limit's hard state bound) with the ZOH and a delay. Each folder compiles at -O2
    with -Wall -Wextra -Werror, and its example and harness run clean under ASan/UBSan."""
    from idmpc.nmpc.ctarget.build import compile_c, compile_objects
    from idmpc.nmpc.ctarget.library import export_c

    flags = sanitizer_flags
    cases = {"track": ("arm-track", dict(delay=(1, 2), discretization="zoh", linearization="lti",
                                         lti_tolerance=0.02)),
             "wheel": ("pendulum-swingup-wheel-limit", dict(delay=2, discretization="zoh"))}
    for name, (scenario, changes) in cases.items():
        plant, s, x0, _ = _scenario(scenario)
        ex = export_c(plant, dataclasses.replace(s, **changes), tmp_path / name, x0=x0, steps=40, name=name)
        d = ex.folder
        compile_c([d / "bench.c", d / f"{name}.c", d / f"{name}_kernel.c"], tmp_path / f"{name}_o2", ("-O2",))
        objects = compile_objects([d / f"{name}.c", d / f"{name}_kernel.c"], flags)
        _setters_driver(d / "setters.c", name, plant, s, x0)
        for exe, args in (("setters", []), ("main", []), ("bench", ["1"])):
            out = compile_c([d / f"{exe}.c", *objects], tmp_path / f"{name}_{exe}", flags)
            r = subprocess.run([str(out), *args], capture_output=True, text=True)
            assert r.returncode == 0 and "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr, \
                (name, exe, r.stderr[-2000:])
        assert json.loads(r.stdout)["steps"] == 40


def test_bad_export_requests_are_named_and_write_nothing(exported, tmp_path):
    from idmpc.nmpc.ctarget.library import export_c

    plant, s, x0, ex = exported
    for name in ("9lives", "int", "my-lib", ""):
        with pytest.raises(InputError, match="C identifier"):
            export_c(plant, s, tmp_path / "a", name=name)
    with pytest.raises(InputError, match="steps"):
        export_c(plant, s, tmp_path / "b", steps=0)
    with pytest.raises(OutputPathError, match="not empty"):
        export_c(plant, s, ex.folder, x0=x0)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputPathError):
        export_c(plant, s, blocker / "sub")
    with pytest.raises(InputError, match="x0"):
        export_c(plant, s, tmp_path / "c", x0=[1.0])
    assert not any(p.name in ("a", "b", "c") for p in tmp_path.iterdir())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]    # no temporary left


def test_cli_export_and_its_errors(tmp_path):
    from idmpc.cli import main

    out = tmp_path / "bal"
    assert main(["export", "c", "pendulum-balance", "--out", str(out), "--no-build"]) == 0
    assert (out / "idmpc_mpc.h").is_file() and not (out / "main").exists()
    assert main(["export", "c", "pendulum-balance", "--out", str(out)]) == 2          # exists
    assert main(["export", "c", "pendulum-balance", "--out", str(tmp_path / "x"), "--name", "a b"]) == 2
    assert main(["export", "c", "fir-p-stationary", "--out", str(tmp_path / "y")]) == 2   # not an mpc
    assert main(["export", "c", "pendulum-balance", "--out", str(tmp_path / "z"), "--no-build",
                 "--bench", "3"]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_generated_code_compiles_at_o2_and_o3_without_warnings(exported, tmp_path):
    _, _, _, ex = exported
    d = ex.folder
    for opt in ("-O2", "-O3"):
        compile_c([d / "bench.c", d / "pend.c", d / "pend_kernel.c"], tmp_path / f"b{opt}", (opt,))


# ------------------------------------------------------------------ the exported EKF
@pytest.mark.parametrize("integrator", ["rk4", "zoh"])
def test_exported_ekf_equals_the_compiled_python_filter(tmp_path, integrator):
    """quadtank-levels: two measured levels, the input disturbance estimated (6 states),
    predicted by RK4 or by the exact ZOH of the linearization (the matrix exponential in C).
    The same noisy measurements through the exported filter (its own interface, ctypes) and
    the Python EKF (numba): estimates to 1e-10 at every sample; then a NaN measurement is
    refused and changes nothing."""
    from idmpc.nmpc.ctarget.library import export_c
    from idmpc.scenario.kinds import load_mpc_scenario
    from idmpc.scenario.plant_spec import build_plant

    sc = load_mpc_scenario("quadtank-levels", overrides={"estimator.integrator": integrator})
    plant = build_plant(sc.plant)
    s = sc.mpc.settings
    ekf = sc.estimator_for(plant)
    x0 = np.asarray(sc.task.x0, float)
    d = tmp_path / "qt"
    export_c(plant, s, d, x0=x0, steps=10, name="qt", estimator=ekf)
    from idmpc.nmpc.ctarget.library import build_export

    build_export(d, "qt", ("-fPIC",))
    lib = load_shared(compile_c([d / "qt.o", d / "qt_kernel.o", d / "qt_ekf_kernel.o"], d / "libqt.so",
                                shared=True))
    header = (d / "qt.h").read_text()
    ne = int(header.split("#define QT_EKF_N ")[1].split()[0])
    nf = int(header.split("#define QT_EKF_NF ")[1].split()[0])
    ny = int(header.split("#define QT_NY ")[1].split()[0])
    assert ne == plant.n + plant.m and ny == 2
    e = ctypes.create_string_buffer(8 * (nf + ny + 1))
    ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
    lib.qt_ekf_init(e)
    est = ekf.initial_state(x0)
    rng = np.random.default_rng(3)
    xhat, u = np.zeros(ne), np.array([3.0, 3.0])
    for k in range(40):
        y = x0[list(ekf.measured)] + 0.05 * rng.standard_normal(ny) + 0.01 * k
        assert lib.qt_ekf_update(e, ptr(u), ptr(y), ptr(xhat)) == 0
        est = ekf.update(est, u, y)
        assert np.max(np.abs(xhat - est.x)) <= 1e-10 * (1 + np.max(np.abs(est.x)))
        u = np.array([3.0 + 0.3 * np.sin(k), 3.0 - 0.2 * np.cos(k)])
    before = bytes(e.raw)
    assert lib.qt_ekf_update(e, ptr(u), ptr(np.array([np.nan, 1.0])), ptr(xhat)) == 4
    assert bytes(e.raw) == before
    # the example runs from the measured levels through the filter
    rows = subprocess.run([str(d / "main")], capture_output=True, text=True, check=True).stdout.splitlines()
    assert len(rows) == 11 and all(r.endswith(",0") for r in rows[1:])


def test_exported_ukf_equals_the_compiled_python_filter(tmp_path):
    """The square-root unscented filter exported: quadtank-levels' plant with the input
    disturbance (6 states) from the two levels, the same record through the exported filter
    (ctypes) and the Python one (numba): estimates to 1e-10 at every sample."""
    from idmpc.nmpc.ctarget.library import build_export, export_c
    from idmpc.nmpc.unscented import UnscentedKalmanFilter
    from idmpc.scenario.kinds import load_mpc_scenario
    from idmpc.scenario.plant_spec import build_plant

    sc = load_mpc_scenario("quadtank-levels")
    plant = build_plant(sc.plant)
    s = sc.mpc.settings
    ukf = UnscentedKalmanFilter(plant, s.Ts, ["h1", "h2"], [0.05, 0.05], disturbance="input",
                                substeps=s.substeps)
    assert ukf.compiled
    x0 = np.asarray(sc.task.x0, float)
    d = tmp_path / "qu"
    export_c(plant, s, d, x0=x0, steps=10, name="qu", estimator=ukf)
    assert (d / "qu_ukf_kernel.c").is_file() and "qu_ukf_update" in (d / "qu.h").read_text()
    build_export(d, "qu", ("-fPIC",))
    lib = load_shared(compile_c([d / "qu.o", d / "qu_kernel.o", d / "qu_ukf_kernel.o"], d / "libqu.so",
                                shared=True))
    header = (d / "qu.h").read_text()
    ne = int(header.split("#define QU_UKF_N ")[1].split()[0])
    nf = int(header.split("#define QU_UKF_NF ")[1].split()[0])
    e = ctypes.create_string_buffer(8 * (nf + 2 + 1))
    ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
    lib.qu_ukf_init(e)
    est = ukf.initial_state(x0)
    rng = np.random.default_rng(5)
    xhat, u = np.zeros(ne), np.array([3.0, 3.0])
    for k in range(40):
        y = x0[:2] + 0.05 * rng.standard_normal(2) + 0.01 * k
        assert lib.qu_ukf_update(e, ptr(u), ptr(y), ptr(xhat)) == 0
        est = ukf.update(est, u, y)
        assert np.max(np.abs(xhat - est.x)) <= 1e-10 * (1 + np.max(np.abs(est.x)))
        u = np.array([3.0 + 0.3 * np.sin(k), 3.0 - 0.2 * np.cos(k)])
    rows = subprocess.run([str(d / "main")], capture_output=True, text=True, check=True).stdout.splitlines()
    assert len(rows) == 11 and all(r.endswith(",0") for r in rows[1:])


def test_an_estimator_the_c_target_does_not_cover_is_named(tmp_path):
    from idmpc.nmpc.ctarget.library import export_c
    from idmpc.nmpc.unscented import UnscentedKalmanFilter

    plant, s, x0, _ = _scenario("pendulum-balance")
    ukf = UnscentedKalmanFilter(plant, s.Ts, ["theta_p", "theta_r"], [1e-3, 1e-3], integrator="cvodes")
    with pytest.raises(UnsupportedError, match="runs in Python.*compiled filters"):
        export_c(plant, s, tmp_path / "p", x0=x0, estimator=ukf)
    assert not (tmp_path / "p").exists()
