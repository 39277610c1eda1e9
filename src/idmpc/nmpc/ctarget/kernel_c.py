"""The compiled engine's module for one plant, as C: its step entries and their wrappers.

:func:`kernel_c_source` translates the plant's generated kernel module (the one numba
compiles, :func:`idmpc.nmpc.kernel_cache.load_kernel`) with :mod:`idmpc.nmpc.ctarget.translate`:
the steps of the active set (``mpc_step``) and of the interior point (``mpc_step_ipm``),
with RK4 or the exact ZOH (``…_zoh``), with every function they call. Each entry also gets a wrapper of plain
pointers and sizes (``<entry>_raw``), the one a foreign-function call (ctypes) reaches.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from pathlib import Path

from idmpc.errors import UnsupportedError
from idmpc.nmpc.ctarget.c_types import HELPERS, TYPES, ArrayType, TupleType, c_type
from idmpc.nmpc.ctarget.lanes import plan_linearization
from idmpc.nmpc.ctarget.translate import Translator
from idmpc.nmpc.render import TERMINAL_ENTRIES, closed_loop_name

__all__ = ["C_ENTRIES", "EKF_ARGS", "ESTIMATOR_ARGS", "LOOP_ARGS", "LTI_ARGS", "STEP_ARGS", "TERMINAL_ARGS",
           "KernelC", "estimator_c_source", "kernel_c_source", "packed_layout"]

# the step entries the C target has: every one of the compiled engine (RK4 or exact ZOH,
# active set or interior point)
C_ENTRIES = ("mpc_step", "mpc_step_ipm", "mpc_step_zoh", "mpc_step_ipm_zoh")

_FA1, _FA2, _IA1, _IA3 = ArrayType("f", 1), ArrayType("f", 2), ArrayType("i", 1), ArrayType("i", 3)
_FA3 = ArrayType("f", 3)
#: The LTI plan's check (idmpc.nmpc._step_template.lti_deviation): x0, up, xp, Ts, par, scale and
#: its scratch X, U, A, B, c.
LTI_ARGS = (_FA1, _FA2, _FA2, "f64", _FA1, _FA1, _FA2, _FA2, _FA3, _FA3, _FA2)
#: A step's closed loop (templates/closed_loop.py.tmpl's signature).
LOOP_ARGS = tuple(zip(
    ("x0", "u_prev0", "K", "sub", "parT", "Ts", "bound", "fb", "ib", "nc", "lti", "max_iter", "pdas_passes",
     "Qx", "Ru", "wd2", "Sx", "target", "wrap", "flags", "XP0", "UP0", "WW0", "XP1", "UP1", "WW1", "X", "U",
     "status", "iters", "softened", "cost", "S"),
    (_FA1, _FA1, "i64", "i64", _FA1, "f64", _FA1, _FA1, _IA1, "i64", "bool", "i64", "i64",
     _FA2, _FA2, _FA1, _FA2, _FA1, _IA1, _IA1, _FA2, _FA2, _IA3, _FA2, _FA2, _IA3, _FA2, _FA2,
     _IA1, _IA1, _IA1, _FA1, _FA1), strict=True))

#: The step's arguments and their types (templates/mpc_step.py.tmpl's signature).
STEP_ARGS = (("x_meas", _FA1), ("u_prev", _FA1), ("first", "bool"), ("xp_old", _FA2), ("up_old", _FA2),
             ("W_old", _IA3), ("xp", _FA2), ("up", _FA2), ("W", _IA3), ("fb", _FA1), ("ib", _IA1),
             ("nc", "i64"), ("Ts", "f64"), ("lti", "bool"), ("max_iter", "i64"), ("pdas_passes", "i64"))


#: The "dare" terminal weight's recomputation (templates/terminal.py.tmpl): X, U, fb, ib, T,
#: Ts and its scratch.
TERMINAL_ARGS = (_FA2, _FA2, _FA1, _IA1, "i64", "f64", _FA1)
#: The compiled filters' updates and their arguments (idmpc.nmpc._step_template).
EKF_ARGS = (("fb", _FA1), ("idx", _IA1), ("u", _FA1), ("y", _FA1), ("predict", "bool"), ("Ts", "f64"),
            ("npar", "i64"))
ESTIMATOR_ARGS = {"ekf_update": EKF_ARGS, "ukf_update": (*EKF_ARGS, ("substeps", "i64"))}


@dataclass(frozen=True)
class KernelC:
    """A plant's kernel in C: the source and what it defines.

    Parameters
    ----------
    header : str
        The declarations a caller needs: the array views, the tuple structs and the
        prototypes of the public functions (the step entries, their raw wrappers, ``rhs``).
    body : str
        The definitions (after ``#include`` of the header, or the header pasted before).
    entries : dict
        Step entry → (its C function, its raw wrapper).
    ret_type : str
        The C struct the step entries return (status, QP iterations, SQP iterations).
    n_params : int
        The plant's parameters (the ``par`` view's length).
    parameters : tuple of str
        Their names, in the ``par`` order.
    module : Path
        The generated Python module it was translated from.
    loops : dict
        Step entry → the packed function of its closed loop (``loops=True``).
    terminal : str
        The C function of the terminal weight's entry (``terminal=``), else "".
    """

    header: str
    body: str
    entries: dict
    ret_type: str
    n_params: int
    parameters: tuple
    module: Path
    loops: dict = field(default_factory=dict)
    terminal: str = ""

    @property
    def source(self) -> str:
        """One translation unit: the header and the body."""
        return self.header + "\n" + self.body

    def renamed(self, name: str) -> KernelC:
        """The same code with ``idmpc_`` names under prefix ``name`` (an exported library's
        namespace: two libraries link into one program)."""
        def sub(text: str) -> str:
            return text.replace("idmpc_", f"{name}_")
        return KernelC(sub(self.header), sub(self.body), {e: tuple(sub(f) for f in fs) for e, fs in
                                                          self.entries.items()}, sub(self.ret_type),
                       self.n_params, self.parameters, self.module, terminal=sub(self.terminal))


def _module(path: Path):
    spec = importlib.util.spec_from_file_location(f"idmpc_c_source_{path.stem}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _raw_wrapper(tr: Translator, spec, raw: str) -> tuple[str, str]:
    """(prototype, definition) of ``raw(pointers and sizes…, int64_t *ret)``: the entry, its
    arrays built from plain pointers and their dimensions (three per array, 1 for unused)."""
    params, build, call = [], [], []
    for (name, t) in STEP_ARGS:
        if isinstance(t, ArrayType):
            ct = "double" if t.kind == "f" else "int64_t"
            params.append(f"{ct} *{name}")
            params += [f"int64_t {name}_n{d}" for d in range(3)]
            build.append(f"    {c_type(t)} v_{name} = {{{name}, {{{name}_n0, {name}_n1, {name}_n2}}}};")
            call.append(f"v_{name}")
        else:
            params.append(f"{c_type(t)} {name}")
            call.append(name)
    if not isinstance(spec.ret, TupleType):
        raise AssertionError("a step returns (status, QP iterations, SQP iterations)")
    params.append("int64_t *ret")
    proto = f"void {raw}({', '.join(params)})"
    body = "\n".join(build)
    outs = "\n".join(f"    ret[{i}] = (int64_t)r.e{i};" for i in range(len(spec.ret.items)))
    return proto + ";", (f"{proto}\n{{\n{body}\n"
                         f"    {tr.ctype(spec.ret)} r = {spec.cname}({', '.join(call)});\n{outs}\n}}\n")


def _packed_args(args, as_views: bool) -> list[str]:
    """The C expressions that read each argument of ``args`` from the packed arrays ``a``
    (each array's address and three dimensions, the integers and booleans) and ``f`` (the
    floats): an array as a view, or as its address and dimensions."""
    out, ia, fa = [], 0, 0
    for _, t in args:
        if isinstance(t, ArrayType):
            ptr = f"({'double' if t.kind == 'f' else 'int64_t'} *)(intptr_t)a[{ia}]"
            dims = [f"a[{ia + d}]" for d in (1, 2, 3)]
            out += [f"(({c_type(t)}){{{ptr}, {{{', '.join(dims)}}}}})"] if as_views else [ptr, *dims]
            ia += 4
        elif t == "f64":
            out.append(f"f[{fa}]")
            fa += 1
        else:
            out.append(f"(bool)a[{ia}]" if t == "bool" else f"a[{ia}]")
            ia += 1
    return out


def _packed_wrapper(raw: str) -> tuple[str, str]:
    """(prototype, definition) of ``raw_packed(a, f, ret)``: the raw wrapper's arguments read
    from two arrays — ``a`` the arrays' addresses and dimensions and the integer and boolean
    scalars, ``f`` the floating-point scalars, in :data:`STEP_ARGS` order — so that a
    foreign-function call converts three arguments, not forty-four."""
    proto = f"void {raw}_packed(const int64_t *a, const double *f, int64_t *ret)"
    return proto + ";", f"{proto}\n{{\n    {raw}({', '.join(_packed_args(STEP_ARGS, False))}, ret);\n}}\n"


def _packed_call(tr: Translator, spec, args, name: str) -> tuple[str, str]:
    """(prototype, definition) of ``name(a, f, ret)``: ``spec``'s function with its arguments
    read from ``a`` and ``f`` (:func:`_packed_args`) in the order of ``args``, its returned
    tuple's items into ``ret``."""
    proto = f"void {name}(const int64_t *a, const double *f, int64_t *ret)"
    outs = "\n".join(f"    ret[{i}] = (int64_t)r.e{i};" for i in range(len(spec.ret.items)))
    return proto + ";", (f"{proto}\n{{\n    {tr.ctype(spec.ret)} r = {spec.cname}(\n        "
                         + ",\n        ".join(_packed_args(args, True)) + f");\n{outs}\n}}\n")


def packed_layout(args=STEP_ARGS) -> tuple[dict, int, int]:
    """Where a packed wrapper reads each argument of ``args`` (default the step's): name →
    ("a" or "f", index), and the lengths of ``a`` and ``f``."""
    where, ia, fa = {}, 0, 0
    for name, t in args:
        if t == "f64":
            where[name] = ("f", fa)
            fa += 1
        else:
            where[name] = ("a", ia)
            ia += 4 if isinstance(t, ArrayType) else 1
    return where, ia, fa


def kernel_c_source(module_path, prefix: str = "idmpc_k_", entries=C_ENTRIES, *,
                    packed: bool = False, lti_check: bool = False, loops: bool = False,
                    terminal: str = "") -> KernelC:
    """The C translation of a generated kernel module's step entries and of ``rhs``.

    Parameters
    ----------
    module_path : str or Path
        The module :func:`idmpc.nmpc.kernel_cache.load_kernel` wrote for the plant.
    prefix : str
        Prefix of the C functions (a C identifier).
    entries : sequence of str
        The step entries to translate (of :data:`C_ENTRIES`; each is compiled code of its
        own: an export takes the one its settings run).
    packed : bool
        Also ``<entry>_raw_packed``, the raw wrapper with its arguments in two arrays (the
        ``c`` engine's ctypes call).
    lti_check : bool
        Also ``lti_deviation``, the LTI plan's distance from the model's rollout of its
        inputs (:mod:`idmpc.nmpc.lti`).
    loops : bool
        Also each entry's closed loop (step and RK4 plant, templates/closed_loop.py.tmpl),
        as a packed function (``KernelC.loops``).
    terminal : str
        Also this terminal weight entry (of :data:`idmpc.nmpc.render.TERMINAL_ENTRIES`: the
        "dare" weight of a changed model, ``KernelC.terminal``).

    Returns
    -------
    KernelC
    """
    entries = tuple(entries)
    if not entries or any(e not in C_ENTRIES for e in entries):
        raise UnsupportedError(f"the C target's step entries are {', '.join(C_ENTRIES)}; got {entries}",
                               field="entries")
    module_path = Path(module_path)
    mod = _module(module_path)
    tr = Translator(module_path.read_text(), vars(mod), prefix=prefix)
    types = tuple(t for _, t in STEP_ARGS)
    specs = {entry: tr.specialize(entry, types) for entry in entries}
    tr.specialize("rhs", (_FA1,) * 4)     # the plant, for a caller's simulation
    if lti_check:
        tr.specialize("lti_deviation", LTI_ARGS)
    if terminal and terminal not in dict(TERMINAL_ENTRIES):
        raise UnsupportedError(f"the terminal weight entries are {', '.join(dict(TERMINAL_ENTRIES))}; got "
                               f"{terminal!r}", field="terminal")
    tw = tr.specialize(terminal, TERMINAL_ARGS).cname if terminal else ""
    public = frozenset((*entries, "rhs", *(("lti_deviation",) if lti_check else ()),
                        *((terminal,) if terminal else ())))
    raws = {entry: f"{prefix}{entry}_raw" for entry in entries}
    wrappers = [_raw_wrapper(tr, spec, raws[entry]) for entry, spec in specs.items()]
    if packed:
        wrappers += [_packed_wrapper(raws[entry]) for entry in entries]
    loop_fns = {}
    if loops:
        for entry in entries:
            name = closed_loop_name(entry)
            loop_fns[entry] = f"{prefix}{name}_packed"
            wrappers.append(_packed_call(tr, tr.specialize(name, tuple(t for _, t in LOOP_ARGS)), LOOP_ARGS,
                                         loop_fns[entry]))
    rets = {tr.ctype(spec.ret) for spec in specs.values()}
    if len(rets) != 1:
        raise AssertionError("the step entries return one type")
    header = "\n".join([f"/* Translated by idmpc from {module_path.name}; do not edit. */", TYPES,
                        tr.header(public), *(w[0] for w in wrappers), ""])
    lanes_decl, lanes_defs = plan_linearization(tr)     # the plan's stages two or four at a time
    body = "\n".join([HELPERS, lanes_decl, tr.source(public), lanes_defs, *(w[1] for w in wrappers)])
    return KernelC(header=header, body=body, entries={e: (specs[e].cname, raws[e]) for e in entries},
                   ret_type=rets.pop(), n_params=int(mod.N_PARAMS), parameters=tuple(mod.PARAMETERS),
                   module=module_path, loops=loop_fns, terminal=tw)


def estimator_c_source(module_path, entry: str = "ekf_update", prefix: str = "idmpc_e_") -> tuple[str, str]:
    """(header, body) of the C translation of a generated module's compiled filter update:
    ``ekf_update`` (predict by the plant's RK4 map and its exact Jacobian, correct with the
    measured states, Joseph form) or ``ukf_update`` (the square-root cubature filter).

    Parameters
    ----------
    module_path : str or Path
        The module the filter runs (:func:`idmpc.nmpc.kernel_cache.load_kernel` of its plant).
    entry : str
        ``"ekf_update"`` or ``"ukf_update"``.
    prefix : str
        Prefix of the C functions.

    Returns
    -------
    tuple of str
    """
    module_path = Path(module_path)
    mod = _module(module_path)
    tr = Translator(module_path.read_text(), vars(mod), prefix=prefix)
    tr.specialize(entry, tuple(t for _, t in ESTIMATOR_ARGS[entry]))
    public = frozenset({entry})
    header = "\n".join([f"/* Translated by idmpc from {module_path.name}; do not edit. */", TYPES,
                        tr.header(public), ""])
    return header, "\n".join([HELPERS, tr.source(public)])
