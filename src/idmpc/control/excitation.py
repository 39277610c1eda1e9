"""MPC with excitation for an output-error model: tracking that keeps its own data informative.

The controller tracks a reference with the model G(q, θ̂) = B/F (an output-error model,
θ = (b, f)) and, over a sliding window of W samples that ends with its horizon, keeps the
information of the closed loop's own data above a requirement,

    I_W(U) = Σ_{t in window} ψ_t ψ_tᵀ ⪰ R,      ψ_t = ∂ŷ_t/∂θ = [q^{-k}/F u ; −q^{-k} B/F² u],

with R = κ (γ λ₀ χ²_α / 2) V''_app: the information that makes the window's prediction-error
estimate good enough for the application with probability α (theory §5), κ ≥ 1 a margin.
ψ is a linear filter of u, so the part of I_W the planned inputs U contribute is quadratic
in U, and I_W(U) ⪰ R is not convex. It is handled as Larsson, Annergren, Hjalmarsson et al.
(ECC 2013) suggest, by a convex inner approximation, here by tangent cuts: along a direction
v, g_v(U) = vᵀI_W(U)v is a convex quadratic, so its tangent at any point U₀ lies below it,
and the linear constraint g_v(U₀) + ∇g_v(U₀)ᵀ(U − U₀) ≥ vᵀRv implies g_v(U) ≥ vᵀRv. Each
sample solves the tracking QP with the cuts along the whitened eigen-directions of the
shifted previous plan, then adds the cuts of its own solution where the LMI still fails
(a cutting-plane loop, a few rounds): every solution meets the requirement along every
cut direction, and the record says how close it is to the whole LMI (its smallest
whitened eigenvalue). Where the input bounds leave no input that meets the cuts, the
sample tracks without excitation and the record says so.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.control.excitation_plan import plan_with_requirement, solve_with_cuts
from idmpc.control.prediction import as_statespace
from idmpc.errors import InputError
from idmpc.identification.confidence import chi2_quantile

__all__ = ["ExcitationMPC", "ExcitationState", "requirement_for", "sensitivity_system"]


def _tf2ss(num, den):
    """(A, B, C, D) of num(q⁻¹)/den(q⁻¹) (monic den), SISO, controllable canonical form."""
    from scipy.signal import BadCoefficients, tf2ss

    n = max(len(num), len(den))
    num = np.concatenate((np.asarray(num, float), np.zeros(n - len(num))))
    den = np.concatenate((np.asarray(den, float), np.zeros(n - len(den))))
    if n == 1:
        return np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.array([[num[0] / den[0]]])
    with warnings.catch_warnings():
        # the leading zeros of a delayed numerator are expected, not "badly conditioned"
        warnings.simplefilter("ignore", BadCoefficients)
        return tf2ss(num, den)


def sensitivity_system(model):
    """A state-space system whose input is u and whose output is ψ_t = ∂ŷ_t/∂θ of an
    output-error model (the predictor ŷ = B/F u).

    Parameters
    ----------
    model : PolynomialModel
        Structure "oe".

    Returns
    -------
    (A, B, C) : ndarrays of shapes (s, s), (s, 1), (d, s)
        ψ_t = C x_t (strictly causal: the B polynomial starts at q⁻ⁿᵏ, nk ≥ 1).

    Raises
    ------
    InputError
        Not an output-error model, or nk = 0.
    """
    from numpy.polynomial import polynomial as P

    if getattr(model, "structure", None) != "oe":
        raise InputError(f"the excitation MPC needs an output-error model (structure 'oe'), got "
                         f"{getattr(model, 'structure', type(model).__name__)!r}", field="model")
    if model.nk < 1:
        raise InputError("the excitation MPC needs a delay nk ≥ 1 (u(t) cannot act on y(t))", field="nk")
    F = model.F_total
    Bq = model.B                      # coefficients in q⁻¹ from q⁰ (with the nk leading zeros)
    filters = []
    for k in range(model.nb):         # ∂ŷ/∂b_k = q^{-(nk+k)} / F u
        num = np.zeros(model.nk + k + 1)
        num[-1] = 1.0
        filters.append((num, F))
    F2 = P.polymul(model.F, F)
    for k in range(1, model.nf + 1):  # ∂ŷ/∂f_k = −q^{-k} B / (F F̄) u
        num = -np.concatenate((np.zeros(k), Bq))
        filters.append((num, F2))
    blocks = [_tf2ss(n_, d_) for n_, d_ in filters]
    sizes = [b[0].shape[0] for b in blocks]
    S = sum(sizes)
    A, B, C = np.zeros((S, S)), np.zeros((S, 1)), np.zeros((len(blocks), S))
    o = 0
    for i, (a, b, c, dd) in enumerate(blocks):
        if np.any(dd != 0):
            raise InputError("a sensitivity filter has a direct term (nk = 0?)", field="nk")
        s = a.shape[0]
        A[o:o + s, o:o + s], B[o:o + s], C[i, o:o + s] = a, b, c
        o += s
    return A, B, C


@dataclass(frozen=True, eq=False)
class ExcitationState:
    """What the excitation MPC carries from one sample to the next (explicit, not hidden).

    Attributes
    ----------
    xg : ndarray, shape (n,)
        The model's state.
    xs : ndarray, shape (s,)
        The sensitivity system's state (ψ_t = C_s xs).
    psi : tuple of ndarray
        ψ of the last W − T samples (the window's past).
    u : ndarray, shape (t,)
        The inputs applied so far, oldest first.
    plan : ndarray, shape (T,), optional
        The last sample's planned inputs (None before the first).
    """

    xg: np.ndarray
    xs: np.ndarray
    psi: tuple
    u: np.ndarray
    plan: np.ndarray | None = None


@dataclass(eq=False)
class ExcitationMPC:
    """Tracking MPC of an OE model with an information requirement over a sliding window.

    ``state = mpc.initial_state()``, then each sample
    ``u, state, record = mpc.step(state, y, reference)`` (the shape of every idmpc
    controller's step). The record is a dict: ``excitation``, ``feasible`` (the plan met the
    requirement), ``lambda_min`` (the smallest whitened eigenvalue of the planned window
    information: ≥ 1 met), ``slack`` and ``rounds`` (cutting-plane rounds).

    Parameters
    ----------
    model : PolynomialModel
        The OE model θ̂ it predicts with (another one: :meth:`set_model`).
    horizon : int
        T, the samples planned.
    window : int
        W ≥ T: the samples whose information must meet ``requirement`` (the last W − T
        applied and the T planned).
    requirement : ndarray, shape (d, d) or None
        R (in units of Σψψᵀ: λ₀ already divided out, see :func:`requirement_for`); None:
        no excitation (a plain tracking MPC, for comparison).
    input_weight : float
        ρ on u².
    u_bounds : (float, float)
        Input bounds.
    rounds : int
        Cutting-plane rounds per sample.
    tol : float
        The requirement counts as met when the smallest whitened eigenvalue is ≥ 1 − tol.
    """

    model: object
    horizon: int
    window: int
    requirement: np.ndarray | None = None
    input_weight: float = 0.01
    u_bounds: tuple = (-np.inf, np.inf)
    rounds: int = 4
    tol: float = 1e-6

    def __post_init__(self):
        T = _checks.integer(self.horizon, "horizon", minimum=1)
        W = _checks.integer(self.window, "window", minimum=T)
        self.horizon, self.window = T, W
        if self.requirement is not None:
            R = _checks.matrix(self.requirement, "requirement")
            self.requirement = 0.5 * (R + R.T)
            self._L = np.linalg.cholesky(self.requirement + 1e-300 * np.eye(R.shape[0]))
        self.set_model(self.model)

    # ------------------------------------------------------------------ model
    def set_model(self, model) -> None:
        """Predict with ``model`` from now on (no recompilation). A state of the old model is
        re-run in the new one by :meth:`initial_state` over its inputs (``state.u``).

        Parameters
        ----------
        model : PolynomialModel or StateSpaceModel
            The new prediction model (θ̂ from the data so far).
        """
        self.model = model
        A, B, C, D = as_statespace(model)
        if np.any(np.asarray(D) != 0):
            raise InputError("the model must have a delay (nk ≥ 1)", field="nk")
        self._G = (np.asarray(A, float), np.asarray(B, float).reshape(-1, 1),
                   np.asarray(C, float).reshape(1, -1))
        self._S = sensitivity_system(model)
        self._prediction_matrices()

    def initial_state(self, u_history=None) -> ExcitationState:
        """The state after the inputs ``u_history`` (none: at rest): the model and its
        sensitivities run over them.

        Parameters
        ----------
        u_history : array_like, shape (t,), optional
            The inputs applied so far, oldest first.

        Returns
        -------
        ExcitationState
        """
        u_hist = np.zeros(0) if u_history is None else np.asarray(u_history, float).reshape(-1).copy()
        xg = np.zeros(self._G[0].shape[0])
        xs = np.zeros(self._S[0].shape[0])
        psi = []
        for u in u_hist:
            psi.append(self._S[2] @ xs)
            xg = self._G[0] @ xg + self._G[1][:, 0] * u
            xs = self._S[0] @ xs + self._S[1][:, 0] * u
        keep = self.window - self.horizon
        return ExcitationState(xg, xs, tuple(psi[-keep:]) if keep > 0 else (), u_hist, None)

    def _prediction_matrices(self):
        T = self.horizon
        A, B, C = self._G
        As, Bs, Cs = self._S
        n, s, d = A.shape[0], As.shape[0], Cs.shape[0]
        # ŷ_{t+j} = C A^j x_t + Σ_{k<j} C A^{j-1-k} B u_{t+k}, j = 1 … T
        Phi = np.zeros((T, n))
        Gam = np.zeros((T, T))
        Ap = [np.eye(n)]
        for _ in range(T):
            Ap.append(A @ Ap[-1])
        markov = [(C @ Ap[i] @ B)[0, 0] for i in range(T)]
        for j in range(1, T + 1):
            Phi[j - 1] = (C @ Ap[j])[0]
            for k in range(j):
                Gam[j - 1, k] = markov[j - 1 - k]
        # ψ_{t+j} = Cs As^j s_t + Σ_{k<j} Cs As^{j-1-k} Bs u_{t+k}, j = 1 … T: (T, d, s), (T, d, T)
        Psi0 = np.zeros((T, d, s))
        PsiU = np.zeros((T, d, T))
        powers = [np.eye(s)]
        for _ in range(T):
            powers.append(As @ powers[-1])
        for j in range(1, T + 1):
            Psi0[j - 1] = Cs @ powers[j]
            for k in range(j):
                PsiU[j - 1, :, k] = (Cs @ powers[j - 1 - k] @ Bs)[:, 0]
        self._Phi, self._Gam, self._Psi0, self._PsiU = Phi, Gam, Psi0, PsiU

    # ------------------------------------------------------------------ step
    def _past(self, state: ExcitationState) -> list:
        """ψ of the window's known samples: the last W − T up to now (ψ_t depends on inputs
        before t only, so the current sample's is known)."""
        n = self.window - self.horizon
        if n <= 0:
            return []
        return ([*state.psi, self._S[2] @ state.xs])[-n:]

    def information(self, state: ExcitationState, U) -> np.ndarray:
        """I_W for the planned inputs U (T,): ψ of the last W − T samples up to now, and of the
        T samples after it that the plan determines.

        Parameters
        ----------
        state : ExcitationState
            The controller's state (the window's past).
        U : array_like, shape (T,)
            The planned inputs.

        Returns
        -------
        ndarray, shape (d, d)
            The information matrix I_W of the window.
        """
        past = self._past(state)
        I = sum((np.outer(p, p) for p in past), np.zeros((self._S[2].shape[0],) * 2))
        psi = self._Psi0 @ state.xs + self._PsiU @ np.asarray(U, float)       # (T, d)
        return I + psi.T @ psi

    def _residual(self, state: ExcitationState, U0, v):
        """The window's information along v as c₀ + ‖r(U)‖², r affine in U: (c₀, r(U0), ∂r/∂U)."""
        past = self._past(state)
        c0 = sum(float(v @ p) ** 2 for p in past)
        a_j = np.einsum("d,tdk->tk", v, self._PsiU)        # v'ψ_{t+j} = a_j U + b_j
        b_j = np.einsum("d,tds,s->t", v, self._Psi0, state.xs)
        return c0, a_j @ U0 + b_j, a_j

    def step(self, state: ExcitationState, y: float, reference) -> tuple[float, ExcitationState, dict]:
        """The input u_t for the measured output y_t and the reference r_{t+1…t+T}.

        Parameters
        ----------
        state : ExcitationState
            The controller's state (:meth:`initial_state`, or the last step's).
        y : float
            The measured output y_t.
        reference : array_like, shape (T,)
            The reference r_{t+1…t+T}.

        Returns
        -------
        u : float
            The input u_t.
        state : ExcitationState
            The next state.
        record : dict
            The sample's excitation (see the class docstring).
        """
        T = self.horizon
        r = np.broadcast_to(np.asarray(reference, float), (T,))
        A, B, C = self._G
        d_hat = float(y) - float((C @ state.xg)[0])        # output disturbance (offset-free tracking)
        free = self._Phi @ state.xg + d_hat
        H = 2 * (self._Gam.T @ self._Gam + self.input_weight * np.eye(T))
        g = 2 * self._Gam.T @ (free - r)
        lo, hi = np.full(T, self.u_bounds[0]), np.full(T, self.u_bounds[1])
        shifted = None if state.plan is None else np.r_[state.plan[1:], state.plan[-1]]
        if self.requirement is not None:
            U, rec = plan_with_requirement(H, g, lo, hi, shifted, self._L,
                                           lambda U: self.information(state, U),
                                           lambda U0, v: self._residual(state, U0, v),
                                           rounds=self.rounds, tol=self.tol)
        else:
            U, rec = None, {"excitation": False, "feasible": True, "lambda_min": None, "rounds": 0}
        if U is None:
            U, _, status = solve_with_cuts(H, g, lo, hi, None)
            if U is None:
                U = np.zeros(T) if shifted is None else shifted
                rec["solver"] = status
        u = float(np.clip(U[0], *self.u_bounds))
        # advance the model and its sensitivities with the applied input
        keep = self.window - self.horizon     # (the window's past: the last W − T ψ)
        psi = (*state.psi, self._S[2] @ state.xs)[-keep:] if keep > 0 else ()
        new = ExcitationState(A @ state.xg + B[:, 0] * u, self._S[0] @ state.xs + self._S[1][:, 0] * u,
                              psi, np.append(state.u, u), U)
        return u, new, rec


# ---------------------------------------------------------------- shared by both controllers
def requirement_for(hessian, *, gamma: float, alpha: float, lambda0: float, kappa: float = 1.0,
                    dof: str = "full") -> np.ndarray:
    """R = κ λ₀ γ χ²_α / 2 · V''_app: the window information Σψψᵀ that makes the estimate from
    that window good enough for the application with probability α.

    Parameters
    ----------
    hessian : array_like, shape (d, d)
        V''_app at the current model.
    gamma, alpha : float
        The application's accuracy and probability.
    lambda0 : float
        Noise variance (λ̂ of the last identification).
    kappa : float
        Margin ≥ 1.
    dof : {"full", "rank"}
        Degrees of freedom of the χ² quantile.

    Returns
    -------
    ndarray, shape (d, d)
    """
    H = _checks.matrix(hessian, "hessian")
    q, _ = chi2_quantile(_checks.probability(alpha, "alpha"), dof, H)
    return kappa * lambda0 * _checks.positive(gamma, "gamma") * q / 2.0 * 0.5 * (H + H.T)
