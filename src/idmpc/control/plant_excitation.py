"""MPC with excitation for a nonlinear plant: its own MPC keeps its closed-loop data informative.

The controller is the plant's MPC (the :class:`~idmpc.nmpc.problem.MPCProblem` of its
settings: weights, target, wrapped angles, DARE terminal weight, input bounds) on the model
θ̂, linearized once per sample along the shifted previous plan and condensed into the
planned inputs U, with the information requirement of
:class:`~idmpc.control.excitation.ExcitationMPC` over a sliding window,

    I_W(U) = Σ_{t in window} ψ_tᵀ W ψ_t ⪰ R,

where ψ_t = ∂ŷ_t/∂θ is the sensitivity of the predictor that re-identifies the plant from
its operating data: the simulation (output error) of the model from the window's first
state, *stabilized* by a fixed state feedback K around x_op when one is given (the upright
pendulum). The data are the applied u_t and the state x_t the MPC acted on; the predictor's
input is r_t = u_t + K (x_t − x_op) with u = r − K (x̂ − x_op) on its own state x̂ (a wrong θ
gives a bounded prediction error instead of a diverging one): it is
:class:`~idmpc.identification.PlantModel` with ``feedback = (K, x_op)``.

The tangent cuts of the linear controller are taken on the planned ψ's linearization in U
(CasADi's exact Jacobian), and every cutting-plane round re-evaluates the candidate plan's
information through the nonlinear predictor: ``lambda_min`` in each record is the planned
window's true smallest whitened eigenvalue in the model θ̂.

The window's past is that of the re-identification: the predictor started at the window's
first sample (x̂ = x there, zero sensitivity) and run over the data since, re-run every sample
and re-evaluated at a new θ̂ after :meth:`PlantExcitationMPC.set_model`
(:func:`window_information`: the exact information of a window of data).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.control.excitation_plan import plan_with_requirement, solve_with_cuts, whitened
from idmpc.control.plant_excitation_functions import ExcitationFunctions
from idmpc.errors import InputError, UnsupportedError
from idmpc.nmpc.discretize import Linearizer
from idmpc.nmpc.problem import beyond_condensed, linear_stage, mpc_problem
from idmpc.qp.stage import condense, predict

__all__ = ["PlantExcitationMPC", "PlantExcitationState", "window_information"]


def window_information(model, x, u) -> np.ndarray:
    """Σ ψ_tᵀ W ψ_t of a window of operating data for the stabilized predictor (the
    information the window's re-identification has, in the model's θ).

    Parameters
    ----------
    model : PlantModel
        θ, the measured quantities and their weights, the predictor's ``feedback``.
    x : array_like, shape (N, n)
        The states the controller acted on (x[0] starts the predictor).
    u : array_like, shape (N, m)
        The applied inputs.

    Returns
    -------
    ndarray, shape (d, d)
    """
    X = _checks.matrix(x, "x")
    Uv = model._inputs(u)
    if X.shape != (Uv.shape[0], model.plant.n):
        raise InputError(f"x must have shape ({Uv.shape[0]}, {model.plant.n}), got {X.shape}", field="x")
    r = predictor_input(model, X, Uv)
    _, psi, _ = dataclasses.replace(model, x0=tuple(X[0])).simulate(r, jacobian=True)
    W = model.weights
    return np.einsum("tjd,j,tje->de", psi, W, psi)


def predictor_input(model, X, U) -> np.ndarray:
    """r_t = u_t + K (x_t − x_op): the stabilized predictor's input from the data.

    Parameters
    ----------
    model : PlantModel
        Its ``feedback`` (K, x_op), or None (then r = u).
    X : ndarray, shape (N, n)
        States.
    U : ndarray, shape (N, m)
        Applied inputs.

    Returns
    -------
    ndarray, shape (N, m)
    """

    if model.feedback is None:
        return U
    K, xop = model.feedback
    return U + (X - xop) @ K.T


@dataclass(frozen=True, eq=False)
class PlantExcitationState:
    """What the excitation MPC of a plant carries from one sample to the next.

    Attributes
    ----------
    x_data, u_data : tuple of ndarray
        The states the MPC acted on and the inputs it applied over the window's past (its last
        max(W − T, 1) samples), oldest first: the data the re-identification's predictor runs on.
    plan : (ndarray, ndarray), optional
        The last sample's predicted states (T+1, n) and planned inputs (T, m).
    predictor : tuple, optional
        While the window fills, the predictor's run over the data so far (θ̂, the samples run,
        x̂, S and their information): what the data give, kept so that each sample advances it
        by one sample; ignored for another θ̂.
    """

    x_data: tuple = ()
    u_data: tuple = ()
    plan: tuple | None = None
    predictor: tuple | None = None


@dataclass(eq=False)
class PlantExcitationMPC:
    """The plant's MPC on the model θ̂ with an information requirement over a sliding window.

    ``state = mpc.initial_state()``, then ``u, state, record = mpc.step(state, x)`` (the
    shape of every idmpc controller's step); the record is a dict as
    :class:`~idmpc.control.excitation.ExcitationMPC`'s, with the share of R required at that
    sample (``fraction``; the plan holds fraction · R, and ``lambda_min`` is relative to it).

    Parameters
    ----------
    model : PlantModel
        θ̂, the measured quantities and their noise (weights), and the predictor's stabilizing
        ``feedback`` (K, x_op) (see the module docstring). Update it with :meth:`set_model`.
    settings : NMPCSettings
        The plant's MPC (one SQP iteration, trajectory linearization, RK4; its cost, target,
        wrapped angles, terminal weight and input bounds).
    window : int
        W ≥ horizon: the samples whose information must meet ``requirement``.
    requirement : ndarray (d, d) or None
        R in units of Σ ψᵀWψ (W the inverse noise variances: λ₀ = 1); None: the plain MPC.
    rounds : int
        Cutting-plane rounds per sample.
    tol : float
        Met when the smallest whitened eigenvalue is ≥ 1 − tol.
    catch_up : float
        A window short of R (the start, after a model update) is required to gain at most
        ``catch_up`` times the average rate R/W per planned sample beyond what its past holds;
        the record's ``fraction`` is the share of R required at that sample.
    margin : float
        The plan is required to hold (1 + margin) R: each sample re-plans for the window that
        ends with its horizon, and may trade away information of samples an earlier window
        counted; the margin keeps every realized window at R (measured on the upright
        pendulum: without it realized windows fell up to 3 % short).

    Raises
    ------
    UnsupportedError
        The settings have a feature the condensed controller does not cover (output costs,
        rates, state or general constraints, LTI or ZOH linearization).
    """

    model: object
    settings: object
    window: int
    requirement: np.ndarray | None = None
    rounds: int = 4
    tol: float = 1e-6
    catch_up: float = 5.0
    margin: float = 0.05

    def __post_init__(self):
        s = self.settings
        why = beyond_condensed(s)
        if why:
            raise UnsupportedError("the excitation MPC does not cover " + ", ".join(why)
                                   + " of the plant's MPC", field="mpc")
        if abs(float(s.Ts) - float(self.model.Ts)) > 1e-12:
            raise InputError(f"the model's Ts = {self.model.Ts} must equal the MPC's Ts = {s.Ts}", field="Ts")
        T = int(s.horizon)
        self.window = _checks.integer(self.window, "window", minimum=T)
        self.catch_up = _checks.positive(self.catch_up, "catch_up")
        self.margin = _checks.positive(self.margin, "margin", allow_zero=True)
        self.T = T
        if self.requirement is not None:
            self.set_requirement(self.requirement)
        key = ("excitation-functions", T, int(s.substeps))
        if key not in self.model._cache:       # one build per structure and horizon
            self.model._cache[key] = ExcitationFunctions(self.model, T, int(s.substeps))
        self._f = self.model._cache[key]
        if self.window - T > 1:
            self._f.past(self.window - T)      # compiled now, not in the middle of operation
        self.set_model(self.model)

    # ------------------------------------------------------------------ model
    def set_requirement(self, requirement) -> None:
        """Require another information from the next sample on.

        Parameters
        ----------
        requirement : array_like, shape (d, d)
            The information the window must hold (positive definite).
        """
        R = _checks.matrix(requirement, "requirement", shape=(self.model.n_params,) * 2)
        R = 0.5 * (R + R.T)
        try:
            self._L = np.linalg.cholesky(R)
        except np.linalg.LinAlgError:
            raise InputError("requirement must be positive definite", field="requirement") from None
        self.requirement = R

    def set_model(self, model) -> None:
        """Predict with ``model`` (θ̂) from now on: its MPC problem (the DARE terminal weight at
        θ̂) is rebuilt, the compiled functions are not; a state's past information is
        re-evaluated in θ̂ from its data (start its plan afresh: :meth:`initial_state` over its
        data).

        Parameters
        ----------
        model : PlantModel
            The new prediction model at θ̂.
        """
        if model.structure != self.model.structure or tuple(model.names) != tuple(self.model.names):
            raise InputError("set_model needs a model of the same structure", field="model")
        self.model = model
        self._theta = model.theta
        lin = Linearizer(model.plant, self.settings.Ts, substeps=self.settings.substeps, horizon=1, jit=False)
        self.problem = pb = mpc_problem(model.plant, self.settings, lin)
        n, m = pb.n, pb.m
        self._base = linear_stage(pb, np.eye(n), np.zeros((n, m)))
        self._lo = np.tile(pb.u_lower, self.T)
        self._hi = np.tile(pb.u_upper, self.T)
        self._memo = self._pred = None

    def initial_state(self, x_history=None, u_history=None) -> PlantExcitationState:
        """A state with the data ``x_history``, ``u_history`` (none: the first sample next).

        Parameters
        ----------
        x_history, u_history : array_like, shapes (t, n) and (t, m), optional
            The states the MPC acted on and the inputs applied, oldest first.

        Returns
        -------
        PlantExcitationState
        """
        if x_history is None:
            return PlantExcitationState()
        n, m = self._f.n, self._f.m
        X = np.asarray(x_history, float).reshape(-1, n)
        Uh = np.asarray(u_history, float).reshape(-1, m)
        if X.shape[0] != Uh.shape[0]:
            raise InputError("x_history and u_history must have as many samples", field="x_history")
        keep = max(self.window - self.T, 1)          # only the window's past is ever read
        return PlantExcitationState(tuple(X[-keep:]), tuple(Uh[-keep:]))

    # ------------------------------------------------------------- information
    def _z(self, state, x) -> np.ndarray:
        xh, S = self._predictor(state, x)[:2]
        return np.concatenate([x, xh, S.ravel(order="F")])

    def _predictor(self, state: PlantExcitationState, x):
        """The re-identification's predictor at the current sample, for the window that ends
        with the plan: started at the window's first data sample (x̂ = x there, S = 0) and
        run over the data since. Returns (x̂_t, S_t, Σ_past ψᵀψ, past samples), once per sample.

        The re-identification restarts its predictor at each window's first state, so a
        predictor run continuously would count a sensitivity transient it never sees; the
        window's past is therefore re-run every sample, by one compiled rollout of fixed
        length once the window is full. Cached per (state, x) for the sample's many calls."""
        key = x.tobytes()
        if self._pred is not None and self._pred[0] is state and self._pred[1] == key:
            return self._pred[2]
        f, th = self._f, self._theta
        n, d = f.n, f.d
        P = max(self.window - self.T, 1)                     # past samples, the current one last
        Xd = [*state.x_data[-(P - 1):], x] if P > 1 else [x]
        Ud = list(state.u_data[-(P - 1):]) if P > 1 else []
        k = len(Xd)
        if k == P and P > 1:
            psis, z = f.past(P)(np.concatenate([Xd[0], np.zeros(n * d)]), np.array(Xd[:-1]).T,
                                np.array(Ud).T, th)
            z = np.asarray(z).ravel()
            xh, S = z[:n], z[n:].reshape(n, d, order="F")
            Ps = np.asarray(psis).T.reshape(P - 1, d, f.ny).transpose(0, 2, 1)
            past = np.einsum("tjd,tje->de", Ps, Ps)
        else:
            # the window not yet full starts at the first sample, which stays its start until
            # it is full: the predictor advances over the new samples only
            inc = state.predictor
            if inc is None or inc[0] != th.tobytes() or inc[1] > k - 1:
                inc = (th.tobytes(), 0, Xd[0].copy(), np.zeros((n, d)), np.zeros((d, d)))
            _, c, xh, S, past = inc
            for xt, ut in zip(Xd[c:k - 1], Ud[c:k - 1], strict=True):
                p = np.asarray(f.psi(xh, S, th))
                past = past + p.T @ p
                _, xh, S = (np.asarray(v) for v in f.advance(xt, xh, S, ut, th))
                xh = xh.ravel()
            inc = (th.tobytes(), k - 1, xh, S, past)
        now = np.asarray(f.psi(xh, S, th))
        info = past + now.T @ now
        self._pred = (state, key, (xh, S, info, k), inc if not (k == P and P > 1) else None)
        return self._pred[2]

    def _plan_psi(self, state, x, U, jacobian: bool = True):
        """ψ of the T planned samples (T, ny, d) and, with ``jacobian``, ∂ψ/∂U (T, d, ny, T m)
        (vec order: output j fastest, then parameter i, then sample k), memoized on U."""
        key = (x.tobytes(), U.tobytes())
        if (self._memo is not None and self._memo[0] is state and self._memo[1] == key
                and (self._memo[2][1] is not None or not jacobian)):
            return self._memo[2]
        f, T = self._f, self.T
        Ucol = U.reshape(T, f.m).T
        if not jacobian:
            Pz = np.asarray(f.plan_values(self._z(state, x), Ucol, self._theta))
            out = (self._blocks(Pz), None)
            self._memo = (state, key, out)
            return out
        Pz, Jz, Az, Bz = (np.asarray(v) for v in f.plan(self._z(state, x), Ucol, self._theta))
        nz, p = f.nz, Pz.shape[0]
        Az = Az.reshape(nz, T, nz).transpose(1, 0, 2)
        Bz = Bz.reshape(nz, T, f.m).transpose(1, 0, 2)
        Jz = Jz.reshape(p, T, nz).transpose(1, 0, 2)
        G = np.zeros((nz, T * f.m))
        J = np.empty((T, p, T * f.m))
        for k in range(T):              # z_{k+1} = Φ(z_k, u_k): ψ_{t+k+1} sees u_t … u_{t+k}
            G = Az[k] @ G
            G[:, k * f.m:(k + 1) * f.m] += Bz[k]
            J[k] = Jz[k] @ G
        out = (self._blocks(Pz), J.reshape(T, f.d, f.ny, T * f.m))
        self._memo = (state, key, out)
        return out

    def _blocks(self, Pz) -> np.ndarray:
        """(ny d, T) of vec ψ per sample → (T, ny, d)."""
        f = self._f
        return Pz.T.reshape(self.T, f.d, f.ny).transpose(0, 2, 1)

    def information(self, state: PlantExcitationState, x, U) -> np.ndarray:
        """I_W: the past W − T samples' ψ and the T planned ones (the nonlinear predictor).

        Parameters
        ----------
        state : PlantExcitationState
            The controller's state (the window's past data).
        x : array_like, shape (n,)
            The state the plan starts from.
        U : array_like, shape (T m,)
            The planned inputs, stage by stage.

        Returns
        -------
        ndarray, shape (d, d)
            The information matrix I_W of the window.
        """
        x = np.asarray(x, float)
        Psi, _ = self._plan_psi(state, x, np.asarray(U, float), jacobian=False)
        return self._predictor(state, x)[2] + np.einsum("tjd,tje->de", Psi, Psi)

    def _residual(self, state, x, U0, v):
        Psi, J = self._plan_psi(state, x, np.asarray(U0, float))
        c0 = float(v @ self._predictor(state, x)[2] @ v)
        r0 = (Psi @ v).ravel()                                    # (T ny,)
        Jr = np.einsum("i,kijp->kjp", v, J).reshape(-1, J.shape[-1])
        return c0, r0, Jr

    # ------------------------------------------------------------------ step
    def _qp(self, x, Xbar, Ubar):
        """The tracking QP in U, linearized along the shifted previous plan (Xbar (T+1, n) with
        Xbar[0] = x, Ubar (T, m)), as the OSQP engine does: the plan's states are the last QP's
        prediction, not a re-simulation (which an unstable plant amplifies over the horizon)."""
        f, pb, T = self._f, self.problem, self.T
        Fk, A, B = self._f.linearize(Xbar[:T].T, Ubar.T, self._theta)
        A = np.asarray(A).reshape(f.n, T, f.n).transpose(1, 0, 2)     # (T, n, n)
        B = np.asarray(B).reshape(f.n, T, f.m).transpose(1, 0, 2)
        c = np.asarray(Fk).T - np.einsum("kab,kb->ka", A, Xbar[:T]) - np.einsum("kab,kb->ka", B, Ubar)
        lq = dataclasses.replace(self._base, A=A, B=B, c=c)
        ref = pb.references(Xbar)
        q = -np.einsum("kab,kb->ka", lq.Q, ref)                       # the ½ convention: Q is 2·Q
        r = -np.einsum("kab,ka->kb", lq.M, ref[:T])
        H, Gx0, Gq, g0 = condense(lq)
        return H, Gx0 @ x + Gq @ q.ravel() + r.ravel() + g0, lq

    def step(self, state: PlantExcitationState, x) -> tuple[np.ndarray, PlantExcitationState, dict]:
        """One sample of the excitation MPC.

        Parameters
        ----------
        state : PlantExcitationState
            The controller's state (:meth:`initial_state`, or the last step's).
        x : array_like, shape (n,)
            The measured state x_t.

        Returns
        -------
        u : ndarray, shape (m,)
            The input u_t.
        state : PlantExcitationState
            The next state.
        record : dict
            The sample's excitation (see the class docstring).
        """
        x = _checks.vector(x, "x", length=self._f.n)
        T, m = self.T, self._f.m
        if state.plan is None:
            shifted, Xbar, Ubar = None, np.tile(x, (T + 1, 1)), np.zeros((T, m))
        else:
            Xp, Up = state.plan
            Ubar = shifted = np.vstack([Up[1:], Up[-1:]])
            Xbar = np.vstack([x, Xp[2:], Xp[-1:]])
        H, g, lq = self._qp(x, Xbar, Ubar)
        U, rec = None, {"excitation": False, "feasible": True, "lambda_min": None, "rounds": 0}
        if self.requirement is not None:
            # the plan owes at most catch_up × the window's average rate of information (R/W
            # per sample) beyond what the past already holds: a window short of it (the start,
            # a model update that re-evaluates the past in the new θ̂, informative samples
            # leaving the window) is brought back over several horizons, not within one (an
            # unstable plant driven to inject a window's deficit in one horizon is knocked over)
            held = max(0.0, float(whitened(self._L, self._predictor(state, x)[2])[0][0]))
            frac = min(1.0 + self.margin, held + self.catch_up * T / self.window)
            U, rec = plan_with_requirement(
                H, g, self._lo, self._hi, None if shifted is None else Ubar.ravel(), np.sqrt(frac) * self._L,
                lambda V: self.information(state, x, V), lambda V, v: self._residual(state, x, V, v),
                rounds=self.rounds, tol=self.tol)
            rec["fraction"] = frac
        if U is None:
            U, _, status = solve_with_cuts(H, g, self._lo, self._hi, None)
            if U is None:
                U = Ubar.ravel()
                rec["solver"] = status
        plan = (predict(lq, x, U), U.reshape(T, m))
        u = np.clip(plan[1][0], self.problem.u_lower, self.problem.u_upper)
        inc = state.predictor
        if self.requirement is not None:        # the predictor's run over the data, for the next state
            self._predictor(state, x)
            inc = self._pred[3]
        keep = max(self.window - self.T, 1)          # only the window's past is ever read
        new = PlantExcitationState((*state.x_data, x)[-keep:], (*state.u_data, np.asarray(u, float))[-keep:],
                                   plan, inc)
        self._memo = self._pred = None
        return u, new, rec
