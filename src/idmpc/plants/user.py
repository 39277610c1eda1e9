"""A plant of the user's own, from a Python file the user names.

A scenario's ``[plant]`` table may point at a file instead of a built-in plant::

    [plant]
    file = "cstr.py"      # relative to the scenario file
    name = "plant"        # in it: a Plant, or a function of no arguments returning one
    parameters = { k0 = 7.2e10 }   # replaced values (they must be the plant's parameters)

Loading user code is explicit: only the file given is run, once per process and version of
the file (its path, size and modification time key a cache). Errors in it are the user's
and are reported as such — the file, the line and the error — not as a traceback through
idmpc. The plant is also evaluated once at its typical state so that a mistake in its
dynamics shows here, with its line, rather than deep inside a linearization.

The module is not entered in ``sys.modules``: its functions travel to parallel workers by
value (cloudpickle), so a plant of one's own runs under ``--jobs`` as a built-in one does.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import traceback
from pathlib import Path

import numpy as np

from idmpc.errors import InputError
from idmpc.plants.plant import Plant

__all__ = ["UserPlantError", "load_user_plant"]

_MODULES: dict = {}


class UserPlantError(InputError):
    """An error in the user's plant file (its file and line are in the message)."""


def _where(exc: BaseException, path: Path) -> str:
    """'file.py line N' of the deepest frame of ``exc`` in the user's file (or the file alone)."""
    line = getattr(exc, "lineno", None) if isinstance(exc, SyntaxError) else None
    for frame in traceback.extract_tb(exc.__traceback__):
        if Path(frame.filename).resolve() == path:
            line = frame.lineno
    return f"{path.name} line {line}" if line else path.name


def _module(path: Path):
    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns)
    if key not in _MODULES:
        spec = importlib.util.spec_from_file_location(f"idmpc_user_plant_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(module)
        except Exception as exc:   # any error in user code is reported as the user's
            raise UserPlantError(f"{_where(exc, path)}: {type(exc).__name__}: {exc}",
                                 field="plant.file") from exc
        _MODULES[key] = module
    return _MODULES[key]


def load_user_plant(file, name: str = "plant", parameters: dict | None = None) -> Plant:
    """The plant ``name`` of the Python file ``file``, with parameters replaced.

    Parameters
    ----------
    file : str or Path
        The Python file (absolute, or relative to the working directory).
    name : str
        What the file defines: a :class:`Plant`, or a function of no arguments returning one.
    parameters : dict, optional
        Values that replace the plant's (each must be one of its parameters).

    Returns
    -------
    Plant

    Raises
    ------
    UserPlantError
        The file is missing, does not run, lacks ``name``, or its plant fails to evaluate
        (with the file and line).
    """
    path = Path(file).expanduser().resolve()
    if not path.is_file():
        raise UserPlantError(f"{file}: no such file (a plant of your own is a Python file; a relative "
                             "path is relative to the scenario file)", field="plant.file")
    module = _module(path)
    if not hasattr(module, name):
        defined = sorted(k for k, v in vars(module).items()
                         if not k.startswith("_") and (isinstance(v, Plant) or callable(v)))
        raise UserPlantError(f"{path.name} defines no {name!r} (plant.name); it defines: "
                             f"{', '.join(defined) or 'nothing usable'}", field="plant.name")
    obj = getattr(module, name)
    try:
        plant = obj if isinstance(obj, Plant) else obj()
    except Exception as exc:   # the user's function
        raise UserPlantError(f"{_where(exc, path)}: {name}(): {type(exc).__name__}: {exc}",
                             field="plant.file") from exc
    if not isinstance(plant, Plant):
        raise UserPlantError(f"{path.name}: {name} must be an idmpc.Plant or a function returning one, "
                             f"got {type(plant).__name__}", field="plant.name")
    if parameters:
        try:
            plant = plant.with_parameters(**parameters)
        except ValueError as exc:
            raise UserPlantError(f"plant.parameters: {exc}", field="plant.parameters") from None
    _try(plant, path)
    return dataclasses.replace(plant, source=f"{path}:{name}")


def _try(plant: Plant, path: Path) -> None:
    """Evaluate ẋ once at the plant's typical state and an input inside its bounds."""
    lo, hi = plant.u_bounds
    u = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi),
                 np.where(np.isfinite(lo), lo, np.where(np.isfinite(hi), hi, 0.0)))
    try:
        rate = plant(np.asarray(plant.x_scale, dtype=float), u)
        if plant.output is not None:
            plant.h(np.asarray(plant.x_scale, dtype=float), u)
    except Exception as exc:   # the user's dynamics
        raise UserPlantError(f"{_where(exc, path)}: plant {plant.name!r} fails to evaluate: "
                             f"{type(exc).__name__}: {exc}", field="plant.file") from exc
    if rate.shape != (plant.n,):
        raise UserPlantError(f"{path.name}: plant {plant.name!r}'s dynamics give {rate.size} values for "
                             f"{plant.n} states", field="plant.file")
