"""The exception hierarchy of idmpc.

Every error a user can trigger is one of these (all derive from builtins, so
``except ValueError`` keeps working). Messages name the argument, what was
expected and what was received, and how to fix it.
"""

from __future__ import annotations

__all__ = [
    "DimensionError",
    "IdentifiabilityError",
    "IdmpcError",
    "NotFiniteError",
    "SolverError",
    "StabilityError",
    "UnstableClosedLoopError",
]


class IdmpcError(Exception):
    """Base class of every idmpc error."""


class DimensionError(IdmpcError, ValueError):
    """An array has the wrong shape or length."""


class NotFiniteError(IdmpcError, ValueError):
    """An array contains NaN or infinity."""


class StabilityError(IdmpcError, ValueError):
    """A filter that must be stable is not (e.g. an unstable predictor H⁻¹)."""


class IdentifiabilityError(IdmpcError, ValueError):
    """The data do not determine the parameters (singular information matrix)."""


class SolverError(IdmpcError, RuntimeError):
    """A numerical solver failed; the message carries its status."""


class UnstableClosedLoopError(IdmpcError, ValueError):
    """A closed loop that must be stable (the application at θ₀) is not."""
