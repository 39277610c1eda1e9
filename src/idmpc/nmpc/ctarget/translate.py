"""The compiled engine's Python, translated to C99: one algorithm, two targets.

The compiled MPC engine is written once, in the restricted Python that numba compiles
(the solvers of :mod:`idmpc.qp`, the step's templates and the plant's
generated derivatives, rendered into one module per plant by
:func:`idmpc.nmpc.kernel_cache.load_kernel`). This module reads that module's syntax tree
and writes the same functions in C, so the C step runs the same arithmetic in the same
order as the numba step (its inputs equal to rounding, its statuses and active sets the
same), without a second copy of the algorithm to keep in step.

The subset it translates is the one those modules use, typed as numba types it: float64,
int64 and bool scalars; float64 and int64 arrays of 1–3 dimensions (views of caller-owned
memory: a pointer and the dimensions, C order); tuples of arrays (the solvers'
workspaces) and of scalars (several return values). Statements: assignment (also to
tuples and array elements), augmented assignment, ``if``/``elif``/``else``, ``for`` over
``range`` with a constant step, ``while``, ``break``, ``continue``, ``return``. Calls: the
module's own functions (specialized per argument types, as numba does), ``min``, ``max``,
``abs``, ``int``, ``float``, ``math``'s and numpy's scalar functions, and the module's
``take1``/``take2``/``take3`` (a view of a flat buffer). Python's semantics are kept where
C's differ: ``%`` and ``//`` round towards −∞, ``min``/``max`` return their first argument
on ties, a ``for`` loop's variable keeps its last value. Anything else — allocation,
slicing, generators, lists, calls to other functions — is refused by name with its line, so
a kernel that the translator cannot write fails at export, never at run time.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass

from idmpc.nmpc.ctarget.c_types import (
    TranslationError,
    TupleType,
    c_type,
    literal_type,
    local_name,
)
from idmpc.nmpc.ctarget.emit import FunctionC

__all__ = ["Specialization", "Translator"]



@dataclass
class Specialization:
    """One specialization of a function: its argument types, C name, locals and body."""

    name: str
    cname: str
    args: tuple
    node: ast.FunctionDef
    ret: object = None
    env: dict | None = None
    body: str = ""


class Translator:
    """C99 for the functions of a generated kernel module reachable from some entries.

    Parameters
    ----------
    source : str
        The module's Python source (one ``def`` per function; module-level constants).
    constants : dict
        The module's global names and values (its ``__dict__``): numbers become literals.
    prefix : str
        Prefix of every generated C function (a valid C identifier).
    """

    def __init__(self, source: str, constants: dict, prefix: str = "idmpc_k_"):
        tree = ast.parse(source)
        self.functions = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
        # each function's text from its first decorator, for fresh copies of its tree
        lines = source.splitlines(keepends=True)
        self._texts = {}
        for name, n in self.functions.items():
            first = min([d.lineno for d in n.decorator_list] + [n.lineno])
            self._texts[name] = ("".join(lines[first - 1:n.end_lineno]), first)
        self.constants = {k: v for k, v in constants.items()
                          if literal_type(v) is not None and not k.startswith("__")}
        self.prefix = prefix
        self.specs: dict = {}       # (name, arg types) -> Specialization
        self.order: list = []       # specializations, callees before callers
        self.tuples: dict = {}      # TupleType -> C struct name
        self._stack: list = []

    # ---- types -------------------------------------------------------------------
    def tuple_name(self, t: TupleType) -> str:
        """The C struct of a tuple type (generated once per type)."""
        if t not in self.tuples:
            self.tuples[t] = f"{self.prefix}tup{len(self.tuples)}"
        return self.tuples[t]

    def ctype(self, t) -> str:
        return self.tuple_name(t) if isinstance(t, TupleType) else c_type(t)

    def specialize(self, name: str, args: tuple) -> Specialization:
        """The specialization of function ``name`` for argument types ``args`` (inferred
        and translated on first use, with every function it calls)."""
        key = (name, args)
        if key in self.specs:
            return self.specs[key]
        if key in self._stack:
            raise TranslationError(f"{name}: recursion is not translated")
        node = self.functions.get(name)
        if node is None:
            raise TranslationError(f"no function {name!r} in the kernel module")
        if len(node.args.args) != len(args) or node.args.vararg or node.args.kwonlyargs:
            raise TranslationError(f"{name}: called with {len(args)} arguments; it takes "
                                   f"{len(node.args.args)} positional ones")
        n_same = sum(1 for k in self.specs if k[0] == name)
        # (a copy: a specialization may rename its loop counters)
        cname = f"{self.prefix}{name}" + (f"_{n_same}" if n_same else "")
        spec = Specialization(name, cname, args, self._fresh(name))
        self._stack.append(key)
        try:
            FunctionC(self, spec).translate()
        finally:
            self._stack.pop()
        self.specs[key] = spec
        self.order.append(spec)
        return spec

    def _fresh(self, name: str) -> ast.FunctionDef:
        """A new tree of function ``name`` (a specialization renames its loop counters in
        its own): its text parsed again, with the module's line numbers — a fifth of the
        time of ``copy.deepcopy`` on a step entry of tens of thousands of nodes."""
        text, first = self._texts[name]
        node = ast.parse(text).body[0]
        ast.increment_lineno(node, first - 1)
        return node

    # ---- output ------------------------------------------------------------------
    def prototype(self, spec: Specialization) -> str:
        params = []
        for a, t in zip(spec.node.args.args, spec.args, strict=True):
            cname = local_name(a.arg)
            params.append(f"const {self.ctype(t)} *{cname}" if isinstance(t, TupleType)
                          else f"{self.ctype(t)} {cname}")
        ret = "void" if spec.ret is None else self.ctype(spec.ret)
        return f"{ret} {spec.cname}({', '.join(params) or 'void'})"

    def tuple_structs(self) -> str:
        out = []
        for t, name in self.tuples.items():
            fields = " ".join(f"{self.ctype(it)} e{i};" for i, it in enumerate(t.items))
            out.append(f"typedef struct {{ {fields} }} {name};")
        return "\n".join(out)

    def header(self, public: frozenset) -> str:
        """The tuple structs and the prototypes of the functions named in ``public``."""
        protos = [f"{self.prototype(spec)};" for spec in self.order if spec.name in public]
        return "\n".join([self.tuple_structs(), "", *protos, ""])

    def source(self, public: frozenset = frozenset()) -> str:
        """Every specialization's body, after the prototypes of the static ones (functions
        named in ``public`` have external linkage and their prototypes in :meth:`header`)."""
        protos, bodies = [], []
        for spec in self.order:
            storage = "" if spec.name in public else ("static inline " if _inline(spec.node) else "static ")
            if storage:
                protos.append(f"{storage}{self.prototype(spec)};")
            bodies.append(f"{storage}{self.prototype(spec)}\n{{\n{spec.body}}}\n")
        return "\n".join([*protos, "", *bodies])


def _inline(node: ast.FunctionDef) -> bool:
    """Whether the function asks to be inlined (``@njit(inline="always")``: numba inlines
    it, and the C gets ``static inline``)."""
    for d in node.decorator_list:
        if isinstance(d, ast.Call):
            for kw in d.keywords:
                if kw.arg == "inline" and isinstance(kw.value, ast.Constant) and kw.value.value == "always":
                    return True
    return False
