"""The scenario kinds: which settings class a file's ``kind`` parses into, and which command
runs it.

A scenario file names its ``kind`` (``design`` by default); :data:`KINDS` maps each kind to
its top-level dataclass and to the ``idmpc`` command that runs it. Every loader (the API's
:func:`load_scenario`, the CLI's commands, sweeps) reads this one table, so a new kind is
one entry here and one dataclass.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from idmpc.scenario.base import ScenarioError, build_with_overrides, merge_overrides, read_scenario
from idmpc.scenario.mimo_design import MIMODesignScenario
from idmpc.scenario.mpc import MPCScenario
from idmpc.scenario.mpcx import MPCXScenario
from idmpc.scenario.mpcx_plant import MPCXPlantScenario
from idmpc.scenario.plant_design import PlantDesignScenario
from idmpc.scenario.plant_identification import PlantIdentificationScenario
from idmpc.scenario.schema import Scenario

__all__ = ["KINDS", "ScenarioKind", "load_any", "load_mpc_scenario", "load_scenario", "parse_any",
           "parse_scenario"]


@dataclass(frozen=True)
class ScenarioKind:
    """One ``kind`` of scenario file.

    Parameters
    ----------
    name : str
        The value of the file's ``kind`` key.
    command : str
        The ``idmpc`` command that runs it.
    settings : type
        Its top-level settings dataclass.
    variant : type or None
        The dataclass used instead when the file has a ``[plant]`` table (an mpcx scenario
        for a nonlinear plant), else None.
    """

    name: str
    command: str
    settings: type
    variant: type | None = None

    def parse(self, data: dict, overrides: dict | None = None):
        """The validated settings of ``data`` (a parsed TOML file) with dotted ``overrides``."""
        cls = self.variant if self.variant is not None and "plant" in data else self.settings
        return build_with_overrides(cls, data, overrides or {})


#: Every scenario kind by its name.
KINDS: dict[str, ScenarioKind] = {k.name: k for k in (
    ScenarioKind("design", "design", Scenario),
    ScenarioKind("plant-design", "design", PlantDesignScenario),
    ScenarioKind("mimo-design", "design", MIMODesignScenario),
    ScenarioKind("mpc", "mpc", MPCScenario),
    ScenarioKind("mpcx", "mpc", MPCXScenario, variant=MPCXPlantScenario),
    ScenarioKind("plant-identification", "identify", PlantIdentificationScenario),
)}


def kind_of(data: dict, overrides: dict | None = None) -> ScenarioKind:
    """The :class:`ScenarioKind` a scenario's table names (``design`` when it names none).

    Parameters
    ----------
    data : dict
        A parsed scenario file.
    overrides : dict, optional
        Dotted overrides (they may set ``kind``).

    Returns
    -------
    ScenarioKind
    """
    name = merge_overrides(data, overrides or {}).get("kind", "design")
    if not isinstance(name, str) or name not in KINDS:
        raise ScenarioError(f"kind: must be one of {', '.join(repr(k) for k in KINDS)}, got {name!r}",
                            field="kind")
    return KINDS[name]


def parse_any(data: dict, *, overrides: dict | None = None, command: str | None = None):
    """The settings of a scenario of any kind, from its parsed TOML.

    Parameters
    ----------
    data : dict
        A parsed scenario file.
    overrides : dict, optional
        ``{"experiment.gamma": 30, …}``: dotted fields that replace the file's values.
    command : str, optional
        The command that will run it (``"design"`` or ``"mpc"``): a scenario of a kind that
        another command runs is refused, naming that command.

    Returns
    -------
    Scenario, PlantDesignScenario, MPCScenario, MPCXScenario or MPCXPlantScenario
        The validated scenario, by its ``kind``.
    """
    kind = kind_of(data, overrides)
    if command is not None and kind.command != command:
        raise ScenarioError(f"kind: this is a {kind.name!r} scenario; run it with idmpc {kind.command}",
                            field="kind")
    return kind.parse(data, overrides)


def load_any(source, *, overrides: dict | None = None, command: str | None = None):
    """A scenario of any kind from a TOML file or a built-in name (see :func:`parse_any`).

    Parameters
    ----------
    source : str or path
        A TOML file or a built-in scenario's name.
    overrides : dict, optional
        Dotted fields that replace the file's values.
    command : str, optional
        The command that will run it; other commands' kinds are refused.

    Returns
    -------
    object
        The validated scenario, by its ``kind``.
    """
    data, path = read_scenario(source)
    return parse_any(_resolve_files(data, path), overrides=overrides, command=command)


def _resolve_files(data: dict, path) -> dict:
    """A [plant] (or [model]) file, and a plant identification's [data] files, named relative
    to the scenario file, made absolute (an override given on the command line stays relative
    to the working directory)."""
    for table in ("plant", "model"):
        section = data.get(table)
        if not isinstance(section, dict) or not isinstance(section.get("file"), str) or path is None:
            continue
        file = Path(section["file"]).expanduser()
        if not file.is_absolute():
            data = {**data, table: {**section, "file": str(Path(path).parent / file)}}
    section = data.get("data")     # a plant identification's measured files
    if isinstance(section, dict) and path is not None:
        section = dict(section)
        if isinstance(section.get("files"), list):
            section["files"] = [_near(f, path) for f in section["files"]]
        if "validation" in section:
            section["validation"] = _near(section["validation"], path)
        data = {**data, "data": section}
    return data


def _near(file, scenario_path):
    """A file named in a scenario, relative to the scenario's folder (other values as given)."""
    if not isinstance(file, str) or not file or Path(file).expanduser().is_absolute():
        return file
    return str(Path(scenario_path).parent / Path(file).expanduser())


def parse_scenario(data: dict, *, overrides: dict | None = None):
    """A design scenario (``kind`` ``design`` or ``plant-design``) from a parsed TOML table.

    Parameters
    ----------
    data : dict
        A parsed scenario file.
    overrides : dict, optional
        Dotted fields that replace the file's values.

    Returns
    -------
    Scenario or PlantDesignScenario
    """
    return parse_any(data, overrides=overrides, command="design")


def load_scenario(source, *, overrides: dict | None = None):
    """A design scenario from a TOML file path or a built-in name (see :func:`builtin_scenarios`).

    Parameters
    ----------
    source : str or path
        A TOML file or a built-in scenario's name.
    overrides : dict, optional
        ``{"experiment.gamma": 30, …}``: dotted fields that replace the file's values.

    Returns
    -------
    Scenario or PlantDesignScenario
        The validated scenario (by its ``kind``).
    """
    return load_any(source, overrides=overrides, command="design")


def load_mpc_scenario(source, *, overrides: dict | None = None) -> MPCScenario:
    """A closed-loop MPC scenario (``kind = "mpc"``) from a TOML file or a built-in name.

    Parameters
    ----------
    source : str or path
        A TOML file or a built-in scenario's name.
    overrides : dict, optional
        Dotted fields that replace the file's values.

    Returns
    -------
    MPCScenario
    """
    sc = load_any(source, overrides=overrides, command="mpc")
    if not isinstance(sc, MPCScenario):
        raise ScenarioError("kind: this is an 'mpcx' scenario (its own loop: the MPC options do not "
                            "apply); run it with idmpc mpc or idmpc.studies.run_mpcx", field="kind")
    return sc
