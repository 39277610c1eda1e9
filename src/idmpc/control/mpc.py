"""Linear MPC for FIR, ARX and state-space models (theory §8, thesis (4.16), (4.31)).

At sample k, with s₀ and d̂ from the observer (:mod:`idmpc.control.prediction`):

    minimize  Σ_{j=1}^{T} (C s_j + d̂ − r_{k+j})² + λ_u Σ_{j=0}^{T−1} u_j² + λ_Δ Σ_{j=0}^{T−1} (u_j − u_{j−1})²
              + ρ Σ_j (ε_j² + ε_j)                                   (soft output bounds)
    subject to s_{j+1} = A s_j + B u_j,  u_lo ≤ u_j ≤ u_hi,  Δ_lo ≤ u_j − u_{j−1} ≤ Δ_hi,
               y_lo − ε_j ≤ C s_j + d̂ ≤ y_hi + ε_j,  ε_j ≥ 0,

with u_{−1} the last applied input. With ``input_target = "steady_state"`` the input weight
pulls toward u_ss = (r − d̂)/G(1) instead of zero (offset-free for any λ_u); with
``estimator = "state"`` (FIR, ARX) s₀ is the measured state and d̂ = 0. The problem is
built once as the MPC problem object every engine reads (:func:`linear_problem`, an
:class:`~idmpc.nmpc.problem.MPCProblem`) and its stage form
(:func:`~idmpc.nmpc.problem.linear_stage`: state (s_j, u_{j−1}) when the rate enters).
Three solution paths read that stage form, chosen automatically and reported in
:attr:`LinearMPC.path`:

* ``"feedback"`` (no finite bound): the minimizer is linear in (s₀, d̂, r, u_{−1}); the gains
  come once per model from the condensed stage form, each step is a few dot products.
* ``"kernel"`` (numba available): the compiled Riccati solvers of the nonlinear MPC
  (:class:`~idmpc.control.mpc_kernel.KernelPath`: the active set, the interior point with
  output bounds; :attr:`LinearMPC.solver` says which).
* ``"qp"``: the sparse QP (:class:`~idmpc.qp.stage.SparseQP`) set up once in OSQP; each step
  changes only q, l and u and warm-starts. :data:`~idmpc.control.LINEAR_ENGINES` names both.

On either constrained path a QP whose hard input and rate bounds contradict is solved again
with the rate bounds softened (the penalty ρ(δ + δ²)), and counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.control.linear_engines import LINEAR_ENGINES
from idmpc.control.linear_problem import bound_pair, linear_problem
from idmpc.control.mpc_kernel import KernelPath
from idmpc.control.mpc_osqp import OSQPPath
from idmpc.control.prediction import prediction_model
from idmpc.errors import InputError
from idmpc.models.feedback import LinearFeedback, feedback_from_linear_form
from idmpc.nmpc.problem import linear_stage
from idmpc.qp.stage import SparseQP, condense, riccati_conditioning

__all__ = ["LinearMPC", "MPCSettings"]


@dataclass(frozen=True)
class MPCSettings:
    """Settings of the linear MPC (a controller *specification*: ``design(model)``).

    Parameters
    ----------
    horizon : int
        Prediction horizon T ≥ 1.
    input_weight : float
        λ_u ≥ 0 on u² (the built-in scenarios: 0.01).
    rate_weight : float
        λ_Δ ≥ 0 on (Δu)².
    u_bounds, du_bounds, y_bounds : (float, float) or None
        Hard bounds on u and Δu; soft bounds on y (use ±inf for one-sided).
    soft_penalty : float
        ρ, weight of the output-bound slacks (quadratic and exact linear part).
    eps : float
        OSQP absolute and relative tolerance.
    max_iter : int
        OSQP iteration cap (a capped solve is a failure: the previous plan is used).
    polish : bool
        OSQP solution polishing. Off by default: on these problems it was seen to
        return a "successful" polish less accurate than the unpolished iterate.
    input_target : {"zero", "steady_state"}
        What the input weight pulls u toward. "zero" (the thesis's MPC): λ_u u², which
        trades a steady-state offset for effort (with λ_u = 0.01 a step disturbance leaves
        an offset of order 1e-3). "steady_state": λ_u (u_j − u_ss,j)² with the target
        calculation u_ss,j = (r_{k+j+1} − d̂) / G(1) of the prediction model — offset-free
        under a constant disturbance and model error for any input weight (needs
        G(1) ≠ 0; an integrating model's u_ss is 0, as with "zero").
    estimator : {"observer", "state"}
        How the MPC knows where the plant is: "observer" (the thesis's MPC) estimates an
        output disturbance d̂ from the measured output; "state" measures the plant's state
        (FIR and ARX models, whose state is past inputs and outputs) with no disturbance
        estimate — the MPC of a rig whose state is measured.
    engine : {"auto", "kernel", "osqp"}
        Solver of the constrained QP, a name of :data:`LINEAR_ENGINES`: the compiled
        Riccati kernel (the active set for input and rate bounds, the interior point with
        output bounds) or OSQP; "auto" takes the first that runs on this machine.
    """

    horizon: int = 10
    input_weight: float = 0.01
    rate_weight: float = 0.0
    u_bounds: tuple[float, float] | None = None
    du_bounds: tuple[float, float] | None = None
    y_bounds: tuple[float, float] | None = None
    soft_penalty: float = 1e4
    eps: float = 1e-8
    polish: bool = False
    max_iter: int = 4000
    engine: str = "auto"
    input_target: str = "zero"
    estimator: str = "observer"

    def __post_init__(self):
        if self.estimator not in ("observer", "state"):
            raise InputError(f"estimator must be 'observer' or 'state', got {self.estimator!r}",
                             field="estimator")
        names = ("auto", *LINEAR_ENGINES)
        if self.engine not in names:
            raise InputError(f"engine must be {', '.join(repr(n) for n in names[:-1])} or {names[-1]!r}, "
                             f"got {self.engine!r}", field="engine")
        if self.input_target not in ("zero", "steady_state"):
            raise InputError(f"input_target must be 'zero' or 'steady_state', got {self.input_target!r}",
                             field="input_target")
        _checks.integer(self.horizon, "horizon", minimum=1)
        _checks.integer(self.max_iter, "max_iter", minimum=1)
        _checks.positive(self.input_weight, "input_weight", allow_zero=True)
        _checks.positive(self.rate_weight, "rate_weight", allow_zero=True)
        _checks.positive(self.soft_penalty, "soft_penalty")
        _checks.positive(self.eps, "eps")
        for name in ("u_bounds", "du_bounds", "y_bounds"):
            bound_pair(getattr(self, name), name)
        lo, hi = bound_pair(self.du_bounds, "du_bounds")
        if lo > 0 or hi < 0:
            raise InputError("du_bounds must contain 0 (holding the input is always allowed), "
                             f"got {self.du_bounds}", field="du_bounds")

    def linear_feedback(self, *, what: str = "controller"):
        """Refused: the settings are a specification, not a controller fixed for a model.

        Parameters
        ----------
        what : str
            The argument's name in the error message.

        Returns
        -------
        NoReturn
            Always raises :class:`~idmpc.errors.InputError`.
        """
        raise InputError(f"{what}: MPCSettings is a specification; build the controller for the model "
                         "first (settings.design(model)) to fix it for the experiment", field=what)

    @property
    def constrained(self) -> bool:
        """True when any bound is finite (then the QP path runs)."""
        return any(np.any(np.isfinite(bound_pair(getattr(self, n), n)))
                   for n in ("u_bounds", "du_bounds", "y_bounds"))

    def design(self, model) -> LinearMPC:
        """The MPC for ``model``.

        Parameters
        ----------
        model : PolynomialModel, StateSpaceModel or GreyBoxModel
            The prediction model (at its θ).

        Returns
        -------
        LinearMPC
            The controller with its prediction form and QP built.
        """
        return LinearMPC(model, self)


class LinearMPC:
    """A linear MPC designed for one model. Use ``MPCSettings.design(model)``.

    The caller owns the memory: ``u, state, record = mpc.step(state, y, mpc.preview(r, k))``
    from ``state = mpc.initial_state()`` (the shape of every idmpc controller's step).

    Attributes
    ----------
    problem : MPCProblem
        The MPC problem (:func:`linear_problem`), the object every MPC engine reads.
    stage : StageLQ
        Its stage form, built once; each solution path below reads it.
    path : str
        "feedback", "kernel" or "qp" (see the module docstring).
    solver : str
        On the kernel path: "active_set" (input and rate bounds) or "ipm" (output bounds).
    stats : dict
        QP path counters: solves, iterations, fallbacks (softened rate bounds),
        failures (solver status not ok; the previous plan's next input was used).
    settings : MPCSettings
        Horizon, weights, bounds, engine, estimator.
    """

    def __init__(self, model, settings: MPCSettings):
        self.model = model
        self.settings = settings
        self.pm = pm = prediction_model(model, settings.estimator)
        self.problem = linear_problem(pm, settings, float(getattr(model, "Ts", 1.0) or 1.0))
        self.stage = linear_stage(self.problem, pm.A, pm.B)
        self._aug = self.stage.iu >= 0
        # the steady-state input target: r_j = c (r_{j+1} − d̂) on u_j with c = −2 λ_u / G(1)
        self._ur_gain = 0.0
        if settings.input_target == "steady_state" and settings.input_weight > 0:
            g1 = self.dc_gain()
            if not abs(g1) > 1e-12:
                raise InputError(f"input_target 'steady_state' needs a model whose steady-state gain "
                                 f"G(1) is not zero, got {g1:.3g}", field="input_target")
            # an integrating model (G(1) infinite) holds any output with u_ss = 0: no target
            self._ur_gain = -2.0 * settings.input_weight / g1 if np.isfinite(g1) else 0.0
        # the output rows (their sides move by −d̂ each sample): after the input and rate rows
        self._y_rows = None
        if self.problem.constraints is not None:
            first = 1 + (1 if self.problem.du_lower is not None else 0)
            self._y_rows = slice(first, first + 1)
        self.path, self.solver = self._choose_path()
        # well posed: every input of the horizon must matter. The feedback path condenses
        # (it needs the gains) and reads the condensed Hessian's condition; the QP paths
        # read the Riccati recursion's reduced Hessians (the same test, cheaper: a design
        # builds thousands of these controllers)
        self._gain_values = None
        if self.path == "feedback":
            self._condensed = condense(self.stage)
            H = self._condensed[0]
            eig = np.linalg.eigvalsh(H) if np.all(np.isfinite(H)) else np.array([np.nan])
            cond = eig[-1] / eig[0] if eig[0] > 0 else np.inf
        else:
            ratio = riccati_conditioning(self.stage)
            cond = 1.0 / ratio if ratio > 0 else np.inf
        if not np.all(np.isfinite(self.stage.B)) or (self.path == "feedback" and not np.isfinite(eig[0])):
            big = float(np.max(np.abs(np.asarray(getattr(model, "theta", [np.nan]), float))))
            raise InputError("the MPC problem's data are not finite: the model's coefficients (up to "
                             f"{big:.3g} in magnitude) overflow its predicted outputs' squares; scale the "
                             "model or its units", field="model")
        if not np.isfinite(cond) or cond > 1e12:
            raise InputError(
                f"the MPC problem is ill-posed (Hessian condition {cond:.2g}): inputs at the end of "
                "the horizon do not affect the predicted outputs. Set input_weight > 0 or "
                "rate_weight > 0"
            )
        if self.path == "feedback":
            self._gains()
        self.stats = {"solves": 0, "iterations": 0, "fallbacks": 0, "failures": 0}
        T, nx = settings.horizon, self.stage.nx
        self._q = np.zeros((T + 1, nx))     # the sample's linear terms and rows' sides
        self._r = np.zeros((T, 1))
        self._x0 = np.zeros(nx)
        if self.stage.rows is not None:
            self._lg, self._ug = self.stage.rows.lg.copy(), self.stage.rows.ug.copy()
        self._osqp = OSQPPath(self.stage, settings, self._sample, self.stats, pm.n_states,
                              rate=self.problem.du_lower is not None)
        if self.path == "qp":
            self._osqp.qp_for(False)      # set up once: each step changes q, l and u only
        self._kernel = (KernelPath(self.stage, settings, pm, self._sample, (self._x0, self._q, self._r),
                                   self._ur_gain, self.stats, self._osqp) if self.path == "kernel" else None)

    def _choose_path(self) -> tuple[str, str]:
        s = self.settings
        if not s.constrained:
            return "feedback", ""
        engine = (next(e for e in LINEAR_ENGINES.values() if not e.why_not()) if s.engine == "auto"
                  else LINEAR_ENGINES[s.engine])
        if engine.why_not():
            raise InputError(f"engine {s.engine!r}: {engine.why_not()}; use another engine or 'auto'",
                             field="engine")
        if engine.path == "kernel":
            return "kernel", ("ipm" if self.stage.rows is not None else "active_set")
        return engine.path, ""

    def _gains(self) -> tuple:
        """(k_s, k_d, k_r, k_u) of u₀ = k_s·s₀ + k_d d̂ + k_r·R + k_u u₋₁: the first row of
        the unconstrained minimizer of the condensed stage form, U* = −H⁻¹(G_x0 x₀ + G_q q),
        with x₀ = (s₀, u₋₁) and q_j = 2Cᵀ(d̂ − r_j) on s_j, j = 1…T. Computed once, on
        first use (the QP paths need them only for :meth:`linear_form`)."""
        if self._gain_values is None:
            if getattr(self, "_condensed", None) is None:
                self._condensed = condense(self.stage)
            H, Gx0, Gq, _ = self._condensed
            T, n, nx = self.settings.horizon, self.pm.n_states, self.stage.nx
            h = np.linalg.solve(H, np.eye(H.shape[0])[:, 0])  # H symmetric: e₁ᵀ H⁻¹
            kx = -(h @ Gx0)
            a = (-(h @ Gq)).reshape(T + 1, nx)[1:, :n] @ (2.0 * self.pm.C)   # ∂u₀/∂(d̂ − r_j)
            a = a + self._ur_gain * h[:T]     # the input target: r_j = c (r_{j+1} − d̂) on u_j
            self._gain_values = (kx[:n], float(np.sum(a)), -a, float(kx[n]) if self._aug else 0.0)
        return self._gain_values

    k_s = property(lambda self: self._gains()[0], doc="Gain on the prediction state s₀ (n,).")
    k_d = property(lambda self: self._gains()[1], doc="Gain on the output-disturbance estimate d̂.")
    k_r = property(lambda self: self._gains()[2], doc="Gains on the preview r_{k+1…k+T} (T,).")
    k_u = property(lambda self: self._gains()[3], doc="Gain on the last input u_{k−1}.")

    def dc_gain(self) -> float:
        """G(1) of the prediction model.

        Returns
        -------
        float
            C (I − A)⁻¹ B (inf for an integrator).
        """
        pm = self.pm
        try:
            return float(pm.C @ np.linalg.solve(np.eye(pm.n_states) - pm.A, pm.B))
        except np.linalg.LinAlgError:
            return float("inf")

    def linear_feedback(self, *, what: str = "controller") -> LinearFeedback:
        """C(q) of this MPC in the loop u = r − C(q) y of a closed-loop experiment (its exact
        LTI form; an MPC with input, rate or output bounds is not linear and is refused).

        Parameters
        ----------
        what : str
            The argument's name in error messages.

        Returns
        -------
        LinearFeedback
        """
        if self.settings.constrained:
            raise InputError(f"{what}: an MPC with input, rate or output bounds is not a linear "
                             "controller, so the experiment's information is not affine in the "
                             "reference spectrum; use its unconstrained version or a fixed LTI "
                             "controller", field=what)
        return feedback_from_linear_form(*self.linear_form())

    def linear_form(self):
        """The unconstrained MPC as an LTI controller with inputs (y_k, ρ_k), ρ_k = k_r·R_k.

        Returns (Ac, Bc, Cc, Dc) with m_{k+1} = Ac m_k + Bc [y_k, ρ_k], u_k = Cc m_k + Dc [y_k, ρ_k].

        Returns
        -------
        tuple of ndarray
            (Ac, Bc, Cc, Dc).
        """
        pm = self.pm
        e_u = np.zeros(pm.n_memory)
        e_u[pm.uprev] = self.k_u
        Cc = self.k_s @ pm.Sm + self.k_d * pm.Dm + e_u
        Dy = self.k_s @ pm.Sy + self.k_d * pm.Dy
        Dc = np.array([Dy, 1.0])
        Ac = pm.Am + np.outer(pm.Bmu, Cc)
        Bc = np.column_stack([pm.Bmy + pm.Bmu * Dy, pm.Bmu])
        return Ac, Bc, Cc[None, :], Dc[None, :]

    def _sample(self, s0, d, R, u_prev):
        """x₀, q and the rows' sides of this sample (the stage form's per-sample data)."""
        n = self.pm.n_states
        self._x0[:n] = s0
        if self._aug:
            self._x0[n] = u_prev
        self._q[1:, :n] = np.outer(2.0 * (d - np.asarray(R, float)), self.pm.C)
        if self._ur_gain:
            self._r[:, 0] = self._ur_gain * (np.asarray(R, float) - d)
        rows = self.stage.rows
        if rows is None:
            return self._x0, self._q, self._r, None, None
        if self._y_rows is None:
            return self._x0, self._q, self._r, rows.lg, rows.ug
        lg, ug = self._lg, self._ug          # (buffers: only the output rows move, by −d̂)
        lg[:, self._y_rows] = rows.lg[:, self._y_rows] - d
        ug[:, self._y_rows] = rows.ug[:, self._y_rows] - d
        return self._x0, self._q, self._r, lg, ug

    def qp_data(self, s0, d, R, u_prev, *, soft_rate: bool = False):
        """(q, l, u) of the step's sparse QP (its matrices: ``sparse_qp(soft_rate)``).

        Parameters
        ----------
        s0 : ndarray
            The prediction model's state at the sample.
        d : float
            The output disturbance estimate.
        R : ndarray, shape (T,)
            The reference preview.
        u_prev : float
            The input of the previous sample.
        soft_rate : bool
            The QP of the fallback with softened rate bounds.

        Returns
        -------
        tuple of ndarray
            (q, l, u): the linear cost and the constraint bounds.
        """
        return self._osqp.qp_for(soft_rate).qp.vectors(*self._sample(s0, d, R, u_prev))

    def sparse_qp(self, soft_rate: bool = False) -> SparseQP:
        """The step's sparse QP (z = (x₁…x_T, u₀…u_{T−1}, slacks)).

        Parameters
        ----------
        soft_rate : bool
            The fallback with softened rate bounds.

        Returns
        -------
        SparseQP
            Its fixed matrices P and A, and its layout.
        """
        return self._osqp.qp_for(soft_rate).qp

    def initial_state(self, u_prev: float = 0.0) -> np.ndarray:
        """A fresh memory (plant and controller at rest).

        Parameters
        ----------
        u_prev : float
            The input applied before the first sample.

        Returns
        -------
        ndarray, shape (n_memory,)
            The memory :meth:`step` updates.
        """
        m = np.zeros(self.pm.n_memory)
        m[self.pm.uprev] = u_prev
        return m

    def preview(self, r, k: int) -> np.ndarray:
        """R_k = (r_{k+1} … r_{k+T}), holding the last value past the end.

        Parameters
        ----------
        r : array_like, shape (N,)
            The reference signal.
        k : int
            The sample.

        Returns
        -------
        ndarray, shape (T,)
        """
        idx = np.minimum(np.arange(k + 1, k + self.settings.horizon + 1), len(r) - 1)
        return np.asarray(r)[idx]

    def reference_signal(self, r) -> np.ndarray:
        """ρ_k = k_r · R_k for every k: the reference's input to :meth:`linear_form`.

        Parameters
        ----------
        r : array_like, shape (N,)
            The reference signal.

        Returns
        -------
        ndarray, shape (N,)
            ρ_k for k = 0 … N − 1.
        """
        r = np.asarray(r, dtype=float)
        T = self.settings.horizon
        idx = np.minimum(np.arange(1, T + 1)[None, :] + np.arange(r.size)[:, None], r.size - 1)
        return r[idx] @ self.k_r

    def step(self, state: np.ndarray, y: float, reference: np.ndarray) -> tuple[float, np.ndarray, None]:
        """u_k from the measurement y_k and the preview of the reference.

        Parameters
        ----------
        state : ndarray, shape (n_memory,)
            The controller's memory (:meth:`initial_state`, or the last step's).
        y : float
            The measured output y_k.
        reference : ndarray, shape (T,)
            The reference preview R_k = (r_{k+1} … r_{k+T}) (:meth:`preview`).

        Returns
        -------
        u : float
            The input u_k.
        state : ndarray, shape (n_memory,)
            The next memory (a new array).
        record : None
            (the solves are counted in ``stats``)
        """
        pm, memory, R = self.pm, state, reference
        s0 = pm.Sm @ memory + pm.Sy * y
        d = float(pm.Dm @ memory + pm.Dy * y)
        u_prev = float(memory[pm.uprev])
        if self.path == "feedback":
            u = float(self.k_s @ s0 + self.k_d * d + self.k_r @ R + self.k_u * u_prev)
        elif self.path == "kernel":
            u = self._kernel.solve(s0, d, R, u_prev)
        else:
            u = self._osqp.solve(s0, d, R, u_prev)
        return u, pm.Am @ memory + pm.Bmy * y + pm.Bmu * u, None

    def run_compiled(self, A0, B0, C0, r, v, scale):
        """The whole closed loop in one compiled call, or None where it does not apply.

        Parameters
        ----------
        A0, B0, C0, r, v, scale
            As :meth:`KernelPath.closed_loop <idmpc.control.mpc_kernel.KernelPath.closed_loop>`.

        Returns
        -------
        tuple or None
            (y, u, stable), or None (no kernel path, output bounds or a failed QP).
        """
        if self._kernel is None:
            return None
        return self._kernel.closed_loop(A0, B0, C0, r, v, scale)
