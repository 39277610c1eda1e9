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
    :func:`pem`, :class:`Estimate`, :class:`ConfidenceEllipsoid`, :func:`load_estimate`.
Measured data and model validation
    :class:`IOData`, :func:`load_data` (CSV, .npz, .mat, DataFrame), :func:`compare`
    (simulation and k-step fit), :func:`residual_analysis` (whiteness and independence
    tests), :func:`order_selection`, :func:`parse_structures` (``"oe(nb=2, nf=1:3)"``).
Several inputs and outputs (MIMO identification)
    :class:`IOData` with channel lists; :class:`InnovationsModel` (A, B, C, D, K, Λ),
    :class:`CanonicalStateSpace` and :func:`canonical_form` (the identifiable observable
    canonical form), :class:`MIMOGreyBox`, :func:`quadtank_greybox` and
    :func:`quadruple_tank` (the quadruple-tank process); :func:`n4sid` (subspace, order from
    singular values, x₀), :func:`pem_ss` (prediction error, log det Λ, exact gradients,
    cov θ̂) → :class:`SSEstimate`, :func:`arx_mimo` (least squares) → :class:`ARXEstimate`,
    :class:`MISOPolynomial` (output error and Box–Jenkins, one multi-input model per
    output), :func:`identify_miso` and :func:`miso_order_selection` → :class:`MISOSelection`,
    :func:`validate_mimo` (fits and residual tests per output), :func:`estimate_delays` and
    :func:`shift_inputs` (input delays), :func:`frequency_sensitivities` (∂G/∂θ, ∂H/∂θ),
    :func:`multichannel_signal` (excitation for several inputs); :func:`mimo_information_basis`
    and :func:`line_information` (the information of a matrix input spectrum, affine in it);
    :func:`design_mimo_multisine` (the least-power multisine with one PSD matrix per line),
    :func:`design_mimo_ma` and :func:`realize_mimo_ma` (a moving-average matrix spectrum,
    exactly nonnegative, and a signal with it); :func:`sample_information` (the information
    of one given record) and :func:`calibrated_realization` (the draw that meets the
    requirement with the least power, scaled by its own information); :class:`MIMOMPC`
    (offset-free MPC of an innovations model, bounded or not) and :class:`MIMOMPCRule`,
    :class:`DecentralizedPI` (PI loops with SIMC gains from a model) and :class:`PIRule`,
    :func:`simulate_mimo_loop`, :class:`MIMOApplicationCost` (the V_app of a rule's controller);
    :func:`design_mimo_experiment` (a ``kind = "mimo-design"`` scenario end to end) →
    :class:`MIMODesignResult`.
Physical parameters of nonlinear plants (:mod:`idmpc.identification.plant`)
    :class:`PlantModel` (a :class:`Plant` with free parameters θ and measured states or
    outputs), :func:`plant_information` (forward sensitivities), :func:`identify_plant`
    (output-error least squares with exact Jacobians, several starts, bounds, the initial
    state estimated), :func:`validate_plant` (simulation of a validation record from its
    fitted start: RMS error and fit per output) → :class:`PlantValidation`,
    :class:`PlantApplicationCost` (V_app of the plant's own MPC, by compiled closed loops),
    :func:`ad_hessian` (its V''_app by automatic differentiation through the MPC),
    :func:`lqr_feedback` (the stabilizing feedback of a closed-loop experiment),
    :func:`check_equilibrium` (an operating point (x_op, u_op) checked).
Input design for a nonlinear plant (:mod:`idmpc.design.segments`)
    :func:`segment_dictionary` (candidate segments with their information),
    :func:`design_segments` (the least-power mix that meets the requirement when realized),
    :func:`design_plant_experiment` (a ``kind = "plant-design"`` scenario end to end).
MPC with excitation (:mod:`idmpc.control.excitation`, output-error models)
    :class:`ExcitationMPC` (tracking with an information requirement over a sliding window,
    by tangent cuts), :func:`requirement_for`, :func:`run_excitation_loop` (operate,
    re-identify, update).
MPC with excitation for a nonlinear plant (:mod:`idmpc.control.plant_excitation`)
    :class:`PlantExcitationMPC` (the plant's MPC with the window information of its
    re-identification's predictor as a requirement), :func:`window_information`,
    :func:`run_plant_excitation_loop` → :class:`PlantExcitationRun`.
Interop (:mod:`idmpc.models.interop`)
    ``model.to_control()``, ``model.to_scipy()``, :func:`from_control`,
    :func:`from_scipy`; :func:`as_feedback` (a fixed controller for a closed-loop experiment).
Signals (:mod:`idmpc.signals`)
    :func:`white_noise`, :func:`prbs`, :func:`random_binary`, :func:`multisine`,
    :func:`realize`, :func:`realize_correlations`, :func:`sample_correlation`,
    :func:`welch_spectrum`, :class:`Signal`.
Design (:mod:`idmpc.design`, :mod:`idmpc.scenario`)
    :func:`design_input` (the SDP) for an :class:`Experiment`, a family
    (:class:`PartialCorrelation`, :class:`MovingAverage`, :class:`Multisine`) and
    constraints (:class:`ApplicationEllipsoid`, :class:`ApplicationScenarios`,
    :class:`PowerBound`, :class:`SpectrumBound`, :class:`FrequencyVariance`,
    :class:`AmplitudeBound`, :class:`ExcitationFloor`) → :class:`DesignResult`;
    :func:`design_experiment` (a whole scenario: V''_app, SDP, signal, Monte Carlo),
    :func:`load_scenario`, :func:`validate_design`, :func:`least_power_for_alpha`.
Applications (:mod:`idmpc.control`, :mod:`idmpc.sim`, :mod:`idmpc.application`)
    :class:`PController`, :class:`MPCSettings` (→ :class:`LinearMPC`),
    :func:`simulate_closed_loop`, :class:`ApplicationCost` (V_app),
    :class:`HessianSettings` (how V''_app is estimated, by name), :func:`central_difference_hessian`,
    :func:`quadratic_fit_hessian`,
    :func:`ellipsoid_hessian`, :func:`classification_agreement`, :func:`application_check`
    and :func:`check_against_scenario` (is an identified model good enough?).
Nonlinear MPC (:mod:`idmpc.plants`, :mod:`idmpc.nmpc`)
    :class:`Plant`, :func:`get_plant`, :class:`NMPCSettings`, :func:`make_controller`
    (the compiled engine in C where a compiler exists, else numba's, else OSQP), :func:`mpc_problem`
    (→ :class:`MPCProblem`: the one problem every engine reads), :func:`simulate_mpc`
    (and ``KernelMPC.closed_loop``, the same loop compiled), :func:`replay_mpc` (the MPC
    along a record of the rig: the inputs it would have sent), :func:`export_c` (the MPC as
    dependency-free C for a target; the ``"c"`` engine runs the same C), :class:`ExtendedKalmanFilter`
    (output feedback from measured states: ``simulate_mpc(..., estimator=ekf)``) and
    :class:`UnscentedKalmanFilter` (the square-root cubature filter, where linearization
    fails; for stiff plants the EKF's compiled exact-ZOH prediction, or CVODES').
Errors (:mod:`idmpc.errors`)
    :class:`IdmpcError`: :class:`InputError` (exit 2 of the CLI), :class:`NumericalError`
    (exit 3), :class:`Interrupted` (130).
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

# The package imports lazily (PEP 562): `import idmpc` and the `idmpc` command start in a
# fraction of a second, so a bad argument is reported at once, and numpy/scipy/cvxpy/casadi
# load only when a name that needs them is first used.
from idmpc._version import __version__  # noqa: F401  (in __all__ below)

_EXPORTS = {
    'AmplitudeBound': 'idmpc.design',
    'ApplicationEllipsoid': 'idmpc.design',
    'ApplicationScenarios': 'idmpc.design',
    'DesignResult': 'idmpc.design',
    'ExcitationFloor': 'idmpc.design',
    'Experiment': 'idmpc.design',
    'FrequencyVariance': 'idmpc.design',
    'InfeasibleDesignError': 'idmpc.design',
    'MovingAverage': 'idmpc.design',
    'Multisine': 'idmpc.design',
    'PartialCorrelation': 'idmpc.design',
    'PowerBound': 'idmpc.design',
    'SpectrumBound': 'idmpc.design',
    'design_input': 'idmpc.design',
    'design_experiment': 'idmpc.studies.design',
    'load_scenario': 'idmpc.scenario',
    'run_mpc': 'idmpc.studies.mpc',
    'run_mpcx': 'idmpc.studies.mpcx',
    'validate_design': 'idmpc.validation',
    'least_power_for_alpha': 'idmpc.validation.power',
    'NMPCSettings': 'idmpc.nmpc',
    'make_controller': 'idmpc.nmpc',
    'export_c': 'idmpc.nmpc.ctarget.library',
    'MPCProblem': 'idmpc.nmpc',
    'mpc_problem': 'idmpc.nmpc',
    'ExtendedKalmanFilter': 'idmpc.nmpc',
    'UnscentedKalmanFilter': 'idmpc.nmpc.unscented',
    'Plant': 'idmpc.plants',
    'get_plant': 'idmpc.plants',
    'simulate_mpc': 'idmpc.sim.nonlinear',
    'replay_mpc': 'idmpc.sim.replay',
    'MPCReplay': 'idmpc.sim.replay',
    'ApplicationCost': 'idmpc.application',
    'ApplicationCheck': 'idmpc.validation.check',
    'application_check': 'idmpc.validation.check',
    'check_against_scenario': 'idmpc.studies.check',
    'IOData': 'idmpc.identification.data',
    'InnovationsModel': 'idmpc.models.innovations',
    'innovations_from_control': 'idmpc.models.innovations',
    'CanonicalStateSpace': 'idmpc.models.canonical',
    'canonical_form': 'idmpc.models.canonical',
    'MIMOGreyBox': 'idmpc.models.mimo_greybox',
    'quadtank_greybox': 'idmpc.models.quadtank',
    'quadruple_tank': 'idmpc.plants.quadtank',
    'n4sid': 'idmpc.identification.subspace',
    'SubspaceResult': 'idmpc.identification.subspace',
    'pem_ss': 'idmpc.identification.pem_ss',
    'MISOPolynomial': 'idmpc.models.miso',
    'identify_miso': 'idmpc.identification.miso_fit',
    'miso_order_selection': 'idmpc.identification.miso_fit',
    'MISOSelection': 'idmpc.identification.miso_fit',
    'SSEstimate': 'idmpc.identification.pem_ss',
    'arx_mimo': 'idmpc.identification.arx_mimo',
    'ARXEstimate': 'idmpc.identification.arx_mimo',
    'validate_mimo': 'idmpc.identification.validate_mimo',
    'estimate_delays': 'idmpc.identification.delays',
    'shift_inputs': 'idmpc.identification.delays',
    'frequency_sensitivities': 'idmpc.models.innovations',
    'multichannel_signal': 'idmpc.signals.multichannel',
    'mimo_information_basis': 'idmpc.identification.mimo_information',
    'line_information': 'idmpc.identification.mimo_information',
    'MIMOInformationBasis': 'idmpc.identification.mimo_information',
    'design_mimo_multisine': 'idmpc.design.mimo_multisine',
    'MIMOMultisineDesign': 'idmpc.design.mimo_multisine',
    'design_mimo_ma': 'idmpc.design.mimo_ma',
    'realize_mimo_ma': 'idmpc.design.mimo_ma',
    'calibrated_realization': 'idmpc.design.mimo_ma',
    'CalibratedSignal': 'idmpc.design.mimo_ma',
    'sample_information': 'idmpc.identification.mimo_information',
    'design_mimo_experiment': 'idmpc.studies.mimo_design',
    'MIMODesignResult': 'idmpc.studies.mimo_design',
    'MIMOMADesign': 'idmpc.design.mimo_ma',
    'MIMOMPC': 'idmpc.control.mimo_mpc',
    'MIMOMPCRule': 'idmpc.control.mimo_mpc',
    'DecentralizedPI': 'idmpc.control.decentralized_pi',
    'PIRule': 'idmpc.control.decentralized_pi',
    'simulate_mimo_loop': 'idmpc.sim.mimo_loop',
    'MIMOApplicationCost': 'idmpc.application.mimo_cost',
    'MIMOValidation': 'idmpc.identification.validate_mimo',
    'PlantModel': 'idmpc.identification.plant',
    'PlantApplicationCost': 'idmpc.application.plant_cost',
    'ad_hessian': 'idmpc.application.plant_ad',
    'lqr_feedback': 'idmpc.identification.operating_point',
    'check_equilibrium': 'idmpc.identification.operating_point',
    'segment_dictionary': 'idmpc.design.segment_dictionary',
    'design_segments': 'idmpc.design.segments',
    'design_plant_experiment': 'idmpc.studies.plant_design',
    'ExcitationMPC': 'idmpc.control.excitation',
    'requirement_for': 'idmpc.control.excitation',
    'run_excitation_loop': 'idmpc.sim.excitation_loop',
    'PlantExcitationMPC': 'idmpc.control.plant_excitation',
    'window_information': 'idmpc.control.plant_excitation',
    'run_plant_excitation_loop': 'idmpc.sim.plant_excitation_loop',
    'PlantExcitationRun': 'idmpc.sim.plant_excitation_loop',
    'identify_plant': 'idmpc.identification.plant_fit',
    'validate_plant': 'idmpc.identification.plant_fit',
    'PlantValidation': 'idmpc.identification.plant_fit',
    'plant_information': 'idmpc.identification.plant',
    'load_data': 'idmpc.identification.data',
    'load_estimate': 'idmpc.identification.estimate',
    'compare': 'idmpc.identification.validate',
    'residual_analysis': 'idmpc.identification.validate',
    'order_selection': 'idmpc.identification.validate',
    'parse_structures': 'idmpc.models.spec',
    'from_control': 'idmpc.models.interop',
    'from_scipy': 'idmpc.models.interop',
    'as_feedback': 'idmpc.models.feedback',
    'HessianEstimate': 'idmpc.application',
    'HessianSettings': 'idmpc.application',
    'central_difference_hessian': 'idmpc.application',
    'classification_agreement': 'idmpc.application',
    'ellipsoid_hessian': 'idmpc.application',
    'quadratic_fit_hessian': 'idmpc.application',
    'LinearMPC': 'idmpc.control',
    'MPCSettings': 'idmpc.control',
    'PController': 'idmpc.control',
    'DimensionError': 'idmpc.errors',
    'DivergenceError': 'idmpc.errors',
    'EXIT_CODES': 'idmpc.errors',
    'IdentifiabilityError': 'idmpc.errors',
    'IdmpcError': 'idmpc.errors',
    'InputError': 'idmpc.errors',
    'InputTypeError': 'idmpc.errors',
    'Interrupted': 'idmpc.errors',
    'NotFiniteError': 'idmpc.errors',
    'NumericalError': 'idmpc.errors',
    'OutputPathError': 'idmpc.errors',
    'ResourceError': 'idmpc.errors',
    'RunLockedError': 'idmpc.errors',
    'SolverError': 'idmpc.errors',
    'StabilityError': 'idmpc.errors',
    'UnstableClosedLoopError': 'idmpc.errors',
    'UnsupportedError': 'idmpc.errors',
    'ConfidenceEllipsoid': 'idmpc.identification',
    'Estimate': 'idmpc.identification',
    'InformationBasis': 'idmpc.identification',
    'identify': 'idmpc.identification',
    'information_basis': 'idmpc.identification',
    'information_matrix': 'idmpc.identification',
    'least_squares': 'idmpc.identification',
    'line_information_basis': 'idmpc.identification',
    'pem': 'idmpc.identification',
    'DCMotorParameters': 'idmpc.models',
    'GreyBoxModel': 'idmpc.models',
    'PolynomialModel': 'idmpc.models',
    'StateSpaceModel': 'idmpc.models',
    'armax': 'idmpc.models',
    'arx': 'idmpc.models',
    'box_jenkins': 'idmpc.models',
    'dc_motor': 'idmpc.models',
    'fir': 'idmpc.models',
    'output_error': 'idmpc.models',
    'parallel_map': 'idmpc.parallel',
    'Signal': 'idmpc.signals',
    'multisine': 'idmpc.signals',
    'prbs': 'idmpc.signals',
    'random_binary': 'idmpc.signals',
    'realize': 'idmpc.signals',
    'realize_correlations': 'idmpc.signals',
    'sample_correlation': 'idmpc.signals',
    'welch_spectrum': 'idmpc.signals',
    'white_noise': 'idmpc.signals',
    'ClosedLoopResult': 'idmpc.sim',
    'simulate_closed_loop': 'idmpc.sim',
    'AutoregressiveSpectrum': 'idmpc.spectra',
    'LineSpectrum': 'idmpc.spectra',
    'MovingAverageSpectrum': 'idmpc.spectra',
    'white_spectrum': 'idmpc.spectra',
    'get_system': 'idmpc.systems',
    'identification_study': 'idmpc.validation',
}

__all__ = sorted([*_EXPORTS, "__version__"])


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'idmpc' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # resolved once
    return value


def __dir__():
    return __all__
