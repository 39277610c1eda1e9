"""The DC motor with a flexible shaft (thesis §3.4.1, eq. (3.38)).

States x = [φ₁, φ̇₁, φ₂, φ̇₂] [rad, rad/s], input armature voltage u [V],
output y = φ₂ [rad]. With P₁ = J₁ + J_R f_T², P₂ = f_R f_T² + f₁ + f_S and
P₃ = f_S + f₂ (armature inductance neglected):

    φ̈₁ = [−k_S φ₁ − (P₂ + f_T² k_a k_v / R_a) φ̇₁ + k_S φ₂ + f_S φ̇₂ + (f_T k_a / R_a) u] / P₁
    φ̈₂ = [k_S φ₁ + f_S φ̇₁ − k_S φ₂ − P₃ φ̇₂] / J₂
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError
from idmpc.models.greybox import GreyBoxModel

__all__ = ["DCMotorParameters", "dc_motor", "dc_motor_matrices", "dc_motor_speed_gain"]


@dataclass(frozen=True)
class DCMotorParameters:
    """Physical parameters of the DC motor (SI units; the thesis's values as defaults).

    Attributes
    ----------
    JR : rotor inertia [kg m²]
    fR : rotor viscous friction [N m s]
    fT : gear (transformation) factor [-]
    J1, J2 : inertia of wheel 1 and wheel 2 [kg m²]
    f1, f2 : viscous friction of wheel 1 and wheel 2 [N m s]
    kS : shaft spring constant [N m/rad]
    fS : shaft damping [N m s]
    ka : torque constant [N m/A]
    kv : back-EMF constant [V s/rad]
    Ra : armature resistance [Ω]
    """

    JR: float = 2e-5
    fR: float = 1e-6
    fT: float = 5.0
    J1: float = 2e-3
    J2: float = 2e-3
    f1: float = 1e-4
    f2: float = 1e-4
    kS: float = 0.1
    fS: float = 1e-4
    ka: float = 0.05
    kv: float = 0.05
    Ra: float = 5.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            _checks.positive(getattr(self, f.name), f.name)


def dc_motor_matrices(p) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous (A, B, C, D) of (3.38) for parameters ``p`` (attribute access).

    Written with plain arithmetic so that complex-valued parameters pass through
    (complex-step sensitivities).

    Parameters
    ----------
    p : DCMotorParameters or object
        The physical parameters (attributes of :class:`DCMotorParameters`).

    Returns
    -------
    tuple of ndarray
        A (4, 4), B (4, 1), C (1, 4), D (1, 1) of the continuous model.
    """
    P1 = p.J1 + p.JR * p.fT**2
    P2 = p.fR * p.fT**2 + p.f1 + p.fS
    P3 = p.fS + p.f2
    damp1 = P2 + p.fT**2 * p.ka * p.kv / p.Ra
    zero = 0.0 * P1  # keeps the dtype complex when the parameters are
    A = np.array([
        [zero, 1.0 + zero, zero, zero],
        [-p.kS / P1, -damp1 / P1, p.kS / P1, p.fS / P1],
        [zero, zero, zero, 1.0 + zero],
        [p.kS / p.J2, p.fS / p.J2, -p.kS / p.J2, -P3 / p.J2],
    ])
    B = np.array([[zero], [p.fT * p.ka / (p.Ra * P1)], [zero], [zero]])
    C = np.array([[0.0, 0.0, 1.0, 0.0]])
    D = np.zeros((1, 1))
    return A, B, C, D


class _Params:
    """Attribute view of fixed parameters overridden by the free ones (complex-safe)."""

    def __init__(self, fixed: DCMotorParameters, free: tuple[str, ...], theta):
        self.__dict__.update(dataclasses.asdict(fixed))
        for name, val in zip(free, theta, strict=True):
            self.__dict__[name] = val


def _continuous(theta, *, fixed: DCMotorParameters, free: tuple[str, ...]):
    return dc_motor_matrices(_Params(fixed, free, theta))


def dc_motor(
    *,
    Ts: float = 0.05,
    free: tuple[str, ...] = ("kS", "fS", "J2", "ka"),
    parameters: DCMotorParameters | None = None,
) -> GreyBoxModel:
    """The DC motor as an output-error grey-box model sampled by ZOH.

    Parameters
    ----------
    Ts : float
        Sampling period [s] (default 0.05 s).
    free : tuple of str
        Names of the parameters that form θ (the rest stay at ``parameters``).
    parameters : DCMotorParameters, optional
        Physical values (defaults: the thesis's).

    Returns
    -------
    GreyBoxModel
        θ = the values of ``free``; y = φ₂ [rad], u [V].
    """
    params = parameters if parameters is not None else DCMotorParameters()
    known = {f.name for f in dataclasses.fields(DCMotorParameters)}
    free = tuple(free)
    unknown = [n for n in free if n not in known]
    if unknown:
        raise InputError(f"free: unknown DC motor parameter(s) {unknown}; choose from {sorted(known)}")
    if len(set(free)) != len(free) or not free:
        raise InputError(f"free must name distinct parameters, got {free}")
    theta = np.array([getattr(params, n) for n in free])
    return GreyBoxModel(
        functools.partial(_continuous, fixed=params, free=free), theta, free, Ts,
        structure="dcmotor",
    )


def dc_motor_speed_gain(p: DCMotorParameters | None = None) -> float:
    """Steady-state speed per volt, φ̇₂/u [rad/(V s)], from the equilibrium of (3.38).

    At rest acceleration, k_S(φ₁ − φ₂) = f₂ ω and the wheel-1 balance gives
    ω = (f_T k_a / R_a) u / (f₁ + f₂ + f_R f_T² + f_T² k_a k_v / R_a).

    Parameters
    ----------
    p : DCMotorParameters, optional
        The physical parameters (default: the nominal ones).

    Returns
    -------
    float
        φ̇₂/u [rad/(V s)].
    """
    p = p if p is not None else DCMotorParameters()
    return (p.fT * p.ka / p.Ra) / (p.f1 + p.f2 + p.fR * p.fT**2 + p.fT**2 * p.ka * p.kv / p.Ra)
