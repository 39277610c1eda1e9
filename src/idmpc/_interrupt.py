"""Interrupts as a flag: SIGINT and SIGTERM end a long run at the next safe point.

The ``idmpc`` command installs :func:`handlers` around a command. A signal then only
sets a flag; the loops that can take long (every MPC sample, every Monte Carlo chunk,
every sweep point, every V_app batch) call :func:`check`, which raises
:class:`~idmpc.errors.Interrupted` there, after the work in hand is recorded. Raising
from the handler itself (Python's default KeyboardInterrupt) is not safe here: a CasADi
Function call polls Python's signals itself and swallows a pending KeyboardInterrupt
(measured: 9 of 12 lost in a loop over a CasADi function), and an exception in the
middle of writing a checkpoint line could cut it. A second SIGINT raises
KeyboardInterrupt at once, for a run that never reaches a safe point.

Library users who do not install the handlers keep Python's behaviour; :func:`check`
then costs one dictionary lookup.
"""

from __future__ import annotations

import contextlib
import signal

from idmpc.errors import Interrupted

__all__ = ["check", "deliver", "handlers", "requested"]

# The process's pending signal: signal handlers are process-wide by nature, so this one
# piece of state is too. Only :func:`handlers` sets it, and resets it on exit.
_PENDING: dict = {"signal": None, "active": False}


def requested() -> str | None:
    """The name of a pending interrupt (``"SIGINT"``…), or None."""
    return _PENDING["signal"]


def check(done: str = "") -> None:
    """Raise :class:`Interrupted` if a SIGINT/SIGTERM arrived (``done``: what was finished)."""
    name = _PENDING["signal"]
    if name is not None:
        raise Interrupted(f"interrupted by {name}" + (f" after {done}" if done else ""))


def deliver(name: str = "SIGINT") -> None:
    """A signal that a library caught for itself, passed on: OSQP's C solver holds SIGINT
    while it solves and only returns "interrupted"; without this the Ctrl-C would be lost
    (a run went on to its end in 3 of 20 tries). Outside :func:`handlers` (idmpc used as a
    library) it is Python's own: KeyboardInterrupt."""
    if not _PENDING["active"]:
        raise KeyboardInterrupt
    if _PENDING["signal"] is None:
        _handler(getattr(signal, name), None)


def _handler(signum, frame):
    name = signal.Signals(signum).name
    if _PENDING["signal"] is not None and signum == signal.SIGINT:
        raise KeyboardInterrupt   # a second Ctrl-C: stop now
    _PENDING["signal"] = name
    if signum == signal.SIGINT:   # (Python runs handlers in the main thread: printing is safe)
        import sys

        print(f"\nidmpc: {name}: stopping at the next safe point, keeping what is done "
              "(Ctrl-C again to stop at once)", file=sys.stderr, flush=True)


@contextlib.contextmanager
def handlers():
    """Within the block, SIGINT and SIGTERM set the flag read by :func:`check`."""
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, _handler)
        except (ValueError, OSError):   # not the main thread: keep the defaults
            pass
    _PENDING["signal"], _PENDING["active"] = None, bool(old)
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        _PENDING["signal"], _PENDING["active"] = None, False
