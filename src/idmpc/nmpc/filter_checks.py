"""The checks the state estimators share: which states a filter measures, the arguments of an
update, and whether an estimate still follows the plant."""

from __future__ import annotations

import numbers

import numpy as np

from idmpc.errors import DimensionError, InputError, NotFiniteError
from idmpc.nmpc.records import PLAN_BOUND

__all__ = ["measured_indices", "plausible", "update_inputs"]


def plausible(x, x_scale) -> bool:
    """An estimate a filter still follows the plant with: finite, within PLAN_BOUND times each
    state's scale (as a plan must be: records.plan_fault)."""
    return bool(np.all(np.abs(x) <= PLAN_BOUND * np.asarray(x_scale, dtype=float)))


def measured_indices(plant, measured) -> np.ndarray:
    """Indices of the measured states from their names (``plant.states``) or indices."""
    names = list(plant.states)
    out = []
    if isinstance(measured, str):          # one state by its name
        measured = [measured]
    if not isinstance(measured, list | tuple | np.ndarray):
        raise InputError(f"measured: must be a list of state names or indices, got {measured!r}",
                         field="measured")
    for m in measured:
        if isinstance(m, bool) or not isinstance(m, str | numbers.Integral):
            raise InputError(f"measured: {m!r} is neither a state's name nor its index", field="measured")
        if isinstance(m, str):
            if m not in names:
                raise InputError(f"measured: {m!r} is not a state of plant {plant.name!r} (its states: "
                                 f"{', '.join(names)})", field="measured")
            out.append(names.index(m))
        else:
            i = int(m)
            if not 0 <= i < plant.n:
                raise InputError(f"measured: state index {i} does not exist (plant {plant.name!r} has "
                                 f"states 0…{plant.n - 1})", field="measured")
            out.append(i)
    if not out:
        raise InputError("measured: give at least one measured state", field="measured")
    if len(set(out)) != len(out):
        raise InputError(f"measured: a state is listed twice: {list(measured)}", field="measured")
    return np.array(out, dtype=int)


def update_inputs(filt, u_prev, y) -> tuple[np.ndarray, np.ndarray]:
    """(u_prev, y) of a filter's update, checked: sizes (the plant's m, the filter's ny) and
    finiteness, each error naming its argument (the EKF and the unscented filter read it).

    Parameters
    ----------
    filt : ExtendedKalmanFilter or UnscentedKalmanFilter
        The filter (its ``plant`` and ``ny``).
    u_prev, y : array_like
        The input applied since the last update and the measurement.

    Returns
    -------
    u, y : ndarray
        1-D float arrays.
    """
    y = np.asarray(y, dtype=float).reshape(-1)
    u = np.asarray(u_prev, dtype=float).reshape(-1)
    m, ny = filt.plant.m, filt.ny
    if y.size != ny or u.size != m:
        raise DimensionError(f"update: y must have {ny} entries and u_prev {m}, got {y.size} and {u.size}",
                             field="y" if y.size != ny else "u_prev")
    for name, v in (("u_prev", u), ("y", y)):
        if not np.all(np.isfinite(v)):
            raise NotFiniteError(f"{name} must be finite numbers, got {v}", field=name)
    return u, y
