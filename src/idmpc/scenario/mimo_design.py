"""Design scenarios for a plant with several inputs and outputs (``kind = "mimo-design"``).

A linear multivariable structure at θ₀ (the grey-box linearized quadruple tank), the
offset-free MPC that will be built on the identified model as the application, and the
least-power matrix spectrum whose information makes that model good enough with
probability α — run by ``idmpc design NAME`` like the single-input designs::

    kind = "mimo-design"
    [model]        structure = "quadtank", point, Ts, noise_std (per output)
    [application]  controller = "mpc" (horizon, output_weight, move_weight, u_bounds,
                   du_bounds, y_bounds) or "pi" (pairing, closed_loop_time); steps, length
    [experiment]   N, alpha, gamma, dof (shared with the design scenarios)
    [hessian]      method, level (shared)
    [design]       family = "moving_average", order, cross_spectrum, compare_diagonal,
                   channel_power, output_power, objective ("input_power", "A", "D", "E"),
                   power_budget
    [validation]   runs, white, power_runs (shared with the plant designs)
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idmpc.application.hessian_settings import HessianSettings
from idmpc.control.decentralized_pi import PIRule
from idmpc.control.mimo_mpc import MIMOMPCRule
from idmpc.design.mimo_ma import OBJECTIVES
from idmpc.models.canonical import canonical_form
from idmpc.models.innovations import InnovationsModel
from idmpc.models.quadtank import quadtank_greybox
from idmpc.scenario.base import as_table, check_fields, check_header, fail, reject_unused
from idmpc.scenario.chosen import build_chosen, check_choice, chosen_table
from idmpc.scenario.monte_carlo import PlantValidationSpec
from idmpc.scenario.schema import ExperimentSpec

__all__ = ["MIMO_CONTROLLERS", "MIMOApplicationSpec", "MIMODesignScenario", "MIMODesignSpec", "MIMOModelSpec"]

_POINTS = ("minimum-phase", "non-minimum-phase")


def _positive_pair(spec, where: str, name: str, what: str) -> None:
    """An optional field of two positive numbers (one per channel of the two-by-two plant)."""
    v = getattr(spec, name)
    if v is not None and (len(v) != 2 or not all(x > 0 for x in v)):
        fail(f"{where}.{name}", f"must be 2 positive {what}, got {list(v)}")


@dataclass(frozen=True)
class MIMOModelSpec:
    """[model]: the true multivariable system θ₀ and its measurement noise: the grey-box
    quadruple tank, or a model of one's own (``structure = "model"``: the model.json that
    ``idmpc identify`` writes, in its identifiable canonical form, output error)."""

    structure: str = "quadtank"
    point: str = "minimum-phase"      # the published operating point of the quadruple tank
    Ts: float = 2.0                   # [s]
    noise_std: tuple[float, ...] = (0.02, 0.02)   # σ of each output's white noise [output units]
    file: str | None = None           # structure = "model": the model.json (relative to the scenario)

    def unused_fields(self) -> set[str]:
        return {"point", "Ts"} if self.structure == "model" else {"file"}

    def __post_init__(self):
        w = "model"
        check_fields(self, w)
        if self.structure not in ("quadtank", "model"):
            fail(f"{w}.structure", f"must be 'quadtank' (the grey-box quadruple tank, θ = γ1, γ2, k1, k2) "
                 f"or 'model' (a model.json of your own), got {self.structure!r}")
        reject_unused(self, w, f"to structure {self.structure!r}")
        if self.structure == "model" and not self.file:
            fail(f"{w}.file", "is required with structure = 'model' (the model.json idmpc identify wrote)")
        if self.point not in _POINTS:
            fail(f"{w}.point", f"must be one of {', '.join(map(repr, _POINTS))}, got {self.point!r}")
        if not self.Ts > 0:
            fail(f"{w}.Ts", f"must be > 0 [s], got {self.Ts}")
        if len(self.noise_std) != 2 or not all(s > 0 for s in self.noise_std):
            fail(f"{w}.noise_std", f"must be 2 positive standard deviations (one per output), got "
                 f"{list(self.noise_std)}")
        if self.structure == "model":
            self.build()                  # the file read and checked now, its errors named here

    def build(self):
        """The structure at θ₀, carrying its noise covariance Λ = diag(σ²)."""
        Lam = np.diag(np.square(self.noise_std))
        if self.structure == "quadtank":
            return dataclasses.replace(quadtank_greybox(self.point, Ts=self.Ts), noise_covariance=Lam)
        try:
            model = InnovationsModel.from_dict(json.loads(Path(self.file).read_text()), where=self.file)
        except OSError as exc:
            fail("model.file", f"cannot read {self.file}: {exc.strerror}")
        except (ValueError, KeyError, TypeError) as exc:
            fail("model.file", f"{self.file} is not a model.json of idmpc identify: {exc}")
        if (model.nu, model.ny) != (2, 2):
            fail("model.file", f"the multivariable design takes 2 inputs and 2 outputs, {self.file} has "
                 f"{model.nu} and {model.ny}")
        try:
            structure, _ = canonical_form(model.with_noise(None, None), noise=False)
        except ValueError as exc:
            fail("model.file", f"{self.file}: {exc}")
        return dataclasses.replace(structure, noise_covariance=Lam)


#: The controllers a multivariable [application] table can choose: the library rule its other
#: keys build, field for field.
MIMO_CONTROLLERS = {"mpc": MIMOMPCRule, "pi": PIRule}


@dataclass(frozen=True)
class MIMOApplicationSpec:
    """[application]: the controller that will use the identified model, and the set-point
    run that defines V_app.

    ``controller`` picks a rule of :data:`MIMO_CONTROLLERS`; the table's other keys but
    ``steps`` and ``length`` are that rule's fields (``horizon``, ``output_weight``,
    ``move_weight``, ``u_bounds``, ``du_bounds``, ``y_bounds`` of
    :class:`~idmpc.control.mimo_mpc.MIMOMPCRule`; ``pairing``, ``closed_loop_time`` of
    :class:`~idmpc.control.decentralized_pi.PIRule`), checked by the rule.

    Attributes
    ----------
    controller : str
        "mpc" (offset-free MPC on the identified model) or "pi" (decentralized PI loops
        tuned from it).
    rule : MIMOMPCRule or PIRule
        How the controller is built from a model.
    steps : tuple of tuple of float
        Set-point changes: rows (sample, r_1, …, r_ny), each holding from that sample on.
    length : int
        Samples of the closed-loop run.
    """

    controller: str = "mpc"
    rule: MIMOMPCRule | PIRule | None = None
    steps: tuple[tuple[float, ...], ...] = ((20.0, 0.5, 0.0), (150.0, 0.5, -0.3))
    length: int = 300

    @classmethod
    def from_table(cls, data: dict, where: str) -> MIMOApplicationSpec:
        """The section from its table: its own keys, and the chosen rule's.

        Parameters
        ----------
        data : dict
            The [application] table.
        where : str
            Its name ("application").

        Returns
        -------
        MIMOApplicationSpec
        """
        return build_chosen(cls, data, where, registry=MIMO_CONTROLLERS, selector="controller", slot="rule")

    def to_table(self, used_only: bool = False) -> dict:
        """The flat [application] table this section parses from.

        Parameters
        ----------
        used_only : bool
            Unused (every key applies).

        Returns
        -------
        dict
        """
        return chosen_table(self, "rule", used_only)

    def __post_init__(self):
        w = "application"
        check_choice(self.controller, f"{w}.controller", tuple(MIMO_CONTROLLERS))
        chosen = MIMO_CONTROLLERS[self.controller]
        if self.rule is None:
            object.__setattr__(self, "rule", chosen())
        if not isinstance(self.rule, chosen):
            fail(f"{w}.rule", f"must be a {chosen.__name__} for controller {self.controller!r}, got "
                 f"{type(self.rule).__name__}")
        check_fields(self, w)
        if self.length < 2:
            fail(f"{w}.length", f"must be ≥ 2 samples, got {self.length}")
        if not self.steps:
            fail(f"{w}.steps", "needs at least one set-point change (a zero reference makes V_app "
                 "independent of tracking)")
        last = -1.0
        for i, row in enumerate(self.steps):
            if len(row) != 3:
                fail(f"{w}.steps[{i}]", f"must be (sample, r1, r2), got {list(row)}")
            if row[0] != int(row[0]) or not last < row[0] < self.length:
                fail(f"{w}.steps[{i}][0]", f"must be an integer sample in ({int(last)}, {self.length}) "
                     f"(increasing, inside the run), got {row[0]}")
            last = row[0]
        if all(v == 0 for row in self.steps for v in row[1:]):
            fail(f"{w}.steps", "are all zero: a zero reference makes V_app independent of tracking")
        # the two-by-two plant: one value per channel where the rule gives several
        r = self.rule
        for name in ("output_weight", "move_weight", "du_bounds", "u_bounds", "y_bounds", "pairing",
                     "closed_loop_time"):
            v = getattr(r, name, None)
            if isinstance(v, tuple) and len(v) != 2:
                fail(f"{w}.{name}", f"must have 2 entries (one per channel of the two-by-two plant), got "
                     f"{len(v)}")

    def reference(self) -> np.ndarray:
        """r(t), shape (length + horizon, 2): the set points, held past the run's end."""
        r = np.zeros((self.length + self.rule.horizon, 2))
        for row in self.steps:
            r[int(row[0]):] = row[1:]
        return r


@dataclass(frozen=True)
class MIMODesignSpec:
    """[design]: the matrix spectrum family and what the design is compared with."""

    family: str = "moving_average"
    order: int = 10                       # M, the largest correlation lag
    cross_spectrum: bool = True           # let the inputs correlate
    compare_diagonal: bool = True         # also design with uncorrelated inputs (what correlation buys)
    channel_power: tuple[float, ...] | None = None   # bounds on each input's power
    objective: str = "input_power"        # or "A", "D", "E": the most information within power_budget
    power_budget: float | None = None     # total input power allowed (A, D, E)
    output_power: tuple[float, ...] | None = None   # bounds on each output's power caused by the input

    def __post_init__(self):
        w = "design"
        check_fields(self, w)
        if self.objective not in OBJECTIVES:
            fail(f"{w}.objective", f"must be one of {', '.join(map(repr, OBJECTIVES))}, got "
                 f"{self.objective!r}")
        if self.objective == "input_power" and self.power_budget is not None:
            fail(f"{w}.power_budget", "applies to the A, D and E objectives (the least-power design finds "
                 "its own power)")
        if self.objective != "input_power" and not (self.power_budget or 0) > 0:
            fail(f"{w}.power_budget", f"objective {self.objective!r} maximizes information: give a total "
                 "input power > 0")
        if self.family != "moving_average":
            fail(f"{w}.family", "must be 'moving_average' (a matrix MA spectrum, exactly positive and "
                 "realized exactly; the multisine for several inputs is an API design, "
                 f"idmpc.design_mimo_multisine), got {self.family!r}")
        if self.order < 0:
            fail(f"{w}.order", f"must be ≥ 0, got {self.order}")
        _positive_pair(self, w, "channel_power", "bounds (one per input)")
        _positive_pair(self, w, "output_power", "bounds (one per output) [output units²]")
        if self.compare_diagonal and not self.cross_spectrum:
            fail(f"{w}.compare_diagonal", "compares a correlated design with the uncorrelated one; "
                 "with cross_spectrum = false the design is already uncorrelated: set it false")

    def unused_fields(self) -> set[str]:
        return set()


@dataclass(frozen=True)
class MIMODesignScenario:
    """A multivariable design scenario (see the module docstring)."""

    name: str = "mimo-design"
    description: str = ""
    kind: str = "mimo-design"
    seed: int = 0
    model: MIMOModelSpec = field(default_factory=MIMOModelSpec)
    application: MIMOApplicationSpec = field(default_factory=MIMOApplicationSpec)
    experiment: ExperimentSpec = field(default_factory=ExperimentSpec)
    hessian: HessianSettings = field(default_factory=HessianSettings)
    design: MIMODesignSpec = field(default_factory=MIMODesignSpec)
    validation: PlantValidationSpec = field(default_factory=PlantValidationSpec)

    def __post_init__(self):
        check_header(self, "mimo-design", "a multivariable design scenario")
        ex = self.experiment
        if ex.loop != "open":
            fail("experiment.loop", "must be 'open': the multivariable design excites the plant's "
                 "inputs directly (closed-loop designs are single-input)")
        reject_unused(ex, "experiment", "to an open-loop experiment")
        if ex.N <= 4:
            fail("experiment.N", f"must exceed the number of parameters (4), got {ex.N}")
        if self.design.order >= ex.N:
            fail("design.order", f"must be < experiment.N = {ex.N}, got {self.design.order}")

    def to_dict(self, used_only: bool = False) -> dict:
        return as_table(self, used_only)
