"""Meaningful inputs that a check must not refuse: an equality as a bound (lower = upper), a
multisine grid longer than the experiment, a given Hessian set from the command line, a
reference as long as the run, rate bounds of two sides, a compile that says what it does."""

import io
from contextlib import redirect_stderr

import numpy as np
import pytest

import idmpc
from idmpc.errors import InputError
from idmpc.nmpc.ctarget.build import c_compiler
from idmpc.nmpc.ipopt import IpoptMPC
from idmpc.nmpc.kernel_cache import compile_progress
from idmpc.plants import get_plant
from idmpc.scenario.kinds import load_scenario
from idmpc.sim.excitation_loop import _reference


@pytest.mark.parametrize("penalty", ["hard", "exact"])
# (the compiled engine: the default one, C where a compiler exists)
@pytest.mark.parametrize("engine", ["c" if c_compiler() else "kernel", "osqp", "ipopt"])
def test_a_terminal_equality_holds_on_every_engine(engine, penalty):
    plant = get_plant("reaction_wheel_pendulum")
    s = idmpc.NMPCSettings(Ts=0.02, horizon=30, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                           target=[np.pi, 0, 0, 0], wrap=(0,), state_bound_penalty=penalty,
                           terminal_bounds=([-np.inf, 0.0, -np.inf, -np.inf], [np.inf, 0.0, np.inf, np.inf]))
    ctrl = IpoptMPC(plant, s) if engine == "ipopt" else idmpc.make_controller(plant, s, engine)
    x0 = np.array([np.pi - 0.2, 0.0, 0.0, 0.0])
    _, _, rec = ctrl.step(ctrl.initial_state(x0), x0)
    assert rec.status.ok
    # the plan ends at rest (ω_p(T) = 0) to the engine's tolerance (OSQP: eps 1e-5)
    assert abs(rec.x_plan[-1, 1]) <= (1e-9 if engine != "osqp" else 1e-4)


def test_lower_above_upper_is_still_refused():
    with pytest.raises(InputError, match="terminal_bounds: lower .* must be ≤ upper"):
        idmpc.NMPCSettings(Ts=0.02, horizon=5, state_weight=[1.0], input_weight=[1.0], target=[0.0],
                           terminal_bounds=([1.0], [0.0]))


def test_a_multisine_grid_longer_than_the_experiment():
    # 513 lines on [0, π] with N = 500: the grid's period is 1024, not the signal's length
    s = load_scenario("fir-mpc-unconstrained", overrides={"design.family": "multisine", "design.period": 1024})
    assert s.design.build_family(s.experiment.N).frequencies.size == 513


def test_a_given_hessian_from_the_command_line():
    s = load_scenario("fir-mpc-unconstrained", overrides={"application.controller": "hessian",
                                                          "application.hessian": [[2.0, 0.1], [0.1, 1.0]]})
    # the file's boundary application set does not apply to a given Hessian: dropped, not refused
    assert s.design.application_set == "ellipsoid"
    with pytest.raises(idmpc.InputError, match="design.application_set"):      # unless asked for
        load_scenario("fir-mpc-unconstrained", overrides={
            "application.controller": "hessian", "application.hessian": [[2.0, 0.1], [0.1, 1.0]],
            "design.application_set": "both"})


def test_a_reference_as_long_as_the_run():
    r = _reference(np.arange(5.0), 5, 3)          # N = 5 samples, horizon 3: held at its last value
    assert np.array_equal(r, [0, 1, 2, 3, 4, 4, 4, 4])
    assert np.array_equal(_reference(np.arange(20.0), 5, 3), np.arange(8.0))
    assert np.array_equal(_reference(2.5, 4, 2), np.full(6, 2.5))
    with pytest.raises(InputError, match="fewer than steps"):
        _reference(np.arange(3.0), 5, 3)


def test_a_compile_says_what_it_does_and_what_it_cost():
    err = io.StringIO()
    with redirect_stderr(err), compile_progress("the test kernel", True, every=3600.0):
        pass
    lines = err.getvalue().splitlines()
    assert lines[0].startswith("idmpc: compiling the test kernel once")
    assert lines[-1].startswith("idmpc: compiled the test kernel in ") and "(CPU " in lines[-1]
    err = io.StringIO()
    with redirect_stderr(err), compile_progress("cached", False):
        pass
    assert err.getvalue() == ""


def test_a_signal_a_library_caught_is_passed_on():
    """OSQP holds SIGINT while it solves and returns 'interrupted': idmpc passes it on (the
    run stops at its next safe point under the CLI's handlers; KeyboardInterrupt outside)."""
    from idmpc import _interrupt

    with pytest.raises(KeyboardInterrupt):
        _interrupt.deliver("SIGINT")
    with _interrupt.handlers():
        assert _interrupt.requested() is None
        with redirect_stderr(io.StringIO()):
            _interrupt.deliver("SIGINT")
        assert _interrupt.requested() == "SIGINT"
    assert _interrupt.requested() is None
