"""The MPC engines behind one interface, and the one table of them.

An engine turns a plant and its :class:`~idmpc.nmpc.settings.NMPCSettings` (the problem of
:func:`~idmpc.nmpc.problem.mpc_problem`) into a controller with

* ``initial_state(x0, u_prev=None)`` → the controller state (an
  :class:`~idmpc.nmpc.records.SLMPCState`),
* ``step(state, x)`` → ``(u, state, record)`` (record: a
  :class:`~idmpc.nmpc.records.StepRecord`),
* ``settings``, ``problem``, ``engine`` (its name), ``engine_note`` (what it runs, or why
  "auto" passed a preferred engine over; "" if nothing to say), ``load_seconds`` (None, or
  what loading compiled code took) and ``stats`` (counters), and optionally
  ``closed_loop(...)`` (the whole loop in one compiled call).

:data:`ENGINES` lists them by name with what each covers; :func:`make_controller`, the
CLI's ``--engine``, the scenario's ``mpc.engine`` and ``idmpc bench`` read it, so ``"auto"``
is a lookup (the first engine by priority that covers the settings), not code. An engine
added with :func:`register_engine` (from outside the package too) is at once a valid
``--engine``/``mpc.engine`` value.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

from idmpc._jit import numba_available, numba_reason
from idmpc.errors import InputError
from idmpc.nmpc.ctarget.c_engine import CMPC, c_support
from idmpc.nmpc.delay import DelayCompensatedMPC
from idmpc.nmpc.kernel import KernelMPC, KernelUnsupported, kernel_support
from idmpc.nmpc.slmpc import SLMPC

__all__ = ["ENGINES", "Engine", "choose_engine", "engine_names", "make_controller", "register_engine"]


@dataclass(frozen=True)
class Engine:
    """One MPC engine.

    Parameters
    ----------
    name : str
        Its name (``--engine``, ``mpc.engine``).
    build : callable
        ``build(plant, settings)`` → the controller.
    covers : callable
        ``covers(settings)`` → ``""`` when the engine runs these settings on this machine,
        else the reason it cannot (shown to the user when ``"auto"`` passes it over).
    priority : int
        ``"auto"`` tries the engines in increasing priority.
    description : str
        One line for ``--help`` and the documentation.
    """

    name: str
    build: Callable
    covers: Callable[[object], str]
    priority: int = 100
    description: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"Engine.name must be a non-empty string, got {self.name!r}", field="name")
        for field in ("build", "covers"):
            if not callable(getattr(self, field)):
                raise InputError(f"Engine.{field} must be callable, got {getattr(self, field)!r}",
                                 field=field)
        if isinstance(self.priority, bool) or not isinstance(self.priority, int):
            raise InputError(f"Engine.priority must be an integer, got {self.priority!r}", field="priority")

    def why_not(self, settings) -> str:
        """``""`` when the engine covers ``settings``, else the reason (``covers`` checked).

        Parameters
        ----------
        settings : NMPCSettings
            The MPC's settings.

        Returns
        -------
        str
        """
        why = self.covers(settings)
        if not isinstance(why, str):
            raise InputError(f"engine {self.name!r}: covers(settings) must return a string ('' when it "
                             f"covers them), got {type(why).__name__}", field="covers")
        return why


#: The engines by name (``"auto"`` is not one: it picks among them).
ENGINES: dict[str, Engine] = {}


def register_engine(engine: Engine) -> Engine:
    """Add ``engine`` to :data:`ENGINES` (a name already taken is refused).

    Parameters
    ----------
    engine : Engine
        The engine.

    Returns
    -------
    Engine
        The engine registered.
    """
    if not isinstance(engine, Engine):
        raise InputError(f"engine must be an idmpc.nmpc.engines.Engine, got {type(engine).__name__}",
                         field="engine")
    if engine.name == "auto" or engine.name in ENGINES:
        raise InputError(f"engine name {engine.name!r} is taken; choose another", field="engine")
    ENGINES[engine.name] = engine
    return engine


def engine_names(*, auto: bool = True) -> tuple[str, ...]:
    """The valid engine names (``"auto"`` first unless ``auto`` is false).

    Parameters
    ----------
    auto : bool
        Include ``"auto"``.

    Returns
    -------
    tuple of str
    """
    return (("auto",) if auto else ()) + tuple(ENGINES)


def check_engine_name(name: str, field: str = "engine") -> str:
    """``name`` if it names an engine (or ``"auto"``), else an InputError naming ``field``.

    Parameters
    ----------
    name : str
        The name given.
    field : str
        The setting's name in the error message.

    Returns
    -------
    str
    """
    names = engine_names()
    if name not in names:
        raise InputError(f"{field} must be one of {', '.join(repr(n) for n in names)}, got {name!r}",
                         field=field)
    return name


def choose_engine(settings, engine: str = "auto") -> tuple[Engine, str]:
    """The engine that runs ``settings``: ``engine`` itself, or for "auto" the first of
    :data:`ENGINES` by priority that covers them (a lookup: nothing is built).

    Parameters
    ----------
    settings : NMPCSettings
        The MPC's settings.
    engine : str
        An engine's name, or "auto".

    Returns
    -------
    engine : Engine
    note : str
        Why "auto" passed a preferred engine over ("" if it did not).

    Raises
    ------
    KernelUnsupported
        The engine named does not cover the settings, or (for "auto") none does.
    """
    check_engine_name(engine)
    if engine != "auto":
        eng = ENGINES[engine]
        why = eng.why_not(settings)
        if why:
            raise KernelUnsupported(f"engine {engine!r}: {why}; use another engine or 'auto'")
        return eng, ""
    passed = []
    for eng in sorted(ENGINES.values(), key=lambda e: e.priority):
        why = eng.why_not(settings)
        if not why:
            return eng, (passed[0] if passed else "")
        passed.append(why)
    raise KernelUnsupported("no MPC engine covers these settings: " + "; ".join(passed))


def make_controller(plant, settings, engine: str = "auto"):
    """The MPC of ``plant`` under ``settings`` on ``engine`` (a name of :data:`ENGINES` or "auto").

    "auto" takes the first engine by priority that covers the settings (:func:`choose_engine`:
    the compiled engine in C where a C compiler exists, else numba's, else OSQP, with a
    one-line warning when neither compiled engine can run); the controller's ``engine``
    attribute says which one runs and ``engine_note`` what it runs and why a preferred one
    was passed over.

    Parameters
    ----------
    plant : Plant
        The plant.
    settings : NMPCSettings
        The MPC's settings.
    engine : str
        An engine's name, or "auto".

    Returns
    -------
    controller
        CMPC, KernelMPC, SLMPC or a registered engine's controller.
    """
    eng, note = choose_engine(settings, engine)
    if engine == "auto" and eng.name == "osqp" and not numba_available():
        warnings.warn(f"idmpc: compiled MPC engine unavailable ({numba_reason()}); using OSQP",
                      RuntimeWarning, stacklevel=2)
    if any(settings.delay):      # the engines have no delay: compensated by prediction around one
        ctrl = DelayCompensatedMPC(lambda s: eng.build(plant, s), plant, settings)
    else:
        ctrl = eng.build(plant, settings)
    if note:
        ctrl.engine_note = "; ".join(t for t in (ctrl.engine_note, note) if t)
    return ctrl


# "c" first where a C compiler exists: the same arithmetic as "kernel" (equal to 1e-10 over
# closed loops), built in seconds where numba's first compile takes a minute, and as fast or
# faster to run (docs/deploy.md); numba is the compiled engine without a compiler
register_engine(Engine("c", CMPC, c_support, priority=5,
                       description="the compiled engine translated to C (system compiler, ctypes): "
                                   "generated derivatives, Riccati active set or interior point"))
register_engine(Engine("kernel", KernelMPC, kernel_support, priority=10,
                       description="compiled (numba): generated derivatives, Riccati active set or "
                                   "interior point"))
register_engine(Engine("osqp", SLMPC, lambda settings: "", priority=50,
                       description="OSQP on the sparse QP (any settings)"))
