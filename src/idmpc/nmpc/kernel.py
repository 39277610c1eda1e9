"""The compiled MPC engine: one numba call per sample (theory §8; the fast path).

Per sample, :func:`mpc_step` (in :mod:`idmpc.nmpc._step_template`, compiled per plant)
shifts the previous plan, linearizes the RK4 map along it with exact derivatives
generated from the plant's one definition (:mod:`idmpc.nmpc.codegen`), builds the LQ
problem and solves it with the Riccati active-set solver of :mod:`idmpc.qp.active_set`.
:class:`KernelMPC` has the interface of :class:`~idmpc.nmpc.SLMPC`
(``initial_state``, ``step``, ``stats``, ``settings``) and the same cost, so the two
engines are interchangeable; :func:`make_controller` picks one.

What the fast path covers: input and rate bounds (the state augmented by the previous
input) on the active set; state, mixed, terminal and output rows, hard or soft (the exact
penalty ρ(s² + s)), on the Riccati interior point (:mod:`idmpc.qp.ipm`); soft state bounds
with the quadratic penalty (:func:`idmpc.qp.penalized.solve_lq_penalized`); rate weights,
Gauss–Newton output costs with time-varying references, wrapped angles, the DARE, stage
or no terminal cost, trajectory and LTI linearization, RK4 or exact ZOH (the matrix
exponential of :mod:`idmpc.nmpc._zoh_template`) and SQP iterations with the trust region
of the OSQP engine. :func:`kernel_support` says what it does not cover.

Compiled code is cached on disk (``$IDMPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/idmpc``,
else ``~/.cache/idmpc``), one module per plant, RK4 substeps and problem size (the sample
time is an argument).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from idmpc import _checks
from idmpc._jit import numba_available, numba_reason
from idmpc.errors import DimensionError, InputError, NotFiniteError, UnsupportedError
from idmpc.nmpc.kernel_cache import buffer_views, compile_progress, compiled_module, load_kernel
from idmpc.nmpc.lti import LTIMonitor
from idmpc.nmpc.problem import mpc_problem, output_reference_rows, stage_rows
from idmpc.nmpc.records import MPCRun, SLMPCState, StepRecord
from idmpc.nmpc.render import closed_loop_name
from idmpc.status import LQ_STATUS, Status

__all__ = ["KernelMPC", "KernelUnsupported", "kernel_support"]



class KernelUnsupported(UnsupportedError):
    """The settings need a feature the compiled engine does not have."""


def kernel_support(settings) -> str:
    """'' when the compiled engine can run these settings, else the reason it cannot.

    Parameters
    ----------
    settings : NMPCSettings
        The MPC's settings.

    Returns
    -------
    str
    """
    if not numba_available():
        return f"numba is not available ({numba_reason()})"
    return ""


def _engine_note(s, rows) -> str:
    """What the compiled engine runs for these settings (the solver and the rows it holds)."""
    if rows is None:
        return ("compiled, active set: input and rate bounds"
                + (", quadratic state penalty" if s.x_bounds is not None else ""))
    what = [w for w, on in (("state bounds", s.x_bounds is not None),
                            ("linear constraints", s.constraints is not None),
                            ("output bounds", s.output_bounds is not None),
                            ("terminal bounds", s.terminal_bounds is not None)) if on]
    return (f"compiled, interior point: {s.state_bound_penalty} {', '.join(what)} with the input and rate "
            "bounds")


def _fill_rows(v, rows, pb, m: int, ipm: tuple) -> None:
    """The interior point's constraint rows and settings into the step's buffer views ``v``."""
    for name in ("Gx", "Gu", "lg", "ug", "soft", "soft_fb", "rho1", "rho2"):
        v[name][...] = getattr(rows, name)
    v["has_hard"][0] = int(np.any(rows.soft != rows.soft_fb))
    # bounded outputs: the row of each (stage_rows' order), refilled every sample from the
    # outputs linearized along the plan
    v["yrows"][:] = -1
    if pb.bounded_outputs.size:
        first = (m * (2 if pb.du_lower is not None else 1) + pb.bounded_states.size
                 + (0 if pb.constraints is None else pb.constraints[0].shape[0]))
        v["ylo"][:], v["yhi"][:] = pb.output_lower, pb.output_upper
        v["yrows"][pb.bounded_outputs] = first + np.arange(pb.bounded_outputs.size)
    v["ipm_iter"][0], v["ipm_tol"][0], v["ipm_warm"][0] = ipm


def _fill_problem(v, pb, s) -> None:
    """The problem's weights, bounds, target, scales and SQP settings into the buffer views."""
    v["Qx"][:], v["Ru"][:], v["wd2"][:] = pb.Q, pb.R, np.diag(pb.R_rate)
    v["Sx"][:] = pb.S
    v["qdiag"][1] = int(pb.has_cross)
    v["qdiag"][0] = int(np.count_nonzero(pb.Q - np.diag(np.diag(pb.Q))) == 0)
    v["PT"][:] = pb.P
    v["wrap"][list(pb.wrap)] = 1
    v["ulo"][:], v["uhi"][:] = pb.u_lower, pb.u_upper
    v["lo"][:], v["hi"][:] = pb.u_lower, pb.u_upper
    v["dlo"][:], v["dhi"][:] = (-np.inf, np.inf) if pb.du_lower is None else (pb.du_lower, pb.du_upper)
    v["target"][:] = pb.target
    # SQP: the OSQP engine's variable scaling for the trust region
    v["sx"][:], v["su"][:] = pb.x_scale, pb.u_scale
    v["trust"][0] = float(s.trust_region)
    v["sqp"][0] = int(s.iterations)


class KernelMPC:
    """Successive-linearization MPC on the compiled engine (same interface as SLMPC).

    Parameters
    ----------
    plant : Plant
    settings : NMPCSettings
        As for :class:`~idmpc.nmpc.SLMPC`; ``eps`` and ``osqp`` are not used (the
        active-set solver is exact up to rounding).
    max_iter : int
        Cap on the equality-constrained solves per sample; at the cap the best feasible
        point found is used and the record says ``"capped"``.
    pdas_passes : int
        Primal-dual active-set passes before the (finite) primal active-set phase.
    ipm_iter, ipm_tol, ipm_warm : int, float, float
        The interior point's iteration cap per QP, relative tolerance and warm-start floor τ
        (state, mixed or output rows; :func:`idmpc.qp.ipm.solve_lq_ipm`).
    """

    engine = "kernel"
    engine_note = ""        # the solver it runs, when not the active set (set per instance)
    load_seconds = None     # the compiled module's load time (set per instance)
    #: '' when this engine runs the settings here, else why not (another target's own check)
    support = staticmethod(kernel_support)
    numba_rollout = True      # the LTI check's rollout: the generated module's compiled one

    def __init__(self, plant, settings, *, max_iter: int = 200, pdas_passes: int = 6, ipm_iter: int = 60,
                 ipm_tol: float = 1e-9, ipm_warm: float = 1e-2):
        why = self.support(settings)
        if why:
            raise KernelUnsupported(why)
        s = settings
        n, m, T = plant.n, plant.m, int(s.horizon)
        t0 = time.perf_counter()
        self.problem = pb = mpc_problem(plant, s)     # (checks the sizes)
        self.plant, self.settings, self.n, self.m, self.T = plant, s, n, m, T
        aug = pb.has_rate
        nx = n + m if aug else n
        self._mod = mod = load_kernel(plant, s.substeps, nx)
        self.max_iter, self.pdas_passes = int(max_iter), int(pdas_passes)
        self.ipm_iter, self.ipm_tol, self.ipm_warm = int(ipm_iter), float(ipm_tol), float(ipm_warm)
        ny = int(mod.N_OUTPUTS) if s.output_weight is not None else 0
        self.ulo, self.uhi = pb.u_lower.copy(), pb.u_upper.copy()
        rows = stage_rows(pb, nx)
        # the solver: the active set for input boxes, rates and a quadratic state penalty;
        # the interior point when there are state rows it cannot hold (hard, exact penalty)
        self.solver = "active_set" if rows is None else "ipm"
        self._ipm = rows is not None
        self.engine_note = _engine_note(s, rows)
        nc = 0 if rows is None else rows.lg.shape[1]
        # every array of the step lives in two flat buffers (STEP_LAYOUT); the named
        # views below are how Python fills them
        self._fb, self._ib, v = buffer_views(T, n, nx, m, int(mod.N_OUTPUTS), int(mod.N_PARAMS), nc)
        # the plant's parameters are run-time values of the compiled step (one compile per
        # plant structure and size): with_parameters() only refills them
        v["par"][:] = [float(plant.parameters[name]) for name in mod.PARAMETERS]
        Qx, Ru, wd2, PT, B, Q, M, R = (v[k] for k in ("Qx", "Ru", "wd2", "PT", "B", "Q", "M", "R"))
        self._yref = v["yref"]
        self._flags = v["flags"]
        self._lq = dict(x0=v["x0a"], A=v["A"], B=B, c=v["c"], Q=Q, M=M, R=R, q=v["q"], r=v["r"],
                        lo=v["lo"], hi=v["hi"], dlo=v["dlo"], dhi=v["dhi"], iu=n if aug else -1,
                        x=v["xs"], u=v["us"])
        if rows is not None:
            _fill_rows(v, rows, pb, m, (self.ipm_iter, self.ipm_tol, self.ipm_warm))
            self._lq.update((k, v[k]) for k in ("Gx", "Gu", "lg", "ug", "soft", "rho1", "rho2"))
        elif pb.x_lower is not None:   # quadratic state penalty: weight ρ / scale² per bounded state
            xlo, xhi, wpen = v["xlo"], v["xhi"], v["wpen"]
            xlo[:], xhi[:] = pb.x_lower, pb.x_upper
            bounded = np.isfinite(xlo) | np.isfinite(xhi)
            wpen[:] = np.where(bounded, pb.state_bound_weight / pb.x_scale**2, 0.0)
        if ny:
            v["wy2"][:] = pb.output_weight2
        self._ny = ny
        self.P_T = pb.P
        _fill_problem(v, pb, s)
        if aug:   # the previous-input block of the augmented dynamics: u_{k} carried on
            B[:, n:, :] = np.eye(m)
        self._stage_weights(mod)(Q, M, R, Qx, Ru, wd2, v["Sx"], PT, n)
        self._ref_vectorized = None
        self._lti = s.linearization == "lti"
        self._Ts = float(s.Ts)
        self.stats = {"steps": 0, "qp_failures": 0, "fallbacks": 0, "capped": 0, "softened": 0,
                      "relinearized": 0}
        entry = ("mpc_step" + ("_ipm" if rows is not None else "")
                 + ("_zoh" if s.discretization == "zoh" else ""))
        self._step_entry, self._loop_entry = entry, closed_loop_name(entry)
        self._views = v
        self._args = (self._fb, self._ib, nc, self._Ts, self._lti, self.max_iter, self.pdas_passes)
        self._monitor = LTIMonitor(plant, s, mod if self.numba_rollout else None) if s.lti_checked else None
        self._step = self._bind_step(mod, entry)
        self.load_seconds = time.perf_counter() - t0

    def _bind_step(self, mod, entry: str):
        """The step function of ``entry``, compiled (or loaded from the cache) now, not on
        the first sample; then no more specializations: other argument types raise
        TypeError (step converts them). An engine on another target overrides this."""
        step = getattr(mod, entry)
        n, m = self.n, self.m
        xo, uo, Wo = self._blank()
        what = f"the MPC kernel for plant {self.plant.name!r} ({n} states, {m} inputs, {entry})"
        with compile_progress(what, not compiled_module(mod, entry)):
            step(np.zeros(n), np.zeros(m), True, xo, uo, Wo, *self._blank(), *self._args)
        if hasattr(step, "disable_compile"):
            step.disable_compile()
        return step

    @staticmethod
    def _stage_weights(mod):
        """The module's stage_weights (compiled: numba's cache holds it with the step)."""
        return mod.stage_weights

    @staticmethod
    def _bind_loop(mod, entry: str):
        """The closed-loop function of ``entry`` (numba's; another target overrides this)."""
        return getattr(mod, entry)

    def step_arguments(self) -> dict:
        """The compiled step's data, as another target stores it (copies).

        Returns
        -------
        dict
            ``fb``, ``ib``: the flat buffers (weights, bounds, target, parameters, scratch);
            ``offsets``: buffer view name → its first entry in its buffer; ``nx``: the LQ
            problem's states (the plant's, and the previous input where a rate is weighted
            or bounded); ``entry``: the step variant; ``nc``, ``Ts``, ``lti``, ``max_iter``,
            ``pdas_passes``: the step's scalar arguments.
        """
        fb, ib, nc, Ts, lti, max_iter, pdas = self._args
        base = {"f": fb.__array_interface__["data"][0], "i": ib.__array_interface__["data"][0]}
        offsets = {}
        for name, view in self._views.items():
            kind = "f" if view.dtype == fb.dtype else "i"
            offsets[name] = (view.__array_interface__["data"][0] - base[kind]) // view.itemsize
        entry = "mpc_step" + ("_ipm" if self._ipm else "") + ("_zoh" if self.settings.discretization == "zoh"
                                                              else "")
        return {"fb": fb.copy(), "ib": ib.copy(), "offsets": offsets, "nx": int(self._views["Q"].shape[1]),
                "entry": entry, "nc": int(nc),
                "Ts": float(Ts), "lti": bool(lti), "max_iter": int(max_iter), "pdas_passes": int(pdas)}

    @property
    def source_path(self) -> Path:
        """The generated module this controller runs (readable Python: the plant's
        linearization, the specialized solver and the step)."""
        return Path(self._mod.__file__)

    def with_parameters(self, **changes) -> KernelMPC:
        """The same controller for the plant with some parameters changed.

        The parameters are run-time values of the compiled step, so this compiles
        nothing: it builds new buffers (and the terminal weight of the new model) around
        the same compiled module — milliseconds, not the ~20 s of a compile.

        Parameters
        ----------
        changes : float
            New values of the plant's parameters, by name.

        Returns
        -------
        KernelMPC
        """
        return type(self)(self.plant.with_parameters(**changes), self.settings, max_iter=self.max_iter,
                         pdas_passes=self.pdas_passes, ipm_iter=self.ipm_iter, ipm_tol=self.ipm_tol,
                         ipm_warm=self.ipm_warm)

    def closed_loop(self, x0, steps: int, *, true_plant=None, substeps: int = 20, u_prev=None,
                    divergence_bound: float = 1e6):
        """The closed loop of :func:`idmpc.sim.nonlinear.simulate_mpc` in one compiled call.

        Each sample runs this controller's compiled step, then integrates the true plant by
        RK4 — no Python between the samples, for studies that evaluate many closed loops
        (input design for a nonlinear plant). The trajectory of ``simulate_mpc`` up to rounding.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            The initial state.
        steps : int
            Samples.
        true_plant : Plant, optional
            The simulated plant (the controller's structure, other parameters; default the
            controller's plant).
        substeps : int
            RK4 steps per sample of the simulation.
        u_prev : array_like, shape (m,), optional
            The input applied before the first sample.
        divergence_bound : float
            The loop stops when a state is not finite or beyond this many times its scale.

        Returns
        -------
        MPCRun
            With ``step_seconds`` the loop's time per sample (each sample is not timed)
            and the statuses of :func:`simulate_mpc`: "completed", "solver_failure" (the
            first QP failed, or the shifted plan was used up) or "diverged" (a state
            non-finite or beyond ``divergence_bound`` × its scale); ``records`` empty.
        """
        if self._monitor is not None:
            raise UnsupportedError("closed_loop: the LTI variant's validity check (lti_tolerance) runs "
                                   "sample by sample: use simulate_mpc, or lti_tolerance = inf")
        if self._ny:
            raise UnsupportedError("closed_loop: an output cost with a reference over time needs the "
                                   "Python loop (simulate_mpc)", field="output_weight")
        K = _checks.integer(steps, "steps", minimum=1)
        sub = _checks.integer(substeps, "substeps", minimum=1)
        truth = true_plant or self.plant
        if tuple(truth.parameters) != tuple(self.plant.parameters) or truth.states != self.plant.states:
            raise InputError("closed_loop: the true plant must be this controller's plant with other "
                             "parameter values (plant.with_parameters)", field="true_plant")
        x0 = _checks.vector(x0, "x0", length=self.n)
        up0 = np.zeros(self.m) if u_prev is None else _checks.vector(u_prev, "u_prev", length=self.m)
        parT = np.array([float(truth.parameters[name]) for name in self._mod.PARAMETERS])
        bound = float(divergence_bound) * np.asarray(truth.x_scale, float)
        T, n, m = self.T, self.n, self.m
        plans = (np.zeros((T + 1, n)), np.zeros((T, m)), np.zeros((2, T, m), np.int64),
                 np.zeros((T + 1, n)), np.zeros((T, m)), np.zeros((2, T, m), np.int64))
        X, U = np.full((K + 1, n), np.nan), np.full((K, m), np.nan)
        status, iters, soft = np.zeros(K, np.int64), np.zeros(K, np.int64), np.zeros(K, np.int64)
        cost = np.zeros(1)
        v = self._views
        loop = self._bind_loop(self._mod, self._loop_entry)
        t0 = time.perf_counter()
        fb, ib, nc = self._args[:3]
        done, why = loop(x0, up0, K, sub, parT, self._Ts, bound, fb, ib, nc, self._lti, self.max_iter,
                         self.pdas_passes, v["Qx"], v["Ru"], v["wd2"], v["Sx"], v["target"], v["wrap"],
                         v["flags"], *plans, X, U, status, iters, soft, cost, np.zeros(6 * n + m))
        elapsed = time.perf_counter() - t0
        st = status[:done]
        failures = int(np.sum(st >= 2)) + (1 if why in (1, 2) else 0)
        self.stats["steps"] += int(done)
        self.stats["softened"] += int(np.sum(soft[:done]))
        ok = why == 0
        stat = {0: Status.COMPLETED, 1: Status.SOLVER_FAILURE, 2: Status.SOLVER_FAILURE,
                3: Status.DIVERGED}[int(why)]
        reason = {0: "", 1: "the MPC's QP failed at the first sample",
                  2: f"the QP failed {T} samples in a row (the shifted plan is used up)",
                  3: "the state became non-finite or left the divergence bound"}[int(why)]
        u = U[:done]
        lo, hi = self.ulo, self.uhi
        viol = float(np.max(np.maximum(u - hi, lo - u), initial=0.0))
        return MPCRun(t=np.arange(done + 1) * self._Ts, x=X[:done + 1], u=u,
                      step_seconds=np.full(max(int(done), 1), elapsed / max(int(done), 1)),
                      closed_loop_cost=float(cost[0]), qp_failures=failures, max_constraint_violation=viol,
                      status=stat, reason=reason, fallbacks=int(np.sum(st >= 2)) if ok else 0,
                      softened=int(np.sum(soft[:done])))

    def _blank(self):
        T, n, m = self.T, self.n, self.m
        return np.zeros((T + 1, n)), np.zeros((T, m)), np.zeros((2, T, m), np.int64)


    def last_problem(self) -> dict:
        """The LQ problem of the last step and its solution (copies), in the notation of
        :func:`idmpc.qp.active_set.solve_lq`: x0, A, B, c, Q, M, R, q, r, lo, hi, dlo, dhi,
        iu, and the solution x (T+1, nx), u (T, m) — for checking the solver or
        re-solving the QP elsewhere.

        Returns
        -------
        dict
            The arrays, by the names above.
        """
        return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self._lq.items()}

    def _fill_reference(self, k: int) -> None:
        """y_ref over the horizon from sample k (into the step's buffer)."""
        t = (k + np.arange(self.T + 1)) * self.settings.Ts
        self._yref[:], self._ref_vectorized = output_reference_rows(
            self.settings.output_reference, t, self._yref.shape[1], self._ref_vectorized)

    def initial_state(self, x0, u_prev=None) -> SLMPCState:
        """Start: hold x₀ and u_{−1} over the horizon.

        Parameters
        ----------
        x0 : array_like, shape (n,)
            The initial state.
        u_prev : array_like, shape (m,), optional
            The input applied before (default zero).

        Returns
        -------
        SLMPCState
        """
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.n or not np.all(np.isfinite(x0)):
            raise NotFiniteError(f"x0 must be {self.n} finite numbers, got {x0}")
        up = np.zeros(self.m) if u_prev is None else np.asarray(u_prev, float).reshape(-1)
        if up.size != self.m or not np.all(np.isfinite(up)):
            raise NotFiniteError(f"u_prev must be {self.m} finite numbers, got {up}")
        T, m = self.T, self.m
        return SLMPCState(np.tile(x0, (T + 1, 1)), np.tile(up, (T, 1)), up,
                          working_set=np.zeros((2, T, m), np.int64))

    def step(self, state: SLMPCState, x) -> tuple[np.ndarray, SLMPCState, StepRecord]:
        """u_t for the measured state x; returns (u, next state, record).

        Parameters
        ----------
        state : SLMPCState
            The controller's state.
        x : array_like, shape (n,)
            The measured state (finite; the compiled call checks its size and finiteness,
            and other array types than float64 take a slower path).

        Returns
        -------
        u : ndarray, shape (m,)
        state : SLMPCState
        record : StepRecord
        """
        if self._monitor is None:
            return self._step_once(state, x, self._args)
        t0 = time.perf_counter()
        u, new, rec = self._step_once(state, x, self._args)
        if not rec.fallback and not self._monitor.valid(np.asarray(x, float).reshape(-1), rec.u_plan,
                                                        rec.x_plan):
            # the LTI plan left the tolerance of the nonlinear model: along the trajectory
            fb, ib, nc, Ts, _, it, pd = self._args
            u, new, rec = self._step_once(state, x, (fb, ib, nc, Ts, False, it, pd))
            self.stats["steps"] -= 1
            self.stats["relinearized"] += 1
            rec.__dict__["relinearized"] = True     # (a record built for this sample)
        rec.__dict__["total_seconds"] = time.perf_counter() - t0    # the check and a re-solve too
        return u, new, rec

    def _step_once(self, state, x, args):
        t0 = time.perf_counter()
        if self._ny and self.settings.output_reference is not None:
            self._fill_reference(state.k)
        T, n, m = self.T, self.n, self.m
        xp, up, W = np.empty((T + 1, n)), np.empty((T, m)), np.empty((2, T, m), np.int64)
        Wo = state.working_set
        t1 = time.perf_counter()
        first, xo, uo, up_prev = state.k == 0, state.x_plan, state.u_plan, state.u_prev
        try:   # the compiled step accepts only its own types (compiling more is disabled)
            st, it, sqp = self._step(x, up_prev, first, xo, uo, Wo, xp, up, W, *args)
        except TypeError:
            x, up_prev, xo, uo = (np.ascontiguousarray(a, dtype=float) for a in (x, up_prev, xo, uo))
            x, up_prev = x.reshape(-1), up_prev.reshape(-1)
            if Wo is None or getattr(Wo, "shape", None) != W.shape:
                Wo = np.zeros((2, T, m), np.int64)   # e.g. a state of the OSQP engine
            st, it, sqp = self._step(x, up_prev, first, xo, uo, Wo, xp, up, W, *args)
        t2 = time.perf_counter()
        if st == 4 or st == 5:
            if st == 5:
                raise DimensionError(f"the state does not fit this controller (horizon {T}, {n} states, "
                                     f"{m} inputs): start from initial_state")
            raise NotFiniteError(f"the measured state must be {n} finite numbers, got {x}")
        stats = self.stats
        stats["steps"] += 1
        fallback = st >= 2
        if fallback:
            stats["qp_failures"] += 1
            stats["fallbacks"] += 1
        elif st == 1:
            stats["capped"] += 1
        softened = self._ipm and bool(self._flags[0])
        if softened:
            stats["softened"] += 1
        u = up[0].copy()
        new = _new_state(xp, up, u, state.k + 1, W)
        # linearization and solve are one fused call: its time is solve_seconds
        rec = _new_record(LQ_STATUS[st], max(sqp, 1), it, t2 - t1, time.perf_counter() - t0, fallback, xp,
                          up,
                          softened)
        return u, new, rec


def _new_state(xp, up, u, k, W) -> SLMPCState:
    # the frozen dataclass's __init__ sets each field through object.__setattr__ (~1 µs
    # here, a twentieth of a step): the same object, built directly
    s = object.__new__(SLMPCState)
    s.__dict__.update(x_plan=xp, u_plan=up, u_prev=u, z=None, dual=None, k=k, working_set=W)
    return s


def _new_record(status, sqp, it, solve_s, total_s, fallback, xp, up, softened) -> StepRecord:
    r = object.__new__(StepRecord)   # (as _new_state)
    r.__dict__.update(status=status, iterations=sqp, qp_iterations=it, linearize_seconds=math.nan,
                      solve_seconds=solve_s, total_seconds=total_s, fallback=fallback, x_plan=xp, u_plan=up,
                      softened=softened, relinearized=False, detail="")
    return r
