"""Where the LTI variant is valid: its plan checked against the nonlinear model.

The thesis's LTI variant linearizes once per sample, at (x_t, u_{t−1}), and holds that
model over the whole horizon. Near an equilibrium that is as good as the trajectory
linearization and cheaper; over a large motion (a swing-up) the held model predicts
nothing like the plant, and the MPC fails without saying so (the swing-up's cost went
from 30 998 to 428 668). :class:`LTIMonitor` rolls the planned inputs through the
controller's own nonlinear discrete model (RK4, its substeps) and measures how far the
LTI plan's states are from that rollout, in units of the states' scales; where the
deviation exceeds ``NMPCSettings.lti_tolerance`` the engines solve that sample again
with the model linearized along the trajectory, and count it (``relinearized``).
"""

from __future__ import annotations

import numpy as np

from idmpc.nmpc.discretize import rk4_function

__all__ = ["LTIMonitor"]


class LTIMonitor:
    """The LTI plan's deviation from the nonlinear rollout of its inputs.

    Parameters
    ----------
    plant : Plant
    settings : NMPCSettings
        Ts, horizon, substeps and ``lti_tolerance`` are read.

    module : generated kernel module, optional
        The compiled engine's module: the rollout then runs compiled through the plant's
        generated RK4 map (``lti_deviation``, microseconds); else through CasADi.
    """

    def __init__(self, plant, settings, module=None):
        self.tolerance = float(settings.lti_tolerance)
        self._scale = np.asarray(plant.x_scale, float)
        self._Ts = float(settings.Ts)
        self._mod = module
        if module is None:
            self._roll = rk4_function(plant, settings.Ts, settings.substeps).mapaccum(int(settings.horizon))
        else:
            n, m = plant.n, plant.m
            self._par = np.array([float(plant.parameters[k]) for k in module.PARAMETERS])
            self._buf = (np.zeros((1, n)), np.zeros((1, m)), np.zeros((1, n, n)), np.zeros((1, n, m)),
                         np.zeros((1, n)))

    def deviation(self, x0, u_plan, x_plan) -> float:
        """max over stages and states of |x_plan − rollout| / x_scale (x_plan (T+1, n) from
        x0, u_plan (T, m))."""
        if self._mod is not None:
            return float(self._mod.lti_deviation(np.ascontiguousarray(x0, dtype=float), u_plan, x_plan,
                                                 self._Ts, self._par, self._scale, *self._buf))
        X = np.asarray(self._roll(np.asarray(x0, float), np.asarray(u_plan, float).T)).T   # (T, n)
        return float(np.max(np.abs(X - x_plan[1:]) / self._scale))

    def valid(self, x0, u_plan, x_plan) -> bool:
        """Whether the LTI plan is within the tolerance of the nonlinear model."""
        return self.deviation(x0, u_plan, x_plan) <= self.tolerance
