"""C for one specialization of a kernel function, from its inferred types."""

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
    c_literal,
    c_type,
    local_name,
)
from idmpc.nmpc.ctarget.infer import Inference

__all__ = ["FunctionC"]


class FunctionC(Inference):
    """A specialization's C: :meth:`translate` infers its types, then writes its body."""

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
        lines = [f"    (void){local_name(p)};" for p in self.params]
        for name, t in self.env.items():
            if name in self.params:
                continue
            init = "{0}" if isinstance(t, (ArrayType, TupleType)) else "0"
            lines.append(f"    {self.tr.ctype(t)} {local_name(name)} = {init}; (void){local_name(name)};")
        self.indent = 1
        lines += self.block(body)
        self.spec.body = "".join(line + "\n" for line in lines)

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
            vt = self.binop_type(s.op, t, self.type_of(s.value), s)
            return [f"{p}{self.store(s.target)} = {self.cast(val, vt, t)};"]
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
            return [*out, f"{p}}}"]
        if isinstance(s, ast.For):
            return self.for_range(s)
        if isinstance(s, ast.While):
            out = [f"{p}while ({self.expr(s.test)}) {{"]
            self.indent += 1
            out += self.block(s.body)
            self.indent -= 1
            return [*out, f"{p}}}"]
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
               f"{p}    {local_name(s.target.id)} = {i};"]
        self.indent += 1
        out += self.block(s.body)
        self.indent -= 1
        return [*out, f"{p}}}"]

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
            return [f"{p}{local_name(target.id)} = {self.cast(code, t, dst)};"]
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
            return local_name(target.id)
        return self.subscript(target)

    def cast(self, code: str, src, dst) -> str:
        if src == dst or dst is None or isinstance(dst, (ArrayType, TupleType)):
            return code
        return f"(({c_type(dst)})({code}))"

    def value_as(self, node, t) -> str:
        """``node`` as a value of type ``t`` (a tuple literal as a compound literal)."""
        if isinstance(t, TupleType) and isinstance(node, ast.Tuple):
            parts = [self.cast(self.expr(e), self.type_of(e), it)
                     for e, it in zip(node.elts, t.items, strict=True)]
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
            return self.dim_code(self.expr(v.value), self.type_of(v.value), self.const_int(node.slice))
        t = self.type_of(v)
        base = self.expr(v)
        if isinstance(t, TupleType):
            i = self.const_int(node.slice) % len(t.items)
            if isinstance(v, ast.Name) and v.id in self.params:
                return f"{local_name(v.id)}->e{i}"
            return f"({base}).e{i}"
        items = self.index_items(node)
        idx = []
        for d, it in enumerate(items):
            c = self.const_int(it)
            code = self.expr(it)
            if c is not None and c < 0:       # a constant negative index counts from the end
                code = f"({self.dim_code(base, t, d)} - {-c})"
            idx.append(code)
        flat = idx[0]
        for d in range(1, len(idx)):
            flat = f"({flat}) * {self.dim_code(base, t, d)} + ({idx[d]})"
        if len(items) == t.ndim:
            return f"{base}.d[{flat}]"
        # fewer indices than dimensions: the view of the remaining ones
        rest = [self.dim_code(base, t, d) for d in range(len(items), t.ndim)]
        size = " * ".join(rest)
        dims = rest + ["1"] * (3 - len(rest))
        return f"(({c_type(t)}){{{base}.d + ({flat}) * {size}, {{{', '.join(dims)}}}}})"

    @staticmethod
    def dim_code(base: str, t: ArrayType, d: int) -> str:
        """Dimension ``d`` of array ``base``: a literal when known at generation."""
        known = t.dim(d)
        return f"INT64_C({known})" if known is not None else f"{base}.n[{d}]"

    def expr(self, node) -> str:
        if isinstance(node, ast.Constant):
            return c_literal(node.value)
        if isinstance(node, ast.Name):
            if node.id in self.params and isinstance(self.params[node.id], TupleType):
                return f"(*{local_name(node.id)})"      # (tuples are passed by pointer)
            if node.id in self.env:
                return local_name(node.id)
            return c_literal(self.tr.constants[node.id])
        if isinstance(node, ast.Attribute):
            if node.attr == "shape":
                t = self.type_of(node)
                at = self.type_of(node.value)
                base = self.expr(node.value)
                dims = ", ".join(self.dim_code(base, at, d) for d in range(len(t.items)))
                return f"(({self.tr.ctype(t)}){{{dims}}})"
            return c_literal(CONSTS[node.attr])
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
                parts.append(f"({self.expr(left)} {CMPOPS[type(op)]} {self.expr(right)})")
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
        if type(op) in BINOPS:
            return f"({self.cast(a, ta, t)} {BINOPS[type(op)]} {self.cast(b, tb, t)})"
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
                kind = "f" if t == F64 else "i"
                return f"idmpc_powi_{kind}({self.cast(a, ta, t)}, {self.cast(b, tb, I64)})"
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
            if name in MATH1:
                return f"{MATH1[name]}({self.cast(args[0], types[0], F64)})"
            fn = MATH2[name]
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
                    cargs.append(local_name(a.id))    # (already a pointer)
                elif isinstance(a, ast.Name):
                    cargs.append(f"&{code}")
                else:
                    self.fail(node, "a tuple argument that is not a name")
            else:
                cargs.append(code)
        return f"{spec.cname}({', '.join(cargs)})"

