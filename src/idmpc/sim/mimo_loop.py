"""A multivariable plant under a controller with the ``step(state, y, r)`` shape, sample by
sample: y(t) measured (with noise when given), u(t) computed and applied."""

from __future__ import annotations

import numpy as np

from idmpc.errors import DimensionError, UnstableClosedLoopError
from idmpc.models.innovations import InnovationsModel

__all__ = ["simulate_mimo_loop"]

# outputs beyond this many times the reference's scale: the loop is unstable
_DIVERGED = 1e8


def simulate_mimo_loop(plant: InnovationsModel, controller, reference, *, noise=None):
    """Closed loop of ``plant`` and ``controller`` over the reference's samples.

    Parameters
    ----------
    plant : InnovationsModel
        The true plant (its K shapes the noise; output error when K is None).
    controller : object
        ``initial_state()``, ``step(state, y, r) -> (u, state, record)`` and ``horizon``.
    reference : array_like, shape (T + horizon, ny)
        Set points r(t); the controller sees r(t + 1) … r(t + horizon).
    noise : array_like, shape (T, ny), optional
        Innovations e(t).

    Returns
    -------
    y : ndarray, shape (T, ny)
    u : ndarray, shape (T, nu)

    Raises
    ------
    UnstableClosedLoopError
        When the outputs grow beyond any meaningful scale (the controller destabilizes the plant).
    """
    r = np.asarray(reference, dtype=float)
    Hp = controller.horizon
    T = r.shape[0] - Hp
    if r.ndim != 2 or r.shape[1] != plant.ny or T < 1:
        raise DimensionError(f"reference must have shape (T + {Hp}, {plant.ny}), got {r.shape}",
                             field="reference")
    e = np.zeros((T, plant.ny)) if noise is None else np.asarray(noise, dtype=float).reshape(T, plant.ny)
    K = plant.K if plant.K is not None else np.zeros((plant.order, plant.ny))
    x, state = np.zeros(plant.order), controller.initial_state()
    Y, U = np.empty((T, plant.ny)), np.empty((T, plant.nu))
    scale = _DIVERGED * max(1.0, float(np.abs(r).max()))
    u = state.u
    for t in range(T):
        y = plant.C @ x + plant.D @ u + e[t]
        u, state, _ = controller.step(state, y, r[t + 1:t + 1 + Hp])
        Y[t], U[t] = y, u
        x = plant.A @ x + plant.B @ u + K @ e[t]
        if not np.all(np.abs(y) < scale):
            raise UnstableClosedLoopError(f"the closed loop diverged at sample {t} (|y| > {scale:.3g})")
    return Y, U
