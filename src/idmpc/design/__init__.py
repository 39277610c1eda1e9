"""Application-oriented optimal input design (theory §2–§5)."""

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
from idmpc.design.realization import load_design_spectrum, realize_design, realize_parameters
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
    "load_design_spectrum",
    "realize_design",
    "realize_parameters",
    "shortest_experiment",
    "white_noise_power",
]
