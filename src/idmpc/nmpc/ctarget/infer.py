"""Type inference of one function of the kernel module: numba's rules for numba's subset.

Each name gets one type, the join of what is assigned to it (bool ⊂ int64 ⊂ float64;
views of one kind and rank, their known sizes kept where they agree); a loop counter
that is a float elsewhere is renamed inside its loop (numba types each definition; C
needs one type per name). A construct outside the subset fails here, naming the
function and the line.
"""

from __future__ import annotations

import ast

from idmpc.nmpc.ctarget.c_types import (
    BINOPS,
    BOOL,
    CMPOPS,
    CONSTS,
    F64,
    I64,
    MATH1,
    MATH2,
    ArrayType,
    TranslationError,
    TupleType,
    join_types,
    literal_type,
)

__all__ = ["Inference"]


class Inference:
    """The types of one specialization's names and of its expressions.

    Parameters
    ----------
    tr : Translator
        The translation (its functions, constants and specializations).
    spec : Specialization
        The function and its argument types.
    """

    def __init__(self, tr, spec):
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

    def assign_type(self, target, t, node):
        if isinstance(target, ast.Name):
            if target.id in self.params and self.params[target.id] != join_types(self.params[target.id], t,
                                                                            self.where(node)):
                self.fail(node, "widening the type of a parameter")
            self.env[target.id] = join_types(self.env.get(target.id), t, self.where(node))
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
                    self.ret = join_types(self.ret, t, self.where(s))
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
        if (isinstance(node, ast.Constant) and isinstance(node.value, int)
                and not isinstance(node.value, bool)):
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
        if type(op) in BINOPS or isinstance(op, (ast.Mod, ast.FloorDiv)):
            t = join_types(a, b, self.where(node))
            return I64 if t == BOOL else t
        self.fail(node, f"the operator {type(op).__name__}")

    def name_type(self, node: ast.Name):
        if node.id in self.env:
            return self.env[node.id]
        if node.id in self.tr.constants:
            return literal_type(self.tr.constants[node.id])
        # a local read before the inference reached its assignment (in a loop): no type yet
        if any(isinstance(n, ast.Name) and n.id == node.id and isinstance(n.ctx, ast.Store)
               for n in ast.walk(self.spec.node)):
            return None
        self.fail(node, f"the name {node.id!r} (not a local, parameter or number constant)")

    def type_of(self, node):
        if isinstance(node, ast.Constant):
            t = literal_type(node.value)
            if t is None:
                self.fail(node, "a constant that is not a number")
            return t
        if isinstance(node, ast.Name):
            return self.name_type(node)
        if isinstance(node, ast.Attribute):
            if isinstance(node.value, ast.Name) and node.value.id in ("math", "np") and node.attr in CONSTS:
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
            if any(type(op) not in CMPOPS for op in node.ops):
                self.fail(node, "the comparison operator")
            return BOOL
        if isinstance(node, ast.IfExp):
            self.cond_type(node.test)
            return join_types(self.type_of(node.body), self.type_of(node.orelse), self.where(node))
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
        return ArrayType(t.kind, t.ndim - len(items), t.shape[len(items):] if t.shape else ())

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
            if name in MATH1 or name in MATH2 or name == "abs":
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
                t = join_types(t, a, self.where(node))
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
            dims = tuple(self.const_int(a) for a in node.args[2:])
            return TupleType((ArrayType(buf.kind, k, dims if any(d is not None for d in dims) else ()), I64))
        if name in self.tr.functions:
            if None in args:
                return None
            return self.tr.specialize(name, tuple(args)).ret
        self.fail(node, f"the call of {name!r}")

    # ---- code --------------------------------------------------------------------
