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
from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc._jit import casadi_jit_options
from idmpc.control.excitation_plan import plan_with_requirement, solve_with_cuts, whitened
from idmpc.errors import InputError, UnsupportedError
from idmpc.nmpc.discretize import Linearizer
from idmpc.nmpc.problem import beyond_condensed, linear_stage, mpc_problem
from idmpc.qp.stage import condense, predict

__all__ = ["PlantExcitationMPC", "window_information"]


class _Functions:
    """CasADi functions of one model structure (θ symbolic: a new θ̂ needs no rebuild)."""

    def __init__(self, model, horizon: int, mpc_substeps: int):
        import casadi as ca

        p = model.plant
        n, m, d = p.n, p.m, model.n_params
        x, u, th = model._symbols()
        pdict = model._pdict(th)
        # the MPC's prediction and its linearization: (x, u, θ) → (x⁺, A, B)
        mpc_model = dataclasses.replace(model, substeps=mpc_substeps, _cache={})
        xn = mpc_model._discrete(x, u, th)
        step = ca.Function("lin", [x, u, th], [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)])
        T = horizon
        U = ca.MX.sym("U", m, T)
        TH = ca.MX.sym("th", d)
        Xk = ca.MX.sym("X", n, T)
        self.linearize = ca.Function("linearize", [Xk, U, TH],
                                     list(step.map(T, "serial")(Xk, U, ca.repmat(TH, 1, T))))
        # the stabilized predictor: the plant's state x (the data, or its prediction in the
        # plan), the predictor's x̂ and S = ∂x̂/∂θ; u is the applied input
        xh = ca.SX.sym("xh", n)
        S = ca.SX.sym("S", n, d)
        if model.feedback is not None:
            K = ca.DM(model.feedback[0])
            ua = u + K @ (x - xh)            # r − K(x̂ − x_op) with r = u + K(x − x_op)
        else:
            ua = u
        xhn = model._discrete(xh, ua, th)
        Sn = ca.jacobian(xhn, xh) @ S + ca.jacobian(xhn, th)
        xn_pred = model._discrete(x, u, th)
        y = model._output_expr(xh, pdict)
        sw = ca.DM(np.sqrt(model.weights))
        psi = ca.diag(sw) @ (ca.jacobian(y, xh) @ S + ca.jacobian(y, th))     # (ny, d), weighted
        self.psi = ca.Function("psi", [xh, S, th], [psi])
        self.advance = ca.Function("advance", [x, xh, S, u, th], [xn_pred, xhn, Sn])
        # the plan's ψ and ∂ψ/∂U by the chain rule along the plan: z = (x, x̂, vec S) with
        # z⁺ = Φ(z, u) and ψ = Ψ(z); per sample the small Jacobians Φ_z, Φ_u, Ψ_z, then
        # ∂z_k/∂U = Φ_z ∂z_{k−1}/∂U + Φ_u e_{k−1} in numpy (an SX graph of the whole plan's
        # Jacobian has 1.5 M instructions for the pendulum and costs 13 ms; this costs < 1 ms)
        z = ca.vertcat(x, xh, ca.vec(S))
        zn = ca.vertcat(xn_pred, xhn, ca.vec(Sn))
        zstep = ca.Function("zstep", [x, xh, S, u, th], [zn, ca.jacobian(zn, z), ca.jacobian(zn, u)])
        zs = ca.SX.sym("z", z.shape[0])
        zsplit = (zs[:n], zs[n:2 * n], ca.reshape(zs[2 * n:], n, d))
        zf = _compiled(ca.Function("zf", [zs, u, th], zstep(*zsplit, u, th)))
        pz = ca.vec(self.psi(*zsplit[1:], th))
        zpsi = _compiled(ca.Function("zpsi", [zs, th], [pz, ca.jacobian(pz, zs)]))
        Z0 = ca.MX.sym("z0", z.shape[0])
        Zs, Az, Bz = zf.mapaccum("plan", T, [0], [0])(Z0, U, ca.repmat(TH, 1, T))
        Pz, Jz = zpsi.map(T, "serial")(Zs, ca.repmat(TH, 1, T))
        self.plan = ca.Function("plan", [Z0, U, TH], [Pz, Jz, Az, Bz])
        zv = ca.Function("zv", [zs, u, th], [zstep(*zsplit, u, th)[0]])
        Zv = zv.mapaccum("values", T, [0], [0])(Z0, U, ca.repmat(TH, 1, T))
        self.plan_values = ca.Function("plan_values", [Z0, U, TH],
                                       [zpsi.map(T, "serial")(Zv, ca.repmat(TH, 1, T))[0]])
        self._past_funs = {}
        self._zh_step = None
        self.nz = int(z.shape[0])
        self.ny = model.n_outputs
        self.n, self.m, self.d, self.T = n, m, d, T


    def past(self, P: int):
        """Function (z0 = (x̂₀, vec S₀), X (n×(P−1)), U (m×(P−1)), θ) → (vec ψ of the first P−1
        samples (ny d × (P−1)), the predictor's (x̂, vec S) after them): the window's past,
        compiled once per length."""
        import casadi as ca

        if P not in self._past_funs:
            if self._zh_step is None:
                n, m, d = self.n, self.m, self.d
                zh, xj, uj = ca.SX.sym("zh", n + n * d), ca.SX.sym("x", n), ca.SX.sym("u", m)
                th = ca.SX.sym("th", d)
                xh, S = zh[:n], ca.reshape(zh[n:], n, d)
                _, xhn, Sn = self.advance(xj, xh, S, uj, th)
                outs = [ca.vertcat(xhn, ca.vec(Sn)), ca.vec(self.psi(xh, S, th))]
                self._zh_step = _compiled(ca.Function("zh_step", [zh, xj, uj, th], outs))
            Z0 = ca.MX.sym("z0", self.n + self.n * self.d)
            X, U = ca.MX.sym("X", self.n, P - 1), ca.MX.sym("U", self.m, P - 1)
            TH = ca.MX.sym("th", self.d)
            Zs, Ps = self._zh_step.mapaccum("past", P - 1)(Z0, X, U, ca.repmat(TH, 1, P - 1))
            self._past_funs[P] = ca.Function("past", [Z0, X, U, TH], [Ps, Zs[:, -1]])
        return self._past_funs[P]


def _compiled(fun):
    """``fun`` compiled to C by the system compiler (once per structure, ~1 s; evaluated 5–10×
    faster than CasADi's virtual machine), or ``fun`` itself where no compiler works."""
    import casadi as ca

    try:
        out = ca.Function(fun.name(), fun.sx_in(), fun.call(fun.sx_in()), casadi_jit_options(("-O1",)))
        out(*[np.zeros(fun.size_in(i)) for i in range(fun.n_in())])   # fail here, not in a step
        return out
    except Exception:      # no compiler: interpreted (slower, same numbers to rounding)
        return fun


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


@dataclass(eq=False)
class PlantExcitationMPC:
    """The plant's MPC on the model θ̂ with an information requirement over a sliding window.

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
    records : list
        One dict per sample, as :class:`~idmpc.control.excitation.ExcitationMPC`'s, with the
        share of R required at that sample (``fraction``; the plan holds fraction · R, and
        ``lambda_min`` is relative to it).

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
    records: list = field(default_factory=list, repr=False)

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
            self.model._cache[key] = _Functions(self.model, T, int(s.substeps))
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

    def set_model(self, model, *, x_history=None, u_history=None) -> None:
        """Predict with ``model`` (θ̂) from now on: its MPC problem (the DARE terminal weight at
        θ̂) is rebuilt, the compiled functions are not, and the window's past information is
        re-evaluated in θ̂ from the data.

        Parameters
        ----------
        model : PlantModel
            The new prediction model at θ̂.
        x_history, u_history : array_like, shapes (t, n) and (t, m), optional
            The states the MPC acted on and the inputs applied, oldest first: they replace
            the controller's own record of the data (default: keep it).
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
        if x_history is not None:
            X = np.asarray(x_history, float).reshape(-1, n)
            Uh = np.asarray(u_history, float).reshape(-1, m)
            if X.shape[0] != Uh.shape[0]:
                raise InputError("x_history and u_history must have as many samples", field="x_history")
            self._hx, self._hu = list(X), list(Uh)
        elif not hasattr(self, "_hx"):
            self._hx, self._hu = [], []
        self._plan = None
        self._memo = self._pred = self._inc = None

    # ------------------------------------------------------------- information
    def _z(self, x) -> np.ndarray:
        xh, S = self._predictor(x)[:2]
        return np.concatenate([x, xh, S.ravel(order="F")])

    def _predictor(self, x):
        """The re-identification's predictor at the current sample, for the window that ends
        with the plan: started at the window's first data sample (x̂ = x there, S = 0) and
        run over the data since. Returns (x̂_t, S_t, Σ_past ψᵀψ, past samples), once per sample.

        The re-identification restarts its predictor at each window's first state, so a
        predictor run continuously would count a sensitivity transient it never sees; the
        window's past is therefore re-run every sample, by one compiled rollout of fixed
        length once the window is full."""
        if self._pred is not None:
            return self._pred
        f, th = self._f, self._theta
        n, d = f.n, f.d
        P = max(self.window - self.T, 1)                     # past samples, the current one last
        Xd = [*self._hx[-(P - 1):], x] if P > 1 else [x]
        Ud = self._hu[-(P - 1):] if P > 1 else []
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
            inc = self._inc
            if inc is None or inc[0] != th.tobytes() or inc[1] > k - 1:
                inc = (th.tobytes(), 0, Xd[0].copy(), np.zeros((n, d)), np.zeros((d, d)))
            _, c, xh, S, past = inc
            for xt, ut in zip(Xd[c:k - 1], Ud[c:k - 1], strict=True):
                p = np.asarray(f.psi(xh, S, th))
                past = past + p.T @ p
                _, xh, S = (np.asarray(v) for v in f.advance(xt, xh, S, ut, th))
                xh = xh.ravel()
            self._inc = (th.tobytes(), k - 1, xh, S, past)
        now = np.asarray(f.psi(xh, S, th))
        info = past + now.T @ now
        self._pred = (xh, S, info, k)
        return self._pred

    def _plan_psi(self, x, U, jacobian: bool = True):
        """ψ of the T planned samples (T, ny, d) and, with ``jacobian``, ∂ψ/∂U (T, d, ny, T m)
        (vec order: output j fastest, then parameter i, then sample k), memoized on U."""
        key = (x.tobytes(), U.tobytes())
        if self._memo is not None and self._memo[0] == key and (self._memo[1][1] is not None or not jacobian):
            return self._memo[1]
        f, T = self._f, self.T
        Ucol = U.reshape(T, f.m).T
        if not jacobian:
            Pz = np.asarray(f.plan_values(self._z(x), Ucol, self._theta))
            out = (self._blocks(Pz), None)
            self._memo = (key, out)
            return out
        Pz, Jz, Az, Bz = (np.asarray(v) for v in f.plan(self._z(x), Ucol, self._theta))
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
        self._memo = (key, out)
        return out

    def _blocks(self, Pz) -> np.ndarray:
        """(ny d, T) of vec ψ per sample → (T, ny, d)."""
        f = self._f
        return Pz.T.reshape(self.T, f.d, f.ny).transpose(0, 2, 1)

    def _past_information(self) -> np.ndarray:
        return self._predictor(self._x)[2]

    def information(self, x, U) -> np.ndarray:
        """I_W: the past W − T samples' ψ and the T planned ones (the nonlinear predictor).

        Parameters
        ----------
        x : array_like, shape (n,)
            The state the plan starts from.
        U : array_like, shape (T m,)
            The planned inputs, stage by stage.

        Returns
        -------
        ndarray, shape (d, d)
            The information matrix I_W of the window.
        """
        Psi, _ = self._plan_psi(np.asarray(x, float), np.asarray(U, float), jacobian=False)
        return self._past_information() + np.einsum("tjd,tje->de", Psi, Psi)

    def _residual(self, x, U0, v):
        Psi, J = self._plan_psi(x, np.asarray(U0, float))
        c0 = float(v @ self._past_information() @ v)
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

    def step(self, x) -> np.ndarray:
        """One sample of the excitation MPC.

        Parameters
        ----------
        x : array_like, shape (n,)
            The measured state x_t.

        Returns
        -------
        ndarray, shape (m,)
            The input u_t.
        """
        x = _checks.vector(x, "x", length=self._f.n)
        self._x = x
        T, m = self.T, self._f.m
        if self._plan is None:
            shifted, Xbar, Ubar = None, np.tile(x, (T + 1, 1)), np.zeros((T, m))
        else:
            Xp, Up = self._plan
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
            held = max(0.0, float(whitened(self._L, self._past_information())[0][0]))
            frac = min(1.0 + self.margin, held + self.catch_up * T / self.window)
            U, rec = plan_with_requirement(
                H, g, self._lo, self._hi, None if shifted is None else Ubar.ravel(), np.sqrt(frac) * self._L,
                lambda V: self.information(x, V), lambda V, v: self._residual(x, V, v), rounds=self.rounds,
                tol=self.tol)
            rec["fraction"] = frac
        if U is None:
            U, _, status = solve_with_cuts(H, g, self._lo, self._hi, None)
            if U is None:
                U = Ubar.ravel()
                rec["solver"] = status
        self._plan = (predict(lq, x, U), U.reshape(T, m))
        u = np.clip(self._plan[1][0], self.problem.u_lower, self.problem.u_upper)
        self.records.append(rec)
        self._hx.append(x)
        self._hu.append(np.asarray(u, float))
        keep = max(self.window - self.T, 1)          # only the window's past is ever read
        if len(self._hx) > keep:
            del self._hx[:-keep], self._hu[:-keep]
        self._memo = self._pred = None
        return u
