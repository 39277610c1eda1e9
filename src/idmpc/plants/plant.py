"""Nonlinear plants ẋ = f(x, u; p), written once in CasADi-compatible code.

A plant's ``dynamics(x, u, p)`` receives CasADi symbols (x, u: column vectors;
p: a dict of floats) and returns the list of the n state derivatives. Use the
math functions of ``casadi`` (``ca.sin``…) or of numpy (they dispatch to CasADi);
no ``if`` on the state, no in-place assignment. From that one definition idmpc
builds exact Jacobians (automatic differentiation), the discretized model of the
controller and the accurate integrator of the simulation.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from idmpc.errors import DimensionError, InputError, InputTypeError

__all__ = ["Plant"]


@dataclass(frozen=True, eq=False)
class Plant:
    """A continuous-time plant.

    Parameters
    ----------
    name : str
    states, inputs : tuple of str
        Names (and so the dimensions n, m).
    dynamics : callable
        ``dynamics(x, u, p) -> list`` of n expressions.
    parameters : dict
        Parameter values passed as ``p``.
    u_bounds : (array_like, array_like)
        Lower and upper input bounds, each of length m.
    x_scale : array_like, optional
        Typical magnitude of each state (for scaling the QP); default 1.
    output : callable, optional
        The output map y = h(x, u): ``output(x, p) -> list`` of quantities of interest
        (e.g. an end-effector position, a sensor's reading), or ``output(x, u, p)`` for
        outputs that also read the input (a direct feedthrough: a motor's current measured
        at the voltage applied); usable in costs, bounds, filters and the identification.
        Default none. Timing: a record's row pairs y(t) with the input of the same row; in
        a closed loop a measurement is taken before the new input is sent, so it reads the
        input still acting, u(t − 1); a plan's output at stage k reads u_k, so an output
        that reads the input is costed and bounded on the stages 0…T−1 that have one.
    state_units, input_units : tuple of str, optional
        Units of the states and inputs for figures and reports ("rad", "rad/s", "A", …);
        default none.
    outputs : tuple of str, optional
        Names of the quantities ``output`` gives (a sensor's channels): measured records
        are matched to them by name (``idmpc identify --data``); default y0, y1, ….
    output_units : tuple of str, optional
        Their units ("cm", "V", …), for figures, reports and the validation's RMS errors.
    output_noise : tuple of float, optional
        The sensors' noise standard deviations [output units]: the identification weighs
        each output by 1/σ² and the Kalman filters measure with them, unless told otherwise.
    source : str, optional
        Where the plant was defined, ``/path/file.py:name`` for a plant loaded from a user's
        file (so that a saved model can load it again); None for built-in and inline plants.

    Examples
    --------
    >>> integrator = idmpc.Plant("integrator", ("x",), ("u",), lambda x, u, p: [u[0]], {},
    ...                          ((-1.0,), (1.0,)))
    >>> integrator(np.zeros(1), np.ones(1))   # ẋ = u
    array([1.])
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    dynamics: Callable
    parameters: dict = field(default_factory=dict)
    u_bounds: tuple = ((-np.inf,), (np.inf,))
    x_scale: tuple | None = None
    output: Callable | None = None
    state_units: tuple | None = None
    input_units: tuple | None = None
    outputs: tuple | None = None
    output_units: tuple | None = None
    output_noise: tuple | None = None
    source: str | None = None

    def __post_init__(self):
        for name, size in (("state_units", self.n), ("input_units", self.m)):
            units = getattr(self, name)
            if units is not None and len(units) != size:
                raise DimensionError(f"{name} must have {size} entries, got {len(units)}", field=name)
        lo = np.asarray(self.u_bounds[0], dtype=float).reshape(-1)
        hi = np.asarray(self.u_bounds[1], dtype=float).reshape(-1)
        if lo.size != self.m or hi.size != self.m:
            raise DimensionError(f"u_bounds must have {self.m} lower and upper values, got "
                                 f"{lo.size} and {hi.size}")
        if np.any(lo > hi):
            raise InputError(f"u_bounds: lower {lo} > upper {hi}")
        object.__setattr__(self, "u_bounds", (lo, hi))
        xs = np.ones(self.n) if self.x_scale is None else np.asarray(self.x_scale, float).reshape(-1)
        if xs.size != self.n or np.any(xs <= 0):
            raise InputError(f"x_scale must have {self.n} positive entries")
        object.__setattr__(self, "x_scale", xs)
        if not isinstance(self.parameters, dict):
            raise InputTypeError(f"plant {self.name!r}: parameters must be a dict name → number",
                                 field="parameters")
        for k, v in self.parameters.items():
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise InputError(f"plant {self.name!r}: parameter {k} must be a finite number, got {v!r}",
                                 field=f"parameters.{k}")
        self._check()
        object.__setattr__(self, "_reads_input", self._output_arity() == 3)
        self._check_outputs()

    def _output_arity(self) -> int:
        """2 for ``output(x, p)``, 3 for ``output(x, u, p)`` (0 without an output map)."""
        if self.output is None:
            return 0
        try:
            params = inspect.signature(self.output).parameters.values()
        except (TypeError, ValueError):        # a callable without a signature: the classic form
            return 2
        kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
        required = [q for q in params if q.kind in kinds and q.default is inspect.Parameter.empty]
        if any(q.kind is inspect.Parameter.VAR_POSITIONAL for q in params) and len(required) < 2:
            return 2
        if len(required) not in (2, 3):
            raise InputTypeError(f"plant {self.name!r}: output must be output(x, p) or output(x, u, p), "
                                 f"got a function of {len(required)} arguments", field="output")
        return len(required)

    @property
    def output_reads_input(self) -> bool:
        """Whether the output map reads the input (y = h(x, u): a direct feedthrough)."""
        return self._reads_input

    def h(self, x, u=None, parameters: dict | None = None):
        """The outputs y = h(x, u) as one CasADi column (SX/MX for symbols, DM for numbers).

        Parameters
        ----------
        x : array_like or casadi symbol, shape (n,)
            The state.
        u : array_like or casadi symbol, shape (m,), optional
            The input acting (required when :attr:`output_reads_input`; see the class
            docstring for which input that is).
        parameters : dict, optional
            Parameter values (numbers or symbols); default the plant's.

        Returns
        -------
        casadi.SX, casadi.MX or casadi.DM, shape (ny, 1)
        """
        import casadi as ca

        if self.output is None:
            raise InputError(f"plant {self.name!r} has no output map (output = …)", field="output")
        p = self.parameters if parameters is None else parameters
        if self._reads_input:
            if u is None:
                raise InputError(f"plant {self.name!r}'s outputs read the input: h(x, u) needs u",
                                 field="u")
            y = self.output(x, u, p)
        else:
            y = self.output(x, p)
        if isinstance(y, np.ndarray):
            y = list(y.ravel())
        return ca.vertcat(*y) if isinstance(y, list | tuple) else y

    def output_trajectory(self, x, u) -> np.ndarray:
        """The outputs along a trajectory, y(t) = h(x(t), u(t)), the last input held where x
        has one sample more than u (a closed loop's x(0…N) under u(0…N−1)).

        Parameters
        ----------
        x : array_like, shape (N, n) or (N + 1, n)
            The states.
        u : array_like, shape (N, m)
            The inputs (read only when :attr:`output_reads_input`).

        Returns
        -------
        ndarray, shape (len(x), ny)
        """
        import casadi as ca

        x = np.asarray(x, float)
        if x.ndim not in (1, 2) or x.shape[-1] != self.n:
            raise DimensionError(f"x must be (N, {self.n}), got shape {x.shape}", field="x")
        x = x.reshape(-1, self.n)
        N = x.shape[0]
        if not self._reads_input or N == 0:
            u = np.zeros((N, self.m))
        else:
            u = np.zeros((0, self.m)) if u is None else np.asarray(u, float)
            if u.ndim not in (1, 2) or (u.size and u.shape[-1] != self.m and self.m != 1):
                raise DimensionError(f"u must be (N, {self.m}), got shape {u.shape}", field="u")
            u = u.reshape(-1, self.m)
            if u.shape[0] == 0:
                raise DimensionError(f"plant {self.name!r}'s outputs read the input: give the inputs "
                                     "along the trajectory", field="u")
            u = np.vstack([u[:N], np.repeat(u[-1:], max(N - u.shape[0], 0), axis=0)])
        if N == 0:
            return np.zeros((0, self.ny))
        xs, us = ca.SX.sym("x", self.n), ca.SX.sym("u", self.m)
        fun = ca.Function("h", [xs, us], [self.h(xs, us)])
        return np.asarray(fun.map(x.shape[0])(x.T, u.T)).T

    @property
    def ny(self) -> int:
        """The number of outputs (0 without an output map)."""
        if self.output is None:
            return 0
        import casadi as ca

        return int(self.h(ca.SX.sym("x", self.n), ca.SX.sym("u", self.m)).numel())

    def _check_outputs(self) -> None:
        declared = {k: getattr(self, k) for k in ("outputs", "output_units", "output_noise")}
        if all(v is None for v in declared.values()):
            return
        if self.output is None:
            name = next(k for k, v in declared.items() if v is not None)
            raise InputError(f"{name}: plant {self.name!r} has no output map (output = …) to name",
                             field=name)
        ny = self.ny
        for name, value in declared.items():
            if value is not None and (not isinstance(value, list | tuple) or len(value) != ny):
                raise DimensionError(f"{name} must have {ny} entries (one per output of plant "
                                     f"{self.name!r}), got {value!r}", field=name)
        if self.outputs is not None:
            if not all(isinstance(v, str) and v for v in self.outputs) or len(set(self.outputs)) != ny:
                raise InputError(f"outputs must be {ny} distinct names, got {self.outputs!r}",
                                 field="outputs")
            object.__setattr__(self, "outputs", tuple(self.outputs))
        if self.output_units is not None:
            object.__setattr__(self, "output_units", tuple(str(u) for u in self.output_units))
        if self.output_noise is not None:
            sigma = [v for v in self.output_noise if not isinstance(v, bool) and isinstance(v, numbers.Real)
                     and math.isfinite(v) and v > 0]
            if len(sigma) != ny:
                raise InputError(f"output_noise must be {ny} standard deviations > 0 [output units], got "
                                 f"{self.output_noise!r}", field="output_noise")
            object.__setattr__(self, "output_noise", tuple(float(v) for v in sigma))

    def output_label(self, i: int) -> str:
        """'name [unit]' of output i (y<i> where the plant names none).

        Parameters
        ----------
        i : int
            The output's index.

        Returns
        -------
        str
        """
        name = self.outputs[i] if self.outputs else f"y{i}"
        u = self.output_units[i] if self.output_units else ""
        return f"{name} [{u}]" if u else name

    def state_label(self, i: int) -> str:
        """'name [unit]' of state i (the name alone without units).

        Parameters
        ----------
        i : int
            The state's index.

        Returns
        -------
        str
        """
        u = self.state_units[i] if self.state_units else ""
        return f"{self.states[i]} [{u}]" if u else self.states[i]

    def input_label(self, j: int) -> str:
        """'name [unit]' of input j.

        Parameters
        ----------
        j : int
            The input's index.

        Returns
        -------
        str
        """
        u = self.input_units[j] if self.input_units else ""
        return f"{self.inputs[j]} [{u}]" if u else self.inputs[j]

    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def m(self) -> int:
        return len(self.inputs)

    def with_parameters(self, **changes) -> Plant:
        """The same plant with some parameters changed (model mismatch studies).

        Parameters
        ----------
        changes : float
            New parameter values, by name (each must be a parameter of the plant).

        Returns
        -------
        Plant
        """
        unknown = set(changes) - set(self.parameters)
        if unknown:
            raise InputError(f"unknown parameters {sorted(unknown)} of plant {self.name!r}; "
                             f"known: {sorted(self.parameters)}")
        return dataclasses.replace(self, parameters={**self.parameters, **changes})

    def symbolic(self, parameters: dict | None = None):
        """(x, u, ẋ) as CasADi SX; ``parameters`` (default: the plant's values) may hold
        SX symbols, for code that takes the parameters at run time.

        Parameters
        ----------
        parameters : dict, optional
            Parameter values (numbers or SX) by name.

        Returns
        -------
        x, u, xdot : casadi.SX
            Column vectors (n,), (m,), (n,).
        """
        import casadi as ca

        x = ca.SX.sym("x", self.n)
        u = ca.SX.sym("u", self.m)
        f = self.dynamics(x, u, self.parameters if parameters is None else parameters)
        if isinstance(f, np.ndarray):   # an np.array of CasADi expressions
            f = list(f.ravel())
        if isinstance(f, list | tuple):
            if len(f) != self.n:
                raise DimensionError(f"plant {self.name!r}: dynamics returned {len(f)} derivatives for "
                                     f"{self.n} states {self.states}")
            f = ca.vertcat(*f)
        if f.shape != (self.n, 1):
            raise DimensionError(f"plant {self.name!r}: dynamics must return {self.n} derivatives, "
                                 f"got shape {f.shape}")
        return x, u, f

    def function(self):
        """CasADi Function f(x, u) -> ẋ.

        Returns
        -------
        casadi.Function
        """
        import casadi as ca

        x, u, f = self.symbolic()
        return ca.Function(f"f_{self.name}", [x, u], [f])

    def _check(self):
        try:
            x, u, f = self.symbolic()
        except DimensionError:
            raise
        except Exception as exc:
            raise InputTypeError(f"plant {self.name!r}: dynamics(x, u, p) must be written with CasADi-"
                                 f"compatible operations: {exc}") from exc
        # evaluated at a test point: math.sin on a symbol, for example, silently gives a
        # constant NaN instead of an expression — caught here, not in the first MPC step
        import casadi as ca

        lo, hi = self.u_bounds
        both = np.isfinite(lo) & np.isfinite(hi)
        u0 = np.where(both, 0.5 * (np.where(both, lo, 0) + np.where(both, hi, 0)), 0.0)
        u0 = np.clip(u0 + 0.1 * np.where(both, hi - np.where(both, lo, 0), 1.0), lo, hi)
        x0 = 0.1 * self.x_scale * (1 + np.arange(self.n) / max(self.n, 1))
        val = np.asarray(ca.Function("f", [x, u], [f])(x0, u0)).ravel()
        if not np.all(np.isfinite(val)):
            bad = [self.states[i] for i in np.flatnonzero(~np.isfinite(val))]
            raise InputError(f"plant {self.name!r}: the derivatives of {', '.join(bad)} are not finite at "
                             f"the test point x = {np.round(x0, 4).tolist()}, u = {np.round(u0, 4).tolist()}"
                             "; use casadi (ca.sin…) or numpy functions on the symbols, not math.*",
                             field="dynamics")

    def __call__(self, x, u) -> np.ndarray:
        """ẋ at numeric (x, u)."""
        return np.asarray(self.function()(x, u)).ravel()

    def equilibrium_input(self, x, u_guess=None) -> np.ndarray:
        """An input that makes ẋ = 0 at x in the least-squares sense (Gauss–Newton).

        Parameters
        ----------
        x : array_like, shape (n,)
            The state.
        u_guess : array_like, shape (m,), optional
            The start of the iteration (default zero).

        Returns
        -------
        ndarray, shape (m,)
        """
        import casadi as ca

        x = np.asarray(x, float)
        xs, us, f = self.symbolic()
        J = ca.Function("J", [xs, us], [f, ca.jacobian(f, us)])
        u = np.zeros(self.m) if u_guess is None else np.asarray(u_guess, float)
        for _ in range(50):
            fv, Ju = (np.asarray(v) for v in J(x, u))
            step = np.linalg.lstsq(Ju, -fv.ravel(), rcond=None)[0]
            u = u + step
            if np.linalg.norm(step) < 1e-12 * (1 + np.linalg.norm(u)):
                break
        return u
