"""Controllers used as applications: P control and linear MPC."""

from idmpc.control.linear_engines import LINEAR_ENGINES, LinearEngine
from idmpc.control.linear_problem import linear_problem
from idmpc.control.mpc import LinearMPC, MPCSettings
from idmpc.control.prediction import PredictionModel, as_statespace, prediction_model
from idmpc.control.proportional import PController
from idmpc.models.feedback import LinearFeedback

__all__ = [
           "LINEAR_ENGINES",
           "LinearEngine",
           "LinearFeedback",
           "LinearMPC",
           "MPCSettings",
           "PController",
           "PredictionModel",
           "as_statespace",
           "linear_problem",
           "prediction_model",
]
