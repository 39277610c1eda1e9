"""The exception hierarchy of idmpc: one error model for the library and the CLI.

Every error a user can trigger is an :class:`IdmpcError`, in one of three categories
that the ``idmpc`` command maps to its exit codes:

* :class:`InputError` (exit 2): invalid input — a scenario field, an argument, a file,
  an output path, a problem too large for the machine. The fix is on the user's side.
* :class:`NumericalError` (exit 3): a numerical failure — an infeasible design, an
  unstable closed loop, a solver that failed, a diverging simulation.
* :class:`Interrupted` (exit 130): SIGINT or SIGTERM; what was finished is kept.

Each error also derives from the builtin it refines (``ValueError``, ``TypeError``,
``RuntimeError``…), so ``except ValueError`` keeps working. Messages are one line:
the argument or dotted field path, what is wrong, and how to fix it.
"""

from __future__ import annotations

__all__ = [
    "EXIT_CODES",
    "DimensionError",
    "DivergenceError",
    "IdentifiabilityError",
    "IdmpcError",
    "InfeasibleDesignError",
    "InputError",
    "InputTypeError",
    "Interrupted",
    "NotFiniteError",
    "NumericalError",
    "OutputPathError",
    "ResourceError",
    "RunLockedError",
    "SofteningWarning",
    "SolverError",
    "StabilityError",
    "UnstableClosedLoopError",
    "UnsupportedError",
    "message_body",
]


class IdmpcError(Exception):
    """Base class of every idmpc error.

    Attributes
    ----------
    exit_code : int
        The ``idmpc`` command's exit code for this error (2 input, 3 numerical, 130
        interrupted).
    field : str or None
        The dotted field path or argument the error is about, when there is one.
    """

    exit_code = 1
    category = "error"

    def __init__(self, message: str = "", *, field: str | None = None):
        super().__init__(message)
        self.field = field


class InputError(IdmpcError, ValueError):
    """Invalid input: a value, an argument, a file or a path (exit code 2)."""

    exit_code = 2
    category = "error"


class InputTypeError(InputError, TypeError):
    """An argument of the wrong type (a string where a number is expected, …)."""


class DimensionError(InputError):
    """An array has the wrong shape or length."""


class NotFiniteError(InputError):
    """An array or a number contains NaN or infinity."""


class UnsupportedError(InputError):
    """A valid request that the chosen engine or method cannot do (the message names one that can)."""


class OutputPathError(InputError):
    """An output path cannot be used (a file where a folder is needed, not writable, outside the root)."""


class RunLockedError(OutputPathError):
    """Another running idmpc process holds the output folder."""


class ResourceError(InputError):
    """The problem needs more memory or work than the machine (or ``--max-memory``) allows."""


class NumericalError(IdmpcError, ArithmeticError):
    """A numerical failure (exit code 3)."""

    exit_code = 3
    category = "numerical failure"


class StabilityError(NumericalError, ValueError):
    """A filter that must be stable is not (e.g. an unstable predictor H⁻¹)."""


class IdentifiabilityError(NumericalError, ValueError):
    """The data do not determine the parameters (singular information matrix)."""


class SolverError(NumericalError, RuntimeError):
    """A numerical solver failed; the message carries its status."""


class InfeasibleDesignError(NumericalError, ValueError):
    """The constraints of a design cannot all hold; the message names the culprits."""


class UnstableClosedLoopError(NumericalError, ValueError):
    """A closed loop that must be stable (the application at θ₀, an experiment's loop) is not."""


class DivergenceError(NumericalError, FloatingPointError):
    """A simulation diverged (a non-finite state, or one beyond its stated divergence bound)."""


class Interrupted(IdmpcError):
    """The run was interrupted (SIGINT or SIGTERM); finished work was kept (exit code 130)."""

    exit_code = 130
    category = "interrupted"


#: Exit codes of the ``idmpc`` command.
EXIT_CODES = {"ok": 0, "input": InputError.exit_code, "numerical": NumericalError.exit_code,
              "interrupted": Interrupted.exit_code}


class SofteningWarning(UserWarning):
    """Hard bounds that admitted no input were softened during a run (the count and the
    worst excess are in the message and in the run's ``softened``)."""


def message_body(exc, field: str | None = None) -> str:
    """An error's message without the field name it starts with, for a caller that names the
    field itself (a scenario's ``mpc.x_upper: …`` from the library's ``x_upper: …``).

    Parameters
    ----------
    exc : Exception
        The error.
    field : str, optional
        The name to strip (default the error's ``field``).

    Returns
    -------
    str
    """
    f, msg = field if field is not None else (getattr(exc, "field", None) or ""), str(exc)
    return msg[len(f):].lstrip(" :") if f and msg.startswith(f) else msg
