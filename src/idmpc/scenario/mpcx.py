"""MPC-with-excitation scenarios (``kind = "mpcx"``), run by ``idmpc mpc``.

A scenario names the true output-error system ([model]), the MPC's first, wrong model
([initial]), the application whose accuracy the re-identified model must reach
([application]: a linear MPC tracking a reference, γ, α, the margin κ), the excitation MPC
([mpc]: horizon, window, bounds, re-identification period) and the operation ([operation]:
the set point, the samples, the warm-up). :func:`idmpc.studies.mpcx.run_mpcx` runs

* the loop with excitation and, with the same noise, without it (the excitation's cost);
* a separate experiment instead: the plant taken off its set point for one window and
  driven by the least-amplitude PRBS (around the operating input) whose information meets
  the same requirement — the tracking cost of stopping to identify;
* a Monte Carlo over ``validation.runs`` noise realizations: the fraction of runs whose first
  re-identified model meets V_app(θ̂) ≤ 1/γ, with and without excitation,

and returns result.json's content.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from idmpc.models import output_error
from idmpc.scenario.base import check_fields, check_header, fail, used_dict
from idmpc.scenario.monte_carlo import MPCXValidationSpec

__all__ = ["MPCXScenario"]


@dataclass(frozen=True)
class OEModelSpec:
    """[model] / [initial]: an output-error model b, f (and the noise variance for the truth)."""

    b: tuple[float, ...] = (0.5,)
    f: tuple[float, ...] = (-0.8,)
    nk: int = 1
    lambda0: float = 0.01

    def __post_init__(self):
        check_fields(self, "model")
        if not self.b:
            fail("model.b", "needs at least one coefficient")
        if self.nk < 1:
            fail("model.nk", f"must be ≥ 1 (u(t) cannot act on y(t)), got {self.nk}")
        if self.lambda0 <= 0:
            fail("model.lambda0", f"must be positive, got {self.lambda0}")

    def build(self, where: str = "model"):
        try:
            return output_error(list(self.b), list(self.f), nk=self.nk)
        except ValueError as exc:
            fail(where, str(exc))


@dataclass(frozen=True)
class MPCXApplicationSpec:
    """[application]: the MPC whose accuracy matters, and how much."""

    horizon: int = 10
    input_weight: float = 0.01
    reference_amplitude: float = 1.0
    reference_period: int = 100
    reference_length: int = 200
    gamma: float = 3000.0
    alpha: float = 0.95
    kappa: float = 1.2
    update_requirement: bool = False    # re-evaluate V''_app (and λ̂) at each re-identified model

    def __post_init__(self):
        check_fields(self, "application")
        if not 0 < self.alpha < 1:
            fail("application.alpha", f"must lie in (0, 1), got {self.alpha}")
        for name in ("gamma", "kappa"):
            if getattr(self, name) <= 0:
                fail(f"application.{name}", f"must be positive, got {getattr(self, name)}")
        if self.kappa < 1:
            fail("application.kappa", f"must be ≥ 1 (a margin on the requirement), got {self.kappa}")
        if self.reference_period < 2 or self.reference_length < self.reference_period:
            fail("application.reference_period", "must be ≥ 2 and ≤ reference_length")


@dataclass(frozen=True)
class MPCXControllerSpec:
    """[mpc]: the excitation MPC."""

    horizon: int = 10
    input_weight: float = 0.01
    u_bounds: tuple[float, float] = (-3.0, 3.0)
    window: int = 200
    reidentify_every: int = 50

    def __post_init__(self):
        check_fields(self, "mpc", inf_ok=("u_bounds",))
        if self.horizon < 1:
            fail("mpc.horizon", f"must be ≥ 1, got {self.horizon}")
        if self.window < self.horizon:
            fail("mpc.window", f"must be ≥ mpc.horizon = {self.horizon}, got {self.window}")
        if self.reidentify_every < 1:
            fail("mpc.reidentify_every", f"must be ≥ 1, got {self.reidentify_every}")
        lo, hi = self.u_bounds
        if not lo < 0 < hi:
            fail("mpc.u_bounds", f"must contain 0 strictly, got {list(self.u_bounds)}")


@dataclass(frozen=True)
class OperationSpec:
    """[operation]: the set point and how long the plant runs."""

    reference: float = 1.0
    steps: int = 600
    warmup: int = 150

    def __post_init__(self):
        check_fields(self, "operation")
        if self.warmup < 0:
            fail("operation.warmup", f"must be ≥ 0, got {self.warmup}")


@dataclass(frozen=True)
class MPCXScenario:
    """An MPC-with-excitation scenario (see the module docstring)."""

    name: str = "mpcx"
    description: str = ""
    kind: str = "mpcx"
    seed: int = 0
    model: OEModelSpec = field(default_factory=OEModelSpec)
    initial: OEModelSpec = field(default_factory=lambda: OEModelSpec(b=(0.35,), f=(-0.6,)))
    application: MPCXApplicationSpec = field(default_factory=MPCXApplicationSpec)
    mpc: MPCXControllerSpec = field(default_factory=MPCXControllerSpec)
    operation: OperationSpec = field(default_factory=OperationSpec)
    validation: MPCXValidationSpec = field(default_factory=MPCXValidationSpec)

    def __post_init__(self):
        check_header(self, "mpcx")
        t, i = self.model, self.initial
        if (len(t.b), len(t.f), t.nk) != (len(i.b), len(i.f), i.nk):
            fail("initial", f"must have the true model's orders (nb = {len(t.b)}, nf = {len(t.f)}, "
                  f"nk = {t.nk}): the MPC re-identifies that structure")
        o, m = self.operation, self.mpc
        if o.steps < o.warmup + m.window:
            fail("operation.steps", f"must be ≥ warmup + mpc.window = {o.warmup + m.window} (one window "
                  f"of operating data before the first re-identification), got {o.steps}")

    def to_dict(self, used_only: bool = False) -> dict:
        return used_dict(self) if used_only else dataclasses.asdict(self)
