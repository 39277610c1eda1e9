"""Nonlinear plants ẋ = f(x, u; p)."""

from idmpc.plants.builtin import (
    PLANTS,
    cart_pole,
    exothermic_cstr,
    get_plant,
    reaction_wheel_pendulum,
    two_link_arm,
)
from idmpc.plants.plant import Plant
from idmpc.plants.quadtank import quadruple_tank, quadtank_equilibrium

__all__ = ["PLANTS", "Plant", "cart_pole", "exothermic_cstr", "get_plant", "quadruple_tank",
           "quadtank_equilibrium", "reaction_wheel_pendulum", "two_link_arm"]
