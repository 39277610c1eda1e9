"""MPC scenarios (TOML, the same machinery as the design scenarios) and ``run_mpc``."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from idmpc.nmpc import NMPCSettings
from idmpc.nmpc.discretize import INTEGRATORS
from idmpc.nmpc.engines import engine_names
from idmpc.nmpc.estimate import ExtendedKalmanFilter
from idmpc.nmpc.unscented import UnscentedKalmanFilter
from idmpc.scenario.base import (
    ScenarioError,
    check_fields,
    check_header,
    fail,
    reject_unused,
    used_dict,
)
from idmpc.scenario.plant_spec import PlantSpec, build_plant, check_parameters

__all__ = [
    "DisturbanceSpec",
    "EstimatorSpec",
    "MPCScenario",
    "MPCSpec",
    "SimulationSpec",
    "TaskSpec",
    "nmpc_settings",
]


@dataclass(frozen=True)
class TaskSpec:
    """[task]: start, target, duration, and what counts as reaching the goal."""

    x0: tuple[float, ...] = ()
    target: tuple[float, ...] = ()
    duration: float = 3.0                  # [s]
    hold: float = 1.0                      # the goal must hold over the last `hold` seconds
    tolerance: tuple[float, ...] = ()      # per-state |error| (wrapped) for the goal; inf to ignore
    reference: str = "none"                # "none" or "circle" (end-effector tracking)
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0
    period: float = 1.0                    # [s]
    phase: float = 0.0                     # [rad]
    track_tolerance: float = 0.05          # RMS end-effector error over the last period [m]

    def unused_fields(self) -> set[str]:
        circle = {"center", "radius", "period", "phase", "track_tolerance"}
        return circle if self.reference == "none" else {"tolerance", "hold"}

    def __post_init__(self):
        w = "task"
        if self.reference not in ("none", "circle"):
            fail("task.reference", f"must be 'none' or 'circle', got {self.reference!r}")
        check_fields(self, w, inf_ok=("tolerance",))
        reject_unused(self, w, f"to reference {self.reference!r}")
        if not self.x0:
            fail("task.x0", "is required (the initial state)")
        for name in ("duration", "hold", "period", "track_tolerance"):
            if not getattr(self, name) > 0:
                fail(f"{w}.{name}", f"must be > 0, got {getattr(self, name)}")
        if self.radius < 0:
            fail(f"{w}.radius", f"must be ≥ 0, got {self.radius}")
        for i, v in enumerate(self.tolerance):
            if not v >= 0:
                fail(f"{w}.tolerance[{i}]", f"must be ≥ 0 (inf to ignore the state), got {v}")


@dataclass(frozen=True)
class MPCSpec:
    """[mpc]: the controller (see :class:`idmpc.nmpc.NMPCSettings`)."""

    Ts: float = 0.02
    horizon: int = 40
    state_weight: tuple[float, ...] = ()
    input_weight: tuple[float, ...] = ()
    # the cost's matrices as other MPC tools take them (eᵀQe + uᵀRu; rows of a matrix, or
    # its diagonal), in place of the residual weights; P: a terminal weight of one's own
    Q: tuple[tuple[float, ...], ...] | None = None
    R: tuple[tuple[float, ...], ...] | None = None
    P: tuple[tuple[float, ...], ...] | None = None
    S: tuple[tuple[float, ...], ...] | None = None   # cross weight 2 eᵀ S u: n rows of m
    rate_weight: tuple[float, ...] | None = None
    wrap: tuple[int, ...] = ()
    output_weight: tuple[float, ...] | None = None
    terminal: str = "dare"
    du_bounds: tuple[float, ...] | tuple[tuple[float, ...], ...] | None = None   # |Δu| ≤ d, or (lower, upper)
    x_lower: tuple[float, ...] | None = None     # state bounds (inf where absent), stages 1…T
    x_upper: tuple[float, ...] | None = None
    # general linear constraints c_lower ≤ C x + D u ≤ c_upper (rows), stages 0…T−1
    C: tuple[tuple[float, ...], ...] | None = None
    D: tuple[tuple[float, ...], ...] | None = None
    c_lower: tuple[float, ...] | None = None
    c_upper: tuple[float, ...] | None = None
    terminal_lower: tuple[float, ...] | None = None   # bounds on x_T (inf where absent)
    terminal_upper: tuple[float, ...] | None = None
    output_lower: tuple[float, ...] | None = None     # bounds on the plant's outputs, stages 1…T
    output_upper: tuple[float, ...] | None = None
    state_bound_weight: float = 1e3
    state_bound_penalty: str = "exact"           # "hard", "exact" ρ(s²+s) or "quadratic" ρs²
    discretization: str = "rk4"
    substeps: int = 2
    linearization: str = "trajectory"
    lti_tolerance: float = 0.05          # LTI variant: re-linearize a sample whose plan strays this far
    iterations: int = 1
    eps: float = 1e-5
    trust_region: float = 1.0           # SQP (iterations > 1): the scaled step's ∞-norm bound
    max_iter: int = 4000                # OSQP iterations per QP (tight rate bounds may need more)
    jit: bool = True                    # compile the linearization to C (CasADi JIT)
    osqp: dict | None = None            # further OSQP settings, e.g. {rho = 0.1, scaling = 20}
    engine: str = "auto"                # "auto" (compiled kernel when it can), "kernel" or "osqp"

    def unused_fields(self) -> set[str]:
        pairs = (("Q", "state_weight"), ("R", "input_weight"), ("P", "terminal"))
        return {old for new, old in pairs if getattr(self, new) is not None}

    def __post_init__(self):
        check_fields(self, "mpc", inf_ok=("du_bounds", "x_lower", "x_upper", "c_lower", "c_upper",
                                           "terminal_lower", "terminal_upper", "output_lower", "output_upper",
                                           "lti_tolerance"))
        matrix = [f for f in ("C", "D") if getattr(self, f) is not None]
        sides = [f for f in ("c_lower", "c_upper") if getattr(self, f) is not None]
        if bool(matrix) != bool(sides):
            fail(f"mpc.{(matrix or sides)[0]}", "general constraints c_lower ≤ C x + D u ≤ c_upper need C "
                  "or D (the rows) and c_lower or c_upper (the sides)")
        reject_unused(self, "mpc", "with the matrices Q, R or P given")
        if self.engine not in engine_names():
            fail("mpc.engine", f"must be one of {', '.join(repr(n) for n in engine_names())}, got "
                 f"{self.engine!r}")


@dataclass(frozen=True)
class SimulationSpec:
    """[simulation]: the accurate plant integration and robustness settings."""

    substeps: int = 20
    mismatch: dict = field(default_factory=dict)   # true-plant parameter changes
    noise: float = 0.0              # state measurement noise σ (the whole state measured)
    measurement_noise: tuple[float, ...] | None = None   # σ per measured state, with [estimator]
    process_noise: tuple[float, ...] | None = None   # σ per state per sample added to the true plant
    seed: int = 0
    divergence_bound: float = 1e6   # |x_i| > bound · x_scale_i ends the run (exit 3)

    def __post_init__(self):
        w = "simulation"
        check_fields(self, w)
        check_parameters(self.mismatch, f"{w}.mismatch")
        if self.substeps < 1:
            fail(f"{w}.substeps", f"must be ≥ 1 (RK4 steps per sample), got {self.substeps}")
        if self.noise < 0:
            fail(f"{w}.noise", f"must be ≥ 0 (a standard deviation), got {self.noise}")
        if self.seed < 0:
            fail(f"{w}.seed", f"must be ≥ 0, got {self.seed}")
        if not self.divergence_bound > 0:
            fail(f"{w}.divergence_bound", f"must be > 0, got {self.divergence_bound}")


#: the estimators a scenario can run
FILTERS = ("ekf", "ukf")


@dataclass(frozen=True)
class EstimatorSpec:
    """[estimator]: what the controller measures. "none": the whole state (with
    simulation.noise); "ekf" or "ukf": the states named in ``measured``, with
    simulation.measurement_noise, through an extended Kalman filter or the square-root
    unscented (cubature) filter; either predicts by ``integrator`` "rk4" or, for a stiff
    plant, "cvodes"."""

    kind: str = "none"
    measured: tuple[str, ...] = ()
    integrator: str = "rk4"          # the filter's prediction: "rk4" or "cvodes" (stiff plants)
    process_noise: tuple[float, ...] | None = None   # σ per state per sample (default 1e-3 · x_scale)
    disturbance: str = "none"        # "input": estimate constant input disturbances (offset-free)
    disturbance_noise: tuple[float, ...] | None = None   # their random walk σ per sample

    def __post_init__(self):
        w = "estimator"
        check_fields(self, w)
        if self.disturbance not in ("none", "input"):
            fail(f"{w}.disturbance", f"must be 'none' or 'input' (a constant disturbance on each input, "
                  f"estimated: offset-free tracking), got {self.disturbance!r}")
        if self.disturbance == "input" and self.kind not in FILTERS:
            fail(f"{w}.disturbance", "'input' needs kind = 'ekf' or 'ukf' (the disturbance is estimated "
                  "by the filter)")
        if self.disturbance_noise is not None and self.disturbance != "input":
            fail(f"{w}.disturbance_noise", "applies to disturbance = 'input'")
        if self.kind not in ("none", *FILTERS):
            fail(f"{w}.kind", f"must be 'none' (the state is measured), 'ekf' or 'ukf', got {self.kind!r}")
        if self.kind in FILTERS and not self.measured:
            fail(f"{w}.measured", f"is required with kind = {self.kind!r} (the names of the measured states)")
        if self.integrator not in INTEGRATORS:
            fail(f"{w}.integrator", f"must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}")
        if self.integrator != "rk4" and self.kind not in FILTERS:
            fail(f"{w}.integrator", "applies to kind = 'ekf' or 'ukf' (the filter's prediction)")
        if self.kind == "none" and (self.measured or self.process_noise is not None):
            fail(f"{w}.measured" if self.measured else f"{w}.process_noise",
                  "does not apply with kind = 'none' (the whole state is measured)")


@dataclass(frozen=True)
class DisturbanceSpec:
    """[disturbance]: what acts on the true plant beyond its model (the simulation's loads)."""

    input: tuple[float, ...] | None = None   # a constant disturbance added to each input

    def __post_init__(self):
        check_fields(self, "disturbance")


@dataclass(frozen=True)
class MPCScenario:
    name: str = "mpc"
    description: str = ""
    kind: str = "mpc"
    plant: PlantSpec = field(default_factory=PlantSpec)
    task: TaskSpec = field(default_factory=TaskSpec)
    mpc: MPCSpec = field(default_factory=MPCSpec)
    simulation: SimulationSpec = field(default_factory=SimulationSpec)
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)

    def __post_init__(self):
        check_header(self, "mpc")
        plant = build_plant(self.plant)
        try:
            plant.with_parameters(**self.simulation.mismatch)
        except ValueError as exc:
            fail("simulation.mismatch", str(exc))
        n = plant.n
        pn = self.simulation.process_noise
        if pn is not None and (len(pn) != n or any(v < 0 for v in pn)):
            fail("simulation.process_noise", f"must be {n} standard deviations ≥ 0 (one per state: "
                  f"{', '.join(plant.states)}), got {list(pn)}")
        if self.disturbance.input is not None and len(self.disturbance.input) != plant.m:
            fail("disturbance.input", f"must have {plant.m} entries (one per input of plant {plant.name}: "
                  f"{', '.join(plant.inputs)}), got {len(self.disturbance.input)}")
        t, c = self.task, self.mpc
        # the task's sizes here; the controller's are checked by the library (NMPCSettings,
        # check_sizes) and reported under mpc.<field>
        for name, value in (("task.x0", t.x0), ("task.target", t.target), ("task.tolerance", t.tolerance),
                            ("mpc.x_lower", c.x_lower), ("mpc.x_upper", c.x_upper)):
            if value is not None and value != () and len(value) != n:
                fail(name, f"must have {n} entries (one per state of plant {plant.name}: "
                      f"{', '.join(plant.states)}), got {len(value)}")
        if t.duration < c.Ts:
            fail("task.duration", f"must be ≥ mpc.Ts = {c.Ts} s (at least one sample), got {t.duration}")
        if t.hold < c.Ts and t.reference == "none" and t.tolerance:
            fail("task.hold", f"must be ≥ mpc.Ts = {c.Ts} s, got {t.hold}")
        if t.reference == "circle" and c.output_weight is None:
            fail("mpc.output_weight", "is required with task.reference = 'circle' (what tracks the circle)")
        e, sim = self.estimator, self.simulation
        if e.kind in FILTERS:
            if sim.measurement_noise is None:
                fail("simulation.measurement_noise", f"is required with estimator.kind = {e.kind!r} (σ per "
                      "measured state)")
            if sim.noise:
                fail("simulation.noise", "is the whole-state measurement noise; with estimator.kind = "
                      f"{e.kind!r} give simulation.measurement_noise instead")
            try:
                self.estimator_for(plant)
            except ValueError as exc:
                f = getattr(exc, "field", None)
                where = {"measurement_noise": "simulation.measurement_noise"}.get(f, f"estimator.{f}")
                fail(where, str(exc)[len(f):].lstrip(" :") if f and str(exc).startswith(f) else str(exc))
        elif sim.measurement_noise is not None:
            fail("simulation.measurement_noise", "needs estimator.kind = 'ekf' or 'ukf' (with the whole "
                  "state measured, use simulation.noise)")

    def estimator_for(self, plant):
        """The scenario's estimator for ``plant`` (None when the state is measured)."""
        e = self.estimator
        if e.kind == "none":
            return None
        # measured = ["output"]: the plant's output map y = h(x) (the arm's tip), not states
        meas = "output" if tuple(e.measured) == ("output",) else list(e.measured)
        common = {"process_noise": None if e.process_noise is None else list(e.process_noise),
                  "substeps": self.mpc.substeps, "disturbance": e.disturbance, "integrator": e.integrator,
                  "disturbance_noise": None if e.disturbance_noise is None else list(e.disturbance_noise)}
        if e.kind == "ukf":
            return UnscentedKalmanFilter(plant, self.mpc.Ts, meas, list(self.simulation.measurement_noise),
                                         **common)
        return ExtendedKalmanFilter(plant, self.mpc.Ts, meas, list(self.simulation.measurement_noise),
                                    **common)

    def to_dict(self, used_only: bool = False):
        """The scenario as a dictionary; ``used_only`` drops the task fields its reference
        does not read."""
        return used_dict(self) if used_only else dataclasses.asdict(self)


def library_fail(exc, m=None):
    """A library error about an MPC setting, reported under its scenario field mpc.<field>
    (the terminal weight under mpc.P where the file gave that matrix).

    Parameters
    ----------
    exc : Exception
        The library's error (its ``field`` names the setting).
    m : MPCSpec, optional
        The scenario's [mpc] table.

    Raises
    ------
    ScenarioError
        Always.
    """
    f, msg = getattr(exc, "field", None), str(exc)
    if f == "terminal" and m is not None and m.P is not None:
        f, msg = "P", msg.replace("terminal", "P", 1)
    if m is not None and f in ("constraints", "terminal_bounds", "output_bounds"):   # (the file's own)
        if msg.startswith(f):
            msg = msg[len(f):].lstrip(" :")
        f = {"constraints": "C" if m.C is not None else "D",
             "terminal_bounds": "terminal_lower" if m.terminal_lower is not None else "terminal_upper",
             "output_bounds": "output_lower" if m.output_lower is not None else "output_upper"}[f]
    if not f:
        fail("mpc", msg)
    fail(f"mpc.{f}", msg[len(f):].lstrip(" :") if msg.startswith(f) else msg)


@dataclass(frozen=True)
class Ref:
    """Picklable wrapper of a reference function."""

    fn: object

    def __call__(self, t):
        return self.fn(t)


def general_constraints(m, plant):
    """(C, D, lower, upper) of the [mpc] table's general constraints, or None.

    Parameters
    ----------
    m : MPCSpec
        The [mpc] table.
    plant : Plant
        The plant (the sizes of a missing C or D).

    Returns
    -------
    tuple or None
    """
    if m.C is None and m.D is None:
        return None
    rows = len(m.C if m.C is not None else m.D)
    for name in ("C", "D"):
        mat = getattr(m, name)
        if mat is not None and len({len(r) for r in mat}) > 1:
            fail(f"mpc.{name}", "rows of one length make a matrix")
    C = np.asarray(m.C, float) if m.C is not None else np.zeros((rows, plant.n))
    D = np.asarray(m.D, float) if m.D is not None else np.zeros((rows, plant.m))
    lo = np.asarray(m.c_lower, float) if m.c_lower is not None else np.full(rows, -np.inf)
    hi = np.asarray(m.c_upper, float) if m.c_upper is not None else np.full(rows, np.inf)
    return C, D, lo, hi


def output_bounds(m, plant):
    """(lower, upper) of the plant's outputs from mpc.output_lower/upper (±inf where one
    side is not given), or None.

    Parameters
    ----------
    m : MPCSpec
        The [mpc] table.
    plant : Plant
        The plant.

    Returns
    -------
    tuple of ndarray or None
    """
    if m.output_lower is None and m.output_upper is None:
        return None
    ny = len(m.output_lower if m.output_lower is not None else m.output_upper)
    return (np.asarray(m.output_lower if m.output_lower is not None else [-np.inf] * ny, float),
            np.asarray(m.output_upper if m.output_upper is not None else [np.inf] * ny, float))


def matrix_rows(rows, name: str, *, diagonal: bool = True) -> np.ndarray:
    """A matrix written as rows in a scenario (``diagonal``: a single row is the diagonal).

    Parameters
    ----------
    rows : list of list of float
        The rows.
    name : str
        The field (mpc.<name>) in error messages.
    diagonal : bool
        Whether a single row is the diagonal.

    Returns
    -------
    ndarray
    """
    if diagonal and len(rows) == 1:
        return np.asarray(rows[0], float)
    lengths = {len(r) for r in rows}
    if len(lengths) > 1:
        fail(f"mpc.{name}", f"rows of one length make a matrix, got lengths {sorted(lengths)}"
                             + (" (or one row: the diagonal)" if diagonal else ""))
    return np.asarray(rows, float)


def nmpc_settings(sc: MPCScenario, plant, method: str = "slmpc"):
    """The :class:`~idmpc.nmpc.NMPCSettings` of an MPC scenario's [task] and [mpc] tables.

    Parameters
    ----------
    sc : MPCScenario
        The scenario.
    plant : Plant
        Its plant (the sizes of the bounds).
    method : str
        ``"slmpc"``, ``"slmpc-lti"`` (the LTI linearization) or ``"nmpc"``.

    Returns
    -------
    NMPCSettings
        A library error about a setting is reported as a ScenarioError under mpc.<field>.
    """
    m, t = sc.mpc, sc.task
    ref = None
    if t.reference == "circle":
        c, r, w, ph = np.asarray(t.center), t.radius, 2 * math.pi / t.period, t.phase

        def ref(time_s, c=c, r=r, w=w, ph=ph):
            # a time or an array of times (rows): the compiled engine asks for a horizon at once
            a = w * np.asarray(time_s, float) + ph
            return c + r * np.stack([np.cos(a), np.sin(a)], axis=-1)

    target = np.asarray(t.target if t.target else t.x0, float)
    try:
        settings = NMPCSettings(
            Ts=m.Ts, horizon=m.horizon,
            state_weight=None if m.Q is not None else np.asarray(m.state_weight, float),
            input_weight=None if m.R is not None else np.asarray(m.input_weight, float), target=target,
            Q=None if m.Q is None else matrix_rows(m.Q, "Q"),
            R=None if m.R is None else matrix_rows(m.R, "R"),
            S=None if m.S is None else matrix_rows(m.S, "S", diagonal=False),
            rate_weight=None if m.rate_weight is None else np.asarray(m.rate_weight, float),
            wrap=tuple(m.wrap),
            output_weight=None if m.output_weight is None else np.asarray(m.output_weight),
            output_reference=Ref(ref) if ref else None,
            terminal=m.terminal if m.P is None else matrix_rows(m.P, "P"),
            du_bounds=m.du_bounds,     # (half-widths or a pair: NMPCSettings reads and checks both)
            x_bounds=None if m.x_lower is None and m.x_upper is None else (
                np.asarray(m.x_lower if m.x_lower is not None else [-np.inf] * plant.n, float),
                np.asarray(m.x_upper if m.x_upper is not None else [np.inf] * plant.n, float)),
            state_bound_weight=m.state_bound_weight,
            state_bound_penalty=m.state_bound_penalty,
            constraints=general_constraints(m, plant),
            terminal_bounds=None if m.terminal_lower is None and m.terminal_upper is None else (
                np.asarray(m.terminal_lower if m.terminal_lower is not None else [-np.inf] * plant.n, float),
                np.asarray(m.terminal_upper if m.terminal_upper is not None else [np.inf] * plant.n, float)),
            output_bounds=output_bounds(m, plant),
            discretization=m.discretization, substeps=m.substeps,
            linearization="lti" if method == "slmpc-lti" else m.linearization, lti_tolerance=m.lti_tolerance,
            iterations=m.iterations, eps=m.eps, trust_region=m.trust_region, max_iter=m.max_iter,
            jit=m.jit, **({} if m.osqp is None else {"osqp": {"check_termination": 5, **m.osqp}}))
    except ScenarioError:
        raise
    except (TypeError, ValueError) as exc:
        library_fail(exc, m)
    return settings
