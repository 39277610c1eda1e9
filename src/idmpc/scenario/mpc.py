"""MPC scenarios (TOML, the same machinery as the design scenarios) and ``run_mpc``."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from idmpc.errors import InputError, message_body
from idmpc.nmpc import NMPCSettings
from idmpc.nmpc.engines import engine_names
from idmpc.nmpc.setting_fields import delay_samples
from idmpc.nmpc.settings_table import settings_from_table, settings_table, table_key
from idmpc.scenario.base import (
    as_table,
    build_fields,
    check_fields,
    check_header,
    coerce,
    fail,
    reject_unused,
)
from idmpc.scenario.estimator_table import ESTIMATORS, EstimatorTable
from idmpc.scenario.plant_spec import PlantSpec, build_plant, check_parameters

__all__ = [
    "ControllerScenario",
    "DisturbanceSpec",
    "MPCScenario",
    "MPCTable",
    "SimulationSpec",
    "TaskSpec",
    "build_with_controller",
    "controller_settings",
    "controller_table",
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
class MPCTable:
    """[mpc]: the controller's settings and the engine that runs them.

    The table's keys are :class:`~idmpc.nmpc.NMPCSettings`' own (with the bounds and the
    general rows split into keys, :mod:`idmpc.nmpc.settings_table`) and ``engine``; the
    target and an output reference are the task's.

    Attributes
    ----------
    settings : NMPCSettings
        The controller's settings.
    engine : str
        "auto" or a name of :data:`idmpc.nmpc.ENGINES`.
    """

    settings: NMPCSettings
    engine: str = "auto"

    def __post_init__(self):
        if not isinstance(self.settings, NMPCSettings):
            fail("mpc", f"must be the controller's NMPCSettings, got {type(self.settings).__name__}")
        if self.engine not in engine_names():
            fail("mpc.engine", f"must be one of {', '.join(repr(n) for n in engine_names())}, got "
                 f"{self.engine!r}")

    def to_table(self, used_only: bool = False) -> dict:
        """The [mpc] table that parses back into this section.

        Parameters
        ----------
        used_only : bool
            Unused here: a table holds only the settings that are set.

        Returns
        -------
        dict
        """
        return {**settings_table(self.settings), "engine": self.engine}


def circle_reference(task: TaskSpec):
    """The end effector's reference of ``task.reference = "circle"`` (None otherwise).

    Parameters
    ----------
    task : TaskSpec

    Returns
    -------
    Ref or None
        t [s] ↦ y_ref(t), for a time or an array of times (rows: the compiled engine asks for
        a horizon at once).
    """
    if task.reference != "circle":
        return None
    c, r, w, ph = np.asarray(task.center), task.radius, 2 * math.pi / task.period, task.phase

    def ref(time_s, c=c, r=r, w=w, ph=ph):
        a = w * np.asarray(time_s, float) + ph
        return c + r * np.stack([np.cos(a), np.sin(a)], axis=-1)

    return Ref(ref)


def controller_table(table, plant, task: TaskSpec) -> MPCTable:
    """The [mpc] section of a scenario, for its plant and task.

    Parameters
    ----------
    table : dict
        The [mpc] table.
    plant : Plant
        The controller's plant (the settings' sizes are checked against it).
    task : TaskSpec
        The task (the target, or x0 where none is given, and the output reference).

    Returns
    -------
    MPCTable
        A library error about a setting is a ScenarioError under mpc.<key>.
    """
    if not isinstance(table, dict):
        fail("mpc", f"must be a table, got {type(table).__name__}")
    engine = table.get("engine", "auto")
    if not isinstance(engine, str):
        fail("mpc.engine", f"must be a string, got {type(engine).__name__} {engine!r}")
    target = np.asarray(task.target if task.target else task.x0, float)
    try:
        settings = settings_from_table(table, plant, target=target, output_reference=circle_reference(task),
                                       extra=("engine",))
    except InputError as exc:
        if exc.field == "output_reference":
            fail("mpc.output_weight", "needs task.reference = 'circle' (the outputs' reference)")
        if exc.field == "target" and "target" not in table:     # (the task's, or x0 where it gives none)
            fail("task.target" if task.target else "task.x0", message_body(exc))
        fail(f"mpc.{exc.field}" if exc.field else "mpc", message_body(exc))
    return MPCTable(settings, engine)


def build_with_controller(cls, data: dict, where: str = ""):
    """A scenario with [plant], [task] and [mpc] from its table: [mpc] is built after the
    other two (its sizes are the plant's, its target and reference the task's).

    Parameters
    ----------
    cls : type
        The scenario's dataclass (its fields ``plant``, ``task`` and ``mpc``).
    data : dict
        The scenario's table.
    where : str
        Its dotted name ("" at the top).

    Returns
    -------
    object
        The scenario.
    """
    if not isinstance(data, dict):
        fail(where or "scenario", f"must be a table, got {type(data).__name__}")
    plant = coerce(data.get("plant", {}), PlantSpec, "plant")
    task = coerce(data.get("task", {}), TaskSpec, "task")
    mpc = controller_table(data.get("mpc", {}), build_plant(plant), task)
    return build_fields(cls, {**data, "plant": plant, "task": task, "mpc": mpc}, where)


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
    # the true plant's input delays [samples] (one, or one per input); default the controller's
    # mpc.delay (the rig has the delay its model says)
    input_delay: int | tuple[int, ...] | None = None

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
        if self.input_delay is not None:       # (the library's check of a delay)
            try:
                object.__setattr__(self, "input_delay", delay_samples(self.input_delay))
            except InputError as exc:
                fail(f"{w}.input_delay", message_body(exc, "delay"))


@dataclass(frozen=True)
class DisturbanceSpec:
    """[disturbance]: what acts on the true plant beyond its model (the simulation's loads)."""

    input: tuple[float, ...] | None = None   # a constant disturbance added to each input

    def __post_init__(self):
        check_fields(self, "disturbance")


class ControllerScenario:
    """What every scenario with [plant], [task] and [mpc] shares (MPC runs, plant designs,
    MPC with excitation of a plant): its [mpc] is built after the other two."""

    @classmethod
    def from_table(cls, data: dict, where: str = ""):
        """The scenario from its TOML table (see :func:`build_with_controller`).

        Parameters
        ----------
        data : dict
            The file's tables.
        where : str
            Its dotted name.

        Returns
        -------
        object
            The scenario.
        """
        return build_with_controller(cls, data, where)

    def require_mpc(self) -> None:
        """Refuse a scenario built without its [mpc] section."""
        if not isinstance(getattr(self, "mpc", None), MPCTable):
            fail("mpc", "is required (the controller's settings: Ts, horizon, weights …)")


@dataclass(frozen=True)
class MPCScenario(ControllerScenario):
    name: str = "mpc"
    description: str = ""
    kind: str = "mpc"
    plant: PlantSpec = field(default_factory=PlantSpec)
    task: TaskSpec = field(default_factory=TaskSpec)
    mpc: MPCTable | None = None
    simulation: SimulationSpec = field(default_factory=SimulationSpec)
    estimator: EstimatorTable = field(default_factory=EstimatorTable)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)

    def __post_init__(self):
        check_header(self, "mpc")
        self.require_mpc()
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
        if self.simulation.input_delay is not None and len(self.simulation.input_delay) not in (1, plant.m):
            fail("simulation.input_delay", f"must be one number or {plant.m} (one per input of plant "
                 f"{plant.name}), got {len(self.simulation.input_delay)}")
        if self.disturbance.input is not None and len(self.disturbance.input) != plant.m:
            fail("disturbance.input", f"must have {plant.m} entries (one per input of plant {plant.name}: "
                  f"{', '.join(plant.inputs)}), got {len(self.disturbance.input)}")
        t, c = self.task, self.mpc.settings
        # the task's sizes here; the controller's are checked by the library (NMPCSettings,
        # check_sizes) when [mpc] is built, and reported under mpc.<key>
        for name, value in (("task.x0", t.x0), ("task.target", t.target), ("task.tolerance", t.tolerance)):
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
        if e.kind in ESTIMATORS:
            if sim.measurement_noise is None:
                fail("simulation.measurement_noise", f"is required with estimator.kind = {e.kind!r} (σ per "
                      "measured state)")
            if sim.noise:
                fail("simulation.noise", "is the whole-state measurement noise; with estimator.kind = "
                      f"{e.kind!r} give simulation.measurement_noise instead")
            try:
                self.estimator_for(plant)
            except (TypeError, ValueError) as exc:
                f = getattr(exc, "field", None)
                where = {"measurement_noise": "simulation.measurement_noise", None: "estimator"}.get(
                    f, f"estimator.{f}")
                fail(where, message_body(exc))
        elif sim.measurement_noise is not None:
            fail("simulation.measurement_noise", "needs estimator.kind = 'ekf' or 'ukf' (with the whole "
                  "state measured, use simulation.noise)")

    def true_delay(self) -> tuple[int, ...]:
        """The simulated plant's input delays: simulation.input_delay, else the controller's.

        Returns
        -------
        tuple of int
        """
        given = self.simulation.input_delay
        return tuple(given) if given is not None else tuple(self.mpc.settings.delay)

    def estimator_for(self, plant):
        """The scenario's estimator for ``plant`` (None when the state is measured).

        Parameters
        ----------
        plant : Plant
            The controller's plant.

        Returns
        -------
        ExtendedKalmanFilter, UnscentedKalmanFilter or None
        """
        e = self.estimator
        if e.kind == "none":
            return None
        options = dict(e.options)
        # measured = ["output"]: the plant's output map y = h(x) (the arm's tip), not states
        if isinstance(options["measured"], list | tuple) and tuple(options["measured"]) == ("output",):
            options["measured"] = "output"
        s = self.mpc.settings
        return ESTIMATORS[e.kind](plant, s.Ts, measurement_noise=list(self.simulation.measurement_noise),
                                  substeps=s.substeps, **options)

    def to_dict(self, used_only: bool = False):
        """The scenario as the table it parses from; ``used_only`` drops the task fields its
        reference does not read."""
        return as_table(self, used_only)


def controller_settings(sc, method: str = "slmpc") -> NMPCSettings:
    """The controller's settings of a scenario's [mpc] table for a run's method.

    Parameters
    ----------
    sc : MPCScenario
        The scenario.
    method : str
        ``"slmpc"``, ``"slmpc-lti"`` (the thesis's LTI linearization, whatever the table
        says) or ``"nmpc"``.

    Returns
    -------
    NMPCSettings
    """
    settings = sc.mpc.settings
    if method == "slmpc-lti" and settings.linearization != "lti":
        return dataclasses.replace(settings, linearization="lti")
    return settings


def library_fail(exc, settings=None):
    """A library error about an MPC setting, reported under its scenario key mpc.<key>.

    Parameters
    ----------
    exc : Exception
        The library's error (its ``field`` names the setting).
    settings : NMPCSettings, optional
        The settings (a given terminal matrix is the table's ``P``).

    Raises
    ------
    ScenarioError
        Always.
    """
    f = getattr(exc, "field", None)
    fail(f"mpc.{table_key(f, settings)}" if f else "mpc", message_body(exc))


@dataclass(frozen=True)
class Ref:
    """Picklable wrapper of a reference function."""

    fn: object

    def __call__(self, t):
        return self.fn(t)
