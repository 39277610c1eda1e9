"""Discretization and linearization of a plant along a trajectory (theory §8, steps 1–2).

Two discretizations of ẋ = f(x, u) over one sample Ts, each with exact
derivatives by CasADi's automatic differentiation:

* ``"rk4"``: the RK4 map (with substeps) and its exact sensitivities ∂F/∂x, ∂F/∂u;
* ``"zoh"``: the exact zero-order hold of the affine linearization at (x̄, ū), the
  matrix exponential of [[A, B, f̄ − A x̄ − B ū], [0, 0, 0]] Ts.

:class:`Linearizer` evaluates either along a whole trajectory in one vectorized
CasADi call (``Function.map``), giving x_{k+1} ≈ A_k x_k + B_k u_k + c_k.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from idmpc._jit import casadi_jit_options
from idmpc.errors import InputError

__all__ = ["Linearizer", "rk4_function"]


def rk4_expression(plant, Ts, substeps: int = 1, parameters: dict | None = None):
    """(x, u, x after Ts) as CasADi SX with RK4 (``substeps`` steps), u held; Ts may be a
    number or an SX symbol, and ``parameters`` a dict of SX symbols (default: the plant's
    values)."""
    import casadi as ca

    x, u, f = plant.symbolic(parameters)
    if parameters is None:
        fun = ca.Function("f", [x, u], [f])
        call = lambda xv: fun(xv, u)  # noqa: E731
    else:   # f holds parameter symbols: inline it (a Function would call them free)
        call = lambda xv: ca.substitute(f, x, xv)  # noqa: E731
    h = Ts / substeps
    xk = x
    for _ in range(substeps):
        k1 = call(xk)
        k2 = call(xk + h / 2 * k1)
        k3 = call(xk + h / 2 * k2)
        k4 = call(xk + h * k3)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x, u, xk


def rk4_sensitivities(plant, Ts, substeps: int = 1, parameters: dict | None = None):
    """(x, u, x after Ts, ∂x⁺/∂x, ∂x⁺/∂u) of the RK4 map as CasADi SX, the Jacobians by
    propagating the tangents through the RK4 stages (forward-mode differentiation of the
    map, written out).

    The same derivatives as ``jacobian`` of :func:`rk4_expression`'s map, in fewer
    operations: each stage costs f's Jacobian times the (n, n + m) tangent, where the
    graph CasADi builds for the whole map's Jacobian repeats work across its seeds
    (measured: 355 operations against 409 for the pendulum, 1502 against 2247 for the arm,
    with CasADi's common-subexpression elimination on both).
    """
    import casadi as ca

    xs, us, f = plant.symbolic(parameters)
    n, m = xs.shape[0], us.shape[0]
    fx, fu = ca.jacobian(f, xs), ca.jacobian(f, us)
    x, u = ca.SX.sym("x", n), ca.SX.sym("u", m)

    def stage(xv, tangent):
        f_, fx_, fu_ = (ca.substitute(e, ca.vertcat(xs, us), ca.vertcat(xv, u)) for e in (f, fx, fu))
        return f_, ca.mtimes(fx_, tangent) + ca.horzcat(ca.SX.zeros(n, n), fu_)

    h = Ts / substeps
    xk = x
    S = ca.horzcat(ca.SX.eye(n), ca.SX.zeros(n, m))      # ∂x_k/∂(x, u)
    for _ in range(substeps):
        k1, d1 = stage(xk, S)
        k2, d2 = stage(xk + h / 2 * k1, S + h / 2 * d1)
        k3, d3 = stage(xk + h / 2 * k2, S + h / 2 * d2)
        k4, d4 = stage(xk + h * k3, S + h * d3)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        S = S + h / 6 * (d1 + 2 * d2 + 2 * d3 + d4)
    return x, u, xk, S[:, :n], S[:, n:]


def rk4_function(plant, Ts: float, substeps: int = 1):
    """CasADi Function F(x, u) = x after Ts with RK4 (``substeps`` steps), u held.

    Parameters
    ----------
    plant : Plant
        The plant.
    Ts : float
        Sampling period [s].
    substeps : int
        RK4 steps per sample.

    Returns
    -------
    casadi.Function
        F(x, u) → x⁺.
    """
    import casadi as ca

    x, u, xk = rk4_expression(plant, Ts, substeps)
    return ca.Function(f"F_{plant.name}", [x, u], [xk])


#: the estimators' one-sample predictions: fixed RK4 steps, the exact ZOH of the linearization
#: at the estimate (the exponential Euler step: A-stable, compiled; the EKF), or CVODES'
#: adaptive implicit steps
INTEGRATORS = ("rk4", "zoh", "cvodes")


def cvodes_function(plant, Ts: float):
    """CasADi Function F(x, u) = x after Ts by CVODES' adaptive implicit (BDF) steps, u held:
    the one-sample map of a stiff plant, as accurate as its tolerances (relative 1e-8,
    absolute 1e-10), differentiable by CasADi (forward sensitivities).

    Parameters
    ----------
    plant : Plant
    Ts : float
        Sampling period [s].

    Returns
    -------
    casadi.Function
        F(x, u) → x⁺.
    """
    import casadi as ca

    x, u, f = plant.symbolic()
    step = ca.integrator(f"cvodes_{plant.name}", "cvodes", {"x": x, "p": u, "ode": f}, 0.0, Ts,
                         {"reltol": 1e-8, "abstol": 1e-10, "show_eval_warnings": False})
    return ca.Function(f"F_{plant.name}", [x, u], [step(x0=x, p=u)["xf"]])


class Linearizer:
    """x_{k+1} ≈ A_k x_k + B_k u_k + c_k along a trajectory, exactly differentiated.

    Parameters
    ----------
    plant : Plant
        The plant.
    Ts : float
        The sampling period [s].
    method : {"rk4", "zoh"}
        RK4 of the nonlinear plant, or the exact ZOH of its linearization.
    substeps : int
        RK4 steps per sample.
    horizon : int
        Stages evaluated at once (the mapped function's width).
    jit : bool
        Compile the derivatives to C with the system compiler (interpreted without one).
    """

    def __init__(self, plant, Ts: float, *, method: str = "rk4", substeps: int = 2, horizon: int = 1,
                 jit: bool = True):
        import casadi as ca

        if method not in ("rk4", "zoh"):
            raise InputError(f"discretization must be 'rk4' or 'zoh', got {method!r}")
        self.plant, self.Ts, self.method = plant, float(Ts), method
        n, m = plant.n, plant.m
        x, u, f = plant.symbolic()
        if method == "rk4":
            F = rk4_function(plant, Ts, substeps)
            xn = F(x, u)
            out = [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)]
        else:
            out = [f, ca.jacobian(f, x), ca.jacobian(f, u)]
        # dense outputs: the buffer interface writes the nonzeros only
        outs = [ca.densify(v) for v in out]
        lin = None
        self.jit = False
        if jit:
            # C code compiled by the system compiler (0.14 s; the mapped evaluation then
            # takes 8 µs instead of 30 µs at T = 40). Without a compiler: interpreted.
            try:
                lin = ca.Function("lin", [x, u], outs, casadi_jit_options(("-O2",)))
                lin(np.zeros(n), np.zeros(m))  # fail here, not on the first step
                self.jit = True
            except Exception as exc:
                import warnings

                warnings.warn(f"CasADi JIT unavailable ({type(exc).__name__}); the plant's "
                              "derivatives are interpreted (slower)", stacklevel=2)
                lin = None
        if lin is None:
            lin = ca.Function("lin", [x, u], outs)
        self._lin = lin
        self._map = lin.map(horizon, "serial") if horizon > 1 else lin
        self.horizon = horizon
        self.n, self.m = n, m
        # CasADi's buffer interface: arguments and results bound once to numpy arrays, no
        # DM conversion per call (measured 3.7 µs against 95 µs for the mapped call, T = 40).
        # CasADi is column-major: the C-ordered (T, n) array is the (n, T) input, and the
        # (n, T·n) Jacobian block row is the C-ordered (T, n_col, n_row) array.
        self._xin = np.zeros((horizon, n))
        self._uin = np.zeros((horizon, m))
        self._F = np.zeros((horizon, n))
        self._Jx = np.zeros((horizon, n, n))
        self._Ju = np.zeros((horizon, m, n))
        self._buf, self._trigger = self._map.buffer()
        self._buf.set_arg(0, memoryview(self._xin))
        self._buf.set_arg(1, memoryview(self._uin))
        self._buf.set_res(0, memoryview(self._F))
        self._buf.set_res(1, memoryview(self._Jx))
        self._buf.set_res(2, memoryview(self._Ju))

    def __call__(self, xbar: np.ndarray, ubar: np.ndarray):
        """(A, B, c) of shapes (T, n, n), (T, n, m), (T, n) for xbar (T, n), ubar (T, m)."""
        T = xbar.shape[0]
        n, m = self.n, self.m
        if T == self.horizon:
            self._xin[:] = xbar
            self._uin[:] = ubar
            self._trigger()
            F = self._F.copy()
            A = self._Jx.transpose(0, 2, 1).copy()
            B = self._Ju.transpose(0, 2, 1).copy()
        else:
            F, Jx, Ju = (np.asarray(v) for v in self._lin.map(T, "serial")(xbar.T, ubar.T))
            A = Jx.reshape(n, T, n).transpose(1, 0, 2)  # Jx is (n, T·n): blocks side by side
            B = Ju.reshape(n, T, m).transpose(1, 0, 2)
            F = F.T  # (T, n)
        if self.method == "rk4":
            c = F - np.einsum("tij,tj->ti", A, xbar) - np.einsum("tij,tj->ti", B, ubar)
            return A, B, c
        # exact ZOH of ẋ = A x + B u + (f̄ − A x̄ − B ū)
        off = F - np.einsum("tij,tj->ti", A, xbar) - np.einsum("tij,tj->ti", B, ubar)
        M = np.zeros((T, n + m + 1, n + m + 1))
        M[:, :n, :n] = A
        M[:, :n, n : n + m] = B
        M[:, :n, -1] = off
        E = expm(M * self.Ts)
        return E[:, :n, :n], E[:, :n, n : n + m], E[:, :n, -1]
