"""``kind = "plant-identification"``: a nonlinear plant's parameters from a rig's files, as a
scenario (``idmpc identify SCENARIO.toml``). The same settings as ``idmpc identify --data …
--plant …`` (:func:`~idmpc.studies.identify_plant_data.identify_plant_data` reads them), and
the parameters' bounds the command line does not take.

    name = "cascade-id"
    kind = "plant-identification"
    [plant]                  file = "cascade.py"          (a built-in name, or a file)
    [model]                  free = ["a1", "a2"], lower = [0.05, 0.05], upper = [1, 1],
                             measured = ["h1", "h2"], delay = [0] (or max_delay = 10: estimated,
                             delay_search = "auto-each": one per input)
    [data]                   files = ["est.csv"], validation = "val.csv", u = ["q"], y = ["h1", "h2"]
    [experiment]             u_op = [30], x_op = [7.34, 11.47], x0 = "estimate"
    [identification]         criterion = "multiple-shooting", starts = 8
    [validation]             window = 20, lags = 25, level = 0.99, horizon = 5
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from idmpc.identification.miso_fit import LINEAR_FAMILIES
from idmpc.identification.plant_delay import DELAY_SEARCHES
from idmpc.scenario.base import check_fields, check_header, fail, reject_unused
from idmpc.scenario.plant_spec import PlantSpec, build_plant

__all__ = ["PlantIdentificationScenario"]

CRITERIA = ("multiple-shooting", "output-error")


@dataclass(frozen=True)
class IdentifiedModelSpec:
    """[model]: the parameters to identify, their bounds, and what the data measure."""

    free: tuple[str, ...] = ()
    lower: tuple[float, ...] = ()             # bounds of θ, one per free parameter (default: sign kept)
    upper: tuple[float, ...] = ()
    measured: tuple[str, ...] = ()            # the states y holds, or ["output"] (h(x)); default: y's names
    delay: tuple[int, ...] = ()               # input delays in samples (one for all, or one per input)
    max_delay: int = -1                       # ≥ 0: estimate the delay among 0 … max_delay
    delay_search: str = "auto"                # with max_delay: "auto" (one for all), "auto-each" (each)

    def unused_fields(self) -> set[str]:
        return {"delay_search"} if self.max_delay < 0 else set()

    def __post_init__(self):
        check_fields(self, "model", inf_ok=("lower", "upper"))
        if not self.free:
            fail("model.free", "name the plant parameters to identify (e.g. [\"a1\", \"a2\"])")
        for name in ("lower", "upper"):
            v = getattr(self, name)
            if v and len(v) != len(self.free):
                fail(f"model.{name}", f"must have {len(self.free)} entries (one per free parameter "
                     f"{', '.join(self.free)}), got {len(v)}")
        if bool(self.lower) != bool(self.upper):
            fail("model.lower" if not self.lower else "model.upper", "give both bounds (or neither)")
        if self.lower and any(a >= b for a, b in zip(self.lower, self.upper, strict=True)):
            fail("model.lower", f"must lie below model.upper, got {list(self.lower)} and {list(self.upper)}")
        if self.max_delay >= 0 and self.delay:
            fail("model.max_delay", "estimates the delay: drop model.delay (or this, to give the delay)")
        if self.max_delay < -1:
            fail("model.max_delay", f"must be ≥ 0 samples (or -1: no search), got {self.max_delay}")
        if self.delay_search not in DELAY_SEARCHES:
            fail("model.delay_search", f"must be {' or '.join(map(repr, DELAY_SEARCHES))}, got "
                 f"{self.delay_search!r}")
        reject_unused(self, "model", "without a delay search (model.max_delay)")


@dataclass(frozen=True)
class DataSpec:
    """[data]: the measured files (relative to the scenario file) and their columns."""

    files: tuple[str, ...] = ()               # several files: several experiments, θ shared
    validation: str = ""                       # a record not fitted on ("": the estimation record)
    u: tuple[str, ...] = ()                    # input columns (default: u, else u1, u2, …)
    y: tuple[str, ...] = ()                    # output columns
    Ts: float = 0.0                            # sampling period [s] (0: from the files)

    def __post_init__(self):
        check_fields(self, "data")
        if not self.files:
            fail("data.files", "name the estimation record(s) (.csv with a header, .npz or .mat)")
        if self.Ts < 0:
            fail("data.Ts", f"must be > 0 (or 0: from the files), got {self.Ts}")


@dataclass(frozen=True)
class OperatingSpec:
    """[experiment]: the operating point and the records' initial state."""

    u_op: tuple[float, ...] = ()               # the operating input (the excitation is u − u_op)
    x_op: tuple[float, ...] = ()               # the operating state, where the initial-state fits start
    x0: str = "estimate"                       # "estimate" (wherever the rig was) or "given" (at x_op)

    def __post_init__(self):
        check_fields(self, "experiment")
        if self.x0 not in ("estimate", "given"):
            fail("experiment.x0", f"must be 'estimate' or 'given', got {self.x0!r}")


@dataclass(frozen=True)
class SearchSpec:
    """[identification]: how each start reaches its minimum, and how many starts."""

    criterion: str = "multiple-shooting"
    segment_length: int = 0                    # samples per shooting segment (0: N/20, at least 10)
    starts: int = 8                            # random starts besides the plant's θ (from the seed)

    def __post_init__(self):
        check_fields(self, "identification")
        if self.criterion not in CRITERIA:
            fail("identification.criterion", f"must be one of {', '.join(CRITERIA)}, got {self.criterion!r}")
        if self.segment_length < 0 or self.starts < 0:
            fail("identification.segment_length" if self.segment_length < 0 else "identification.starts",
                 "must be ≥ 0")


@dataclass(frozen=True)
class ValidationSpec:
    """[validation]: the benchmarks' protocol and the linear baselines."""

    window: int = 20                           # samples of the initial-state fit (excluded from the errors)
    lags: int = 25                             # the residual tests' largest lag
    level: float = 0.99                        # their confidence
    linear: tuple[str, ...] = LINEAR_FAMILIES   # [] for none
    horizon: int = 5                           # k of the k-step-ahead prediction (0: none)

    def __post_init__(self):
        check_fields(self, "validation")
        if self.window < 1 or self.lags < 1:
            fail("validation.window" if self.window < 1 else "validation.lags", "must be ≥ 1")
        if not 0 < self.level < 1:
            fail("validation.level", f"must lie in (0, 1), got {self.level}")
        if self.horizon < 0:
            fail("validation.horizon", f"must be ≥ 0 samples (0: no k-step prediction), got {self.horizon}")


@dataclass(frozen=True)
class PlantIdentificationScenario:
    name: str = "plant-identification"
    description: str = ""
    kind: str = "plant-identification"
    seed: int = 0
    plant: PlantSpec = field(default_factory=PlantSpec)
    model: IdentifiedModelSpec = field(default_factory=IdentifiedModelSpec)
    data: DataSpec = field(default_factory=DataSpec)
    experiment: OperatingSpec = field(default_factory=OperatingSpec)
    identification: SearchSpec = field(default_factory=SearchSpec)
    validation: ValidationSpec = field(default_factory=ValidationSpec)

    def __post_init__(self):
        check_header(self, "plant-identification")
        plant = build_plant(self.plant)
        unknown = [n for n in self.model.free if n not in plant.parameters]
        if unknown:
            fail("model.free", f"plant {plant.name!r} has no parameter {unknown[0]!r} (its parameters: "
                 f"{', '.join(plant.parameters)})")
        for name, size, what in (("experiment.u_op", plant.m, "input"),
                                 ("experiment.x_op", plant.n, "state")):
            v = getattr(self.experiment, name.split(".")[1])
            if v and len(v) != size:
                fail(name, f"must have {size} entries (one per {what} of plant {plant.name!r}), got {len(v)}")

    def to_dict(self) -> dict:
        """The scenario as a dictionary (for result.json)."""
        return dataclasses.asdict(self)
