"""Helpers for the interruption tests: a small scenario and a CLI run killed part-way."""

import os
import signal
import subprocess
import sys
import time

SCENARIO = """
name = "{name}"
seed = {seed}
[model]
structure = "fir"
b = [1.0, 0.5]
lambda0 = 0.5
[application]
controller = "mpc"
horizon = 8
reference = {{ kind = "square", period = 20, length = 60 }}
[experiment]
N = 300
[design]
family = "partial_correlation"
order = 2
"""

# the child restores the default SIGINT handler (a background job may inherit SIG_IGN)
_CHILD = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
          "from idmpc.cli import main; sys.exit(main(sys.argv[1:]))")


def run_and_kill(args, log, lines: int, sig) -> int:
    """Run ``idmpc ARGS`` in a subprocess, send ``sig`` once ``log`` has ``lines`` lines;
    return the number of records (lines after the header) the log holds afterwards."""
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 3600     # a hang guard only: the kill waits for the log, not a clock
    while time.time() < deadline:
        if log.exists() and len(log.read_text().splitlines()) >= lines:
            break
        time.sleep(0.02)
    os.kill(proc.pid, getattr(signal, sig) if isinstance(sig, str) else sig)
    proc.wait(timeout=3600)
    return len(log.read_text().splitlines()) - 1
