"""Physical parameters of a nonlinear plant from input/output data.

A :class:`PlantModel` turns a :class:`~idmpc.plants.Plant` into a model structure: the
named free parameters θ (the rest stay at their values), the measured quantities (states by
name, or the plant's output map h(x) or h(x, u)), the sampling period with zero-order-hold
inputs, an initial state, and optionally a fixed static state feedback u = r − K (x − x_op)
for plants that are unstable at the operating point (the reaction-wheel pendulum upright).

The predictor is the simulation (output error): x(t+1) = F(x(t), u(t); θ) by RK4 with
substeps, ŷ(t) = h(x(t), u(t)) (u of the record's same row). Its sensitivities
ψ(t) = ∂ŷ(t)/∂θ come from CasADi's forward automatic differentiation through the whole
rollout, so

* :func:`plant_information` gives the experiment's information (1/N) Σ ψ Wψᵀ (W the inverse
  relative noise variances of the outputs), cov θ̂ ≈ λ₀ (N I)⁻¹ as for the linear models;
* :func:`identify_plant` minimizes Σ ‖W^{½}(y − ŷ(θ))‖² (scipy's trust-region least squares
  with those exact Jacobians, within bounds, from several starts) and returns an
  :class:`~idmpc.identification.Estimate` with cov θ̂ = λ̂ (Σ ψWψᵀ)⁻¹.

Identifiability: the physics often fixes only ratios (the pendulum's dynamics see m g l/J,
k/J and k/J_r, not the six parameters; the arm's see three combinations of masses and
lengths). A rank-deficient information at θ₀ is refused with the unidentifiable direction
named; free a set of parameters that the combinations determine (the pendulum: J, J_r, k
with m, g, l known).

In closed loop the feedback acts on the model's own (noise-free) state: the predictor is
exact when the controller measures the state without noise, and an approximation otherwise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc.errors import DimensionError, IdentifiabilityError, InputError
from idmpc.plants.builtin import PLANTS, get_plant
from idmpc.plants.user import load_user_plant

__all__ = ["PlantModel", "check_identifiable", "plant_information", "plant_model_from_dict",
           "plant_model_to_dict"]


@dataclass(frozen=True, eq=False)
class PlantModel:
    """A nonlinear plant as a model structure with parameters θ (see the module docstring).

    Parameters
    ----------
    plant : Plant
    free : tuple of str
        Names of the plant parameters that form θ, in order.
    Ts : float
        Sampling period [s]; the input is held over each period.
    measured : tuple of str or "output"
        Measured states by name, or "output" for the plant's output map h(x).
    noise_std : array_like, optional
        Relative standard deviations of the measured quantities (their ratio weighs the
        outputs; the common scale is λ, estimated). Default: the plant's ``output_noise``
        when it measures the outputs and declares them, else 1.
    x0 : array_like, optional
        Initial state (default: zeros).
    substeps : int
        RK4 substeps per sample.
    feedback : (K, x_op), optional
        Static state feedback u = r − K (x − x_op) (K of shape (m, n)); the experiment's
        excitation is then r.
    u_op : array_like, shape (m,), optional
        The operating input (default zeros): the plant receives u_op + the excitation (a
        tank held at its levels by pumps running at v⁰). Inputs, applied inputs and their
        powers are deviations from it.
    delay : int or sequence of int, optional
        Input delays in samples (one for all inputs, or one per input; default none): the
        plant receives u(t − delay), the input before the record's start held at u_op.

    Examples
    --------
    >>> pendulum = idmpc.get_plant("reaction_wheel_pendulum")
    >>> idmpc.PlantModel(pendulum, ("J", "Jr", "k"), Ts=0.02, measured=("theta_p", "theta_r")).names
    ('J', 'Jr', 'k')
    """
    plant: object
    free: tuple
    Ts: float
    measured: tuple | str = "output"
    noise_std: tuple | None = None
    x0: tuple | None = None
    substeps: int = 4
    feedback: tuple | None = None
    u_op: tuple | None = None
    delay: tuple | int | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        p = self.plant
        free = tuple(self.free)
        unknown = [n for n in free if n not in p.parameters]
        if unknown or not free or len(set(free)) != len(free):
            raise InputError(f"free must name distinct parameters of plant {p.name!r} "
                             f"({', '.join(p.parameters)}), got {list(free)}", field="free")
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "Ts", _checks.positive(self.Ts, "Ts"))
        _checks.integer(self.substeps, "substeps", minimum=1)
        if self.measured == "output":
            if p.output is None:
                raise InputError(f"plant {p.name!r} has no output map: give measured = state names "
                                 f"({', '.join(p.states)})", field="measured")
        else:
            meas = (self.measured,) if isinstance(self.measured, str) else tuple(self.measured)
            bad = [s for s in meas if s not in p.states]
            if bad or not meas:
                raise InputError(f"measured: unknown states {bad} of plant {p.name!r} "
                                 f"(states: {', '.join(p.states)})", field="measured")
            object.__setattr__(self, "measured", meas)
        x0 = np.zeros(p.n) if self.x0 is None else _checks.vector(self.x0, "x0", length=p.n)
        object.__setattr__(self, "x0", tuple(float(v) for v in x0))
        u_op = np.zeros(p.m) if self.u_op is None else _checks.vector(self.u_op, "u_op", length=p.m)
        object.__setattr__(self, "u_op", tuple(float(v) for v in u_op))
        delay = np.zeros(p.m) if self.delay is None else np.asarray(self.delay, dtype=float).reshape(-1)
        if delay.size == 1:              # one number for every input
            delay = np.full(p.m, delay[0])
        if delay.shape != (p.m,) or not np.all(np.mod(delay, 1) == 0) or np.any(delay < 0):
            raise InputError(f"delay must be whole samples ≥ 0, one number or one per input ({p.m}), got "
                             f"{self.delay!r}", field="delay")
        object.__setattr__(self, "delay", tuple(int(v) for v in delay))
        if any(self.delay) and self.feedback is not None:
            raise InputError("delay: an experiment under feedback delays the loop's input, not the "
                             "excitation; give the delay to the plant's dynamics instead", field="delay")
        if self.feedback is not None:
            K, xop = self.feedback
            K = _checks.matrix(np.reshape(K, (p.m, p.n)), "feedback K", shape=(p.m, p.n))
            xop = _checks.vector(xop, "feedback x_op", length=p.n)
            object.__setattr__(self, "feedback", (K, xop))

    # ------------------------------------------------------------------ θ
    @property
    def names(self) -> tuple[str, ...]:
        return self.free

    @property
    def theta(self) -> np.ndarray:
        return np.array([float(self.plant.parameters[n]) for n in self.free])

    @property
    def n_params(self) -> int:
        return len(self.free)

    @property
    def structure(self) -> str:
        return f"plant:{self.plant.name}"

    def with_theta(self, theta) -> PlantModel:
        """The same structure (and compiled functions) with the free parameters at ``theta``.

        Parameters
        ----------
        theta : array_like, shape (d,)
            The free parameters, in the order of ``free``.

        Returns
        -------
        PlantModel
        """
        th = _checks.vector(theta, "theta", length=self.n_params)
        plant = self.plant.with_parameters(**dict(zip(self.free, th.tolist(), strict=True)))
        return dataclasses.replace(self, plant=plant, _cache=self._cache)   # same structure, same code

    @property
    def excitation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) [input units] of the deviation from u_op that keeps the plant's input
        within its bounds."""
        lower, upper = (np.asarray(b, dtype=float) for b in self.plant.u_bounds)
        return lower - np.asarray(self.u_op), upper - np.asarray(self.u_op)

    @property
    def n_outputs(self) -> int:
        if self.measured != "output":
            return len(self.measured)
        if "ny" not in self._cache:   # one symbolic evaluation of h per structure
            self._cache["ny"] = self.plant.ny
        return self._cache["ny"]

    @property
    def output_std(self) -> np.ndarray | None:
        """The measured quantities' σ: ``noise_std``, else the plant's declared ``output_noise``
        (when it measures the outputs), else None (all alike)."""
        declared = self.plant.output_noise if self.measured == "output" else None
        given = declared if self.noise_std is None else self.noise_std
        if given is None:
            return None
        s = _checks.vector(given, "noise_std", length=self.n_outputs)
        if np.any(s <= 0):
            raise InputError("noise_std must be positive", field="noise_std")
        return s

    @property
    def weights(self) -> np.ndarray:
        s = self.output_std
        return np.ones(self.n_outputs) if s is None else 1.0 / s**2

    # ------------------------------------------------------------- CasADi
    def _symbols(self):
        import casadi as ca

        p = self.plant
        return ca.SX.sym("x", p.n), ca.SX.sym("u", p.m), ca.SX.sym("th", self.n_params)

    def _pdict(self, th):
        d = dict(self.plant.parameters)
        for i, name in enumerate(self.free):
            d[name] = th[i]
        return d

    def _output_expr(self, x, u, pdict):
        """The measured quantities at x under the plant's input u (read by outputs that read
        the input: a record's row pairs y(t) with u(t))."""
        import casadi as ca

        if self.measured == "output":
            return self.plant.h(x, u, pdict)
        return ca.vertcat(*[x[self.plant.states.index(s)] for s in self.measured])

    def _discrete(self, x, u, th):
        """x(t+1) = F(x(t), u(t); θ): RK4 with ``substeps`` over one sample, input held (CasADi
        expressions in, expression out)."""
        import casadi as ca

        if "f" not in self._cache:
            xs, us, ths = self._symbols()
            f = self.plant.dynamics(xs, us, self._pdict(ths))
            f = ca.vertcat(*f) if isinstance(f, list | tuple) else f
            self._cache["f"] = ca.Function("f", [xs, us, ths], [f])
        fun = self._cache["f"]
        h = self.Ts / self.substeps
        xs = x
        for _ in range(self.substeps):
            k1 = fun(xs, u, th)
            k2 = fun(xs + h / 2 * k1, u, th)
            k3 = fun(xs + h / 2 * k2, u, th)
            k4 = fun(xs + h * k3, u, th)
            xs = xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return xs

    def _rollout(self, N: int, jacobian: bool = True):
        """CasADi Function (U (m×N), θ, x0) → (Y (ny×N), ∂vec(Y)/∂θ, applied U), cached per N; without
        ``jacobian`` (Y, applied U) only (a third of the cost); with ``jacobian="x0"``
        (Y, ∂vec(Y)/∂θ, ∂vec(Y)/∂x0); with ``jacobian="end"`` (Y, x(N)), a shooting segment."""
        key = ("rollout", N, jacobian, self._compiled_in())
        if key in self._cache:
            return self._cache[key]
        import casadi as ca

        U, TH, X0, X, Y, Ua = self._rolled(N)
        if jacobian == "end":       # a shooting segment: (Y, x(N)) from its own initial state
            F = ca.Function("segment", [U, TH, X0], [Y, X[:, -1]])
            self._cache[key] = F
            return F
        if jacobian == "x0":        # also ∂vec(Y)/∂x(0): an estimated initial state
            F = ca.Function("rollout_x0", [U, TH, X0], [Y, ca.jacobian(ca.vec(Y), TH),
                                                         ca.jacobian(ca.vec(Y), X0)])
        elif jacobian:
            F = ca.Function("rollout", [U, TH, X0], [Y, ca.jacobian(ca.vec(Y), TH), Ua])
        else:
            F = ca.Function("simulate", [U, TH, X0], [Y, Ua])
        self._cache[key] = F
        return F

    def _step(self):
        """CasADi Function (x, u, θ) → (x(t+1), y(t) = h(x(t), u(t)), applied u), cached."""
        key = ("step", self._compiled_in())
        if key in self._cache:
            return self._cache[key]
        import casadi as ca

        x, u, th = self._symbols()
        fb = self.feedback
        u_applied = u if fb is None else u - ca.DM(fb[0]) @ (x - ca.DM(fb[1]))
        # the plant runs at u_op + the deviation; the applied input is reported as a deviation
        u_plant = u_applied + ca.DM(self.u_op)
        xs = self._discrete(x, u_plant, th)
        y = self._output_expr(x, u_plant, self._pdict(th))
        step = ca.Function("step", [x, u, th], [xs, y, u_applied])
        self._cache[key] = step
        return step

    def linearized_step(self):
        """The one-sample map and its Jacobians in x, for a filter: a CasADi Function
        (x (n,), u (m,), θ) → (x(t+1), ∂x(t+1)/∂x, y(t) = h(x(t), u(t)), ∂y/∂x), the input u the
        excitation as :meth:`delayed_inputs` gives it (the feedback and u_op applied inside).

        Returns
        -------
        casadi.Function
        """
        key = ("linearized_step", self._compiled_in())
        if key in self._cache:
            return self._cache[key]
        import casadi as ca

        x, u, th = self._symbols()
        xs, y, _ = self._step()(x, u, th)
        fun = ca.Function("linearized_step", [x, u, th], [xs, ca.jacobian(xs, x), y, ca.jacobian(y, x)])
        self._cache[key] = fun
        return fun

    def delayed_inputs(self, u) -> np.ndarray:
        """The excitation (N, m) as the plant's step sees it: checked, the input delays applied
        (deviations of 0 before the record's start).

        Parameters
        ----------
        u : array_like, shape (N, m) or (N,)

        Returns
        -------
        ndarray, shape (N, m)
        """
        return self._inputs(u)

    def _compiled_in(self) -> tuple:
        """What the compiled functions hold as constants (the cache is shared by the models that
        ``dataclasses.replace`` derives, which may change them)."""
        fb = None if self.feedback is None else tuple(np.asarray(a).tobytes() for a in self.feedback)
        return self.u_op, fb

    def _rolled(self, N: int):
        """MX symbols (U m×N, θ, x0) and the rollout's (X n×N of x(1…N), Y ny×N, applied U)."""
        import casadi as ca

        p = self.plant
        U = ca.MX.sym("U", p.m, N)
        TH = ca.MX.sym("TH", self.n_params)
        # the initial state is an argument, not a constant: models that differ only in x0 (the
        # windows of operating data) share the compiled rollout
        X0 = ca.MX.sym("X0", p.n)
        roll = self._step().mapaccum("roll", N, [0], [0])   # x accumulated; y(t) = h(x(t)), u(t) per sample
        X, Y, Ua = roll(X0, U, ca.repmat(TH, 1, N))
        return U, TH, X0, X, Y, Ua

    def simulate(self, u, theta=None, *, jacobian: bool = False):
        """ŷ (N, ny) for the input (N, m) [or the excitation r in closed loop]; with
        ``jacobian`` also ψ (N, ny, d) and the applied input (N, m).

        Parameters
        ----------
        u : array_like, shape (N, m)
            The input (the excitation r in closed loop).
        theta : array_like, shape (d,), optional
            The free parameters (default: the model's).
        jacobian : bool
            Also return ψ = ∂ŷ/∂θ and the applied input.

        Returns
        -------
        ndarray or tuple
            ŷ (N, ny), or (ŷ, ψ (N, ny, d), applied input (N, m)).
        """
        U = self._inputs(u)
        th = self.theta if theta is None else _checks.vector(theta, "theta", length=self.n_params)
        if not jacobian:
            Y, _ = self._rollout(U.shape[0], jacobian=False)(U.T, th, np.asarray(self.x0))
            return np.asarray(Y).T
        Y, J, Ua = self._rollout(U.shape[0])(U.T, th, np.asarray(self.x0))
        Y = np.asarray(Y).T
        N, ny = Y.shape
        # vec(Y) stacks Y column by column (ny per sample): row t·ny + j is output j at t
        psi = np.asarray(J).reshape(N, ny, self.n_params)
        return Y, psi, np.asarray(Ua).T

    def _inputs(self, u) -> np.ndarray:
        U = np.asarray(u, dtype=float)
        if U.ndim == 1:
            U = U[:, None]
        if U.ndim != 2 or U.shape[1] != self.plant.m:
            raise DimensionError(f"u must have shape (N, {self.plant.m}) for plant {self.plant.name!r}, "
                                 f"got {np.shape(u)}", field="u")
        if not np.all(np.isfinite(U)):
            raise InputError("u has non-finite values", field="u")
        if any(self.delay):        # the plant sees u(t − d): deviations of 0 before the start
            U = np.column_stack([np.concatenate([np.zeros(min(d, U.shape[0])), U[:U.shape[0] - d, j]])
                                 for j, d in enumerate(self.delay)])
        return U

    def __repr__(self) -> str:
        pars = ", ".join(f"{n}={v:.6g}" for n, v in zip(self.free, self.theta, strict=True))
        return f"PlantModel[{self.plant.name}]({pars}, Ts={self.Ts})"


def plant_information(model: PlantModel, u) -> np.ndarray:
    """Per-sample information (1/N) Σ ψ(t)ᵀ W ψ(t) of the experiment ``u`` at the model's θ.

    cov θ̂ ≈ λ₀ (N I)⁻¹ for output noise of variance λ₀ · noise_std², as for linear models.

    Parameters
    ----------
    model : PlantModel
        At its θ.
    u : array_like, shape (N, m)
        The experiment's input (the excitation r with a feedback).

    Returns
    -------
    ndarray, shape (d, d)
    """
    _, psi, _ = model.simulate(u, jacobian=True)
    W = model.weights
    N = psi.shape[0]
    return np.einsum("tjd,j,tje->de", psi, W, psi) / N


def check_identifiable(model, info, names=None, scale=None) -> None:
    """Refuse a singular information, judged scale-free (parameters of any units).

    Parameters
    ----------
    model : PlantModel
    info : ndarray, shape (k, k)
        The information of θ (k = d), or of θ and estimated initial states together.
    names : sequence of str, optional
        The k unknowns' names (default: θ's).
    scale : array_like, shape (k,), optional
        Their typical sizes, in which a direction is reported as relative changes
        (default: θ₀).

    Raises
    ------
    IdentifiabilityError
        Naming the unknowns the data do not inform, or the combination they do not separate.
    """
    names = list(model.free) if names is None else list(names)
    scale = model.theta if scale is None else np.asarray(scale, dtype=float)
    if not np.all(np.isfinite(info)):
        raise IdentifiabilityError("the information is not finite along this record: the plant's "
                                   "derivatives are infinite or NaN there (e.g. √h at h = 0); start the "
                                   "record, or the initial state, away from such a point")
    dg = np.sqrt(np.maximum(np.diag(info), 0.0))
    if np.any(dg == 0):
        bad = [n for n, v in zip(names, dg, strict=True) if v == 0]
        raise IdentifiabilityError(f"the data carry no information on {bad}: the experiment does not "
                                   "excite them (or they do not enter the measured outputs)")
    corr = info / np.outer(dg, dg)
    vals, vecs = np.linalg.eigh(0.5 * (corr + corr.T))
    # an exactly unidentifiable combination sits at rounding (1e-16 for the pendulum's m, l);
    # a weakly excited but identifiable one far above it (1e-9: its J_r, k from wheel angles
    # hundreds of times larger than the pendulum's)
    if vals[0] < 1e-12 * vals[-1]:
        v = vecs[:, 0] / dg                               # the direction in the unknowns' own units
        # the unidentifiable direction, as relative changes δθ_i/θ_i
        rel = v / np.where(scale != 0, scale, 1.0)
        rel = rel / rel[_checks.largest_index(rel)]          # the largest change reads +1
        combo = ", ".join(f"{c:+.3g} {n}" for c, n in zip(rel, names, strict=True) if abs(c) > 1e-3)
        raise IdentifiabilityError(
            f"{names} are not identifiable from this experiment: the information is "
            f"singular along the relative change ({combo}) (the data determine only combinations of "
            "these unknowns, or the input does not excite them); fix one of them at its known value "
            "or excite more")


def plant_model_to_dict(model: PlantModel) -> dict:
    """A JSON-ready description of a plant model with θ̂ (read back by
    :func:`plant_model_from_dict`): the plant by its built-in name or its file, every
    parameter's value, and the structure's settings."""
    p = model.plant
    if p.source is None and p.name not in PLANTS:
        raise InputError(f"plant {p.name!r} was defined inline: a saved model can name a built-in plant or "
                         "a plant loaded from its file (idmpc.plants.user.load_user_plant), not a function "
                         "in a running program", field="model")
    fb = None if model.feedback is None else {"K": np.asarray(model.feedback[0]).tolist(),
                                              "x_op": np.asarray(model.feedback[1]).tolist()}
    return {"structure": "plant", "plant": p.name, "source": p.source, "parameters": dict(p.parameters),
            "free": list(model.free), "names": list(model.free), "theta": model.theta.tolist(),
            "Ts": model.Ts,
            "measured": model.measured if model.measured == "output" else list(model.measured),
            "noise_std": None if model.noise_std is None else list(model.noise_std),
            "x0": list(model.x0), "u_op": list(model.u_op), "substeps": model.substeps, "feedback": fb,
            "delay": list(model.delay)}


def plant_model_from_dict(d: dict, *, where: str = "model") -> PlantModel:
    """The plant model :func:`plant_model_to_dict` wrote (a user's plant loaded from its file)."""
    try:
        if d.get("source"):
            file, _, name = str(d["source"]).rpartition(":")
            plant = load_user_plant(file, name, d["parameters"])
        else:
            plant = get_plant(d["plant"], **d["parameters"])
        fb = d.get("feedback")
        return PlantModel(plant, tuple(d["free"]), Ts=float(d["Ts"]),
                          measured=d["measured"] if d["measured"] == "output" else tuple(d["measured"]),
                          noise_std=None if d.get("noise_std") is None else tuple(d["noise_std"]),
                          x0=tuple(d["x0"]), substeps=int(d.get("substeps", 4)),
                          feedback=None if fb is None else (np.asarray(fb["K"]), np.asarray(fb["x_op"])),
                          u_op=tuple(d["u_op"]), delay=tuple(d.get("delay") or ()) or None)
    except (KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{where}: not a plant model written by idmpc ({type(exc).__name__}: {exc})",
                         field=where) from None
