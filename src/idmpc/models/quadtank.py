"""The quadruple tank linearized at an operating point, as a grey box in its physical
parameters θ = (γ₁, γ₂, k₁, k₂) (valve ratios and pump gains).

Around levels h⁰, with time constants T_i = (A_i / a_i) √(2 h⁰_i / g) and deviations
x = h − h⁰, u = v − v⁰, y = kc (x₁, x₂):

    ẋ = [[−1/T1, 0, A3/(A1 T3), 0], [0, −1/T2, 0, A4/(A2 T4)], [0, 0, −1/T3, 0],
         [0, 0, 0, −1/T4]] x + [[γ1 k1/A1, 0], [0, γ2 k2/A2], [0, (1−γ2) k2/A3],
         [(1−γ1) k1/A4, 0]] u.

The operating levels are what the rig shows at rest (measured), so they are held fixed
while θ is estimated: γ and k then enter B only, through four products that determine
them (k₁ = γ₁k₁ + (1−γ₁)k₁, γ₁ = γ₁k₁ / k₁, and likewise for pump 2).
"""

from __future__ import annotations

from functools import partial

import numpy as np

from idmpc.errors import InputError
from idmpc.models.mimo_greybox import MIMOGreyBox
from idmpc.plants.quadtank import GEOMETRY, OPERATING_POINTS, quadtank_equilibrium

__all__ = ["QUADTANK_NAMES", "quadtank_greybox", "quadtank_matrices"]

#: The physical parameters of the grey box, in θ's order.
QUADTANK_NAMES = ("gamma1", "gamma2", "k1", "k2")


def quadtank_matrices(theta, h0, geometry=None):
    """Continuous (A, B, C, D) of the linearized tank at levels ``h0`` for θ = (γ₁, γ₂, k₁, k₂).

    Parameters
    ----------
    theta : array_like, shape (4,)
        Valve ratios γ₁, γ₂ and pump gains k₁, k₂ [cm³/(V s)] (complex accepted).
    h0 : array_like, shape (4,)
        Operating levels [cm], positive.
    geometry : dict, optional
        A1 … A4, a1 … a4 [cm²], kc [V/cm], g [cm/s²]; default the laboratory process's.

    Returns
    -------
    tuple of ndarray
        A (4, 4) [1/s], B (4, 2) [cm/(V s)], C (2, 4) [V/cm], D (2, 2).
    """
    p = GEOMETRY if geometry is None else geometry
    g1, g2, k1, k2 = theta
    T = [p[f"A{i + 1}"] / p[f"a{i + 1}"] * np.sqrt(2 * h0[i] / p["g"]) for i in range(4)]
    A = np.array([[-1 / T[0], 0, p["A3"] / (p["A1"] * T[2]), 0],
                  [0, -1 / T[1], 0, p["A4"] / (p["A2"] * T[3])],
                  [0, 0, -1 / T[2], 0],
                  [0, 0, 0, -1 / T[3]]])
    B = np.array([[g1 * k1 / p["A1"], 0 * k1],
                  [0 * k2, g2 * k2 / p["A2"]],
                  [0 * k2, (1 - g2) * k2 / p["A3"]],
                  [(1 - g1) * k1 / p["A4"], 0 * k1]])
    C = np.array([[p["kc"], 0, 0, 0], [0, p["kc"], 0, 0]], dtype=float)
    return A, B, C, np.zeros((2, 2))


def quadtank_greybox(point: str = "minimum-phase", *, Ts: float = 2.0, theta=None, h0=None,
                     noise: bool = False) -> MIMOGreyBox:
    """The linearized quadruple tank as a :class:`MIMOGreyBox` in θ = (γ₁, γ₂, k₁, k₂).

    Parameters
    ----------
    point : {"minimum-phase", "non-minimum-phase"}
        The published operating point (its γ, k and v⁰).
    Ts : float
        Sampling period [s] (the slowest time constant is about a minute).
    theta : array_like, shape (4,), optional
        Parameter values (the published ones by default): the start of an estimate.
    h0 : array_like, shape (4,), optional
        Operating levels [cm]; default the equilibrium of the published point's v⁰.
    noise : bool
        Add a free innovations gain K to θ.

    Returns
    -------
    MIMOGreyBox
    """
    if point not in OPERATING_POINTS:
        raise InputError(f"unknown operating point {point!r}; use one of {sorted(OPERATING_POINTS)}",
                         field="point")
    op = OPERATING_POINTS[point]
    true = np.array([op["gamma1"], op["gamma2"], op["k1"], op["k2"]])
    levels = quadtank_equilibrium({**GEOMETRY, **op}, op["v0"]) if h0 is None else np.asarray(h0, float)
    if levels.shape != (4,) or np.any(levels <= 0):
        raise InputError(f"h0 must be 4 positive levels [cm], got {h0}", field="h0")
    start = true if theta is None else np.asarray(theta, dtype=float)
    if noise:
        start = np.concatenate([start, np.zeros(8)])
    return MIMOGreyBox(partial(quadtank_matrices, h0=tuple(levels)), start, QUADTANK_NAMES, Ts,
                       noise=noise, input_names=("v1", "v2"), output_names=("y1", "y2"))
