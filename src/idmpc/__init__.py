"""idmpc — application-oriented optimal input design and fast MPC of nonlinear systems.

The public API, by pipeline stage:

Models (:mod:`idmpc.models`)
    :func:`fir`, :func:`arx`, :func:`output_error`, :func:`armax`,
    :func:`box_jenkins` (:class:`PolynomialModel`), :class:`StateSpaceModel`,
    :class:`GreyBoxModel`, :func:`dc_motor`.
Spectra (:mod:`idmpc.spectra`)
    :class:`MovingAverageSpectrum`, :class:`AutoregressiveSpectrum`,
    :class:`LineSpectrum`, :func:`white_spectrum`.
Information and identification (:mod:`idmpc.identification`)
    :func:`information_matrix`, :func:`information_basis`,
    :func:`line_information_basis`, :func:`identify`, :func:`least_squares`,
    :func:`pem`, :class:`Estimate`, :class:`ConfidenceEllipsoid`.
Signals (:mod:`idmpc.signals`)
    :func:`white_noise`, :func:`prbs`, :func:`random_binary`, :func:`multisine`,
    :func:`realize`, :func:`realize_correlations`, :func:`sample_correlation`,
    :func:`welch_spectrum`, :class:`Signal`.
Applications (:mod:`idmpc.control`, :mod:`idmpc.sim`, :mod:`idmpc.application`)
    :class:`PController`, :class:`MPCSettings` (→ :class:`LinearMPC`),
    :func:`simulate_closed_loop`, :class:`ApplicationCost` (V_app),
    :func:`central_difference_hessian`, :func:`quadratic_fit_hessian`,
    :func:`ellipsoid_hessian`, :func:`classification_agreement`.
Parallel evaluation
    :func:`parallel_map`.
Validation (:mod:`idmpc.validation`)
    :func:`identification_study`.
Built-in systems (:mod:`idmpc.systems`)
    :func:`get_system`.

Conventions: arrays are time-major, signals have shape (N,); frequencies are in
rad/sample; Φ(ω) = Σ R(k) e^{−ikω} (white noise σ² has Φ = σ²); θ stacks the
parameters in the order of ``model.names``; λ₀ is the innovation variance.
"""

from idmpc._version import __version__
from idmpc.application import (
    ApplicationCost,
    HessianEstimate,
    central_difference_hessian,
    classification_agreement,
    ellipsoid_hessian,
    quadratic_fit_hessian,
)
from idmpc.control import LinearMPC, MPCSettings, PController
from idmpc.errors import (
    DimensionError,
    IdentifiabilityError,
    IdmpcError,
    NotFiniteError,
    SolverError,
    StabilityError,
)
from idmpc.identification import (
    ConfidenceEllipsoid,
    Estimate,
    InformationBasis,
    identify,
    information_basis,
    information_matrix,
    least_squares,
    line_information_basis,
    pem,
)
from idmpc.models import (
    DCMotorParameters,
    GreyBoxModel,
    PolynomialModel,
    StateSpaceModel,
    armax,
    arx,
    box_jenkins,
    dc_motor,
    fir,
    output_error,
)
from idmpc.parallel import parallel_map
from idmpc.signals import (
    Signal,
    multisine,
    prbs,
    random_binary,
    realize,
    realize_correlations,
    sample_correlation,
    welch_spectrum,
    white_noise,
)
from idmpc.sim import ClosedLoopResult, simulate_closed_loop
from idmpc.spectra import (
    AutoregressiveSpectrum,
    LineSpectrum,
    MovingAverageSpectrum,
    white_spectrum,
)
from idmpc.systems import get_system
from idmpc.validation import identification_study

__all__ = [
    "ApplicationCost",
    "AutoregressiveSpectrum",
    "ClosedLoopResult",
    "ConfidenceEllipsoid",
    "DCMotorParameters",
    "DimensionError",
    "Estimate",
    "GreyBoxModel",
    "HessianEstimate",
    "IdentifiabilityError",
    "IdmpcError",
    "InformationBasis",
    "LineSpectrum",
    "LinearMPC",
    "MPCSettings",
    "MovingAverageSpectrum",
    "NotFiniteError",
    "PController",
    "PolynomialModel",
    "Signal",
    "SolverError",
    "StabilityError",
    "StateSpaceModel",
    "__version__",
    "armax",
    "arx",
    "box_jenkins",
    "central_difference_hessian",
    "classification_agreement",
    "dc_motor",
    "ellipsoid_hessian",
    "fir",
    "get_system",
    "identification_study",
    "identify",
    "information_basis",
    "information_matrix",
    "least_squares",
    "line_information_basis",
    "multisine",
    "output_error",
    "parallel_map",
    "pem",
    "prbs",
    "quadratic_fit_hessian",
    "random_binary",
    "realize",
    "realize_correlations",
    "sample_correlation",
    "simulate_closed_loop",
    "welch_spectrum",
    "white_noise",
    "white_spectrum",
]
