"""Dotted overrides of scenario fields: ``--set KEY=VALUE`` and a sweep's ``--grid KEY=V1,V2``.

Written once for every command and kind: a value is TOML syntax (numbers, strings, arrays,
booleans; bare words are strings), a key a dotted field path (``experiment.gamma``); the
merge into a scenario's tables is :func:`idmpc.scenario.base.merge_overrides`.
"""

from __future__ import annotations

import tomllib

from idmpc.errors import InputError
from idmpc.scenario.base import ScenarioError

__all__ = ["ALIASES", "parse_grid", "parse_overrides", "parse_value"]


def parse_value(text: str):
    """A --set value: TOML syntax (numbers, strings, arrays, booleans), bare words as strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_overrides(items) -> dict:
    """``--set`` items → {dotted key: value}; a key given twice is an error (which one wins?)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise InputError(f"--set expects KEY=VALUE (e.g. experiment.gamma=30), got {item!r}",
                             field="--set")
        key, val = item.split("=", 1)
        key = key.strip()
        if not key or any(not part for part in key.split(".")):
            raise InputError(f"--set {item!r}: the key must be a dotted field path such as "
                             "experiment.gamma", field="--set")
        if key in out:
            raise InputError(f"--set {key} is given twice ({out[key]!r} and {val.strip()!r}); give it once",
                             field="--set")
        out[key] = parse_value(val.strip())
    return out



#: Short names of a sweep's grid keys.
ALIASES = {"gamma": "experiment.gamma", "N": "experiment.N", "alpha": "experiment.alpha",
           "dof": "experiment.dof", "family": "design.family", "order": "design.order",
           "lambda0": "model.lambda0"}


def parse_grid(items) -> dict[str, list]:
    """``["gamma=10,30", "N=200,500"]`` → {"experiment.gamma": [10, 30], "experiment.N": [200, 500]}."""
    grid = {}
    for item in items or []:
        if "=" not in item:
            raise ScenarioError(f"--grid expects KEY=V1,V2,… (e.g. gamma=10,30,100), got {item!r}")
        key, vals = item.split("=", 1)
        key = ALIASES.get(key.strip(), key.strip())
        values = [parse_value(v.strip()) for v in vals.split(",") if v.strip()]
        if not values:
            raise ScenarioError(f"--grid {key}: no values", field="--grid")
        if key in grid:
            raise ScenarioError(f"--grid {key} is given twice; give all its values in one --grid "
                                f"{key}=V1,V2,…", field="--grid")
        dup = sorted({str(v) for v in values if values.count(v) > 1})
        if dup:
            raise ScenarioError(f"--grid {key}: values {', '.join(dup)} are repeated", field="--grid")
        grid[key] = values
    if not grid:
        raise ScenarioError("a sweep needs at least one --grid KEY=V1,V2,…")
    return grid
