"""Input signals: classical generators, realization of a designed spectrum, estimates."""

from idmpc.signals.estimation import cross_correlation, sample_correlation, welch_spectrum
from idmpc.signals.generators import (
    PRBS_TAPS,
    line_spectrum_of_period,
    multisine,
    prbs,
    random_binary,
    schroeder_phases,
    white_noise,
)
from idmpc.signals.realize import (
    caratheodory_fejer,
    max_entropy_spectrum,
    realize,
    realize_correlations,
    spectral_factor,
)
from idmpc.signals.signal import Signal

__all__ = [
    "PRBS_TAPS",
    "Signal",
    "caratheodory_fejer",
    "cross_correlation",
    "line_spectrum_of_period",
    "max_entropy_spectrum",
    "multisine",
    "prbs",
    "random_binary",
    "realize",
    "realize_correlations",
    "sample_correlation",
    "schroeder_phases",
    "spectral_factor",
    "welch_spectrum",
    "white_noise",
]
