"""The built-in scenarios (TOML files shipped in ``idmpc/scenarios``)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["builtin_path", "builtin_scenarios"]


def _folder() -> Path:
    return Path(str(resources.files("idmpc") / "scenarios"))


def builtin_scenarios() -> list[str]:
    """Names of the built-in scenarios.

    Returns
    -------
    list of str
    """
    return sorted(p.stem for p in _folder().glob("*.toml"))


def builtin_path(name: str) -> Path:
    """The TOML file of a built-in scenario.

    Parameters
    ----------
    name : str
        The scenario's name (``idmpc scenarios`` lists them).

    Returns
    -------
    Path
    """
    return _folder() / f"{name}.toml"
