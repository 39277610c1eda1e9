"""Input design for a nonlinear plant whose application is its own MPC (``kind = "plant-design"``).

The scenario names a built-in plant, its MPC and task exactly as an MPC scenario does
([plant], [task], [mpc]), the free physical parameters and what is measured ([model]), the
experiment ([experiment]: N, α, γ, the operating point and the stabilizing feedback of a
closed-loop experiment), the segment dictionary ([design]) and the Monte Carlo ([validation]).
:func:`idmpc.studies.plant_design.design_plant_experiment` runs

V''_app of the plant's MPC (central differences of the compiled closed loop) → the segment
design SDP (:mod:`idmpc.design.segments`) → the realized experiment, checked exactly →
the Monte Carlo (identify θ from each simulated experiment, V_app(θ̂) ≤ 1/γ in ≥ α of runs;
white noise of the same power alongside) → the least PRBS power that meets α by Monte Carlo,

and writes result.json with the keys of the linear designs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc.identification.operating_point import check_equilibrium, lqr_feedback
from idmpc.identification.plant import PlantModel
from idmpc.scenario.base import ScenarioError, as_table, check_fields, check_header, fail
from idmpc.scenario.monte_carlo import PlantValidationSpec
from idmpc.scenario.mpc import ControllerScenario, MPCScenario, MPCTable, TaskSpec
from idmpc.scenario.plant_spec import PlantSpec, build_plant

__all__ = ["PlantDesignScenario", "build_plant_model", "check_plant_model"]


@dataclass(frozen=True)
class PlantModelSpec:
    """[model]: θ and the measurements."""

    free: tuple[str, ...] = ()
    measured: tuple[str, ...] = ("output",)     # state names, or ["output"] for the plant's h(x)
    noise_std: tuple[float, ...] = ()          # σ of each measured quantity [its unit]
    substeps: int = 4                          # RK4 substeps per sample of the predictor

    def __post_init__(self):
        check_fields(self, "model")
        if not self.free:
            fail("model.free", "name the plant parameters to identify (e.g. [\"J\", \"Jr\", \"k\"])")
        if any(s <= 0 for s in self.noise_std):
            fail("model.noise_std", f"must be positive standard deviations, got {list(self.noise_std)}")


@dataclass(frozen=True)
class PlantExperimentSpec:
    """[experiment]: the identification experiment."""

    N: int = 1500
    Ts: float = 0.02
    alpha: float = 0.95
    gamma: float = 100.0
    dof: str = "rank"
    x_op: tuple[float, ...] = ()               # operating point (an equilibrium at u_op)
    u_op: tuple[float, ...] = ()               # operating input (default zeros; the excitation adds to it)
    feedback: str = "none"                     # "none" or "lqr" (a stabilizing state feedback)
    feedback_state_weight: tuple[float, ...] = ()
    feedback_input_weight: tuple[float, ...] = ()

    def __post_init__(self):
        check_fields(self, "experiment")
        if self.N < 2:
            fail("experiment.N", f"must be ≥ 2, got {self.N}")
        if self.Ts <= 0:
            fail("experiment.Ts", f"must be positive [s], got {self.Ts}")
        if not 0 < self.alpha < 1:
            fail("experiment.alpha", f"must lie in (0, 1), got {self.alpha}")
        if self.gamma <= 0:
            fail("experiment.gamma", f"must be positive, got {self.gamma}")
        if self.dof not in ("rank", "full"):
            fail("experiment.dof", f"must be 'rank' or 'full', got {self.dof!r}")
        if self.feedback not in ("none", "lqr"):
            fail("experiment.feedback", f"must be 'none' or 'lqr', got {self.feedback!r}")


@dataclass(frozen=True)
class PlantApplicationSpec:
    """[application]: how V_app compares the loops ([task] and [mpc] define the loop)."""

    semantics: str = "controller"
    substeps: int = 20                         # RK4 substeps of the true plant

    def __post_init__(self):
        check_fields(self, "application")
        if self.semantics not in ("controller", "model"):
            fail("application.semantics", f"must be 'controller' or 'model', got {self.semantics!r}")


@dataclass(frozen=True)
class PlantHessianSpec:
    """[hessian]: V''_app by automatic differentiation through the closed loop ("ad"), or by
    central differences ("central", Richardson-extrapolated: "richardson"). With "ad" the
    central differences are computed too and compared in result.json."""

    method: str = "central"
    level: float = 1.0

    def __post_init__(self):
        check_fields(self, "hessian")
        if self.method not in ("ad", "central", "richardson"):
            fail("hessian.method", f"must be 'ad', 'central' or 'richardson' for a plant, got "
                  f"{self.method!r}")
        if self.level <= 0:
            fail("hessian.level", f"must be positive, got {self.level}")


@dataclass(frozen=True)
class SegmentDesignSpec:
    """[design]: the segment dictionary and the objective."""

    length: int = 250
    tail: int | None = None
    levels: tuple[float, ...] = (0.02, 0.05, 0.1, 0.25, 0.5, 1.0)
    kinds: tuple[str, ...] = ("prbs", "multisine", "chirp", "multilevel")
    holds: tuple[int, ...] = (1, 5, 25)
    bands: tuple[tuple[float, float], ...] = ((0.0, 0.05), (0.05, 0.2), (0.2, 1.0))
    amplitude: tuple[float, ...] | None = None
    objective: str = "input_power"
    power_budget: float | None = None

    def __post_init__(self):
        check_fields(self, "design")
        if self.length < 8:
            fail("design.length", f"must be ≥ 8 samples, got {self.length}")
        if not self.levels or any(not 0 < v <= 1 for v in self.levels):
            fail("design.levels", f"must be fractions of the input bound in (0, 1], got {list(self.levels)}")
        if not self.kinds or any(k not in ("prbs", "multisine", "chirp", "multilevel") for k in self.kinds):
            fail("design.kinds", "must name some of 'prbs', 'multisine', 'chirp', 'multilevel', got "
                  f"{list(self.kinds)}")
        if not self.holds or any(h < 1 for h in self.holds):
            fail("design.holds", f"must be clock periods ≥ 1 [samples], got {list(self.holds)}")
        for b in self.bands:
            if len(b) != 2 or not 0 <= b[0] < b[1] <= 1:
                fail("design.bands", f"each band is [lo, hi] with 0 ≤ lo < hi ≤ 1 (fractions of Nyquist), "
                      f"got {list(b)}")
        if self.objective not in ("input_power", "reference_power", "A", "E", "D"):
            fail("design.objective", f"must be 'input_power', 'reference_power', 'A', 'E' or 'D', got "
                  f"{self.objective!r}")
        if self.objective in ("A", "E", "D") and self.power_budget is None:
            fail("design.power_budget", f"objective {self.objective!r} maximizes information: give a power "
                  "budget")


@dataclass(frozen=True)
class PlantDesignScenario(ControllerScenario):
    """A plant-design scenario (see the module docstring)."""

    name: str = "plant-design"
    description: str = ""
    kind: str = "plant-design"
    seed: int = 0
    plant: PlantSpec = field(default_factory=PlantSpec)
    task: TaskSpec = field(default_factory=TaskSpec)
    mpc: MPCTable | None = None
    model: PlantModelSpec = field(default_factory=PlantModelSpec)
    experiment: PlantExperimentSpec = field(default_factory=PlantExperimentSpec)
    application: PlantApplicationSpec = field(default_factory=PlantApplicationSpec)
    hessian: PlantHessianSpec = field(default_factory=PlantHessianSpec)
    design: SegmentDesignSpec = field(default_factory=SegmentDesignSpec)
    validation: PlantValidationSpec = field(default_factory=PlantValidationSpec)

    def __post_init__(self):
        check_header(self, "plant-design")
        self.require_mpc()
        ex = self.experiment
        check_plant_model(self.build_plant(), self.model, ex, "experiment")
        if abs(self.mpc.settings.Ts - ex.Ts) > 1e-12:
            fail("experiment.Ts", f"must equal mpc.Ts = {self.mpc.settings.Ts} (the MPC's sample time is the "
                  "identified model's), got {ex.Ts}")
        if ex.N <= len(self.model.free):
            fail("experiment.N", f"must exceed the number of parameters ({len(self.model.free)})")
        if self.design.length > ex.N:
            fail("design.length", f"must be ≤ experiment.N = {ex.N}, got {self.design.length}")

    def build_plant(self):
        return build_plant(self.plant)

    def mpc_scenario(self) -> MPCScenario:
        """The application's MPC as an MPC scenario (its controller is built the same way)."""
        return MPCScenario(name=self.name, plant=self.plant, task=self.task, mpc=self.mpc)

    def build_model(self):
        """The PlantModel at θ₀: measured quantities, their σ, the operating point and feedback."""
        ex = self.experiment
        return build_plant_model(self.build_plant(), self.model, ex.Ts, x_op=ex.x_op, feedback=ex.feedback,
                                 state_weight=ex.feedback_state_weight, input_weight=ex.feedback_input_weight,
                                 where="experiment", u_op=ex.u_op)

    def to_dict(self, used_only: bool = False) -> dict:
        return as_table(self, used_only)


def check_plant_model(plant, mo: PlantModelSpec, table, where: str) -> None:
    """[model]'s free parameters against the plant, and the operating point and LQR weights of
    ``table`` (the scenario's [experiment] or [excitation], named ``where``) against its sizes."""
    n, m = plant.n, plant.m
    unknown = [p for p in mo.free if p not in plant.parameters]
    if unknown:
        fail("model.free", f"plant {plant.name!r} has no parameter {unknown[0]!r} (its parameters: "
              f"{', '.join(plant.parameters)})")
    if table.x_op and len(table.x_op) != n:
        fail(f"{where}.x_op", f"must have {n} entries (states {', '.join(plant.states)}), got "
              f"{len(table.x_op)}")
    u_op = getattr(table, "u_op", ())
    if u_op and len(u_op) != m:
        fail(f"{where}.u_op", f"must have {m} entries (inputs {', '.join(plant.inputs)}), got {len(u_op)}")
    if u_op:   # the experiment holds the plant at (x_op, u_op): it must be an equilibrium there
        try:
            check_equilibrium(plant, table.x_op or np.zeros(n), u_op)
        except ValueError as exc:
            fail(f"{where}.x_op", str(exc))
    if table.feedback == "lqr":
        if len(table.feedback_state_weight) != n:
            fail(f"{where}.feedback_state_weight", f"must have {n} entries, got "
                  f"{len(table.feedback_state_weight)}")
        if len(table.feedback_input_weight) != m:
            fail(f"{where}.feedback_input_weight", f"must have {m} entries, got "
                  f"{len(table.feedback_input_weight)}")


def build_plant_model(plant, mo: PlantModelSpec, Ts: float, *, x_op, feedback: str, state_weight,
                      input_weight, where: str, u_op=()):
    """A PlantModel at the plant's θ₀ from a scenario's [model] and the operating point and
    stabilizing feedback of its table ``where`` ("experiment" or "excitation"); a ScenarioError
    names the field."""
    xop = np.asarray(x_op, float) if x_op else np.zeros(plant.n)
    uop = np.asarray(u_op, float) if u_op else np.zeros(plant.m)
    fb = None
    try:
        if feedback == "lqr":
            fb = lqr_feedback(plant, Ts, xop, state_weight=state_weight, input_weight=input_weight, u_op=uop)
        elif u_op:
            check_equilibrium(plant, xop, uop)
        measured = "output" if tuple(mo.measured) == ("output",) else tuple(mo.measured)
        model = PlantModel(plant, tuple(mo.free), Ts, measured=measured,
                           noise_std=tuple(mo.noise_std) or None, x0=tuple(xop), substeps=mo.substeps,
                           feedback=fb, u_op=tuple(uop))
        if mo.noise_std and len(mo.noise_std) != model.n_outputs:
            fail("model.noise_std", f"must have {model.n_outputs} entries (one per measured quantity), "
                  f"got {len(mo.noise_std)}")
    except ScenarioError:
        raise
    except ValueError as exc:
        f = getattr(exc, "field", None)
        text = str(exc)
        if f and text.startswith(f"{f}:"):      # the field is named once, as the scenario's
            text = text[len(f) + 1:].lstrip()
        fail(f"model.{f}" if f in ("free", "measured", "noise_std") else
              f"{where}.{f}" if f in ("x_op", "u_op") else f"{where}.feedback", text)
    return model
