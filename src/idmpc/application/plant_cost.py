"""V_app for a nonlinear plant whose application is its own MPC.

The plant's physical parameters θ (a :class:`~idmpc.identification.plant.PlantModel`'s free
parameters) enter the MPC's prediction model. V_app(θ) measures how much the closed loop
degrades when the MPC is built on θ instead of θ₀:

* ``"controller"`` semantics (the default, as for the linear MPC applications): the true
  plant θ₀ in closed loop with the MPC of θ, against the loop with the MPC of θ₀;
* ``"model"`` semantics: the MPC of θ₀ on the plant θ, against the plant θ₀.

V_app(θ) = (1/K) Σ_k Σ_i ((x_θ,i(k) − x_θ₀,i(k)) / s_i)² over the K samples of the task, with s
the plant's state scales (so states of different units count alike), and V_app = inf when the
loop fails or diverges. Every evaluation is one compiled closed loop
(:meth:`~idmpc.nmpc.kernel.KernelMPC.closed_loop`) of the controller re-parametrized at run
time (:meth:`~idmpc.nmpc.kernel.KernelMPC.with_parameters`: nothing is recompiled), about a
millisecond for a few hundred samples; without numba the OSQP engine's Python loop runs instead.

The object has the interface of :class:`~idmpc.application.ApplicationCost` (``theta0``,
``n_params``, ``__call__``, ``evaluate_many``), so the Hessian estimators and the boundary
search apply unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc.application.cost import evaluate_rows
from idmpc.errors import IdmpcError, InputError, UnsupportedError
from idmpc.nmpc import make_controller
from idmpc.sim.nonlinear import simulate_mpc

__all__ = ["PlantApplicationCost"]


@dataclass(frozen=True, eq=False)
class PlantApplicationCost:
    """V_app(θ) of a plant's own MPC (see the module docstring).

    Parameters
    ----------
    model : PlantModel
        The plant at θ₀ and the names of θ.
    settings : NMPCSettings
        The MPC (its target, weights, horizon, bounds).
    x0 : array_like, shape (n,)
        Initial state of the task.
    steps : int
        Samples K of the task.
    semantics : {"controller", "model"}
    substeps : int
        RK4 substeps of the true plant's integration.
    engine : {"auto", "kernel", "osqp"}
    """

    model: object
    settings: object
    x0: np.ndarray
    steps: int
    semantics: str = "controller"
    substeps: int = 20
    engine: str = "auto"
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        if self.semantics not in ("controller", "model"):
            raise InputError(f"semantics must be 'controller' or 'model', got {self.semantics!r}",
                             field="semantics")
        object.__setattr__(self, "x0", _checks.vector(self.x0, "x0", length=self.model.plant.n))
        _checks.integer(self.steps, "steps", minimum=1)
        base = self._run(self.theta0)
        if base is None:
            raise InputError("the task fails with the MPC of θ₀ on the plant θ₀ (its closed loop does not "
                             "complete): no application to compare against", field="settings")
        self._cache["base"] = base

    def __getstate__(self):   # the compiled controller is rebuilt in a worker, not pickled
        state = dict(self.__dict__)
        state["_cache"] = {"base": self._cache.get("base")}
        return state

    @property
    def theta0(self) -> np.ndarray:
        return np.asarray(self.model.theta, dtype=float)

    @property
    def n_params(self) -> int:
        return self.model.n_params

    def _controller(self):
        ctrl = self._cache.get("ctrl")
        if ctrl is None:
            ctrl = make_controller(self.model.plant, self.settings, engine=self.engine)
            self._cache["ctrl"] = ctrl
        return ctrl

    def _run(self, theta) -> np.ndarray | None:
        """The closed loop's states (K + 1, n) for θ, or None when it fails."""
        changes = dict(zip(self.model.free, np.asarray(theta, float).tolist(), strict=True))
        plant0 = self.model.plant
        base = self._controller()
        try:
            if self.semantics == "controller":
                ctrl, truth = (base.with_parameters(**changes) if hasattr(base, "with_parameters") else None,
                               plant0)
            else:
                ctrl, truth = base, plant0.with_parameters(**changes)
            if ctrl is None:   # the OSQP engine: a new controller for the model θ
                ctrl = make_controller(plant0.with_parameters(**changes), self.settings, engine="osqp")
            run = None
            if hasattr(ctrl, "closed_loop"):
                try:
                    run = ctrl.closed_loop(self.x0, self.steps, true_plant=truth, substeps=self.substeps)
                except UnsupportedError:   # an output reference over time: the Python loop below
                    run = None
            if run is None:
                run = simulate_mpc(ctrl.plant, ctrl, self.x0, self.steps, true_plant=truth,
                                   substeps=self.substeps)
        except (IdmpcError, ValueError, np.linalg.LinAlgError):
            return None
        if run.status != "completed" or not np.all(np.isfinite(run.x)):
            return None
        return run.x

    def __call__(self, theta) -> float:
        """V_app(θ) (inf when the closed loop fails)."""
        theta = _checks.vector(theta, "theta", length=self.n_params)
        x = self._run(theta)
        if x is None:
            return float("inf")
        scale = np.asarray(self.model.plant.x_scale, float)
        d = (x[1:] - self._cache["base"][1:]) / scale
        wrap = tuple(getattr(self.settings, "wrap", ()) or ())
        for i in wrap:   # an angle a full turn away is the same angle
            d[:, i] = ((d[:, i] * scale[i] + np.pi) % (2 * np.pi) - np.pi) / scale[i]
        return float(np.mean(np.sum(d**2, axis=1)))

    def evaluate_many(self, thetas, *, jobs: int = 1) -> np.ndarray:
        """V_app at each row of ``thetas`` (K, d), through the parallel map.

        Parameters
        ----------
        thetas : array_like, shape (K, d)
            One parameter vector per row.
        jobs : int
            Worker processes (1: serial, -1: every core).

        Returns
        -------
        ndarray, shape (K,)
            V_app(θ) per row (inf where the closed loop diverged).
        """
        return evaluate_rows(self, thetas, jobs)
