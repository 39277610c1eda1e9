"""A linear design scenario's design tables: [design] (the spectrum family, objective,
application set, realization) with its extra [[design.constraints]], and [validation] (the
Monte Carlo proof). Each builds the library's own objects (:mod:`idmpc.design`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from idmpc import design as D
from idmpc._vocabulary import OBJECTIVES
from idmpc.scenario.base import check_fields, fail, in_range_unique, reject_unused

__all__ = ["CONSTRAINT_KINDS", "ConstraintSpec", "DesignSpec", "ValidationSpec"]


#: The kinds of [[design.constraints]]: kind → (the library class it builds, the keys it reads,
#: the key it requires). One table for the key checks and the build.
CONSTRAINT_KINDS = {
    "power": (D.PowerBound, ("signal", "lower", "upper"), None),
    "amplitude": (D.AmplitudeBound, ("amplitude",), "amplitude"),
    "floor": (D.ExcitationFloor, ("epsilon",), "epsilon"),
    "variance": (D.FrequencyVariance, ("frequencies", "bound"), "bound"),
    "spectrum": (D.SpectrumBound, ("frequencies", "upper"), "upper"),
}
#: The variance bound's grid when the table gives none [rad/sample].
DEFAULT_VARIANCE_GRID = (0.01, 3.141592653589793, 64)


@dataclass(frozen=True)
class ConstraintSpec:
    """[[design.constraints]]: an extra constraint, a class of :data:`CONSTRAINT_KINDS`.

    Attributes
    ----------
    kind : str
        A key of :data:`CONSTRAINT_KINDS`.
    signal, lower, upper, amplitude, epsilon, bound, frequencies
        The keys the kind reads (the others must keep their defaults).
    """

    kind: str
    signal: str = "input"
    lower: float | None = None
    upper: float | None = None
    amplitude: float | None = None
    epsilon: float | None = None
    bound: float | None = None
    frequencies: tuple[float, ...] | None = None

    def unused_fields(self) -> set[str]:
        uses = CONSTRAINT_KINDS[self.kind][1] if self.kind in CONSTRAINT_KINDS else ()
        return {f.name for f in dataclasses.fields(self)} - {"kind", *uses}

    def __post_init__(self):
        w = "design.constraints"
        if self.kind not in CONSTRAINT_KINDS:
            kinds = [repr(k) for k in CONSTRAINT_KINDS]
            fail(f"{w}.kind", f"must be {', '.join(kinds[:-1])} or {kinds[-1]}, got {self.kind!r}")
        check_fields(self, w, inf_ok=("upper",))
        reject_unused(self, w, f"to a {self.kind!r} constraint")
        if self.signal not in ("input", "output", "reference"):
            fail(f"{w}.signal", f"must be 'input', 'output' or 'reference', got {self.signal!r}")
        for name in ("lower", "upper", "amplitude", "epsilon", "bound"):
            v = getattr(self, name)
            if v is not None and not v > 0 and not (name == "lower" and v == 0):
                fail(f"{w}.{name}", f"must be > 0, got {v}")
        if self.kind == "power" and self.lower is None and self.upper is None:
            fail(w, "a 'power' constraint needs lower, upper or both")
        if self.lower is not None and self.upper is not None and self.lower > self.upper:
            fail(f"{w}.lower", f"{self.lower} exceeds upper = {self.upper}")
        needed = CONSTRAINT_KINDS[self.kind][2]
        if needed is not None and getattr(self, needed) is None:
            fail(f"{w}.{needed}", f"is required for a {self.kind!r} constraint")
        if self.frequencies is not None:
            import math

            if not self.frequencies:
                fail(f"{w}.frequencies", "must not be empty (omit it for the default grid)")
            in_range_unique(self.frequencies, f"{w}.frequencies", 0.0, math.pi, "rad/sample")

    def build(self):
        """The library's constraint: the kind's class from the keys it reads.

        Returns
        -------
        object
            A design constraint (its ``sdp_constraints`` adds it to the SDP).
        """
        import numpy as np

        cls, uses, _ = CONSTRAINT_KINDS[self.kind]
        kwargs = {name: getattr(self, name) for name in uses}
        if "frequencies" in uses and kwargs["frequencies"] is not None:
            kwargs["frequencies"] = np.array(kwargs["frequencies"])
        elif self.kind == "variance":
            kwargs["frequencies"] = np.linspace(*DEFAULT_VARIANCE_GRID)
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as exc:
            fail(f"design.constraints ({self.kind})", str(exc))


@dataclass(frozen=True)
class DesignSpec:
    """[design]: the spectrum family and its order, the objective, extra constraints."""

    family: str = "partial_correlation"
    order: int = 10
    period: int | None = None         # multisine grid period (default N)
    band: tuple[float, float] = (0.0, 1.0)
    include_dc: bool = True
    objective: str = "input_power"
    power_budget: float | None = None
    constraints: tuple[ConstraintSpec, ...] = ()
    realization: str = "periodic"     # "periodic" (exact correlations) or "filter" (random)
    application_set: str = "ellipsoid"  # "ellipsoid" (E_app), "boundary" or "both"
    boundary_directions: int = 48

    def unused_fields(self) -> set[str]:
        out = {"period", "band", "include_dc"} if self.family != "multisine" else {"order"}
        if self.application_set == "ellipsoid":
            out.add("boundary_directions")
        return out

    def __post_init__(self):
        w = "design"
        check_fields(self, w)
        if self.realization not in ("periodic", "filter"):
            fail("design.realization", f"must be 'periodic' or 'filter', got {self.realization!r}")
        if self.application_set not in ("ellipsoid", "boundary", "both"):
            fail("design.application_set", "must be 'ellipsoid', 'boundary' or 'both', got "
                  f"{self.application_set!r}")
        if self.family not in ("partial_correlation", "moving_average", "multisine"):
            fail("design.family", "must be 'partial_correlation', 'moving_average' or 'multisine', "
                  f"got {self.family!r}")
        if self.order < 1:
            fail("design.order", f"must be ≥ 1, got {self.order}")
        reject_unused(self, w, f"to family {self.family!r}" if self.family != "multisine" else
                       "to family 'multisine' (its order is the number of lines of the grid: set "
                       "period and band)")
        if self.objective not in OBJECTIVES:
            fail(f"{w}.objective", f"must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
        if self.period is not None and self.period < 2:
            fail(f"{w}.period", f"must be ≥ 2 samples, got {self.period}")
        lo, hi = self.band
        if not 0 <= lo < hi <= 1:
            fail(f"{w}.band", "must be [lo, hi] with 0 ≤ lo < hi ≤ 1 (fractions of Nyquist), got "
                  f"{[lo, hi]}")
        if self.power_budget is not None and not self.power_budget > 0:
            fail(f"{w}.power_budget", f"must be > 0, got {self.power_budget}")
        if self.boundary_directions < 1:
            fail(f"{w}.boundary_directions", f"must be ≥ 1, got {self.boundary_directions}")

    def build_family(self, N: int):
        if self.family == "partial_correlation":
            return D.PartialCorrelation(self.order)
        if self.family == "moving_average":
            return D.MovingAverage(self.order)
        try:
            return D.Multisine.grid(self.period or N, band=self.band, include_dc=self.include_dc)
        except ValueError as exc:
            fail("design", str(exc))


@dataclass(frozen=True)
class ValidationSpec:
    """[validation]: the Monte Carlo proof."""

    runs: int = 1000
    white: bool = True
    power_runs: int = 200    # runs per power of the least white/PRBS power search (0: skip it)
    # runs per experiment length of the sweep that looks for the N restoring the E_SI coverage
    # when the validation finds it more than 3 standard errors below α (0: no sweep)
    sweep_runs: int = 200

    def __post_init__(self):
        check_fields(self, "validation")
        if self.sweep_runs < 0 or self.sweep_runs == 1:
            fail("validation.sweep_runs", f"must be 0 (no sweep) or ≥ 2, got {self.sweep_runs}")
        if self.runs < 0 or self.runs == 1:
            fail("validation.runs", f"must be 0 (no validation) or ≥ 2 (a fraction needs a spread), "
                  f"got {self.runs}")
        if self.power_runs < 0 or self.power_runs == 1:
            fail("validation.power_runs", "must be 0 (no search for the least white/PRBS power) or ≥ 2, "
                  f"got {self.power_runs}")

    def unused_fields(self) -> set[str]:
        return set()
