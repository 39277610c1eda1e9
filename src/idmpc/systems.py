"""Built-in true systems (the input-design examples).

Each is a model at its θ₀ with its noise variance λ₀, used by examples, the
CLI (``idmpc identify NAME``) and the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc.errors import InputError
from idmpc.models import arx, dc_motor, fir, output_error

__all__ = ["SYSTEMS", "TrueSystem", "get_system"]


@dataclass(frozen=True, eq=False)
class TrueSystem:
    """A true system for experiments: model (θ₀), noise variance λ₀ and a description."""

    name: str
    model: object
    lambda0: float
    description: str


def _dcmotor_oe():
    """OE model of the DC motor's ZOH transfer function (θ = its coefficients)."""
    (num, den), _ = dc_motor().discretize().transfer_functions()
    nk = int(np.argmax(np.abs(num) > 1e-14 * np.max(np.abs(num))))
    b = num[nk:]
    return output_error(b, den[1:], nk=nk)


def _registry() -> dict[str, TrueSystem]:
    return {
        "fir3": TrueSystem("fir3", fir([0.5, 0.3, 0.2]), 0.1,
                           "FIR nb = 3, b = [0.5, 0.3, 0.2] (fir-p-* scenarios)"),
        "fir2": TrueSystem("fir2", fir([1.0, 0.5]), 0.5,
                           "FIR nb = 2, b = [1.0, 0.5] (fir-mpc-* scenarios)"),
        "arx": TrueSystem("arx", arx([-0.7], [1.0, 0.5]), 0.1,
                          "ARX na = 1, nb = 2, a1 = −0.7, b = [1.0, 0.5] (arx-mpc)"),
        "oe": TrueSystem("oe", output_error([1.0, 0.5], [-0.7]), 0.1,
                         "OE nb = 2, nf = 1, b = [1.0, 0.5], f1 = −0.7"),
        "dcmotor": TrueSystem("dcmotor", dc_motor(), 1e-4,
                              "DC motor grey box, θ = (kS, fS, J2, ka), Ts = 0.05 s, y = φ2 [rad]"),
        "dcmotor-oe": TrueSystem("dcmotor-oe", _dcmotor_oe(), 1e-4,
                                 "OE model of the DC motor's ZOH transfer function (Ts = 0.05 s)"),
    }


#: The built-in systems' names (listed without building them: the CLI's help needs them fast).
SYSTEMS = ("fir3", "fir2", "arx", "oe", "dcmotor", "dcmotor-oe")


def get_system(name: str) -> TrueSystem:
    """The built-in system ``name`` (see :data:`SYSTEMS`).

    Parameters
    ----------
    name : str
        The system's name.

    Returns
    -------
    TrueSystem
        The model, λ₀ and the documented input of the built-in system.
    """
    reg = {n: None for n in SYSTEMS}
    if name not in reg:
        import difflib

        near = difflib.get_close_matches(name, reg, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise InputError(f"unknown system {name!r}{hint}; choose from: {', '.join(reg)}", field="system")
    return _registry()[name]
