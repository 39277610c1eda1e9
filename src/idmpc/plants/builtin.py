"""Built-in plants (thesis §3.4.2–3.4.3, with the thesis's parameter sets)."""

from __future__ import annotations

import numpy as np

from idmpc.errors import InputError
from idmpc.plants.plant import Plant
from idmpc.plants.quadtank import quadruple_tank

__all__ = ["PLANTS", "cart_pole", "get_plant", "reaction_wheel_pendulum", "two_link_arm"]


def _rwp(x, u, p):
    import casadi as ca

    # θ̈p = −(m g l / J) sin θp − (k / J) u,  θ̈r = (k / Jr) u   (θp = 0 hangs down)
    return [x[1], -(p["m"] * p["g"] * p["l"] / p["J"]) * ca.sin(x[0]) - (p["k"] / p["J"]) * u[0],
            x[3], (p["k"] / p["Jr"]) * u[0]]


def reaction_wheel_pendulum(**overrides) -> Plant:
    """Reaction wheel pendulum, x = [θp, θ̇p, θr, θ̇r], u = motor current [A], |u| ≤ 8 A.

    Parameters
    ----------
    overrides : float
        Parameter values by name, replacing the defaults.

    Returns
    -------
    Plant
    """
    p = {"J": 4.572e-3, "Jr": 2.495e-5, "m": 0.3014, "l": 0.12, "g": 9.81, "k": 27.4e-3}
    p.update(overrides)
    return Plant("reaction_wheel_pendulum", ("theta_p", "omega_p", "theta_r", "omega_r"),
                 ("current",), _rwp, p, ((-8.0,), (8.0,)), x_scale=(np.pi, 10.0, 100.0, 1000.0),
                 state_units=("rad", "rad/s", "rad", "rad/s"), input_units=("A",))


def _arm(x, u, p):
    import casadi as ca

    # M(θ) θ̈ + W(θ, θ̇) θ̇ = τ, point masses at the link ends, horizontal plane (3.44)–(3.45)
    m1, m2, l1, l2 = p["m1"], p["m2"], p["l1"], p["l2"]
    c2, s2 = ca.cos(x[2]), ca.sin(x[2])
    M11 = (m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * c2
    M12 = m2 * l2**2 + m2 * l1 * l2 * c2
    M22 = m2 * l2**2
    h = m2 * l1 * l2 * s2
    # W θ̇ (Coriolis/centrifugal): [−h(2θ̇1θ̇2 + θ̇2²), h θ̇1²]
    w1 = -h * (2 * x[1] * x[3] + x[3] ** 2)
    w2 = h * x[1] ** 2
    r1, r2 = u[0] - w1, u[1] - w2
    det = M11 * M22 - M12 * M12
    a1 = (M22 * r1 - M12 * r2) / det
    a2 = (-M12 * r1 + M11 * r2) / det
    return [x[1], a1, x[3], a2]


def _arm_tip(x, p):
    import casadi as ca

    return [p["l1"] * ca.cos(x[0]) + p["l2"] * ca.cos(x[0] + x[2]),
            p["l1"] * ca.sin(x[0]) + p["l2"] * ca.sin(x[0] + x[2])]


def two_link_arm(**overrides) -> Plant:
    """Two-link arm, x = [θ1, θ̇1, θ2, θ̇2] (θ2 relative), u = torques [N m], |τ| ≤ 1.1.

    Parameters
    ----------
    overrides : float
        Parameter values by name, replacing the defaults.

    Returns
    -------
    Plant
    """
    p = {"m1": 1.0, "m2": 5.0, "l1": 1.0, "l2": 1.0}
    p.update(overrides)
    return Plant("two_link_arm", ("theta1", "omega1", "theta2", "omega2"), ("tau1", "tau2"), _arm, p,
                 ((-1.1, -1.1), (1.1, 1.1)), x_scale=(np.pi, 1.0, np.pi, 1.0), output=_arm_tip,
                 state_units=("rad", "rad/s", "rad", "rad/s"), input_units=("N m", "N m"),
                 outputs=("tip_x", "tip_y"), output_units=("m", "m"))


def _cart_pole(x, u, p):
    import casadi as ca

    mc, mp, l, g = p["mc"], p["mp"], p["l"], p["g"]
    s, c = ca.sin(x[2]), ca.cos(x[2])
    den = mc + mp * s**2
    xdd = (u[0] + mp * s * (l * x[3] ** 2 + g * c)) / den
    thdd = (-u[0] * c - mp * l * x[3] ** 2 * c * s - (mc + mp) * g * s) / (l * den)
    return [x[1], xdd, x[3], thdd]


def cart_pole(**overrides) -> Plant:
    """Cart-pole (the user-plant example of the guide), x = [p, ṗ, θ, θ̇], θ = 0 hanging.

    Parameters
    ----------
    overrides : float
        Parameter values by name, replacing the defaults.

    Returns
    -------
    Plant
    """
    p = {"mc": 1.0, "mp": 0.1, "l": 0.5, "g": 9.81}
    p.update(overrides)
    return Plant("cart_pole", ("position", "velocity", "angle", "rate"), ("force",), _cart_pole, p,
                 ((-10.0,), (10.0,)), x_scale=(1.0, 1.0, np.pi, 5.0),
                 state_units=("m", "m/s", "rad", "rad/s"), input_units=("N",))


def _cstr(x, u, p):
    import casadi as ca

    conc, temp = x[0], x[1]
    rate = p["k0"] * ca.exp(-p["ER"] / temp) * conc          # Arrhenius: stiff near runaway
    return [p["q"] / p["V"] * (p["Caf"] - conc) - rate,
            p["q"] / p["V"] * (p["Tf"] - temp) + p["dH"] * rate + p["UA"] * (u[0] - temp)]


def exothermic_cstr(**overrides) -> Plant:
    """An exothermic continuous stirred-tank reactor (Seborg's first-order A → B),
    x = [C_A mol/L, T K], u = coolant temperature [K] in [250, 350]; time in minutes. Its
    operating point (0.5 mol/L, 350 K) is open-loop unstable: above it the Arrhenius rate
    k0 exp(−E/RT) runs away.

    Parameters
    ----------
    overrides : float
        Parameter values by name, replacing the defaults.

    Returns
    -------
    Plant
    """
    p = {"q": 100.0, "V": 100.0, "Caf": 1.0, "Tf": 350.0, "k0": 7.2e10, "ER": 8750.0, "dH": 5e4 / 239.0,
         "UA": 5e4 / 23900.0}
    p.update(overrides)
    return Plant("exothermic_cstr", ("Ca", "T"), ("Tc",), _cstr, p, ((250.0,), (350.0,)), x_scale=(0.5, 10.0),
                 state_units=("mol/L", "K"), input_units=("K",))


PLANTS = {"reaction_wheel_pendulum": reaction_wheel_pendulum, "two_link_arm": two_link_arm,
          "cart_pole": cart_pole, "quadruple_tank": quadruple_tank, "exothermic_cstr": exothermic_cstr}


def get_plant(name: str, **overrides) -> Plant:
    """A built-in plant by name, with parameter overrides.

    Parameters
    ----------
    name : str
        "reaction_wheel_pendulum", "two_link_arm", "cart_pole", "quadruple_tank" or
        "exothermic_cstr".
    **overrides
        Parameter values that replace the defaults (e.g. ``m=0.3``).

    Returns
    -------
    Plant
        The plant with its (overridden) parameters.

    Examples
    --------
    >>> idmpc.get_plant("reaction_wheel_pendulum", m=0.35).parameters["m"]
    0.35
    """
    if name not in PLANTS:
        import difflib

        near = difflib.get_close_matches(name, PLANTS, n=1)
        how = ("; a plant of your own in a Python file goes in [plant] as file = \"my_plant.py\" (and "
               "name = the Plant or the function returning it in that file)"
               if str(name).endswith(".py") or "/" in str(name) else "")
        raise InputError(f"unknown plant {name!r}" + (f"; did you mean {near[0]!r}?" if near else "")
                         + f" (built-in: {', '.join(PLANTS)})" + how)
    defaults = PLANTS[name]().parameters
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        import difflib

        near = difflib.get_close_matches(unknown[0], defaults, n=1)
        raise InputError(f"plant {name!r} has no parameter {unknown[0]!r}"
                         + (f"; did you mean {near[0]!r}?" if near else "")
                         + f" (its parameters: {', '.join(defaults)})", field=f"parameters.{unknown[0]}")
    return PLANTS[name](**overrides)
