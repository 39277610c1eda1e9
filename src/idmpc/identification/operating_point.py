"""The operating point of a plant experiment: an equilibrium (x_op, u_op) checked, and the
static state feedback that stabilizes an unstable plant there for a closed-loop experiment
(the discrete LQR of its linearization)."""

from __future__ import annotations

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError, StabilityError
from idmpc.nmpc.discretize import Linearizer

__all__ = ["check_equilibrium", "lqr_feedback"]


def check_equilibrium(plant, x_op, u_op=None) -> tuple[np.ndarray, np.ndarray]:
    """(x_op, u_op) checked: f(x_op, u_op) = 0 to 1e-9 of the state's size (u_op default zeros).

    Parameters
    ----------
    plant : Plant
    x_op : array_like, shape (n,)
    u_op : array_like, shape (m,), optional

    Returns
    -------
    (ndarray (n,), ndarray (m,))

    Raises
    ------
    InputError
        Not an equilibrium (field ``x_op``), naming ẋ there.
    """
    xop = _checks.vector(x_op, "x_op", length=plant.n)
    uop = np.zeros(plant.m) if u_op is None else _checks.vector(u_op, "u_op", length=plant.m)
    rate = np.asarray(plant(xop, uop), dtype=float)
    if np.max(np.abs(rate)) > 1e-9 * max(1.0, np.max(np.abs(xop))):
        raise InputError(f"x_op = {xop.tolist()} is not an equilibrium of {plant.name!r} at input "
                         f"{uop.tolist()} (ẋ = {rate.tolist()}): choose an equilibrium as the experiment's "
                         "operating point", field="x_op")
    return xop, uop


def lqr_feedback(plant, Ts: float, x_op, *, state_weight, input_weight, substeps: int = 4, u_op=None):
    """A stabilizing static feedback (K, x_op) for a closed-loop experiment: the discrete LQR of
    the plant linearized at the equilibrium ``x_op`` (RK4 with zero-order hold).

    Parameters
    ----------
    plant : Plant
    Ts : float
        Sampling period [s].
    x_op : array_like, shape (n,)
        The operating point; an equilibrium at the input ``u_op``.
    state_weight, input_weight : array_like, shapes (n,), (m,)
        Diagonal LQR weights.
    substeps : int
        RK4 substeps of the linearization.
    u_op : array_like, shape (m,), optional
        The operating input (default zeros; the experiment's u = u_op + r − K(x − x_op)).

    Returns
    -------
    (ndarray (m, n), ndarray (n,))
        K and x_op, as :class:`PlantModel`'s ``feedback``.

    Raises
    ------
    InputError
        x_op is not an equilibrium at u_op.
    StabilityError
        No stabilizing LQR exists (the linearization is not stabilizable).

    Examples
    --------
    >>> plant = idmpc.get_plant("reaction_wheel_pendulum")
    >>> K, x_op = idmpc.lqr_feedback(plant, 0.02, [np.pi, 0, 0, 0], state_weight=[10, 1, 1, 1],
    ...                              input_weight=[1])
    >>> K.shape
    (1, 4)
    """
    from scipy.linalg import solve_discrete_are

    q = _checks.vector(state_weight, "feedback state_weight", length=plant.n)
    r = _checks.vector(input_weight, "feedback input_weight", length=plant.m)
    if np.any(q < 0) or np.any(r <= 0):
        raise InputError("feedback weights: state weights ≥ 0 and input weights > 0", field="feedback")
    xop, uop = check_equilibrium(plant, x_op, u_op)
    lin = Linearizer(plant, Ts, method="rk4", substeps=substeps, horizon=1, jit=False)
    A, B, _ = lin(xop[None, :], uop[None, :])
    A, B = A[0], B[0]
    try:
        P = solve_discrete_are(A, B, np.diag(q) + 1e-12 * np.eye(plant.n), np.diag(r))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise StabilityError(f"no LQR feedback for {plant.name!r} at x_op: {exc}") from None
    K = np.linalg.solve(np.diag(r) + B.T @ P @ B, B.T @ P @ A)
    rho = float(np.max(np.abs(np.linalg.eigvals(A - B @ K))))
    if rho >= 1.0 - 1e-9:
        raise StabilityError(f"the LQR feedback does not stabilize {plant.name!r} at x_op (spectral "
                             f"radius {rho:.6f}): give positive weights on the unstable states")
    return K, xop
