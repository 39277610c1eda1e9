"""V_app for a multivariable plant whose application is a controller built on the identified
model (an offset-free MPC, or decentralized PI loops tuned from it).

V_app(θ) = (1/T) Σ_t ‖y_θ(t) − y_θ₀(t)‖²_W: the closed loop of the true plant (the model at
θ₀) under the controller designed on the model at θ, against the same loop with the
controller designed on θ₀, over a reference trajectory and without noise (the degradation the model error
alone causes). V_app(θ₀) = 0 and V_app ≥ 0, so its Hessian at θ₀ sets the application
ellipsoid {θ : (θ − θ₀)ᵀ V''_app (θ − θ₀)/2 ≤ 1/γ}.
"""

from __future__ import annotations

import numpy as np

from idmpc.errors import InputError, SolverError, UnstableClosedLoopError
from idmpc.sim.mimo_loop import simulate_mimo_loop

__all__ = ["MIMOApplicationCost"]


class MIMOApplicationCost:
    """V_app(θ) of a controller built on a multivariable structure (a callable, picklable).

    Parameters
    ----------
    structure : CanonicalStateSpace or MIMOGreyBox
        At θ₀: the true plant, and the structure the controller's model is built from.
    reference : array_like, shape (T + horizon, ny)
        Set-point trajectory.
    rule : MIMOMPCRule or PIRule
        How the controller is built from a model (``build(model)``, ``horizon``, ``weight``).
    weight : array_like, shape (ny,), optional
        W of the degradation (default: the rule's, the MPC's output weight or ones).
    """

    def __init__(self, structure, reference, rule, weight=None):
        self.structure = structure
        self.theta0 = np.asarray(structure.theta, dtype=float).copy()
        self.reference = np.asarray(reference, dtype=float)
        self.rule = rule
        self.horizon = rule.horizon
        self.weight = np.broadcast_to(np.asarray(rule.weight if weight is None else weight, float),
                                      (self.reference.shape[1],))
        self._plant = structure.matrices()
        self._nominal = self._outputs(self.theta0)

    def _outputs(self, theta):
        ctrl = self.rule.build(self.structure.with_theta(theta).matrices())
        return simulate_mimo_loop(self._plant, ctrl, self.reference)[0]

    def __call__(self, theta) -> float:
        """V_app at θ (inf when the controller on that model destabilizes the plant or cannot be
        built from it)."""
        try:
            y = self._outputs(np.asarray(theta, dtype=float))
        except (UnstableClosedLoopError, SolverError, InputError, np.linalg.LinAlgError):
            return float("inf")
        return float(np.mean(np.sum(self.weight * (y - self._nominal) ** 2, axis=1)))
