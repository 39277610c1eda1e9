"""Application-oriented optimal input design (THEORY §2–§5)."""

from idmpc.design.api import best_accuracy, design_input, shortest_experiment, white_noise_power
from idmpc.design.constraints import (
    AmplitudeBound,
    ApplicationEllipsoid,
    ApplicationScenarios,
    ExcitationFloor,
    FrequencyVariance,
    PowerBound,
    SpectrumBound,
    chi2_quantile,
)
from idmpc.design.families import MovingAverage, Multisine, PartialCorrelation, affine_maps
from idmpc.design.problem import Experiment, InfeasibleDesignError
from idmpc.design.realization import realize_design
from idmpc.design.result import DesignResult

__all__ = [
    "AmplitudeBound",
    "ApplicationEllipsoid",
    "ApplicationScenarios",
    "DesignResult",
    "ExcitationFloor",
    "Experiment",
    "FrequencyVariance",
    "InfeasibleDesignError",
    "MovingAverage",
    "Multisine",
    "PartialCorrelation",
    "PowerBound",
    "SpectrumBound",
    "affine_maps",
    "best_accuracy",
    "chi2_quantile",
    "design_input",
    "realize_design",
    "shortest_experiment",
    "white_noise_power",
]
