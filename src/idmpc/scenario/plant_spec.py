"""[plant]: a built-in plant or one of the user's own from a Python file, as every scenario
kind that runs a nonlinear plant names it (MPC, plant design, MPC with excitation)."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

from idmpc.plants import PLANTS, get_plant
from idmpc.plants.user import UserPlantError, load_user_plant
from idmpc.scenario.base import check_fields, differs, fail

__all__ = ["PlantSpec", "build_plant", "check_parameters"]


@dataclass(frozen=True)
class PlantSpec:
    """[plant]: a built-in plant, or one of the user's own from a Python file
    (:mod:`idmpc.plants.user`), and parameter overrides."""

    name: str = "reaction_wheel_pendulum"
    parameters: dict = field(default_factory=dict)
    file: str | None = None      # a Python file defining the plant (relative to the scenario file)

    def __post_init__(self):
        check_fields(self, "plant")
        check_parameters(self.parameters, "plant.parameters")

    @property
    def object_name(self) -> str:
        """What the file defines under its name ("plant" unless [plant] name says otherwise)."""
        return self.name if differs(self, "name") else "plant"

    def build(self, **changes):
        """The plant with the scenario's parameters and ``changes`` (e.g. a mismatch) applied.

        Parameters
        ----------
        **changes
            Further parameter values.

        Returns
        -------
        Plant
        """
        params = {**self.parameters, **changes}
        if self.file is not None:
            return load_user_plant(self.file, self.object_name, params)
        return get_plant(self.name, **params)


def build_plant(spec: PlantSpec, **changes):
    """The plant of a scenario's [plant] table (a ScenarioError names the field; an error in a
    plant file of the user's names its file and line).

    Parameters
    ----------
    spec : PlantSpec
    **changes
        Further parameter values (a mismatch).

    Returns
    -------
    Plant
    """
    try:
        return spec.build(**changes)
    except UserPlantError as exc:
        text = str(exc)
        fail(exc.field, text[len(exc.field) + 1:].lstrip() if text.startswith(f"{exc.field}:") else text)
    except ValueError as exc:
        fail("plant.name" if spec.name not in PLANTS else "plant.parameters", str(exc))


def check_parameters(params: dict, where: str) -> None:
    """A table name = finite number (plant parameters, a mismatch), or a ScenarioError."""
    if not isinstance(params, dict):
        fail(where, f"must be a table name = value, got {params!r}")
    for k, v in params.items():
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            fail(f"{where}.{k}", f"must be a finite number, got {v!r}")
