"""Identification with honest uncertainty, and information matrices."""

from idmpc.identification.estimate import ConfidenceEllipsoid, Estimate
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
    "InformationBasis",
    "arx_information",
    "fir_information",
    "identify",
    "information_basis",
    "information_matrix",
    "initial_guess",
    "least_squares",
    "line_information_basis",
    "pem",
]
