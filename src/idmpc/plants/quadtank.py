"""The quadruple-tank process (Johansson, IEEE TCST 2000): two pumps feed four tanks.

Pump i delivers k_i v_i [cm³/s] and splits it by valve ratio γ_i: γ₁ of pump 1 goes to
tank 1 (lower left) and 1 − γ₁ to tank 4 (upper right); γ₂ of pump 2 to tank 2 and 1 − γ₂
to tank 3. Upper tanks drain into the lower ones (3 → 1, 4 → 2). By Bernoulli's law

    dh1/dt = −a1/A1 √(2g h1) + a3/A1 √(2g h3) + γ1 k1/A1 v1
    dh2/dt = −a2/A2 √(2g h2) + a4/A2 √(2g h4) + γ2 k2/A2 v2
    dh3/dt = −a3/A3 √(2g h3) + (1 − γ2) k2/A3 v2
    dh4/dt = −a4/A4 √(2g h4) + (1 − γ1) k1/A4 v1

with the two lower levels measured, y = kc (h1, h2) [V]. With γ₁ + γ₂ > 1 the linearized
plant is minimum phase; with γ₁ + γ₂ < 1 it has a zero in the right half plane (most of
the flow crosses over to the far side first), which limits any controller's bandwidth.
"""

from __future__ import annotations

import numpy as np

from idmpc.errors import InputError
from idmpc.plants.plant import Plant

__all__ = ["GEOMETRY", "OPERATING_POINTS", "quadruple_tank", "quadtank_equilibrium"]

#: Tank cross sections A [cm²], outlet areas a [cm²], the level sensors' gain kc [V/cm]
#: and g [cm/s²] of the laboratory process.
GEOMETRY = {"A1": 28.0, "A2": 32.0, "A3": 28.0, "A4": 32.0,
            "a1": 0.071, "a2": 0.057, "a3": 0.071, "a4": 0.057, "kc": 0.5, "g": 981.0}

#: The published operating points: pump gains k [cm³/(V s)], valve ratios γ, voltages
#: v⁰ [V] and the levels h⁰ [cm] reported there (rounded; the exact equilibrium of the
#: equations is :func:`quadtank_equilibrium`).
OPERATING_POINTS = {
    "minimum-phase": {"k1": 3.33, "k2": 3.35, "gamma1": 0.70, "gamma2": 0.60,
                      "v0": (3.00, 3.00), "h0": (12.4, 12.7, 1.8, 1.4)},
    "non-minimum-phase": {"k1": 3.14, "k2": 3.29, "gamma1": 0.43, "gamma2": 0.34,
                          "v0": (3.15, 3.15), "h0": (12.6, 13.0, 4.8, 4.9)},
}


def _tanks(x, u, p):
    import casadi as ca  # CasADi symbols come in; numeric code never runs this

    g = p["g"]
    flow = [p[f"a{i + 1}"] * ca.sqrt(2 * g * ca.fmax(x[i], 0)) for i in range(4)]
    return [(-flow[0] + flow[2] + p["gamma1"] * p["k1"] * u[0]) / p["A1"],
            (-flow[1] + flow[3] + p["gamma2"] * p["k2"] * u[1]) / p["A2"],
            (-flow[2] + (1 - p["gamma2"]) * p["k2"] * u[1]) / p["A3"],
            (-flow[3] + (1 - p["gamma1"]) * p["k1"] * u[0]) / p["A4"]]


def _levels(x, p):
    return [p["kc"] * x[0], p["kc"] * x[1]]


def _point(point: str) -> dict:
    if point not in OPERATING_POINTS:
        raise InputError(f"unknown operating point {point!r}; use one of {sorted(OPERATING_POINTS)}",
                         field="point")
    return OPERATING_POINTS[point]


def quadruple_tank(point: str = "minimum-phase", **overrides) -> Plant:
    """The nonlinear quadruple tank, x = (h1, h2, h3, h4) [cm], u = pump voltages [V].

    Parameters
    ----------
    point : {"minimum-phase", "non-minimum-phase"}
        Which published pump gains and valve ratios to use.
    **overrides
        Parameter values replacing the defaults (A1 … a4, kc, g, k1, k2, gamma1, gamma2).

    Returns
    -------
    Plant
        Inputs bounded to 0–10 V; ``output`` gives the measured kc·h1, kc·h2 [V].
    """
    op = _point(point)
    p = {**GEOMETRY, **{k: op[k] for k in ("k1", "k2", "gamma1", "gamma2")}}
    p.update(overrides)
    return Plant("quadruple_tank", ("h1", "h2", "h3", "h4"), ("v1", "v2"), _tanks, p,
                 ((0.0, 0.0), (10.0, 10.0)), x_scale=(10.0, 10.0, 5.0, 5.0), output=_levels,
                 state_units=("cm", "cm", "cm", "cm"), input_units=("V", "V"),
                 outputs=("y1", "y2"), output_units=("V", "V"))


def quadtank_equilibrium(parameters: dict, v0) -> np.ndarray:
    """The levels h⁰ [cm] at which constant voltages v⁰ [V] hold the tanks still.

    Parameters
    ----------
    parameters : dict
        A quadruple tank's parameters (``quadruple_tank().parameters``).
    v0 : array_like, shape (2,)
        Pump voltages [V], nonnegative.

    Returns
    -------
    ndarray, shape (4,)
        In closed form: each outflow a_i √(2 g h_i) equals the tank's inflow.
    """
    p = parameters
    v1, v2 = (float(v) for v in v0)
    if v1 < 0 or v2 < 0:
        raise InputError(f"pump voltages must be ≥ 0, got {v0}", field="v0")
    g = p["g"]
    q3 = (1 - p["gamma2"]) * p["k2"] * v2
    q4 = (1 - p["gamma1"]) * p["k1"] * v1
    q1 = p["gamma1"] * p["k1"] * v1 + q3
    q2 = p["gamma2"] * p["k2"] * v2 + q4
    return np.array([(q / p[f"a{i + 1}"]) ** 2 / (2 * g) for i, q in enumerate((q1, q2, q3, q4))])
