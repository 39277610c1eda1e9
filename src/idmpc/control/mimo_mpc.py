"""Offset-free MPC for a multivariable state-space prediction model (unconstrained).

At each sample the controller estimates the model's state with its one-step predictor
(the innovations gain K; output error: the open-loop state) and an output disturbance
d̂ = y − C x̂ − D u_prev held constant over the horizon (which removes steady-state offset
under model error), predicts the outputs over ``horizon`` samples as an affine function
of the input moves ΔU, and minimizes

    Σ_{j=1}^{Hp} ‖r(t + j) − ŷ(t + j)‖²_Q + Σ_{j=0}^{Hu−1} ‖Δu(t + j)‖²_R

in closed form (Hu = Hp: every move is free). The first move is applied. This is the
application whose performance an identified model must keep, as in the SISO designs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError
from idmpc.models.innovations import InnovationsModel

__all__ = ["MIMOMPC", "MIMOMPCState"]


@dataclass(frozen=True)
class MIMOMPCState:
    """The controller's memory: the predictor state and the last input.

    Attributes
    ----------
    x : ndarray, shape (n,)
    u : ndarray, shape (nu,)
    """

    x: np.ndarray
    u: np.ndarray


class MIMOMPC:
    """Unconstrained offset-free MPC of an :class:`InnovationsModel`.

    Parameters
    ----------
    model : InnovationsModel
        The prediction model (an estimate).
    horizon : int
        Hp, the prediction (and move) horizon [samples].
    output_weight : array_like, shape (ny,)
        Q's diagonal.
    move_weight : array_like, shape (nu,)
        R's diagonal (weights of Δu).
    """

    def __init__(self, model: InnovationsModel, horizon: int, output_weight, move_weight):
        if not isinstance(model, InnovationsModel):
            raise DimensionError(f"MIMOMPC takes an InnovationsModel, got {type(model).__name__}",
                                 field="model")
        self.model = model
        self.horizon = Hp = _checks.integer(horizon, "horizon", minimum=1)
        q = np.broadcast_to(np.asarray(output_weight, dtype=float), (model.ny,))
        r = np.broadcast_to(np.asarray(move_weight, dtype=float), (model.nu,))
        A, B, C, D = model.A, model.B, model.C, model.D
        n, nu, ny = model.order, model.nu, model.ny
        # ŷ(t+j) = C A^j x + Σ_{i<j} C A^{j−1−i} B u(t+i) + D u(t+j) + d̂, with u(t+i) = u_prev + Σ_{l≤i} Δu(l)
        Apow = [np.eye(n)]
        for _ in range(Hp):
            Apow.append(A @ Apow[-1])
        self._Fx = np.vstack([C @ Apow[j] for j in range(1, Hp + 1)])              # (Hp ny, n)
        G = np.zeros((Hp * ny, Hp * nu))            # effect of u(t+i), i = 0 … Hp−1, on ŷ(t+j)
        for j in range(1, Hp + 1):
            for i in range(j):
                G[(j - 1) * ny:j * ny, i * nu:(i + 1) * nu] = C @ Apow[j - 1 - i] @ B
            if j < Hp:
                G[(j - 1) * ny:j * ny, j * nu:(j + 1) * nu] += D
        S = np.kron(np.tril(np.ones((Hp, Hp))), np.eye(nu))                       # u = u_prev + S ΔU
        self._Phi = G @ S
        self._Fu = G @ np.kron(np.ones((Hp, 1)), np.eye(nu))                       # u_prev's effect
        Qb = np.kron(np.eye(Hp), np.diag(q))
        H = self._Phi.T @ Qb @ self._Phi + np.kron(np.eye(Hp), np.diag(r))
        self._gain = np.linalg.solve(H, self._Phi.T @ Qb)[:nu]                     # first move only
        self._K = model.K if model.K is not None else np.zeros((n, ny))

    def initial_state(self, u0=None) -> MIMOMPCState:
        """Memory at rest (x̂ = 0) with the last input ``u0`` (zero by default)."""
        u = np.zeros(self.model.nu) if u0 is None else np.asarray(u0, dtype=float).reshape(-1)
        return MIMOMPCState(np.zeros(self.model.order), u)

    def step(self, state: MIMOMPCState, y, reference):
        """One sample: the input to apply and the next memory.

        Parameters
        ----------
        state : MIMOMPCState
        y : array_like, shape (ny,)
            The measured output at t.
        reference : array_like, shape (Hp, ny) or (ny,)
            r(t + 1) … r(t + Hp) (a constant set point may be given once).

        Returns
        -------
        u : ndarray, shape (nu,)
        state : MIMOMPCState
        """
        m = self.model
        y = np.asarray(y, dtype=float).reshape(-1)
        r = np.broadcast_to(np.asarray(reference, dtype=float), (self.horizon, m.ny)).reshape(-1)
        d_hat = y - m.C @ state.x - m.D @ state.u            # output disturbance (offset-free)
        free = self._Fx @ state.x + self._Fu @ state.u + np.tile(d_hat, self.horizon)
        du = self._gain @ (r - free)
        u = state.u + du
        # the predictor, driven by the applied u; its innovation is the disturbance estimate
        x_next = m.A @ state.x + m.B @ u + self._K @ d_hat
        return u, MIMOMPCState(x_next, u)
