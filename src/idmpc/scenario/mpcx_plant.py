"""MPC with excitation for a nonlinear plant (``kind = "mpcx"`` with a [plant] table).

The scenario names a built-in plant (its parameters are the truth θ₀), its MPC and the task
whose closed loop defines the application exactly as a plant-design scenario does ([plant],
[task], [mpc], [model]: the free parameters, what is measured and its noise), the MPC's first,
wrong θ̂ ([initial]), the accuracy the application needs ([application]: γ, α, the margin κ,
how V''_app is computed), the excitation ([excitation]: the information window, the
re-identification period, the stabilizing feedback of the predictor that re-identifies the
plant in operation), the operation ([operation]: the start, the samples, the warm-up) and the
Monte Carlo ([validation]). :func:`idmpc.studies.mpcx_plant.run_mpcx_plant` runs

* V''_app of the plant's MPC at the first model θ̂₀ (by automatic differentiation through its
  closed loop) and the requirement R = κ γ χ²_α/2 · V''_app in units of the measurements'
  inverse noise variances;
* the loop with excitation and, with the same noise, without it;
* a separate experiment instead: the plant held at its operating point by the feedback and
  driven by the least-amplitude PRBS whose information, in θ̂₀, meets R over one window;
  its tracking cost is that of stopping to identify;
* a Monte Carlo over ``validation.runs`` noise realizations: the fraction of runs whose first
  re-identified model (after one window of operation) meets V_app(θ̂) ≤ 1/γ, and whose
  model meets it at the end, with and without excitation,

and returns result.json's content (the keys of the linear mpcx scenarios).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc.scenario.base import as_table, check_fields, check_header, fail
from idmpc.scenario.monte_carlo import MPCXPlantValidationSpec
from idmpc.scenario.mpc import ControllerScenario, MPCScenario, MPCTable, TaskSpec
from idmpc.scenario.plant_design import PlantModelSpec, build_plant_model, check_plant_model
from idmpc.scenario.plant_spec import PlantSpec, build_plant

__all__ = ["MPCXPlantScenario"]


@dataclass(frozen=True)
class InitialThetaSpec:
    """[initial]: the MPC's first model."""

    theta: tuple[float, ...] = ()      # θ̂₀ in the order of model.free

    def __post_init__(self):
        check_fields(self, "initial")


@dataclass(frozen=True)
class PlantMPCXApplicationSpec:
    """[application]: how accurate the re-identified model must be for the plant's MPC."""

    gamma: float = 1e4
    alpha: float = 0.95
    kappa: float = 1.2
    dof: str = "rank"
    hessian: str = "ad"                 # "ad" (through the closed loop) or "central"
    semantics: str = "controller"
    substeps: int = 20                  # RK4 substeps of the true plant
    update_requirement: bool = False    # V''_app re-evaluated at each re-identified model

    def __post_init__(self):
        check_fields(self, "application")
        if not 0 < self.alpha < 1:
            fail("application.alpha", f"must lie in (0, 1), got {self.alpha}")
        for name in ("gamma", "kappa"):
            if getattr(self, name) <= 0:
                fail(f"application.{name}", f"must be positive, got {getattr(self, name)}")
        if self.kappa < 1:
            fail("application.kappa", f"must be ≥ 1 (a margin on the requirement), got {self.kappa}")
        if self.dof not in ("rank", "full"):
            fail("application.dof", f"must be 'rank' or 'full', got {self.dof!r}")
        if self.hessian not in ("ad", "central"):
            fail("application.hessian", f"must be 'ad' or 'central', got {self.hessian!r}")
        if self.semantics not in ("controller", "model"):
            fail("application.semantics", f"must be 'controller' or 'model', got {self.semantics!r}")
        if self.substeps < 1:
            fail("application.substeps", f"must be ≥ 1, got {self.substeps}")


@dataclass(frozen=True)
class PlantExcitationSpec:
    """[excitation]: the excitation MPC's window and the re-identification."""

    window: int = 500
    reidentify_every: int = 100
    n_starts: int = 2                  # random starts of each re-identification besides θ̂
    catch_up: float = 5.0
    margin: float = 0.05
    accept_rse: float = 0.1            # take θ̂ when every relative std error is ≤ this (0: always)
    x_op: tuple[float, ...] = ()       # the operating point of the predictor's feedback
    feedback: str = "lqr"              # "lqr" (plants unstable at x_op) or "none"
    feedback_state_weight: tuple[float, ...] = ()
    feedback_input_weight: tuple[float, ...] = ()

    def __post_init__(self):
        check_fields(self, "excitation")
        if self.reidentify_every < 1:
            fail("excitation.reidentify_every", f"must be ≥ 1, got {self.reidentify_every}")
        if self.n_starts < 0:
            fail("excitation.n_starts", f"must be ≥ 0, got {self.n_starts}")
        if self.catch_up <= 0:
            fail("excitation.catch_up", f"must be positive, got {self.catch_up}")
        if self.margin < 0:
            fail("excitation.margin", f"must be ≥ 0, got {self.margin}")
        if self.accept_rse < 0:
            fail("excitation.accept_rse", f"must be ≥ 0 (0: take every estimate), got {self.accept_rse}")
        if self.feedback not in ("none", "lqr"):
            fail("excitation.feedback", f"must be 'none' or 'lqr', got {self.feedback!r}")


@dataclass(frozen=True)
class PlantOperationSpec:
    """[operation]: where the plant starts and how long it runs."""

    x0: tuple[float, ...] = ()         # default: the task's target
    steps: int = 1100
    warmup: int = 100

    def __post_init__(self):
        check_fields(self, "operation")
        if self.warmup < 0:
            fail("operation.warmup", f"must be ≥ 0, got {self.warmup}")


@dataclass(frozen=True)
class MPCXPlantScenario(ControllerScenario):
    """An MPC-with-excitation scenario of a nonlinear plant (see the module docstring)."""

    name: str = "mpcx-plant"
    description: str = ""
    kind: str = "mpcx"
    seed: int = 0
    plant: PlantSpec = field(default_factory=PlantSpec)
    task: TaskSpec = field(default_factory=TaskSpec)
    mpc: MPCTable | None = None
    model: PlantModelSpec = field(default_factory=PlantModelSpec)
    initial: InitialThetaSpec = field(default_factory=InitialThetaSpec)
    application: PlantMPCXApplicationSpec = field(default_factory=PlantMPCXApplicationSpec)
    excitation: PlantExcitationSpec = field(default_factory=PlantExcitationSpec)
    operation: PlantOperationSpec = field(default_factory=PlantOperationSpec)
    validation: MPCXPlantValidationSpec = field(default_factory=MPCXPlantValidationSpec)

    def __post_init__(self):
        check_header(self, "mpcx")
        self.require_mpc()
        plant = self.build_plant()
        mo, ex, op = self.model, self.excitation, self.operation
        check_plant_model(plant, mo, ex, "excitation")
        if not mo.noise_std:
            fail("model.noise_std", "is required: the measurements' noise standard deviations [their units] "
                  "set the information's scale and the simulated noise")
        th = self.initial.theta
        if len(th) != len(mo.free):
            fail("initial.theta", f"must have {len(mo.free)} entries (θ̂₀ of {', '.join(mo.free)}), got "
                  f"{len(th)}")
        for name, v in zip(mo.free, th, strict=True):
            if float(plant.parameters[name]) > 0 and not v > 0:
                fail("initial.theta", f"{name} is a positive parameter: θ̂₀ must be > 0, got {v}")
        if op.x0 and len(op.x0) != plant.n:
            fail("operation.x0", f"must have {plant.n} entries (states {', '.join(plant.states)}), got "
                  f"{len(op.x0)}")
        if ex.window <= self.mpc.settings.horizon:
            fail("excitation.window", f"must exceed mpc.horizon = {self.mpc.settings.horizon} (the window "
                 "holds the "
                  f"plan and a past), got {ex.window}")
        if op.steps < op.warmup + ex.window:
            fail("operation.steps", f"must be ≥ warmup + excitation.window = {op.warmup + ex.window} (one "
                  f"window of operating data before the first re-identification), got {op.steps}")

    def build_plant(self):
        return build_plant(self.plant)

    def mpc_scenario(self) -> MPCScenario:
        """The plant's MPC as an MPC scenario (its controller is built the same way)."""
        return MPCScenario(name=self.name, plant=self.plant, task=self.task, mpc=self.mpc)

    def build_model(self):
        """The PlantModel at the truth θ₀, with the predictor's feedback."""
        ex = self.excitation
        Ts = self.mpc.settings.Ts
        return build_plant_model(self.build_plant(), self.model, Ts, x_op=ex.x_op or self._target(),
                                 feedback=ex.feedback, state_weight=ex.feedback_state_weight,
                                 input_weight=ex.feedback_input_weight, where="excitation")

    def _target(self) -> tuple:
        return tuple(self.task.target or self.task.x0)

    def start(self) -> np.ndarray:
        return np.asarray(self.operation.x0 or self.excitation.x_op or self._target(), float)

    def to_dict(self, used_only: bool = False) -> dict:
        return as_table(self, used_only)
