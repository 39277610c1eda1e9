"""A result never depends on whether the compiled kernel was compiled in this process or
loaded from the cache: the same closed loops, bitwise, in a process that compiles (a cold
cache) and in one that loads (warm)."""

import os
import subprocess
import sys

import pytest

from idmpc._jit import numba_available

SCRIPT = r"""
import hashlib
import numpy as np
import idmpc
from idmpc.plants.builtin import reaction_wheel_pendulum

plant = reaction_wheel_pendulum()
s = idmpc.NMPCSettings(Ts=0.02, horizon=30, state_weight=[10.0, 1.0, 0.0, 0.01], input_weight=[0.1],
                       target=[np.pi, 0, 0, 0], wrap=(0,))
c = idmpc.make_controller(plant, s, "kernel")
x0 = np.array([np.pi - 0.3, 0.0, 0.0, 0.0])
run = c.closed_loop(x0, 150)                  # the compiled closed loop
state, x, us = c.initial_state(x0), x0.copy(), []
for _ in range(60):                           # and the step called from Python
    u, state, rec = c.step(state, x)
    us.append(u)
    x = x + 0.02 * plant(x, u)
print(hashlib.sha256(run.x.tobytes() + run.u.tobytes() + np.array(us).tobytes()).hexdigest(),
      repr(run.closed_loop_cost))
"""


@pytest.mark.slow       # a compile into an empty cache in a fresh process: about a minute of CPU
@pytest.mark.skipif(not numba_available(), reason="the kernel cache is numba's")
def test_cold_and_warm_kernel_cache_give_the_same_closed_loops(tmp_path):
    env = {**os.environ, "IDMPC_CACHE_DIR": str(tmp_path / "cache"), "PYTHONWARNINGS": "ignore"}
    outs = []
    for _ in range(2):      # the first process compiles into the empty cache, the second loads
        done = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True,
                              timeout=900)
        assert done.returncode == 0, done.stderr[-2000:]
        outs.append(done.stdout.strip().splitlines()[-1])
    assert any((tmp_path / "cache" / "kernels").glob("*.py"))
    assert outs[0] == outs[1]


def _comparable(value):
    """A result.json without what measures the machine (times, provenance; the notes' times)."""
    if isinstance(value, dict):
        return {k: _comparable(v) for k, v in value.items()
                if not any(w in k for w in ("seconds", "timing", "provenance", "elapsed", "compile", "_ms"))}
    if isinstance(value, list):
        return [_comparable(v) for v in value]
    if isinstance(value, str) and " took " in value:     # "the … searches … took 14.0 s of 41.9 s"
        return value.split(" took ")[0]
    return value


def _run_cli(args, cache, out):
    import json

    env = {**os.environ, "IDMPC_CACHE_DIR": str(cache), "PYTHONWARNINGS": "ignore"}
    done = subprocess.run([sys.executable, "-m", "idmpc", *args, "--out", str(out)], env=env,
                          capture_output=True, text=True, timeout=3600)
    assert done.returncode == 0, done.stderr[-3000:]
    return _comparable(json.loads((out / "result.json").read_text()))


@pytest.mark.slow       # two cold compiles and five scenario runs in fresh processes: ~10 min of CPU
@pytest.mark.skipif(not numba_available(), reason="the kernel cache is numba's")
@pytest.mark.parametrize("args", [
    ["design", "pendulum-balance-id", "--mc", "40", "--set", "validation.power_runs=40", "--no-figures"],
    ["mpc", "mpcx-nonlinear", "--no-animation", "--set", "validation.runs=2", "--set", "operation.steps=600",
     "--set", "excitation.window=300", "--set", "excitation.reidentify_every=100"],
], ids=["pendulum-balance-id", "mpcx-nonlinear"])
def test_scenarios_do_not_depend_on_the_kernel_cache_nor_on_jobs(tmp_path, args):
    """The same scenario in fresh processes: compiling into an empty cache, loading from it,
    and loading with two workers give the same result.json, bitwise in every number (times
    and provenance aside)."""
    cache = tmp_path / "cache"
    cold = _run_cli(args, cache, tmp_path / "cold")
    assert any((cache / "kernels").glob("*.py"))          # it did compile into the empty cache
    warm = _run_cli(args, cache, tmp_path / "warm")
    two = _run_cli([*args, "--jobs", "2"], cache, tmp_path / "two")
    assert cold == warm
    assert warm == two
