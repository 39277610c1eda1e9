"""Scenario files: TOML parsed into frozen settings dataclasses.

One source of defaults and of error messages for the library, the CLI and the
files: each section is a dataclass; its ``__post_init__`` validates; unknown
keys, wrong types and bad values raise :class:`ScenarioError` naming the key,
what was expected and, for a typo, the nearest valid key.
"""

from __future__ import annotations

import dataclasses
import difflib
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

from idmpc.errors import IdmpcError

__all__ = [
    "ApplicationSpec",
    "DesignSpec",
    "ExperimentSpec",
    "HessianSpec",
    "ModelSpec",
    "Scenario",
    "ScenarioError",
    "ValidationSpec",
    "load_scenario",
    "parse_scenario",
]


class ScenarioError(IdmpcError, ValueError):
    """An invalid scenario (file or dictionary)."""


def _fail(where: str, msg: str):
    raise ScenarioError(f"{where}: {msg}")


_STRUCTURES = ("fir", "arx", "oe", "armax", "bj", "dcmotor")


@dataclass(frozen=True)
class ModelSpec:
    """[model]: the true system θ₀ and its noise variance λ₀."""

    structure: str = "fir"
    a: tuple[float, ...] = ()
    b: tuple[float, ...] = ()
    c: tuple[float, ...] = ()
    d: tuple[float, ...] = ()
    f: tuple[float, ...] = ()
    nk: int = 1
    lambda0: float = 0.1
    Ts: float = 0.05                      # dcmotor only [s]
    free: tuple[str, ...] = ("kS", "fS", "J2", "ka")  # dcmotor only
    parametrization: str = "greybox"      # dcmotor: "greybox", "oe" or "oe-integrator"

    def __post_init__(self):
        w = "model"
        if self.structure not in _STRUCTURES:
            _fail(f"{w}.structure", f"must be one of {_STRUCTURES}, got {self.structure!r}")
        if self.lambda0 <= 0:
            _fail(f"{w}.lambda0", f"must be > 0 (a noise variance), got {self.lambda0}")
        if self.structure != "dcmotor" and not self.b:
            _fail(f"{w}.b", "is required (the B polynomial coefficients)")
        if self.structure in ("arx", "armax") and not self.a:
            _fail(f"{w}.a", f"is required for structure {self.structure!r}")
        if self.parametrization not in ("greybox", "oe", "oe-integrator"):
            _fail(f"{w}.parametrization",
                  f"must be 'greybox', 'oe' or 'oe-integrator', got {self.parametrization!r}")

    def build(self):
        """The idmpc model at θ₀."""
        import idmpc

        s = self.structure
        try:
            if s == "fir":
                return idmpc.fir(self.b, nk=self.nk)
            if s == "arx":
                return idmpc.arx(self.a, self.b, nk=self.nk)
            if s == "oe":
                return idmpc.output_error(self.b, self.f, nk=self.nk)
            if s == "armax":
                return idmpc.armax(self.a, self.b, self.c, nk=self.nk)
            if s == "bj":
                return idmpc.box_jenkins(self.b, self.c, self.d, self.f, nk=self.nk)
            gb = idmpc.dc_motor(Ts=self.Ts, free=self.free)
            if self.parametrization == "greybox":
                return gb
            (num, den), _ = gb.discretize().transfer_functions()
            import numpy as np

            nk = int(np.argmax(np.abs(num) > 1e-14 * np.max(np.abs(num))))
            if self.parametrization == "oe":
                return idmpc.output_error(num[nk:], den[1:], nk=nk)
            # the motor's integrator known: den = F (1 − q⁻¹), θ = (b, f) of the rest
            from numpy.polynomial import polynomial as P

            f, rest = P.polydiv(den, [1.0, -1.0])
            if np.max(np.abs(rest)) > 1e-9 * np.max(np.abs(den)):
                _fail("model.parametrization", "'oe-integrator' needs a pole at z = 1 (an "
                      f"integrating plant); this transfer function's denominator is {den}")
            return idmpc.output_error(num[nk:], f[1:], nk=nk, integrators=1)
        except (ValueError, TypeError) as exc:
            _fail("model", str(exc))


@dataclass(frozen=True)
class ReferenceSpec:
    """[application.reference]: the reference signal shared by every evaluation."""

    kind: str = "square"     # square | step | steps
    amplitude: float = 1.0
    period: int = 20         # samples (square and steps: the full period)
    length: int = 100

    def __post_init__(self):
        if self.kind not in ("square", "step"):
            _fail("application.reference.kind", f"must be 'square' or 'step', got {self.kind!r}")
        if self.length < 2:
            _fail("application.reference.length", f"must be ≥ 2, got {self.length}")
        if self.period < 2:
            _fail("application.reference.period", f"must be ≥ 2, got {self.period}")

    def signal(self):
        import numpy as np

        n = np.arange(self.length)
        if self.kind == "step":
            return np.full(self.length, self.amplitude)
        return np.where((n // (self.period // 2)) % 2 == 0, self.amplitude, -self.amplitude)


@dataclass(frozen=True)
class ApplicationSpec:
    """[application]: the controller that will use the model, and how V_app measures it."""

    controller: str = "mpc"            # "p" | "mpc" | "hessian"
    gain: float = 1.0                  # P
    horizon: int = 10                  # MPC
    input_weight: float = 0.01
    rate_weight: float = 0.0
    u_bounds: tuple[float, float] | None = None
    du_bounds: tuple[float, float] | None = None
    y_bounds: tuple[float, float] | None = None
    semantics: str | None = None       # default: "model" for P, "controller" for MPC
    metric: str = "mse"                # "mse" | "stationary"
    hessian: tuple[tuple[float, ...], ...] | None = None  # controller = "hessian": V''_app given
    engine: str = "auto"               # MPC QP: "auto" (compiled kernel when it applies) | "kernel" | "osqp"
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)

    def __post_init__(self):
        w = "application"
        if self.controller not in ("p", "mpc", "hessian"):
            _fail(f"{w}.controller", f"must be 'p', 'mpc' or 'hessian', got {self.controller!r}")
        if self.semantics not in (None, "controller", "model"):
            _fail(f"{w}.semantics", f"must be 'controller' or 'model', got {self.semantics!r}")
        if self.metric not in ("mse", "stationary"):
            _fail(f"{w}.metric", f"must be 'mse' or 'stationary', got {self.metric!r}")
        if self.controller == "hessian" and self.hessian is None:
            _fail(f"{w}.hessian", "is required when controller = 'hessian' (the V''_app matrix)")
        if self.horizon < 1:
            _fail(f"{w}.horizon", f"must be ≥ 1, got {self.horizon}")

    def controller_spec(self):
        from idmpc.control import MPCSettings, PController

        if self.controller == "p":
            return PController(self.gain)
        try:
            return MPCSettings(horizon=self.horizon, input_weight=self.input_weight,
                               rate_weight=self.rate_weight, u_bounds=self.u_bounds,
                               du_bounds=self.du_bounds, y_bounds=self.y_bounds, engine=self.engine)
        except ValueError as exc:
            _fail("application", str(exc))

    @property
    def resolved_semantics(self) -> str:
        return self.semantics or ("model" if self.controller == "p" else "controller")


@dataclass(frozen=True)
class ExperimentSpec:
    """[experiment]: length, confidence, accuracy and loop of the identification experiment."""

    N: int = 500
    alpha: float = 0.95
    gamma: float = 100.0
    dof: str = "full"
    loop: str = "open"
    controller_num: tuple[float, ...] = (0.0,)
    controller_den: tuple[float, ...] = (1.0,)

    def __post_init__(self):
        w = "experiment"
        if self.N < 2:
            _fail(f"{w}.N", f"must be an integer ≥ 2, got {self.N}")
        if not 0 < self.alpha < 1:
            _fail(f"{w}.alpha", f"must lie in (0, 1), got {self.alpha}")
        if self.gamma <= 0:
            _fail(f"{w}.gamma", f"must be > 0, got {self.gamma}")
        if self.dof not in ("full", "rank"):
            _fail(f"{w}.dof", f"must be 'full' or 'rank', got {self.dof!r}")
        if self.loop not in ("open", "closed"):
            _fail(f"{w}.loop", f"must be 'open' or 'closed', got {self.loop!r}")


@dataclass(frozen=True)
class HessianSpec:
    """[hessian]: how V''_app(θ₀) is estimated."""

    method: str = "central"    # central | richardson | fit | ellipsoid
    level: float = 0.01        # probes reach level/γ
    points: int | None = None  # fit / ellipsoid sample size
    seed: int = 0

    def __post_init__(self):
        if self.method not in ("central", "richardson", "fit", "ellipsoid"):
            _fail("hessian.method", "must be 'central', 'richardson', 'fit' or 'ellipsoid', got "
                  f"{self.method!r}")
        if not 0 < self.level < 1:
            _fail("hessian.level", f"must lie in (0, 1), got {self.level}")


@dataclass(frozen=True)
class ConstraintSpec:
    """[[design.constraints]]: an extra constraint."""

    kind: str
    signal: str = "input"
    lower: float | None = None
    upper: float | None = None
    amplitude: float | None = None
    epsilon: float | None = None
    bound: float | None = None
    frequencies: tuple[float, ...] | None = None

    def __post_init__(self):
        if self.kind not in ("power", "amplitude", "floor", "variance", "spectrum"):
            _fail("design.constraints.kind", "must be 'power', 'amplitude', 'floor', 'variance' or "
                  f"'spectrum', got {self.kind!r}")

    def build(self):
        import numpy as np

        from idmpc import design as D

        try:
            if self.kind == "power":
                return D.PowerBound(self.signal, self.lower, self.upper)
            if self.kind == "amplitude":
                return D.AmplitudeBound(self.amplitude)
            if self.kind == "floor":
                return D.ExcitationFloor(self.epsilon)
            if self.kind == "variance":
                w = np.array(self.frequencies) if self.frequencies else np.linspace(0.01, np.pi, 64)
                return D.FrequencyVariance(w, self.bound)
            return D.SpectrumBound(None if self.frequencies is None else np.array(self.frequencies),
                                   self.upper)
        except (TypeError, ValueError) as exc:
            _fail(f"design.constraints ({self.kind})", str(exc))


@dataclass(frozen=True)
class DesignSpec:
    """[design]: the spectrum family and its order, the objective, extra constraints."""

    family: str = "partial_correlation"
    order: int = 10
    period: int | None = None         # multisine grid period (default N)
    band: tuple[float, float] = (0.0, 1.0)
    include_dc: bool = True
    objective: str = "input_power"
    power_budget: float | None = None
    constraints: tuple[ConstraintSpec, ...] = ()
    realization: str = "periodic"     # "periodic" (exact correlations) or "filter" (random)
    application_set: str = "ellipsoid"  # "ellipsoid" (E_app), "boundary" or "both"
    boundary_directions: int = 48

    def __post_init__(self):
        if self.realization not in ("periodic", "filter"):
            _fail("design.realization", f"must be 'periodic' or 'filter', got {self.realization!r}")
        if self.application_set not in ("ellipsoid", "boundary", "both"):
            _fail("design.application_set", "must be 'ellipsoid', 'boundary' or 'both', got "
                  f"{self.application_set!r}")
        if self.family not in ("partial_correlation", "moving_average", "multisine"):
            _fail("design.family", "must be 'partial_correlation', 'moving_average' or 'multisine', "
                  f"got {self.family!r}")
        if self.order < 1:
            _fail("design.order", f"must be ≥ 1, got {self.order}")

    def build_family(self, N: int):
        from idmpc import design as D

        if self.family == "partial_correlation":
            return D.PartialCorrelation(self.order)
        if self.family == "moving_average":
            return D.MovingAverage(self.order)
        try:
            return D.Multisine.grid(self.period or N, band=self.band, include_dc=self.include_dc)
        except ValueError as exc:
            _fail("design", str(exc))


@dataclass(frozen=True)
class ValidationSpec:
    """[validation]: the Monte Carlo proof."""

    runs: int = 1000
    white: bool = True

    def __post_init__(self):
        if self.runs < 0:
            _fail("validation.runs", f"must be ≥ 0, got {self.runs}")


@dataclass(frozen=True)
class Scenario:
    """A whole scenario: one per section, plus a name, a description and the seed."""

    name: str = "scenario"
    description: str = ""
    kind: str = "design"
    seed: int = 0
    model: ModelSpec = field(default_factory=ModelSpec)
    application: ApplicationSpec = field(default_factory=ApplicationSpec)
    experiment: ExperimentSpec = field(default_factory=ExperimentSpec)
    hessian: HessianSpec = field(default_factory=HessianSpec)
    design: DesignSpec = field(default_factory=DesignSpec)
    validation: ValidationSpec = field(default_factory=ValidationSpec)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ------------------------------------------------------------------ parsing
def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp)).replace("typing.", "")


def _coerce(value, tp, where: str):
    """Check and convert a TOML value to the annotated type (no silent broadcasting)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ScenarioError as exc:
                errors.append(str(exc))
        raise ScenarioError(errors[0] if errors else f"{where}: invalid value {value!r}")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            _fail(where, f"must be a table, got {type(value).__name__}")
        return _build(tp, value, where)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            _fail(where, f"must be an array, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            _fail(where, f"must be an array of {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            _fail(where, f"must be a number, got {type(value).__name__} {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(where, f"must be an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            _fail(where, f"must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            _fail(where, f"must be a string, got {type(value).__name__} {value!r}")
        return value
    return value


def _build(cls, data: dict, where: str):
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in data.items():
        path = f"{where}.{key}" if where else key
        if key not in names:
            near = difflib.get_close_matches(key, names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f"; valid keys: {', '.join(names)}"
            _fail(path, f"unknown key{hint}")
        kwargs[key] = _coerce(value, hints[key], path)
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except (TypeError, ValueError) as exc:
        _fail(where or "scenario", str(exc))


def parse_scenario(data: dict, *, overrides: dict | None = None) -> Scenario:
    """A :class:`Scenario` from a dictionary (e.g. parsed TOML), with dotted overrides."""
    data = _merge(data, overrides or {})
    if data.get("kind", "design") != "design":
        raise ScenarioError(f"kind: this is a {data['kind']!r} scenario; run it with idmpc "
                            f"{data['kind']}")
    return _build(Scenario, data, "")


def _merge(data: dict, overrides: dict) -> dict:
    import copy

    out = copy.deepcopy(data)
    for dotted, value in overrides.items():
        node = out
        parts = dotted.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"{dotted}: {p} is not a table")
        node[parts[-1]] = value
    return out


def load_scenario(source, *, overrides: dict | None = None) -> Scenario:
    """A scenario from a TOML file path or a built-in name (see :func:`builtin_scenarios`)."""
    from idmpc.scenario.builtin import builtin_path, builtin_scenarios

    path = Path(source)
    if not path.is_file() and not path.suffix:  # a built-in name (even if a folder has that name)
        names = builtin_scenarios()
        if source not in names:
            near = difflib.get_close_matches(str(source), names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ScenarioError(f"scenario {source!r} is neither a file nor a built-in{hint} "
                                f"(built-ins: {', '.join(names)})")
        path = builtin_path(source)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {path}: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML: {exc}") from exc
    return parse_scenario(data, overrides=overrides)
