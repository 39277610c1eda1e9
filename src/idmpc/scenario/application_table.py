"""The [application] table: the controller a design's model is for, and its reference.

``controller`` picks a library class of :data:`CONTROLLERS` and the table's other keys,
except the section's own, are that class's fields: the controller's settings are written
once, in the class, and every one of them is a key of the table.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np

from idmpc.control import MPCSettings, PController
from idmpc.scenario.base import (
    check_fields,
    differs,
    fail,
    reject_unused,
)
from idmpc.scenario.chosen import build_chosen, check_choice, chosen_table

__all__ = ["CONTROLLERS", "ApplicationSpec", "ReferenceSpec"]


@dataclass(frozen=True)
class ReferenceSpec:
    """[application.reference]: the reference signal shared by every evaluation — a square
    wave, a step, or the samples themselves (``reference = [1, 1, -1, …]``, or
    ``kind = "values"`` with ``values``)."""

    kind: str = "square"     # square | step | values
    amplitude: float = 1.0
    period: int = 20         # samples (square: the full period)
    length: int = 100
    values: tuple[float, ...] | None = None   # kind = "values": r_0, r_1, …

    @classmethod
    def from_value(cls, value):
        """A reference written as its samples (an array) is kind "values"."""
        if isinstance(value, list | tuple):
            return {"kind": "values", "values": list(value)}
        return value

    def __post_init__(self):
        w = "application.reference"
        if self.kind not in ("square", "step", "values"):
            fail(f"{w}.kind", f"must be 'square', 'step' or 'values', got {self.kind!r}")
        check_fields(self, w)
        if self.kind == "values":
            if self.values is None:
                fail(f"{w}.values", "is required with kind = 'values' (the reference's samples)")
            for name in ("amplitude", "period", "length"):
                if differs(self, name):
                    fail(f"{w}.{name}", "does not apply to a reference given by its values; remove it")
            if len(self.values) < 2:
                fail(f"{w}.values", f"must have ≥ 2 samples, got {len(self.values)}")
            if not any(v != 0 for v in self.values):
                fail(f"{w}.values", "must not be all zero (a zero reference makes V_app independent of "
                      "tracking)")
            object.__setattr__(self, "length", len(self.values))
            return
        if self.values is not None:
            fail(f"{w}.values", f"applies only to kind = 'values', not {self.kind!r}")
        if self.kind == "step" and differs(self, "period"):
            fail("application.reference.period", "does not apply to kind 'step'; remove it")
        if self.amplitude == 0:
            fail("application.reference.amplitude", "must be ≠ 0 (a zero reference makes V_app "
                  "independent of tracking)")
        if self.length < 2:
            fail("application.reference.length", f"must be ≥ 2, got {self.length}")
        if self.period < 2:
            fail("application.reference.period", f"must be ≥ 2, got {self.period}")
        if self.kind == "square" and self.period > self.length:
            fail("application.reference.period", f"must be ≤ length = {self.length} (one square "
                  f"period must fit in the reference), got {self.period}")

    def signal(self):

        if self.kind == "values":
            return np.asarray(self.values, dtype=float)
        n = np.arange(self.length)
        if self.kind == "step":
            return np.full(self.length, self.amplitude)
        return np.where((n // (self.period // 2)) % 2 == 0, self.amplitude, -self.amplitude)


#: The controllers an [application] table can choose (its ``controller`` key): the library
#: class its other keys build, field for field (so every setting of the class is a key of
#: the table); "hessian" (V''_app given) and "none" run no controller.
CONTROLLERS = {"p": PController, "mpc": MPCSettings}
_CONTROLLER_KINDS = (*CONTROLLERS, "hessian", "none")


def _check_kind(kind, where: str) -> None:
    check_choice(kind, f"{where}.controller", _CONTROLLER_KINDS)


@dataclass(frozen=True)
class ApplicationSpec:
    """[application]: the controller that will use the model, and how V_app measures it.

    The table's ``controller`` picks a class of :data:`CONTROLLERS`; its other keys,
    except this class's own fields, are that class's settings (``horizon``, ``engine``,
    ``max_iter`` … of :class:`~idmpc.control.MPCSettings`; ``gain`` of
    :class:`~idmpc.control.PController`), built into ``settings``.

    Attributes
    ----------
    controller : str
        "p", "mpc", "hessian" (V''_app given) or "none" (no application).
    settings : PController or MPCSettings, optional
        The controller (None for "hessian" and "none").
    semantics : str, optional
        "model" or "controller" (default: "model" for P, "controller" for MPC).
    metric : str
        "mse" or "stationary".
    hessian : tuple of tuple of float, optional
        V''_app, for controller = "hessian".
    reference : ReferenceSpec
        The closed loop's reference.
    """

    controller: str = "mpc"
    settings: PController | MPCSettings | None = None
    semantics: str | None = None
    metric: str = "mse"
    hessian: tuple[tuple[float, ...], ...] | None = None
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)

    def unused_fields(self) -> set[str]:
        """Fields the chosen controller does not read."""
        if self.controller in CONTROLLERS:
            return {"hessian"}
        return {"settings", "semantics", "metric", "reference"} | (
            set() if self.controller == "hessian" else {"hessian"})

    @classmethod
    def from_table(cls, data: dict, where: str) -> ApplicationSpec:
        """The section from its table: this class's keys, and the chosen controller's.

        Parameters
        ----------
        data : dict
            The [application] table.
        where : str
            Its name in error messages ("application").

        Returns
        -------
        ApplicationSpec
        """
        return build_chosen(cls, data, where, registry=CONTROLLERS, selector="controller", slot="settings",
                            kinds=_CONTROLLER_KINDS)

    def to_table(self, used_only: bool = False) -> dict:
        """The [application] table this section parses from (flat: the controller's settings
        beside this class's keys).

        Parameters
        ----------
        used_only : bool
            Only what the chosen controller reads.

        Returns
        -------
        dict
        """
        return chosen_table(self, "settings", used_only)

    def __post_init__(self):
        w = "application"
        _check_kind(self.controller, w)
        chosen = CONTROLLERS.get(self.controller)
        if chosen is not None and self.settings is None:
            object.__setattr__(self, "settings", chosen())
        if self.settings is not None and (chosen is None or not isinstance(self.settings, chosen)):
            fail(f"{w}.settings", f"must be a {chosen.__name__ if chosen else 'None'} for controller "
                 f"{self.controller!r}, got {type(self.settings).__name__}")
        if self.hessian is not None:   # a ragged or non-numeric matrix is named as such
            _check_hessian(self.hessian, f"{w}.hessian")
        check_fields(self, w)
        reject_unused(self, w, f"to controller {self.controller!r}")
        if self.semantics not in (None, "controller", "model"):
            fail(f"{w}.semantics", f"must be 'controller' or 'model', got {self.semantics!r}")
        if self.metric not in ("mse", "stationary"):
            fail(f"{w}.metric", f"must be 'mse' or 'stationary', got {self.metric!r}")
        if self.controller == "hessian" and self.hessian is None:
            fail(f"{w}.hessian", "is required when controller = 'hessian' (the V''_app matrix)")

    def controller_spec(self):
        """The controller the application runs.

        Returns
        -------
        PController or MPCSettings
        """
        return self.settings

    @property
    def resolved_semantics(self) -> str:
        return self.semantics or ("model" if self.controller == "p" else "controller")


def _check_hessian(H, where: str) -> None:
    """A given V''_app: a square, symmetric, finite, positive semidefinite matrix."""

    if not isinstance(H, list | tuple) or not H or not all(isinstance(r, list | tuple) for r in H):
        fail(where, "must be a matrix: an array of rows, e.g. [[2.0, 0.1], [0.1, 1.0]]")
    widths = {len(r) for r in H}
    if len(widths) != 1:
        fail(where, f"is ragged: its rows have {sorted(widths)} entries; every row needs {len(H)}")
    for i, r in enumerate(H):
        for j, v in enumerate(r):
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not np.isfinite(v):
                fail(f"{where}[{i}][{j}]", f"must be a finite number, got {v!r}")
    A = np.array(H, dtype=float)
    if A.shape[0] != A.shape[1]:
        fail(where, f"must be square, got {A.shape[0]}×{A.shape[1]}")
    scale = max(float(np.max(np.abs(A))), 1e-300)
    if np.max(np.abs(A - A.T)) > 1e-9 * scale:
        fail(where, "must be symmetric (a Hessian); give (H + Hᵀ)/2")
    w = np.linalg.eigvalsh(A)
    if w[0] < -1e-9 * scale:
        fail(where, f"must be positive semidefinite (V_app has a minimum at θ₀), its smallest "
              f"eigenvalue is {w[0]:.3g}")
