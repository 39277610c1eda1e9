"""[validation] of the design scenarios: the Monte Carlo that proves a design's promise.

One class holds the settings and their checks; each scenario kind names, in a subclass,
its own defaults and the settings its study reads (the others, changed, are refused).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from idmpc.scenario.base import check_fields, fail, reject_unused

__all__ = ["MPCXPlantValidationSpec", "MPCXValidationSpec", "MonteCarloSpec", "PlantValidationSpec"]


@dataclass(frozen=True)
class MonteCarloSpec:
    """[validation] of a linear design: the Monte Carlo proof.

    Attributes
    ----------
    runs : int
        Identification experiments (0: no validation; else ≥ 2, a fraction needs a spread).
    white : bool
        Also validate white noise (and PRBS) of the same power.
    power_runs : int
        Runs per power of the search for the least white/PRBS power that keeps the promise
        (0: skip it).
    sweep_runs : int
        Runs per experiment length of the sweep for the N that restores the coverage when
        the validation finds it more than 3 standard errors below α (0: no sweep).
    """

    runs: int = 1000
    white: bool = True
    power_runs: int = 200
    sweep_runs: int = 200
    #: the settings the scenario kind's study reads
    READS: ClassVar[tuple[str, ...]] = ("runs", "white", "power_runs", "sweep_runs")

    def unused_fields(self) -> set[str]:
        """The settings this kind of scenario does not read."""
        return {f.name for f in dataclasses.fields(self)} - set(self.READS)

    def __post_init__(self):
        w = "validation"
        check_fields(self, w)
        reject_unused(self, w, f"to this kind of scenario (its validation reads {', '.join(self.READS)})")
        what = {"runs": "no validation", "power_runs": "no search for the least white/PRBS power",
                "sweep_runs": "no sweep"}
        for name, skip in what.items():
            v = getattr(self, name)
            if v < 0 or v == 1:
                fail(f"{w}.{name}", f"must be 0 ({skip}) or ≥ 2 (a fraction needs a spread), got {v}")


@dataclass(frozen=True)
class PlantValidationSpec(MonteCarloSpec):
    """[validation] of a plant or multivariable design (no coverage sweep)."""

    runs: int = 200
    power_runs: int = 0
    READS: ClassVar[tuple[str, ...]] = ("runs", "white", "power_runs")


@dataclass(frozen=True)
class MPCXValidationSpec(MonteCarloSpec):
    """[validation] of an MPC with excitation: its runs."""

    runs: int = 40
    READS: ClassVar[tuple[str, ...]] = ("runs",)


@dataclass(frozen=True)
class MPCXPlantValidationSpec(MPCXValidationSpec):
    """[validation] of an MPC with excitation of a nonlinear plant (each run a closed loop)."""

    runs: int = 20
