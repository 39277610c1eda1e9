"""A linear design scenario's design tables: [design] (the spectrum family, objective,
application set, realization) with its extra [[design.constraints]], and [validation] (the
Monte Carlo proof). Each builds the library's own objects (:mod:`idmpc.design`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from idmpc import design as D
from idmpc._vocabulary import OBJECTIVES
from idmpc.errors import message_body
from idmpc.scenario.base import build_fields, check_fields, fail, reject_unused

__all__ = ["CONSTRAINT_KINDS", "DesignSpec", "constraint_from_table", "constraint_table"]


#: The kinds of [[design.constraints]]: kind → the library class its table builds. The table's
#: other keys are the class's own fields (every one of them reachable, checked by the class).
CONSTRAINT_KINDS = {
    "power": D.PowerBound,
    "amplitude": D.AmplitudeBound,
    "floor": D.ExcitationFloor,
    "variance": D.FrequencyVariance,
    "spectrum": D.SpectrumBound,
}
#: What a table may leave out that its class requires: the variance bound's grid
#: [rad/sample], and a spectrum bound's frequencies (None: a multisine's own lines).
OMITTED = {
    "variance": {"frequencies": lambda: np.linspace(0.01, np.pi, 64)},
    "spectrum": {"frequencies": lambda: None},
}


def _a(kind: str) -> str:
    return f"{'an' if kind[0] in 'aeiou' else 'a'} {kind!r}"


def _kind_of(con) -> str | None:
    return next((k for k, cls in CONSTRAINT_KINDS.items() if type(con) is cls), None)


def constraint_from_table(table, where: str):
    """The library's design constraint of one [[design.constraints]] table.

    Parameters
    ----------
    table : dict
        ``kind`` (a key of :data:`CONSTRAINT_KINDS`) and the class's fields.
    where : str
        The table's dotted name (``design.constraints[0]``).

    Returns
    -------
    object
        A design constraint (its ``sdp_constraints`` adds it to the SDP).
    """
    if not isinstance(table, dict):
        fail(where, f"must be a table with a kind, got {type(table).__name__} {table!r}")
    kind = table.get("kind")
    if kind not in CONSTRAINT_KINDS:
        kinds = [repr(k) for k in CONSTRAINT_KINDS]
        fail(f"{where}.kind", f"must be {', '.join(kinds[:-1])} or {kinds[-1]}, got {kind!r}")
    cls = CONSTRAINT_KINDS[kind]
    keys = [f.name for f in dataclasses.fields(cls)]
    data = {k: v for k, v in table.items() if k != "kind"}
    for key in data:
        others = [k for k, c in CONSTRAINT_KINDS.items() if key in {f.name for f in dataclasses.fields(c)}]
        if key not in keys and others:
            fail(f"{where}.{key}", f"does not apply to {_a(kind)} constraint (it reads {', '.join(keys)}); "
                 "remove it")
    if kind == "power" and data.get("lower") is None and data.get("upper") is None:
        fail(where, "a 'power' constraint needs lower, upper or both")
    for key, default in OMITTED.get(kind, {}).items():
        if data.get(key) is None:
            data[key] = default()
    required = [f.name for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    for key in required:
        if key not in data:
            fail(f"{where}.{key}", f"is required for {_a(kind)} constraint")
    return build_fields(cls, data, where, extra=("kind",))


def constraint_table(con) -> dict:
    """The table :func:`constraint_from_table` reads back into ``con``.

    Parameters
    ----------
    con : object
        A design constraint of one of the classes of :data:`CONSTRAINT_KINDS`.

    Returns
    -------
    dict
    """
    out = {"kind": _kind_of(con)}
    for f in dataclasses.fields(con):
        value = getattr(con, f.name)
        if value is not None:
            out[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
    return out


@dataclass(frozen=True)
class DesignSpec:
    """[design]: the spectrum family and its order, the objective, extra constraints."""

    family: str = "partial_correlation"
    order: int = 10
    period: int | None = None         # multisine grid period (default N)
    band: tuple[float, float] = (0.0, 1.0)
    include_dc: bool = True
    frequencies: tuple[float, ...] | None = None   # multisine: its lines [rad/sample], not a grid
    objective: str = "input_power"
    power_budget: float | None = None
    constraints: tuple[object, ...] = ()   # library constraints (from tables: constraint_from_table)
    realization: str = "periodic"     # "periodic" (exact correlations) or "filter" (random)
    application_set: str = "ellipsoid"  # "ellipsoid" (E_app), "boundary" or "both"
    boundary_directions: int = 48

    def unused_fields(self) -> set[str]:
        out = {"period", "band", "include_dc", "frequencies"} if self.family != "multisine" else {"order"}
        if self.family == "multisine" and self.frequencies is not None:
            out |= {"band", "include_dc"}
        if self.application_set == "ellipsoid":
            out.add("boundary_directions")
        return out

    def __post_init__(self):
        w = "design"
        check_fields(self, w)
        built = []
        for i, con in enumerate(self.constraints):
            if isinstance(con, dict):
                con = constraint_from_table(con, f"{w}.constraints[{i}]")
            elif _kind_of(con) is None:
                fail(f"{w}.constraints[{i}]", "must be a table with a kind (or a design constraint: "
                     f"{', '.join(c.__name__ for c in CONSTRAINT_KINDS.values())}), got {type(con).__name__}")
            built.append(con)
        object.__setattr__(self, "constraints", tuple(built))
        for i, con in enumerate(self.constraints):   # (what the SDP would refuse, named here)
            if not isinstance(con, D.SpectrumBound):
                continue
            if self.family == "partial_correlation":
                fail(f"{w}.constraints[{i}]", "a 'spectrum' bound needs family 'moving_average' or "
                     "'multisine' (a partial correlation sequence does not fix Φ(ω))")
            if self.family == "moving_average" and con.frequencies is None:
                fail(f"{w}.constraints[{i}].frequencies", "is required for a 'spectrum' bound on a "
                     "'moving_average' family (the grid Φ(ω) ≤ upper holds on)")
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
                      "to a multisine on the lines given (frequencies)" if self.frequencies is not None else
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
        if self.frequencies is not None:
            self.build_family(2)               # the lines checked now, by the library, named here
        if self.boundary_directions < 1:
            fail(f"{w}.boundary_directions", f"must be ≥ 1, got {self.boundary_directions}")

    def to_table(self, used_only: bool = False) -> dict:
        """The [design] table this section parses from (each constraint as its table).

        Parameters
        ----------
        used_only : bool
            Leave out what the family does not read.

        Returns
        -------
        dict
        """
        unused = self.unused_fields() if used_only else set()
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in unused}
        out["constraints"] = [constraint_table(c) for c in self.constraints]
        return out

    def build_family(self, N: int):
        if self.family == "partial_correlation":
            return D.PartialCorrelation(self.order)
        if self.family == "moving_average":
            return D.MovingAverage(self.order)
        if self.frequencies is not None:       # lines of one's own (period: their DFT grid, if any)
            try:
                return D.Multisine(np.asarray(self.frequencies, float), period=self.period)
            except ValueError as exc:
                fail(f"design.{getattr(exc, 'field', '') or 'frequencies'}", message_body(exc))
        try:
            return D.Multisine.grid(self.period or N, band=self.band, include_dc=self.include_dc)
        except ValueError as exc:
            fail("design", str(exc))
