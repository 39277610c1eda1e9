"""V_app for a multivariable plant whose application is an MPC built on the identified model.

V_app(θ) = (1/T) Σ_t ‖y_θ(t) − y_θ₀(t)‖²_W: the closed loop of the true plant (the model at
θ₀) under the MPC designed on the model at θ, against the same loop with the MPC designed
on θ₀, over a reference trajectory and without noise (the degradation the model error
alone causes). V_app(θ₀) = 0 and V_app ≥ 0, so its Hessian at θ₀ sets the application
ellipsoid {θ : (θ − θ₀)ᵀ V''_app (θ − θ₀)/2 ≤ 1/γ}.
"""

from __future__ import annotations

import numpy as np

from idmpc.control.mimo_mpc import MIMOMPC
from idmpc.errors import SolverError, UnstableClosedLoopError
from idmpc.sim.mimo_loop import simulate_mimo_loop

__all__ = ["MIMOApplicationCost"]


class MIMOApplicationCost:
    """V_app(θ) of an MPC on a multivariable structure (a callable, picklable).

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
        At θ₀: the true plant, and the structure the MPC's model is built from.
    reference : array_like, shape (T + horizon, ny)
        Set-point trajectory.
    horizon : int
    output_weight, move_weight : array_like
        The MPC's Q and R diagonals.
    weight : array_like, shape (ny,), optional
        W of the degradation (default: the MPC's output weight).
    **bounds
        ``u_bounds``, ``du_bounds``, ``y_bounds`` of the MPC (:class:`~idmpc.control.mimo_mpc.MIMOMPC`).
    """

    def __init__(self, structure, reference, horizon: int, output_weight, move_weight, weight=None,
                 **bounds):
        self.structure = structure
        self.theta0 = np.asarray(structure.theta, dtype=float).copy()
        self.reference = np.asarray(reference, dtype=float)
        self.horizon, self.output_weight, self.move_weight = horizon, output_weight, move_weight
        self.bounds = {k: v for k, v in bounds.items() if v is not None}
        unknown = set(self.bounds) - {"u_bounds", "du_bounds", "y_bounds"}
        if unknown:
            raise TypeError(f"unknown MPC bounds {sorted(unknown)}")
        self.weight = np.broadcast_to(np.asarray(output_weight if weight is None else weight, float),
                                      (self.reference.shape[1],))
        self._plant = structure.matrices()
        self._nominal = self._outputs(self.theta0)

    def _outputs(self, theta):
        model = self.structure.with_theta(theta).matrices()
        ctrl = MIMOMPC(model, self.horizon, self.output_weight, self.move_weight, **self.bounds)
        return simulate_mimo_loop(self._plant, ctrl, self.reference)[0]

    def __call__(self, theta) -> float:
        """V_app at θ (inf when the MPC on that model destabilizes the plant)."""
        try:
            y = self._outputs(np.asarray(theta, dtype=float))
        except (UnstableClosedLoopError, SolverError, np.linalg.LinAlgError):
            return float("inf")
        return float(np.mean(np.sum(self.weight * (y - self._nominal) ** 2, axis=1)))
