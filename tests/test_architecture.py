"""The house: layers that read downwards, no circles, no private names across modules, lazy
imports only where they say why — read from the source (ast), nothing run. And the recipes of
docs/architecture.md followed from outside the package: a design constraint, an MPC engine, a
data format and a model structure, each added without touching idmpc's files."""

from __future__ import annotations

import ast
import dataclasses
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

import idmpc

REPO = Path(__file__).resolve().parents[1]
# the repository's source (the tests may run against an installed copy: the same files)
ROOT = REPO / "src" / "idmpc" if (REPO / "src" / "idmpc").is_dir() else Path(idmpc.__file__).parent

# bottom to top; a module may import its own layer and those below (docs/architecture.md)
LAYERS = [
    ("base", {"idmpc._checks", "idmpc._interrupt", "idmpc._jit", "idmpc._output", "idmpc._provenance",
              "idmpc._version", "idmpc._vocabulary", "idmpc.errors", "idmpc.io", "idmpc.parallel",
              "idmpc.spectra", "idmpc.status", "idmpc.report"}),
    ("qp", {"idmpc.qp"}),
    ("plants", {"idmpc.plants"}),
    ("models", {"idmpc.models", "idmpc.systems"}),
    ("signals", {"idmpc.signals"}),
    ("nmpc", {"idmpc.nmpc"}),
    ("identification", {"idmpc.identification"}),
    ("control", {"idmpc.control"}),
    ("sim", {"idmpc.sim"}),
    ("application", {"idmpc.application"}),
    ("design", {"idmpc.design"}),
    ("validation", {"idmpc.validation"}),
    ("figures", {"idmpc.plotting", "idmpc.mpc_plots", "idmpc.mimo_plots", "idmpc.plant_plots"}),
    ("scenario", {"idmpc.scenario"}),
    ("studies", {"idmpc.studies"}),
    ("front ends", {"idmpc.cli", "idmpc.bench", "idmpc.__main__"}),
]


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(ROOT.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        parts = ["idmpc", *p.relative_to(ROOT).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _rank(module: str) -> int:
    for i, (_, prefixes) in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return i
    raise AssertionError(f"{module} is in no layer of LAYERS: add it (and to docs/architecture.md)")


def _imports():
    """(module, line, imported module, names, inside a function, source line) for every import of idmpc."""
    for mod, path in MODULES.items():
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        tree = ast.parse(text)
        parents = {c: n for n in ast.walk(tree) for c in ast.iter_child_nodes(n)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [(a.name, []) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [(node.module, [a.name for a in node.names])]
            else:
                continue
            inside, up = False, parents.get(node)
            while up is not None:
                if isinstance(up, ast.FunctionDef | ast.AsyncFunctionDef):
                    inside = True
                    break
                up = parents.get(up)
            for target, names in targets:
                if target == "idmpc" or target.startswith("idmpc."):
                    src = lines[node.lineno - 1] + (lines[node.lineno - 2] if node.lineno > 1 else "")
                    yield mod, node.lineno, target, names, inside, src


def _resolved(target: str, names) -> list[str]:
    """The modules an import statement loads (``from pkg import module`` names a module)."""
    out = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
    t = target
    while t not in MODULES and "." in t:
        t = t.rsplit(".", 1)[0]
    return out + ([t] if t in MODULES else [])


def test_every_import_points_down_the_layers():
    upward = []
    for mod, line, target, names, _, _ in _imports():
        if mod == "idmpc":   # the package's lazy public API (PEP 562) sits above every layer
            continue
        for dest in _resolved(target, names):
            if dest != "idmpc" and dest != mod and _rank(dest) > _rank(mod):
                upward.append(f"{mod}:{line} imports {dest} ({LAYERS[_rank(dest)][0]} is above "
                              f"{LAYERS[_rank(mod)][0]})")
    assert not upward, upward


def test_no_import_circles():
    graph = defaultdict(set)
    for mod, _, target, names, _, _ in _imports():
        for dest in _resolved(target, names):
            if dest not in (mod, "idmpc"):
                graph[mod].add(dest)
    # a circle is a path back to the start: depth-first search with colours
    colour, stack, circles = {}, [], []

    def visit(v):
        colour[v] = 1
        stack.append(v)
        for w in sorted(graph[v]):
            if colour.get(w) == 1:
                circles.append([*stack[stack.index(w):], w])
            elif w not in colour:
                visit(w)
        stack.pop()
        colour[v] = 2

    for v in sorted(MODULES):
        if v not in colour:
            visit(v)
    assert not circles, circles


def test_no_private_name_is_imported_from_another_module():
    private = [f"{mod}:{line} {target}.{n}" for mod, line, target, names, _, _ in _imports()
               for n in names if n.startswith("_") and not n.startswith("__") and f"{target}.{n}" not in MODULES]
    assert not private, private


def test_imports_inside_functions_say_why():
    """Only lazy on purpose (start-up time, an optional dependency), and each says so."""
    local = [(mod, line, src) for mod, line, _, _, inside, src in _imports() if inside]
    unexplained = [f"{mod}:{line}" for mod, line, src in local if "lazy" not in src]
    assert not unexplained, unexplained
    assert len(local) <= 30, f"{len(local)} function-local imports of idmpc modules"


def test_modules_stay_small():
    """No module over 500 lines."""
    big = {m: p.read_text().count("\n") + 1 for m, p in MODULES.items()}
    over = {m: n for m, n in big.items() if n > 500}
    assert not over, over


# functions over 80 lines that are not one algorithm kept whole (their docstring says so):
# none left (the five over 80 are compiled kernels kept whole); a long one must be split, or
# listed here with its length and why
LONG_FUNCTIONS: dict[str, int] = {}


def _functions():
    for mod, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                yield f"{mod}:{node.name}", (node.end_lineno or node.lineno) - node.lineno + 1, node


def test_functions_stay_short():
    """No function over 80 lines unless it is one algorithm that reads better whole (its
    docstring says "kept whole") or one of the listed, which must not grow; at most five are
    kept whole."""
    over = [f"{key} ({n} lines)" for key, n, node in _functions() if n > 80
            and "kept whole" not in (ast.get_docstring(node) or "") and n > LONG_FUNCTIONS.get(key, 80)]
    assert not over, over
    whole = [key for key, n, node in _functions() if n > 80 and "kept whole" in (ast.get_docstring(node) or "")]
    assert len(whole) <= 5, whole


# ------------------------------------------------------------------ the recipes, from outside
@dataclasses.dataclass(frozen=True)
class _ParameterBound:
    """A toy design constraint: the information in the first parameter at least ``floor``."""

    floor: float
    name: str = "first_parameter_floor"

    def sdp_constraints(self, ctx):
        e = np.zeros(ctx.d)
        e[0] = 1.0
        row = e @ ctx.information @ e     # I₁₁, affine in the spectrum
        return [row >= self.floor], lambda: ("vec", np.atleast_1d(row.value), np.atleast_1d(self.floor))


def test_a_design_constraint_added_from_outside_the_package():
    """The least power with I₁₁ ≥ f: for an FIR model the per-sample information is the
    input's Toeplitz correlation matrix, I₁₁ = r(0) = P, so the least power is exactly f."""
    model = idmpc.fir([0.5, 0.3])
    lam, floor = 0.1, 2.0
    res = idmpc.design_input(model, idmpc.Experiment(N=100, lambda0=lam), idmpc.PartialCorrelation(order=2),
                             [_ParameterBound(floor)])
    assert res.input_power == pytest.approx(floor, rel=1e-5)
    assert res.information[0, 0] >= floor * (1 - 1e-6)
    assert res.active == ["first_parameter_floor"]


def test_a_design_constraint_reaches_toml_by_one_entry(monkeypatch):
    """One entry in CONSTRAINT_KINDS (kind → class) and the class's fields are the table's keys."""
    import tomllib

    from idmpc.scenario import parse_scenario
    from idmpc.scenario.builtin import builtin_path
    from idmpc.scenario.design_tables import CONSTRAINT_KINDS

    monkeypatch.setitem(CONSTRAINT_KINDS, "first", _ParameterBound)
    data = tomllib.loads(builtin_path("fir-p-stationary").read_text())
    data.setdefault("design", {})["constraints"] = [{"kind": "first", "floor": 2.0}]
    (con,) = parse_scenario(data).design.constraints
    assert con == _ParameterBound(2.0)


class _HoldEngine:
    """A toy MPC engine: holds the previous input (a controller of the engine interface)."""

    engine = "hold"
    engine_note = ""
    load_seconds = None

    def __init__(self, plant, settings):
        from idmpc.nmpc import mpc_problem

        self.plant, self.settings, self.stats = plant, settings, {"steps": 0}
        self.problem = mpc_problem(plant, settings)

    def initial_state(self, x0, u_prev=None):
        from idmpc.nmpc import SLMPCState

        T, m = self.settings.horizon, self.plant.m
        u = np.zeros(m) if u_prev is None else np.asarray(u_prev, float)
        return SLMPCState(np.tile(np.asarray(x0, float), (T + 1, 1)), np.tile(u, (T, 1)), u)

    def step(self, state, x):
        from idmpc.nmpc import SLMPCState, StepRecord
        from idmpc.status import Status

        self.stats["steps"] += 1
        new = SLMPCState(state.x_plan, state.u_plan, state.u_prev, k=state.k + 1)
        return state.u_prev, new, StepRecord(Status.SOLVED, 0, 0, 0.0, 0.0, 0.0, False, state.x_plan,
                                             state.u_plan)


def test_an_mpc_engine_registered_from_outside_the_package():
    """Registered once, the engine is a valid name for make_controller and a scenario's
    mpc.engine, "auto" keeps its preference, and the closed loop runs on it: holding u = 0
    on the cart-pole leaves the cart where it is (the pole's swing moves it only through the
    coupling, which is zero at rest upright)."""
    from idmpc.nmpc import ENGINES, Engine, NMPCSettings, make_controller, register_engine
    from idmpc.nmpc.engines import choose_engine
    from idmpc.scenario.kinds import load_mpc_scenario

    plant = idmpc.get_plant("cart_pole")
    settings = NMPCSettings(Ts=0.05, horizon=10, state_weight=np.ones(plant.n), input_weight=np.ones(plant.m),
                            target=np.zeros(plant.n))
    register_engine(Engine("hold", _HoldEngine, lambda s: "", priority=1000, description="toy"))
    try:
        ctrl = make_controller(plant, settings, "hold")
        assert isinstance(ctrl, _HoldEngine)
        assert choose_engine(settings, "auto")[0].name != "hold"   # priority 1000: last
        run = idmpc.simulate_mpc(plant, ctrl, np.zeros(plant.n), 5)
        assert run.status == "completed" and np.all(run.u == 0) and np.allclose(run.x, 0.0)
        assert load_mpc_scenario("pendulum-balance", overrides={"mpc.engine": "hold"}).mpc.engine == "hold"
    finally:
        ENGINES.pop("hold")
    with pytest.raises(idmpc.InputError, match="mpc.engine"):
        load_mpc_scenario("pendulum-balance", overrides={"mpc.engine": "hold"})


def test_a_data_format_registered_from_outside_the_package(tmp_path):
    """A whitespace-separated text format: load_data reads it through the same column and Ts
    checks as CSV."""
    from idmpc.identification.data import READERS, register_reader

    def read_dat(path):
        head, *rows = path.read_text().split("\n")
        values = np.array([[float(v) for v in r.split()] for r in rows if r.strip()])
        return {name: values[:, j] for j, name in enumerate(head.split())}

    path = tmp_path / "rig.dat"
    t = np.arange(50) * 0.02
    u = np.sin(t)
    path.write_text("t u y\n" + "\n".join(f"{a} {b} {0.5 * b}" for a, b in zip(t, u, strict=True)))
    register_reader(".dat", read_dat)
    try:
        data = idmpc.load_data(path)
        assert data.Ts == pytest.approx(0.02) and np.allclose(data.y, 0.5 * u)
    finally:
        READERS.pop(".dat")
    with pytest.raises(idmpc.InputError, match="unknown data format"):
        idmpc.load_data(path)


@dataclasses.dataclass(frozen=True, eq=False)
class _Gain:
    """A toy model structure y = θ u(t−1) + e: the one-parameter FIR, written from scratch."""

    theta: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.7]))
    names: tuple = ("g",)
    Ts: float | None = None
    structure: str = "gain"

    @property
    def n_params(self) -> int:
        return 1

    def with_theta(self, theta):
        return dataclasses.replace(self, theta=np.asarray(theta, float).reshape(1))

    def freqresp(self, omega):
        z1 = np.exp(-1j * np.asarray(omega, float))
        return self.theta[0] * z1, np.ones_like(z1)

    def sensitivity(self, omega):
        z1 = np.exp(-1j * np.asarray(omega, float))
        return z1[:, None], np.zeros((z1.size, 1), complex)


def test_a_model_structure_defined_outside_the_package():
    """Its per-sample information under white input of power P is P (the FIR's, exactly; cov
    θ̂ ≈ λ₀ (N I)⁻¹), read only through the model's methods."""
    m = _Gain()
    info = idmpc.information_matrix(m, idmpc.white_spectrum(2.0), lambda0=0.5)
    assert info.shape == (1, 1) and info[0, 0] == pytest.approx(2.0, rel=1e-9)


def test_architecture_page_names_every_layer():
    text = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    for name, prefixes in LAYERS:
        for p in prefixes:
            short = p.removeprefix("idmpc.")
            if (ROOT / short).is_dir():   # each folder is named with its job
                assert f"`{short}/`" in text, f"docs/architecture.md does not name {short}/ ({name})"


def test_registered_pieces_that_are_wrong_are_refused_by_name(tmp_path):
    """A user's engine or reader that is not what the table needs is an InputError naming it,
    never a traceback from inside make_controller or load_data."""
    from idmpc.identification.data import READERS, register_reader
    from idmpc.nmpc import ENGINES, Engine, NMPCSettings, make_controller, register_engine

    with pytest.raises(idmpc.InputError, match="Engine.build must be callable"):
        Engine("broken", None, lambda s: "")
    plant = idmpc.get_plant("cart_pole")
    settings = NMPCSettings(Ts=0.05, horizon=10, state_weight=np.ones(plant.n), input_weight=np.ones(plant.m),
                            target=np.zeros(plant.n))
    register_engine(Engine("mute", _HoldEngine, lambda s: None))
    try:
        with pytest.raises(idmpc.InputError, match="covers.*must return a string"):
            make_controller(plant, settings, "mute")
    finally:
        ENGINES.pop("mute")
    path = tmp_path / "rig.dat"
    path.write_text("t u y\n")
    for read, what in ((lambda p: None, "must return"), (lambda p: 1 / 0, "reader .* failed: ZeroDivisionError")):
        register_reader(".dat", read)
        try:
            with pytest.raises(idmpc.InputError, match=what):
                idmpc.load_data(path)
        finally:
            READERS.pop(".dat")
    from idmpc.scenario import ScenarioError, parse_any

    with pytest.raises(ScenarioError, match="kind: must be one of"):
        parse_any({"kind": ["mpc"]})


def test_every_data_file_of_the_package_is_installed():
    """A file the package reads at run time (a template, a built-in scenario) must match a
    package-data pattern of pyproject.toml, or an installed idmpc lacks it (the C target's
    templates once did: `idmpc export c` failed from a wheel, not from the source tree)."""
    import fnmatch
    import tomllib

    pyproject = REPO / "pyproject.toml"
    if not pyproject.is_file() or not (REPO / "src" / "idmpc").is_dir():
        pytest.skip("needs the source tree")
    patterns = tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["package-data"]["idmpc"]
    src = REPO / "src" / "idmpc"
    data = [p.relative_to(src).as_posix() for p in src.rglob("*")
            if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts]
    missing = [f for f in data if not any(fnmatch.fnmatch(f, pat) for pat in patterns)]
    assert data and not missing, missing
