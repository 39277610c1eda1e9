"""The application: its cost V_app(θ) and estimators of its Hessian."""

from idmpc.application.accuracy import classification_agreement, contour_figure, contour_grid
from idmpc.application.cost import ApplicationCost
from idmpc.application.hessian import (
    HessianEstimate,
    central_difference_hessian,
    choose_steps,
    ellipsoid_hessian,
    quadratic_fit_hessian,
)
from idmpc.application.hessian_settings import HESSIAN_METHODS, HessianSettings

__all__ = [
    "HESSIAN_METHODS",
    "ApplicationCost",
    "HessianEstimate",
    "HessianSettings",
    "central_difference_hessian",
    "choose_steps",
    "classification_agreement",
    "contour_figure",
    "contour_grid",
    "ellipsoid_hessian",
    "quadratic_fit_hessian",
]
