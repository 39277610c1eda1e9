"""The compiled engine's Python, translated to C99: one algorithm, two targets.

The compiled MPC engine is written once, in the restricted Python that numba compiles
(:mod:`idmpc.qp.riccati`, :mod:`idmpc.qp.ipm`, the step's templates and the plant's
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
import copy
import math
from dataclasses import dataclass

from idmpc.errors import UnsupportedError

__all__ = ["ArrayType", "TranslationError", "Translator", "TupleType", "c_type"]


class TranslationError(UnsupportedError):
    """The kernel uses a construct the C translator does not write."""


@dataclass(frozen=True)
class ArrayType:
    """A float64 ("f") or int64 ("i") array of ``ndim`` dimensions (a C-order view)."""

    kind: str
    ndim: int


@dataclass(frozen=True)
class TupleType:
    """A tuple of scalars and arrays (its items' types)."""

    items: tuple


F64, I64, BOOL = "f64", "i64", "bool"
_SCALAR_C = {F64: "double", I64: "int64_t", BOOL: "bool"}

# names a C local may not take: keywords, and the functions and macros the C uses
_RESERVED = frozenset("""auto break case char const continue default do double else enum extern float for
goto if inline int long register restrict return short signed sizeof static struct switch typedef union
unsigned void volatile while bool true false sqrt fabs sin cos tan asin acos atan atan2 sinh cosh tanh
asinh acosh atanh exp expm1 log log1p log2 log10 pow floor ceil hypot copysign erf isfinite isnan
INFINITY NAN main fmod llabs""".split())

_MATH1 = {"sqrt": "sqrt", "sin": "sin", "cos": "cos", "tan": "tan", "asin": "asin", "acos": "acos",
          "atan": "atan", "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "asinh": "asinh", "acosh": "acosh",
          "atanh": "atanh", "exp": "exp", "expm1": "expm1", "log": "log", "log1p": "log1p", "log2": "log2",
          "log10": "log10", "erf": "erf", "fabs": "fabs"}
_MATH2 = {"atan2": "atan2", "hypot": "hypot", "copysign": "copysign", "pow": "pow"}
_CONSTS = {"pi": math.pi, "inf": math.inf, "e": math.e, "nan": math.nan}

_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}
_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}


def c_type(t) -> str:
    """The C type of a scalar or array type (tuples are generated structs)."""
    if isinstance(t, ArrayType):
        return "idmpc_fa" if t.kind == "f" else "idmpc_ia"
    return _SCALAR_C[t]


def _join(a, b, where: str):
    if a is None or a == b:
        return b
    if b is None:
        return a
    scalars = (BOOL, I64, F64)
    if a in scalars and b in scalars:
        return scalars[max(scalars.index(a), scalars.index(b))]
    if isinstance(a, TupleType) and isinstance(b, TupleType) and len(a.items) == len(b.items):
        return TupleType(tuple(_join(x, y, where) for x, y in zip(a.items, b.items, strict=True)))
    raise TranslationError(f"{where}: a name holds both {a} and {b}; the C translation needs one type")


def c_literal(v) -> str:
    """A Python number as a C literal (floats round-trip exactly)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return f"INT64_C({v})"
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    s = repr(float(v))
    return s if any(ch in s for ch in ".en") else s + ".0"


def _literal_type(v):
    if isinstance(v, bool):
        return BOOL
    if isinstance(v, int):
        return I64
    if isinstance(v, float):
        return F64
    return None


@dataclass
class _Spec:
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
        self.constants = {k: v for k, v in constants.items()
                          if _literal_type(v) is not None and not k.startswith("__")}
        self.prefix = prefix
        self.specs: dict = {}       # (name, arg types) -> _Spec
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

    def specialize(self, name: str, args: tuple) -> _Spec:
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
        spec = _Spec(name, f"{self.prefix}{name}" + (f"_{n_same}" if n_same else ""), args, copy.deepcopy(node))
        self._stack.append(key)
        try:
            _Function(self, spec).translate()
        finally:
            self._stack.pop()
        self.specs[key] = spec
        self.order.append(spec)
        return spec

    # ---- output ------------------------------------------------------------------
    def prototype(self, spec: _Spec) -> str:
        params = []
        for a, t in zip(spec.node.args.args, spec.args, strict=True):
            cname = _local(a.arg)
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
            storage = "" if spec.name in public else "static "
            if storage:
                protos.append(f"{storage}{self.prototype(spec)};")
            bodies.append(f"{storage}{self.prototype(spec)}\n{{\n{spec.body}}}\n")
        return "\n".join([*protos, "", *bodies])


def _local(name: str) -> str:
    return f"{name}_" if name in _RESERVED or name.startswith("idmpc_") else name


class _Function:
    """Type inference and C for one specialization (numba's rules for numba's subset)."""

    def __init__(self, tr: Translator, spec: _Spec):
        self.tr, self.spec = tr, spec
        self.params = {a.arg: t for a, t in zip(spec.node.args.args, spec.args, strict=True)}
        self.env = dict(self.params)
        self.ret = None
        self.returns_value = None
        self.tmp = 0
        self.lenient = False

    def where(self, node) -> str:
        return f"{self.spec.name}, line {getattr(node, 'lineno', '?')}"

    def fail(self, node, what: str):
        raise TranslationError(f"{self.where(node)}: {what} is not translated to C "
                               f"({ast.unparse(node)[:80]!r})")

    # ---- inference ---------------------------------------------------------------
    def infer(self, body):
        for _ in range(20):   # until the locals' types are fixed
            before = dict(self.env), self.ret
            self.infer_block(body)
            if (dict(self.env), self.ret) == before:
                return
        raise TranslationError(f"{self.spec.name}: the types of its names do not settle")

    def translate(self):
        body = [s for s in self.spec.node.body
                if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
        self.lenient = True      # (float indices are what the renaming below resolves)
        self.infer(body)
        self.lenient = False
        # numba types each definition of a name (SSA): a loop counter that is a float
        # elsewhere in the function is, in C, a name of its own inside its loop
        loops = [n for n in ast.walk(ast.Module(body=body, type_ignores=[]))
                 if isinstance(n, ast.For) and self.env.get(n.target.id) == F64]
        if loops:
            for i, loop in enumerate(loops):
                old, new = loop.target.id, f"{loop.target.id}_loop{i}"
                for n in ast.walk(loop):
                    if isinstance(n, ast.Name) and n.id == old:
                        n.id = new
            self.env, self.ret, self.returns_value = dict(self.params), None, None
        self.infer(body)
        self.spec.ret, self.spec.env = self.ret, self.env
        untyped = [k for k, t in self.env.items() if t is None]
        if untyped:
            raise TranslationError(f"{self.spec.name}: no type for {', '.join(untyped)}")
        lines = [f"    (void){_local(p)};" for p in self.params]
        for name, t in self.env.items():
            if name in self.params:
                continue
            init = "{0}" if isinstance(t, (ArrayType, TupleType)) else "0"
            lines.append(f"    {self.tr.ctype(t)} {_local(name)} = {init}; (void){_local(name)};")
        self.indent = 1
        lines += self.block(body)
        self.spec.body = "".join(line + "\n" for line in lines)

    def assign_type(self, target, t, node):
        if isinstance(target, ast.Name):
            if target.id in self.params and self.params[target.id] != _join(self.params[target.id], t,
                                                                            self.where(node)):
                self.fail(node, "widening the type of a parameter")
            self.env[target.id] = _join(self.env.get(target.id), t, self.where(node))
        elif isinstance(target, ast.Tuple):
            if not isinstance(t, TupleType) or len(t.items) != len(target.elts):
                self.fail(node, "unpacking a value that is not a tuple of that length")
            for el, it in zip(target.elts, t.items, strict=True):
                self.assign_type(el, it, node)
        elif isinstance(target, ast.Subscript):
            self.type_of(target)
        else:
            self.fail(node, f"assignment to {type(target).__name__}")

    def infer_block(self, body):
        for s in body:
            if isinstance(s, ast.Assign):
                if len(s.targets) != 1:
                    self.fail(s, "chained assignment")
                self.value_check(s.value)
                self.assign_type(s.targets[0], self.type_of(s.value), s)
            elif isinstance(s, ast.AugAssign):
                t = self.binop_type(s.op, self.type_of(s.target), self.type_of(s.value), s)
                if isinstance(s.target, ast.Name):
                    self.assign_type(s.target, t, s)
            elif isinstance(s, ast.If):
                self.cond_type(s.test)
                self.infer_block(s.body)
                self.infer_block(s.orelse)
            elif isinstance(s, ast.For):
                self.range_args(s)
                self.assign_type(s.target, I64, s)
                self.infer_block(s.body)
            elif isinstance(s, ast.While):
                if s.orelse:
                    self.fail(s, "while … else")
                self.cond_type(s.test)
                self.infer_block(s.body)
            elif isinstance(s, ast.Return):
                t = None if s.value is None else self.type_of(s.value)
                has = t is not None
                if self.returns_value is not None and self.returns_value != has:
                    self.fail(s, "returning a value on some paths and none on others")
                self.returns_value = has
                if has:
                    self.ret = _join(self.ret, t, self.where(s))
            elif isinstance(s, ast.Expr):
                if not isinstance(s.value, ast.Constant):
                    self.type_of(s.value)
            elif not isinstance(s, (ast.Break, ast.Continue, ast.Pass)):
                self.fail(s, f"the statement {type(s).__name__}")

    def value_check(self, node):
        """Python's ``a or b`` is a or b, not a bool: where such a value is kept, its
        operands must be bools for C's ``||`` to give the same value."""
        for n in ast.walk(node):
            if isinstance(n, ast.BoolOp) and any(self.type_of(v) not in (BOOL, None) for v in n.values):
                if not any(isinstance(p, (ast.IfExp,)) and n is p.test for p in ast.walk(node)):
                    self.fail(n, "and/or whose value is kept (not only tested) on non-bools")

    def cond_type(self, node):
        t = self.type_of(node)
        if t not in (BOOL, I64, F64):
            self.fail(node, "a condition that is not a scalar")

    def range_args(self, s: ast.For):
        it = s.iter
        if not (isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and it.func.id == "range"
                and 1 <= len(it.args) <= 3 and not it.keywords) or s.orelse:
            self.fail(s, "a for loop other than over range(…) without else")
        for a in it.args:
            if self.type_of(a) not in (I64, BOOL):
                self.fail(s, "a range over non-integers")
        if len(it.args) == 3 and self.const_int(it.args[2]) is None:
            self.fail(s, "a range whose step is not a constant")
        if not isinstance(s.target, ast.Name):
            self.fail(s, "a for loop over several names")

    def const_int(self, node):
        if isinstance(node, ast.Constant) and isinstance(node.value, int) and not isinstance(node.value, bool):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            v = self.const_int(node.operand)
            return None if v is None else -v
        if isinstance(node, ast.Name) and node.id not in self.env and isinstance(
                self.tr.constants.get(node.id), int):
            return self.tr.constants[node.id]
        return None

    def binop_type(self, op, a, b, node):
        if a not in (BOOL, I64, F64) or b not in (BOOL, I64, F64):
            self.fail(node, "arithmetic on arrays or tuples")
        if isinstance(op, ast.Div):
            return F64
        if isinstance(op, ast.Pow):
            return F64 if F64 in (a, b) else I64
        if type(op) in _BINOPS or isinstance(op, (ast.Mod, ast.FloorDiv)):
            t = _join(a, b, self.where(node))
            return I64 if t == BOOL else t
        self.fail(node, f"the operator {type(op).__name__}")

    def name_type(self, node: ast.Name):
        if node.id in self.env:
            return self.env[node.id]
        if node.id in self.tr.constants:
            return _literal_type(self.tr.constants[node.id])
        # a local read before the inference reached its assignment (in a loop): no type yet
        if any(isinstance(n, ast.Name) and n.id == node.id and isinstance(n.ctx, ast.Store)
               for n in ast.walk(self.spec.node)):
            return None
        self.fail(node, f"the name {node.id!r} (not a local, parameter or number constant)")

    def type_of(self, node):
        if isinstance(node, ast.Constant):
            t = _literal_type(node.value)
            if t is None:
                self.fail(node, "a constant that is not a number")
            return t
        if isinstance(node, ast.Name):
            return self.name_type(node)
        if isinstance(node, ast.Attribute):
            if isinstance(node.value, ast.Name) and node.value.id in ("math", "np") and node.attr in _CONSTS:
                return F64
            if node.attr == "shape":
                t = self.type_of(node.value)
                if not isinstance(t, ArrayType):
                    self.fail(node, "the shape of a non-array")
                return TupleType((I64,) * t.ndim)
            self.fail(node, "an attribute")
        if isinstance(node, ast.BinOp):
            a, b = self.type_of(node.left), self.type_of(node.right)
            if a is None or b is None:
                return None
            return self.binop_type(node.op, a, b, node)
        if isinstance(node, ast.UnaryOp):
            t = self.type_of(node.operand)
            if isinstance(node.op, ast.Not):
                return BOOL
            if t not in (BOOL, I64, F64, None) or isinstance(node.op, ast.Invert):
                self.fail(node, "this unary operation")
            return I64 if t == BOOL else t
        if isinstance(node, ast.BoolOp):
            # (as a condition; where its value is used, its operands must be bools: see value_check)
            for v in node.values:
                if self.type_of(v) not in (BOOL, I64, F64, None):
                    self.fail(node, "and/or on non-scalars")
            return BOOL
        if isinstance(node, ast.Compare):
            for v in (node.left, *node.comparators):
                if self.type_of(v) not in (BOOL, I64, F64, None):
                    self.fail(node, "a comparison of non-scalars")
            if any(type(op) not in _CMPOPS for op in node.ops):
                self.fail(node, "the comparison operator")
            return BOOL
        if isinstance(node, ast.IfExp):
            self.cond_type(node.test)
            return _join(self.type_of(node.body), self.type_of(node.orelse), self.where(node))
        if isinstance(node, ast.Tuple):
            items = tuple(self.type_of(e) for e in node.elts)
            return None if None in items else TupleType(items)
        if isinstance(node, ast.Subscript):
            return self.subscript_type(node)
        if isinstance(node, ast.Call):
            return self.call_type(node)
        self.fail(node, f"the expression {type(node).__name__}")

    def index_items(self, node: ast.Subscript):
        s = node.slice
        items = s.elts if isinstance(s, ast.Tuple) else [s]
        for it in items:
            if isinstance(it, ast.Slice):
                self.fail(node, "slicing")
            if self.type_of(it) not in (I64, BOOL, None) and not self.lenient:
                self.fail(node, "an index that is not an integer")
        return items

    def subscript_type(self, node: ast.Subscript):
        v = node.value
        if isinstance(v, ast.Attribute) and v.attr == "shape":
            if self.const_int(node.slice) is None:
                self.fail(node, "a shape index that is not a constant")
            return I64
        t = self.type_of(v)
        if t is None:
            return None
        if isinstance(t, TupleType):
            i = self.const_int(node.slice)
            if i is None or not -len(t.items) <= i < len(t.items):
                self.fail(node, "a tuple index that is not a constant in range")
            return t.items[i]
        if not isinstance(t, ArrayType):
            self.fail(node, "indexing a scalar")
        items = self.index_items(node)
        if len(items) > t.ndim:
            self.fail(node, "more indices than dimensions")
        if len(items) == t.ndim:
            return F64 if t.kind == "f" else I64
        return ArrayType(t.kind, t.ndim - len(items))

    def call_type(self, node: ast.Call):
        if node.keywords:
            self.fail(node, "keyword arguments")
        f = node.func
        args = [self.type_of(a) for a in node.args]
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in ("math", "np"):
            name = f.attr
            if name in ("isfinite", "isnan", "isinf"):
                return BOOL
            if name in ("floor", "ceil"):
                return I64 if f.value.id == "math" else F64
            if name in _MATH1 or name in _MATH2 or name == "abs":
                return F64
            self.fail(node, f"the function {f.value.id}.{name}")
        if not isinstance(f, ast.Name):
            self.fail(node, "a call of this kind")
        name = f.id
        if name in ("min", "max"):
            if len(args) < 2:
                self.fail(node, f"{name} of fewer than two scalars")
            t = None
            for a in args:
                t = _join(t, a, self.where(node))
            return t
        if name == "abs":
            return args[0] if args[0] != BOOL else I64
        if name == "int":
            return I64
        if name == "float":
            return F64
        if name in ("take1", "take2", "take3"):
            k = int(name[-1])
            buf = args[0]
            if not (isinstance(buf, ArrayType) and buf.ndim == 1) or len(args) != k + 2:
                self.fail(node, f"{name} of something other than a flat buffer")
            return TupleType((ArrayType(buf.kind, k), I64))
        if name in self.tr.functions:
            if None in args:
                return None
            return self.tr.specialize(name, tuple(args)).ret
        self.fail(node, f"the call of {name!r}")

    # ---- code --------------------------------------------------------------------
    def pad(self) -> str:
        return "    " * self.indent

    def block(self, body) -> list:
        out = []
        for s in body:
            out += self.stmt(s)
        return out

    def new_tmp(self) -> str:
        self.tmp += 1
        return f"idmpc_t{self.tmp}"

    def stmt(self, s) -> list:
        p = self.pad()
        if isinstance(s, ast.Expr):
            if isinstance(s.value, ast.Constant):
                return []
            return [f"{p}{self.expr(s.value)};"]
        if isinstance(s, ast.Assign):
            return self.assign(s.targets[0], s.value, s)
        if isinstance(s, ast.AugAssign):
            t = self.type_of(s.target)
            val = self.binop(s.op, ast.BinOp(s.target, s.op, s.value), s)
            return [f"{p}{self.store(s.target)} = {self.cast(val, self.binop_type(s.op, t, self.type_of(s.value), s), t)};"]
        if isinstance(s, ast.If):
            out = [f"{p}if ({self.expr(s.test)}) {{"]
            self.indent += 1
            out += self.block(s.body)
            self.indent -= 1
            if s.orelse:
                out.append(f"{p}}} else {{")
                self.indent += 1
                out += self.block(s.orelse)
                self.indent -= 1
            return out + [f"{p}}}"]
        if isinstance(s, ast.For):
            return self.for_range(s)
        if isinstance(s, ast.While):
            out = [f"{p}while ({self.expr(s.test)}) {{"]
            self.indent += 1
            out += self.block(s.body)
            self.indent -= 1
            return out + [f"{p}}}"]
        if isinstance(s, ast.Break):
            return [f"{p}break;"]
        if isinstance(s, ast.Continue):
            return [f"{p}continue;"]
        if isinstance(s, ast.Pass):
            return []
        if isinstance(s, ast.Return):
            if s.value is None:
                return [f"{p}return;"]
            return [f"{p}return {self.value_as(s.value, self.ret)};"]
        self.fail(s, f"the statement {type(s).__name__}")

    def for_range(self, s: ast.For) -> list:
        p = self.pad()
        args = s.iter.args
        lo, hi = ("INT64_C(0)", self.expr(args[0])) if len(args) == 1 else (self.expr(args[0]),
                                                                             self.expr(args[1]))
        step = self.const_int(args[2]) if len(args) == 3 else 1
        if step == 0:
            self.fail(s, "range with step 0")
        i, end = self.new_tmp(), self.new_tmp()
        cmp = "<" if step > 0 else ">"
        # Python's loop variable is assigned each pass and keeps its last value after the loop
        out = [f"{p}for (int64_t {i} = {lo}, {end} = {hi}; {i} {cmp} {end}; {i} += {step}) {{",
               f"{p}    {_local(s.target.id)} = {i};"]
        self.indent += 1
        out += self.block(s.body)
        self.indent -= 1
        return out + [f"{p}}}"]

    def assign(self, target, value, node) -> list:
        p = self.pad()
        if isinstance(target, ast.Tuple):
            if isinstance(value, ast.Tuple):
                if len(value.elts) != len(target.elts):
                    self.fail(node, "unpacking a tuple of another length")
                # all right-hand sides first (a, b = b, a swaps)
                tmps, out = [], []
                for v in value.elts:
                    t = self.type_of(v)
                    tmp = self.new_tmp()
                    out.append(f"{p}{self.tr.ctype(t)} {tmp} = {self.expr(v)};")
                    tmps.append((tmp, t))
                for el, (tmp, t) in zip(target.elts, tmps, strict=True):
                    out += self.assign_c(el, tmp, t, node)
                return self.scoped(out)
            t = self.type_of(value)
            take = self.take(value)
            if take is not None:
                view, off = take
                return (self.assign_c(target.elts[0], view, t.items[0], node)
                        + self.assign_c(target.elts[1], off, I64, node))
            tmp = self.new_tmp()
            out = [f"{p}{self.tr.ctype(t)} {tmp} = {self.expr(value)};"]
            for i, el in enumerate(target.elts):
                out += self.assign_c(el, f"{tmp}.e{i}", t.items[i], node)
            return self.scoped(out)
        return self.assign_c(target, self.expr(value), self.type_of(value), node)

    def scoped(self, lines) -> list:
        p = self.pad()
        return [f"{p}{{"] + ["    " + line for line in lines] + [f"{p}}}"]

    def assign_c(self, target, code: str, t, node) -> list:
        p = self.pad()
        if isinstance(target, ast.Name):
            dst = self.env[target.id]
            if isinstance(dst, TupleType) and target.id in self.params:
                self.fail(node, "assigning a tuple parameter")
            return [f"{p}{_local(target.id)} = {self.cast(code, t, dst)};"]
        if isinstance(target, ast.Subscript):
            return [f"{p}{self.store(target)} = {self.cast(code, t, self.type_of(target))};"]
        if isinstance(target, ast.Tuple) and isinstance(t, TupleType):
            out = []
            for i, el in enumerate(target.elts):
                out += self.assign_c(el, f"({code}).e{i}", t.items[i], node)
            return out
        self.fail(node, "this assignment")

    def store(self, target) -> str:
        if isinstance(target, ast.Name):
            return _local(target.id)
        return self.subscript(target)

    def cast(self, code: str, src, dst) -> str:
        if src == dst or dst is None or isinstance(dst, (ArrayType, TupleType)):
            return code
        return f"(({c_type(dst)})({code}))"

    def value_as(self, node, t) -> str:
        """``node`` as a value of type ``t`` (a tuple literal as a compound literal)."""
        if isinstance(t, TupleType) and isinstance(node, ast.Tuple):
            parts = [self.cast(self.expr(e), self.type_of(e), it) for e, it in zip(node.elts, t.items, strict=True)]
            return f"(({self.tr.ctype(t)}){{{', '.join(parts)}}})"
        src = self.type_of(node)
        if isinstance(t, TupleType) and src != t:
            self.fail(node, "returning tuples of different types")
        return self.cast(self.expr(node), src, t)

    def take(self, node):
        """(view, offset after it) of a take1/2/3 call, else None."""
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("take1", "take2", "take3")):
            return None
        buf, off, *dims = (self.expr(a) for a in node.args)
        t = self.type_of(node.args[0])
        d = dims + ["1"] * (3 - len(dims))
        size = " * ".join(f"({x})" for x in dims)
        ctype = c_type(ArrayType(t.kind, 1))
        return f"(({ctype}){{{buf}.d + ({off}), {{{d[0]}, {d[1]}, {d[2]}}}}})", f"({off}) + {size}"

    def subscript(self, node: ast.Subscript) -> str:
        v = node.value
        if isinstance(v, ast.Attribute) and v.attr == "shape":
            return f"{self.expr(v.value)}.n[{self.const_int(node.slice)}]"
        t = self.type_of(v)
        base = self.expr(v)
        if isinstance(t, TupleType):
            i = self.const_int(node.slice) % len(t.items)
            if isinstance(v, ast.Name) and v.id in self.params:
                return f"{_local(v.id)}->e{i}"
            return f"({base}).e{i}"
        items = self.index_items(node)
        idx = []
        for d, it in enumerate(items):
            c = self.const_int(it)
            code = self.expr(it)
            if c is not None and c < 0:       # a constant negative index counts from the end
                code = f"({base}.n[{d}] - {-c})"
            idx.append(code)
        flat = idx[0]
        for d in range(1, len(idx)):
            flat = f"({flat}) * {base}.n[{d}] + ({idx[d]})"
        if len(items) == t.ndim:
            return f"{base}.d[{flat}]"
        # fewer indices than dimensions: the view of the remaining ones
        rest = [f"{base}.n[{d}]" for d in range(len(items), t.ndim)]
        size = " * ".join(rest)
        dims = rest + ["1"] * (3 - len(rest))
        return f"(({c_type(t)}){{{base}.d + ({flat}) * {size}, {{{', '.join(dims)}}}}})"

    def expr(self, node) -> str:
        if isinstance(node, ast.Constant):
            return c_literal(node.value)
        if isinstance(node, ast.Name):
            if node.id in self.params and isinstance(self.params[node.id], TupleType):
                return f"(*{_local(node.id)})"      # (tuples are passed by pointer)
            if node.id in self.env:
                return _local(node.id)
            return c_literal(self.tr.constants[node.id])
        if isinstance(node, ast.Attribute):
            if node.attr == "shape":
                t = self.type_of(node)
                base = self.expr(node.value)
                dims = ", ".join(f"{base}.n[{d}]" for d in range(len(t.items)))
                return f"(({self.tr.ctype(t)}){{{dims}}})"
            return c_literal(_CONSTS[node.attr])
        if isinstance(node, ast.BinOp):
            return self.binop(node.op, node, node)
        if isinstance(node, ast.UnaryOp):
            a = self.expr(node.operand)
            if isinstance(node.op, ast.Not):
                return f"(!({a}))"   # (C's ! is Python's not on numbers too)
            return f"(-({a}))" if isinstance(node.op, ast.USub) else f"(+({a}))"
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) if self.type_of(v) == BOOL else f"({self.expr(v)} != 0)"
                                 for v in node.values) + ")"
        if isinstance(node, ast.Compare):
            parts, left = [], node.left
            for op, right in zip(node.ops, node.comparators, strict=True):
                parts.append(f"({self.expr(left)} {_CMPOPS[type(op)]} {self.expr(right)})")
                left = right
            return parts[0] if len(parts) == 1 else "(" + " && ".join(parts) + ")"
        if isinstance(node, ast.IfExp):
            t = self.type_of(node)
            a = self.cast(self.expr(node.body), self.type_of(node.body), t)
            b = self.cast(self.expr(node.orelse), self.type_of(node.orelse), t)
            return f"(({self.expr(node.test)}) ? {a} : {b})"
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, ast.Tuple):
            return self.value_as(node, self.type_of(node))
        self.fail(node, f"the expression {type(node).__name__}")

    def binop(self, op, node, where) -> str:
        ta, tb = self.type_of(node.left), self.type_of(node.right)
        t = self.binop_type(op, ta, tb, where)
        a, b = self.expr(node.left), self.expr(node.right)
        if type(op) in _BINOPS:
            return f"({self.cast(a, ta, t)} {_BINOPS[type(op)]} {self.cast(b, tb, t)})"
        if isinstance(op, ast.Div):
            return f"({self.cast(a, ta, F64)} / {self.cast(b, tb, F64)})"
        if isinstance(op, ast.Mod):
            return f"idmpc_mod_{'f' if t == F64 else 'i'}({self.cast(a, ta, t)}, {self.cast(b, tb, t)})"
        if isinstance(op, ast.FloorDiv):
            if t == F64:
                return f"floor({a} / {self.cast(b, tb, F64)})"
            return f"idmpc_floordiv({self.cast(a, ta, I64)}, {self.cast(b, tb, I64)})"
        if isinstance(op, ast.Pow):
            if tb in (I64, BOOL):
                return f"idmpc_powi_{'f' if t == F64 else 'i'}({self.cast(a, ta, t)}, {self.cast(b, tb, I64)})"
            return f"pow({self.cast(a, ta, F64)}, {b})"
        self.fail(where, f"the operator {type(op).__name__}")

    def call(self, node: ast.Call) -> str:
        f = node.func
        args = [self.expr(a) for a in node.args]
        types = [self.type_of(a) for a in node.args]
        if isinstance(f, ast.Attribute):
            name = f.attr
            if name in ("isfinite", "isnan", "isinf"):
                return f"{name}({self.cast(args[0], types[0], F64)})"
            if name in ("floor", "ceil"):
                val = f"{name}({self.cast(args[0], types[0], F64)})"
                return f"((int64_t){val})" if f.value.id == "math" else val
            if name == "abs":
                name = "fabs"
            if name in _MATH1:
                return f"{_MATH1[name]}({self.cast(args[0], types[0], F64)})"
            fn = _MATH2[name]
            return f"{fn}({self.cast(args[0], types[0], F64)}, {self.cast(args[1], types[1], F64)})"
        name = f.id
        if name in ("min", "max"):
            t = self.type_of(node)
            code = self.cast(args[0], types[0], t)
            for a, ta in zip(args[1:], types[1:], strict=True):
                code = f"idmpc_{name}_{'f' if t == F64 else 'i'}({code}, {self.cast(a, ta, t)})"
            return code
        if name == "abs":
            return f"fabs({args[0]})" if types[0] == F64 else f"idmpc_abs_i({args[0]})"
        if name == "int":
            return f"((int64_t)({args[0]}))"
        if name == "float":
            return f"((double)({args[0]}))"
        if name in ("take1", "take2", "take3"):
            view, off = self.take(node)
            return f"(({self.tr.ctype(self.type_of(node))}){{{view}, {off}}})"
        spec = self.tr.specialize(name, tuple(types))
        cargs = []
        for a, t, code in zip(node.args, types, args, strict=True):
            if isinstance(t, TupleType):
                if isinstance(a, ast.Name) and a.id in self.params:
                    cargs.append(_local(a.id))    # (already a pointer)
                elif isinstance(a, ast.Name):
                    cargs.append(f"&{code}")
                else:
                    self.fail(node, "a tuple argument that is not a name")
            else:
                cargs.append(code)
        return f"{spec.cname}({', '.join(cargs)})"


#: The array views (TYPES) and the helpers (HELPERS) every translation uses: Python's rounding of % and //, its min/max on
#: ties, integer powers by squaring (as numba's), and the array views.
TYPES = r"""#include <stdbool.h>
#include <stdint.h>

typedef struct { double *d; int64_t n[3]; } idmpc_fa;    /* a float64 view, C order */
typedef struct { int64_t *d; int64_t n[3]; } idmpc_ia;   /* an int64 view, C order */
"""

HELPERS = r"""#include <math.h>

static inline double idmpc_min_f(double a, double b) { return b < a ? b : a; }
static inline double idmpc_max_f(double a, double b) { return b > a ? b : a; }
static inline int64_t idmpc_min_i(int64_t a, int64_t b) { return b < a ? b : a; }
static inline int64_t idmpc_max_i(int64_t a, int64_t b) { return b > a ? b : a; }
static inline int64_t idmpc_abs_i(int64_t a) { return a < 0 ? -a : a; }
static inline double idmpc_mod_f(double a, double b)
{
    double r = fmod(a, b);
    if (r != 0.0 && ((r < 0.0) != (b < 0.0))) r += b;
    return r;
}
static inline int64_t idmpc_mod_i(int64_t a, int64_t b)
{
    int64_t r = a % b;
    if (r != 0 && ((r < 0) != (b < 0))) r += b;
    return r;
}
static inline int64_t idmpc_floordiv(int64_t a, int64_t b)
{
    int64_t q = a / b;
    if ((a % b != 0) && ((a < 0) != (b < 0))) q -= 1;
    return q;
}
static inline double idmpc_powi_f(double x, int64_t n)
{
    double r = 1.0, b = x;
    int64_t e = n < 0 ? -n : n;
    while (e) { if (e & 1) r *= b; b *= b; e >>= 1; }
    return n < 0 ? 1.0 / r : r;
}
static inline int64_t idmpc_powi_i(int64_t x, int64_t n)
{
    int64_t r = 1, b = x;
    while (n > 0) { if (n & 1) r *= b; b *= b; n >>= 1; }
    return r;
}
"""
