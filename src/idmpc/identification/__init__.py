"""Identification with honest uncertainty, and information matrices."""

from idmpc.identification.data import IOData, load_data
from idmpc.identification.estimate import ConfidenceEllipsoid, Estimate, load_estimate
from idmpc.identification.fit import identify, initial_guess, least_squares, pem
from idmpc.identification.information import (
    InformationBasis,
    arx_information,
    fir_information,
    information_basis,
    information_matrix,
    line_information_basis,
)

__all__ = [
    "ConfidenceEllipsoid",
    "Estimate",
    "IOData",
    "InformationBasis",
    "arx_information",
    "fir_information",
    "identify",
    "information_basis",
    "information_matrix",
    "initial_guess",
    "least_squares",
    "line_information_basis",
    "load_data",
    "load_estimate",
    "pem",
]
