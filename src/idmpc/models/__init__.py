"""Linear model structures y = G(q, θ) u + H(q, θ) e.

Every model offers the same small interface, used by identification and design:
``theta``, ``names``, ``n_params``, ``with_theta``, ``simulate(u, e)``,
``freqresp(omega)``, ``sensitivity(omega)``, ``residuals(y, u)`` and
``residual_jacobian(y, u)``.
"""

from idmpc.models.dcmotor import DCMotorParameters, dc_motor, dc_motor_matrices, dc_motor_speed_gain
from idmpc.models.greybox import GreyBoxModel
from idmpc.models.polynomial import PolynomialModel
from idmpc.models.statespace import StateSpaceModel, zoh
from idmpc.models.structures import armax, arx, box_jenkins, fir, output_error

__all__ = [
    "DCMotorParameters",
    "GreyBoxModel",
    "PolynomialModel",
    "StateSpaceModel",
    "armax",
    "arx",
    "box_jenkins",
    "dc_motor",
    "dc_motor_matrices",
    "dc_motor_speed_gain",
    "fir",
    "output_error",
    "zoh",
]
