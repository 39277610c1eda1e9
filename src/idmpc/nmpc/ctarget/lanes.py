"""The plan's linearization several stages at a time: the plant's RK4 map in C vector lanes.

Why: linearizing the plan is most of an MPC step (the arm: 60 % of the C step's time, about
1 900 floating-point operations per stage in one dependent chain through the RK4 stages),
and its stages are independent. The compiler sees one stage at a time and writes scalar
code; this module writes the plant's ``lin`` once more, with every local a vector of
doubles (GCC's and Clang's vector extension), so one instruction does the same operation
for stages k, k + 1, …: two stages in 128-bit registers (SSE2 on x86-64, NEON on ARM, no
flags), four in 256-bit ones where the build targets AVX (``__AVX__``: ``-march=native``
on most x86-64 machines, ``make ARCH=-mavx2``). Both widths are in the file; the
preprocessor keeps the one the build's target has.

The bits are the scalar ones: each lane does the same IEEE operations in the same order
(additions, products, quotients and negations elementwise; C99 mode contracts nothing
into fused multiply-adds), and whatever has no vector form — a library function, a
comparison, a power — is computed lane by lane with the scalar translation's own
expression. The sines and cosines take :func:`idmpc.nmpc.trig.sincos`'s reduction and
polynomials in vector form (:data:`VSINCOS`), and hand an angle outside its fast range
(tiny, huge, not finite) to the scalar ``sincos`` lane by lane. Tests hold both to the
scalar function bit for bit.

A compiler without the extension (or ``-D<prefix>NO_LANES``) compiles the scalar loop; a
horizon that is not a multiple of the width leaves its last stages to it.
A ``lin`` this writer cannot render (it is straight-line code from
:mod:`idmpc.nmpc.codegen`; anything else) keeps the scalar loop too.
"""

from __future__ import annotations

import ast
import copy

from idmpc.nmpc.ctarget.c_types import F64, I64, TranslationError, c_literal, local_name
from idmpc.nmpc.ctarget.emit import FunctionC

__all__ = ["LANES", "WIDE_LANES", "plan_linearization"]

#: Stages per call: two doubles fill a 128-bit register (SSE2, NEON) …
LANES = 2
#: … and four a 256-bit one, where the build targets AVX.
WIDE_LANES = 4

_VECTOR_OPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}

#: The vector sincos (``{P}``: the translation's prefix; ``{C[name]}``: idmpc.nmpc.trig's
#: constants as C literals). Expression for expression trig.sincos's fast path.
VSINCOS = r"""static inline void {P}vsincos({P}vf x, {P}vf *so, {P}vf *co)
{{
    const {P}vu absmask = {{{absmask}}}, one = {{{one}}}, two = {{{two}}};
    {P}vf ax = ({P}vf)(({P}vu)x & absmask);
    int fast = 1;
    for (int j = 0; j < {L}; j++)
        fast &= (ax[j] < {C[REDUCTION_LIMIT]}) && !(ax[j] < {C[TINY]});
    if (!fast) {{       /* tiny, huge or not finite: the scalar function, lane by lane */
        for (int j = 0; j < {L}; j++) {{
            {tup} t = {scalar}(x[j]);
            (*so)[j] = t.e0;
            (*co)[j] = t.e1;
        }}
        return;
    }}
    {P}vf t = x * {V[TWO_OVER_PI]} + {V[ROUNDER]};
    {P}vf fn = t - {V[ROUNDER]};
    {P}vu n = ({P}vu)t;     /* the low bits of 1.5·2⁵² + n: n mod 4 in the last two */
    {P}vf r = ((x - fn * {V[PIO2_1]}) - fn * {V[PIO2_2]}) - fn * {V[PIO2_3]};
    {P}vf z = r * r;
    {P}vf z2 = z * z;
    {P}vf z4 = z2 * z2;
    {P}vf ps = ({V[S1]} + {V[S2]} * z + ({V[S3]} + {V[S4]} * z) * z2)
               + z4 * ({V[S5]} + {V[S6]} * z + {V[S7]} * z2);
    {P}vf pc = ({V[C1]} + {V[C2]} * z + ({V[C3]} + {V[C4]} * z) * z2)
               + z4 * ({V[C5]} + {V[C6]} * z + {V[C7]} * z2);
    {P}vf s = r + (r * z) * ps;
    {P}vf c = ({V[ONE]} - {V[HALF]} * z) + z2 * pc;
    /* quadrant n mod 4: (s, c), (c, −s), (−s, −c), (−c, s): swap where n is odd, then flip
       the sign bit of sin where bit 1 of n is set and of cos where bit 1 of n + 1 is */
    {P}vu odd = -(n & one);
    {P}vu s0 = (({P}vu)c & odd) | (({P}vu)s & ~odd);
    {P}vu c0 = (({P}vu)s & odd) | (({P}vu)c & ~odd);
    *so = ({P}vf)(s0 ^ ((n & two) << 62));
    *co = ({P}vf)(c0 ^ (((n + one) & two) << 62));
}}
"""


def plan_linearization(tr) -> tuple[str, str]:
    """Render the lanes of the translation's ``lin_stages`` (if it has one).

    Rewrites the body of the ``lin_stages`` specialization to call ``<prefix>lin_lanes``
    on groups of stages (two, or four where the build targets AVX) where the vector
    extension exists and the scalar ``lin`` on the rest. Returns (declarations,
    definitions): C to put before and after the translated functions (empty strings when
    there is nothing to render).
    """
    stages = [s for s in tr.order if s.name == "lin_stages"]
    lin = tr.specs.get(("lin", stages[0].args)) if stages else None
    sincos = tr.specs.get(("sincos", (F64,)))
    if lin is None:
        return "", ""
    try:
        bodies = {L: _LanesC(tr, lin, L).body() for L in (LANES, WIDE_LANES)}
    except TranslationError:
        return "", ""      # (the scalar loop: the same results)
    P = tr.prefix
    # (the prototype is "<return type> <name>(<parameters>)": the lanes return nothing)
    proto = "void " + tr.prototype(lin).split(" ", 1)[1].replace(lin.cname, f"{P}lin_lanes", 1)
    decl = "\n".join([
        f"#if (defined(__GNUC__) || defined(__clang__)) && !defined({P}NO_LANES)",
        "#if defined(__AVX__)",
        f"#define {P}LANES {WIDE_LANES}",
        "#else",
        f"#define {P}LANES {LANES}",
        "#endif",
        f"typedef double {P}vf __attribute__((vector_size(8 * {P}LANES)));",
        f"typedef uint64_t {P}vu __attribute__((vector_size(8 * {P}LANES)));",
        f"static {proto};",
        "#endif", ""])
    parts = [f"#ifdef {P}LANES"]
    for L, body in bodies.items():
        parts.append(f"#{'if' if L == LANES else 'elif'} {P}LANES == {L}")
        if sincos is not None:
            parts.append(_vsincos(tr, sincos, L))
        parts.append(f"static {proto}\n{{\n{body}}}")
    parts += ["#endif", "#endif", ""]
    a = [local_name(x.arg) for x in stages[0].node.args.args]     # X, U, T, dt, A, B, c, P
    call = ", ".join([*a[:2], "k", *a[3:]])
    for spec in (s for s in stages if s.args == stages[0].args):
        spec.body = "".join(line + "\n" for line in [
            *(f"    (void){x};" for x in a),
            "    int64_t k = 0;",
            f"#ifdef {P}LANES",
            f"    for (; k + {P}LANES - 1 < {a[2]}; k += {P}LANES)",
            f"        {P}lin_lanes({call});",
            "#endif",
            f"    for (; k < {a[2]}; k++)",
            f"        {lin.cname}({call});",
            "    return INT64_C(0);"])
    return decl, "\n".join(parts)


def _vsincos(tr, sincos, L: int) -> str:
    consts = {k: v for k, v in tr.constants.items() if isinstance(v, float)} | {"ONE": 1.0, "HALF": 0.5}
    splat = {k: _splat(tr, c_literal(float(v)), L) for k, v in consts.items()}
    return VSINCOS.format(P=tr.prefix, L=L, C={k: c_literal(float(v)) for k, v in consts.items()},
                          V=splat, tup=tr.ctype(sincos.ret), scalar=sincos.cname,
                          **{k: ", ".join([v] * L) for k, v in (("absmask", "UINT64_MAX >> 1"),
                                                                ("one", "1"), ("two", "2"))})


def _splat(tr, code: str, L: int) -> str:
    """A scalar in every one of L lanes: a vector literal (one load of a packed constant,
    where a scalar operand would be broadcast at each use)."""
    return f"(({tr.prefix}vf){{{', '.join([code] * L)}}})"


class _LanesC(FunctionC):
    """The body of ``lin`` with its float locals as vectors of L stages (k, k + 1, …)."""

    def __init__(self, tr, lin, L: int):
        super().__init__(tr, lin)
        self.env = dict(lin.env)
        self.k = lin.node.args.args[2].arg
        self.L = L
        self.indent = 1
        self.vectors = {n for n, t in lin.env.items() if t == F64 and n not in self.params}
        # lane j of a vector local v is the C expression v[j]; of the stage index, (k + j)
        for j in range(L):
            self.env.update({f"{local_name(v)}[{j}]": F64 for v in self.vectors})
            self.env[self._k(j)] = I64

    def _k(self, j: int) -> str:
        return self.k if j == 0 else f"({self.k} + {j})"

    def body(self) -> str:
        vf = f"{self.tr.prefix}vf"
        lines = [f"    (void){local_name(p)};" for p in self.params]
        zero = ", ".join(["0.0"] * self.L)
        lines += [f"    {vf} {local_name(v)} = {{{zero}}}; (void){local_name(v)};"
                  for v in sorted(self.vectors)]
        for s in self.spec.node.body:
            lines += self._stmt(s)
        return "".join(line + "\n" for line in lines)

    def _stmt(self, s) -> list:
        if isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant):
            return []
        if isinstance(s, ast.Return):
            return []
        if not isinstance(s, ast.Assign) or len(s.targets) != 1:
            raise TranslationError(f"{self.where(s)}: not straight-line code")
        target, value = s.targets[0], s.value
        if isinstance(target, ast.Name) and target.id in self.vectors:
            return [f"    {local_name(target.id)} = {self._vector(value)};"]
        if (isinstance(target, ast.Tuple) and len(target.elts) == 2
                and all(isinstance(e, ast.Name) and e.id in self.vectors for e in target.elts)
                and isinstance(value, ast.Call) and isinstance(value.func, ast.Name)
                and value.func.id == "sincos" and len(value.args) == 1):
            a = self._vector(value.args[0])
            so, co = (local_name(e.id) for e in target.elts)
            return [f"    {self.tr.prefix}vsincos({a}, &{so}, &{co});"]
        if isinstance(target, ast.Subscript):       # a store: lane by lane
            out = []
            for j in range(self.L):
                out += self.stmt(self._lane(s, j))
            return out
        raise TranslationError(f"{self.where(s)}: an assignment the lanes do not render")

    def _vector(self, node) -> str:
        """``node`` as a vector expression: elementwise where it can be, else lane by lane."""
        code = self._elementwise(node)
        if code is not None and code[1]:
            return code[0]
        if code is not None:
            return _splat(self.tr, code[0], self.L)
        lanes = ", ".join(self.expr(self._lane(node, j)) for j in range(self.L))
        return f"(({self.tr.prefix}vf){{{lanes}}})"

    def _elementwise(self, node):
        """(C, is a vector) for arithmetic on vector locals and uniform scalars; None else."""
        if not self._reads_lanes(node):
            if self.type_of(node) != F64:
                return None
            return self.expr(node), False       # (the same in every lane: dt, P[i], literals)
        if isinstance(node, ast.Name):
            return local_name(node.id), True
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            a = self._elementwise(node.operand)
            return None if a is None else (f"(-({a[0]}))", a[1])
        if isinstance(node, ast.BinOp) and type(node.op) in _VECTOR_OPS:
            a, b = self._elementwise(node.left), self._elementwise(node.right)
            if a is None or b is None:
                return None
            a, b = (x[0] if x[1] else _splat(self.tr, x[0], self.L) for x in (a, b))
            return f"({a} {_VECTOR_OPS[type(node.op)]} {b})", True
        return None

    def _reads_lanes(self, node) -> bool:
        return any(isinstance(n, ast.Name) and (n.id in self.vectors or n.id == self.k)
                   for n in ast.walk(node))

    def _lane(self, node, j: int):
        """A copy of ``node`` reading lane j: v → v[j], k → k + j."""
        node = copy.deepcopy(node)
        for n in ast.walk(node):
            if isinstance(n, ast.Name):
                if n.id in self.vectors:
                    n.id = f"{local_name(n.id)}[{j}]"
                elif n.id == self.k:
                    n.id = self._k(j)
        return node
