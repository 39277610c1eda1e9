"""A plant's exact derivatives as straight-line Python source, for numba to compile.

The plant is written once (CasADi-compatible, :mod:`idmpc.plants`). CasADi builds the
expression graph of the RK4 map and its Jacobians (and of the output map); this module
walks that graph instruction by instruction (``Function.instruction_*``) and writes one
assignment per instruction. The result is exact (the same arithmetic as CasADi's
derivative graph; the plant's parameters are run-time arguments) and needs no C compiler: numba compiles it,
and caches the machine code beside the generated file.

A plant may use any elementwise operation CasADi's SX graph has (arithmetic, powers,
trigonometric, hyperbolic, exp/log, sqrt, abs, min/max, atan2, comparisons and
``if_else``); matrix-valued operations (solve, inverse, determinant) of an MX graph are
not supported — write them out (as the built-in arm does with its 2×2 mass matrix).
"""

from __future__ import annotations

import hashlib
import math

import idmpc.nmpc.trig as trig
from idmpc.errors import UnsupportedError
from idmpc.nmpc.discretize import rk4_sensitivities
from idmpc.nmpc.render import kernel_part

__all__ = ["UnsupportedOperation", "plant_module_source"]


class UnsupportedOperation(UnsupportedError):
    """The plant's expression graph has an operation the generator cannot write."""


def _ops():
    # numba types neither float(bool) nor math.fmod: comparisons are written as conditional
    # expressions, fmod as the exact % of magnitudes with the dividend's sign
    import casadi as ca

    bin_ = {ca.OP_ADD: "({a} + {b})", ca.OP_SUB: "({a} - {b})", ca.OP_MUL: "({a} * {b})",
            ca.OP_DIV: "({a} / {b})", ca.OP_POW: "({a} ** {b})", ca.OP_CONSTPOW: "({a} ** {b})",
            ca.OP_ATAN2: "math.atan2({a}, {b})", ca.OP_FMIN: "min({a}, {b})", ca.OP_FMAX: "max({a}, {b})",
            ca.OP_HYPOT: "math.hypot({a}, {b})", ca.OP_COPYSIGN: "math.copysign({a}, {b})",
            ca.OP_FMOD: "math.copysign(abs({a}) % abs({b}), {a})", ca.OP_LT: "(1.0 if {a} < {b} else 0.0)",
            ca.OP_LE: "(1.0 if {a} <= {b} else 0.0)", ca.OP_EQ: "(1.0 if {a} == {b} else 0.0)",
            ca.OP_NE: "(1.0 if {a} != {b} else 0.0)",
            ca.OP_AND: "(1.0 if ({a} != 0.0 and {b} != 0.0) else 0.0)",
            ca.OP_OR: "(1.0 if ({a} != 0.0 or {b} != 0.0) else 0.0)",
            ca.OP_IF_ELSE_ZERO: "({b} if {a} != 0.0 else 0.0)"}
    un = {ca.OP_ASSIGN: "{a}", ca.OP_NEG: "(-{a})", ca.OP_SQ: "({a} * {a})", ca.OP_TWICE: "(2.0 * {a})",
          ca.OP_INV: "(1.0 / {a})", ca.OP_SQRT: "math.sqrt({a})", ca.OP_SIN: "sincos({a})[0]",
          ca.OP_COS: "sincos({a})[1]", ca.OP_TAN: "math.tan({a})", ca.OP_ASIN: "math.asin({a})",
          ca.OP_ACOS: "math.acos({a})", ca.OP_ATAN: "math.atan({a})", ca.OP_SINH: "math.sinh({a})",
          ca.OP_COSH: "math.cosh({a})", ca.OP_TANH: "math.tanh({a})", ca.OP_ASINH: "math.asinh({a})",
          ca.OP_ACOSH: "math.acosh({a})", ca.OP_ATANH: "math.atanh({a})", ca.OP_EXP: "math.exp({a})",
          ca.OP_LOG: "math.log({a})", ca.OP_FABS: "abs({a})", ca.OP_FLOOR: "math.floor({a})",
          ca.OP_CEIL: "math.ceil({a})", ca.OP_ERF: "math.erf({a})", ca.OP_EXPM1: "math.expm1({a})",
          ca.OP_LOG1P: "math.log1p({a})", ca.OP_NOT: "(1.0 if {a} == 0.0 else 0.0)",
          ca.OP_SIGN: "(1.0 if {a} > 0.0 else (-1.0 if {a} < 0.0 else 0.0))"}
    names = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}
    return ca, bin_, un, names


def _sincos_groups(code, op_sin, op_cos, op_output) -> dict:
    """{instruction: leader} for the sines and cosines of one work entry's value (no write
    to that entry between them; CasADi reuses its work entries): the leader computes both
    (``sincos``), the others read its results. An instruction alone is not listed."""
    groups = {}
    for k, (op, i, o) in enumerate(code):
        if op not in (op_sin, op_cos) or k in groups or o[0] == i[0]:
            continue
        members = []
        for j in range(k + 1, len(code)):
            opj, ij, oj = code[j]
            if opj in (op_sin, op_cos) and ij[0] == i[0]:
                members.append(j)
            if opj != op_output and oj and oj[0] == i[0]:    # (an output's o[0] is its index)
                break
        if members:
            groups.update({j: k for j in [k, *members]})
    return groups


def function_source(fun, name: str, args, in_specs, out_specs, tail=()) -> str:
    """Python source of an SX Function with dense outputs.

    ``args``: the generated function's parameters. ``in_specs[i]``: how input i is read,
    a format string of the element index ``{i}`` (``"X[k, {i}]"``; no ``{i}``: a scalar).
    ``out_specs[i]``: where output i (column-major dense) goes, a format string of the
    row ``{r}`` and column ``{c}`` (``"A[k, {r}, {c}]"``, or ``"f{r}"`` for a local).
    ``tail``: lines appended before the return (they may use those locals).
    """
    ca, bin_, un, names = _ops()
    if not fun.is_a("SXFunction"):
        try:
            fun = fun.expand()
        except RuntimeError as exc:
            raise UnsupportedOperation(
                f"the compiled MPC kernel cannot write CasADi operation of {name!r} that has no "
                f"scalar (SX) form ({str(exc).splitlines()[-1].strip()}); write the plant with "
                "elementwise operations (see idmpc.nmpc.codegen)") from exc
    lines = [f"def {name}({', '.join(args)}):"]
    code = [(fun.instruction_id(k), fun.instruction_input(k), fun.instruction_output(k))
            for k in range(fun.n_instructions())]
    groups = _sincos_groups(code, ca.OP_SIN, ca.OP_COS, ca.OP_OUTPUT)
    for k, (op, i, o) in enumerate(code):
        if k in groups:      # sines and cosines of one angle: one reduction (idmpc.nmpc.trig)
            lead = groups[k]
            if lead == k:
                lines.append(f"    sin{k}, cos{k} = sincos(w{i[0]})")
            lines.append(f"    w{o[0]} = {'sin' if op == ca.OP_SIN else 'cos'}{lead}")
            continue
        if op == ca.OP_INPUT:
            lines.append(f"    w{o[0]} = " + in_specs[i[0]].format(i=i[1]))
        elif op == ca.OP_OUTPUT:
            rows = fun.size1_out(o[0])
            dest = out_specs[o[0]].format(r=o[1] % rows, c=o[1] // rows)
            lines.append(f"    {dest} = w{i[0]}")
        elif op == ca.OP_CONST:
            v = float(fun.instruction_constant(k))
            lit = repr(v) if math.isfinite(v) else (
                "math.nan" if v != v else ("math.inf" if v > 0 else "-math.inf"))
            lines.append(f"    w{o[0]} = {lit}")
        elif op in bin_:
            lines.append(f"    w{o[0]} = " + bin_[op].format(a=f"w{i[0]}", b=f"w{i[1]}"))
        elif op in un:
            lines.append(f"    w{o[0]} = " + un[op].format(a=f"w{i[0]}"))
        else:
            raise UnsupportedOperation(
                f"the compiled MPC kernel cannot write CasADi operation {names.get(op, op)} of "
                f"{name!r}; write the plant with elementwise operations (see idmpc.nmpc.codegen)")
    lines += [f"    {t}" for t in tail]
    lines.append("    return 0")
    return "\n".join(lines) + "\n"


def plant_module_source(plant, substeps: int, salt: str) -> tuple[str, str]:
    """(source, key) of the module with ``lin`` (RK4 map and Jacobians) and ``out``.

    ``lin(X, U, k, dt, A, B, c, P)`` linearizes the RK4 map F (over dt, ``substeps`` steps)
    at (X[k], U[k]): A[k, :n, :n] = ∂F/∂x, B[k, :n, :] = ∂F/∂u and c[k, :n] = F − A x − B u
    (the other entries of an augmented A, B, c are left alone), and ``lin_stages(X, U, T, dt, A,
    B, c, P)`` at stages 0 … T−1; ``linc(X, U, k, F, Jx, Ju, P)``
    writes f(X[k], U[k]) and its continuous Jacobians (for the exact ZOH); ``rhs(X, U, F, P)``
    writes f(X, U) for 1-D X, U (the compiled closed loop's plant). ``out(X, k, U, ku, Y, J, D,
    P)`` writes the plant's output y = h(X[k], U[ku]) (ny,), ∂y/∂x (ny, n) and, where h reads
    the input (``OUTPUT_READS_INPUT``), ∂y/∂u (ny, m) into D (a stub when the plant has
    none). ``P`` holds the plant's parameter values in the order of the module's
    ``PARAMETERS``: they are run-time arguments, not literals, so one compiled module
    serves every parameter set of a plant (and, as the sample time is an argument too,
    every Ts). Reading and writing the stage's rows directly, not views of them, keeps
    the per-stage call free of view objects and their reference counts. The key hashes
    the source and ``salt`` (the rest of the generated module): the cache name.
    """
    import casadi as ca

    n, m = plant.n, plant.m
    names = tuple(plant.parameters)
    psym = ca.SX.sym("p", len(names))
    params = {name: psym[i] for i, name in enumerate(names)}
    dt = ca.SX.sym("dt")
    x, u, xn, Ax, Bu = rk4_sensitivities(plant, dt, substeps, params)
    lin = ca.Function("lin", [x, u, dt, psym], [ca.densify(xn), ca.densify(Ax), ca.densify(Bu)],
                      {"cse": True})
    parts = ["import math\n", "from idmpc._jit import njit\n\n",
             f"N_STATES = {n}\nN_INPUTS = {m}\nN_PARAMS = {len(names)}\nPARAMETERS = {names!r}\n",
             kernel_part(trig), "\n"]
    tail = []
    for i in range(n):
        terms = [f"A[k, {i}, {j}] * X[k, {j}]" for j in range(n)]
        terms += [f"B[k, {i}, {j}] * U[k, {j}]" for j in range(m)]
        tail.append(f"c[k, {i}] = f{i} - (" + " + ".join(terms) + ")")
    parts.append("\n@njit\n" + function_source(
        lin, "lin", ["X", "U", "k", "dt", "A", "B", "c", "P"], ["X[k, {i}]", "U[k, {i}]", "dt", "P[{i}]"],
        ["f{r}", "A[k, {r}, {c}]", "B[k, {r}, {c}]"], tail))
    # the plan's stages: one call, which the C target renders several stages at a time
    parts.append("\n\n@njit\ndef lin_stages(X, U, T, dt, A, B, c, P):\n    for k in range(T):\n"
                 "        lin(X, U, k, dt, A, B, c, P)\n    return 0\n")
    # the continuous f and its Jacobians, for the exact ZOH (idmpc.nmpc._zoh_template)
    xc, uc, fc = plant.symbolic(params)
    linc = ca.Function("linc", [xc, uc, psym], [ca.densify(fc), ca.densify(ca.jacobian(fc, xc)),
                                                ca.densify(ca.jacobian(fc, uc))])
    parts.append("\n@njit\n" + function_source(
        linc, "linc", ["X", "U", "k", "F", "Jx", "Ju", "P"], ["X[k, {i}]", "U[k, {i}]", "P[{i}]"],
        ["F[{r}]", "Jx[{r}, {c}]", "Ju[{r}, {c}]"]))
    # f alone, for the compiled closed loop's plant integration (idmpc.nmpc.render)
    rhs = ca.Function("rhs", [xc, uc, psym], [ca.densify(fc)])
    parts.append("\n@njit\n" + function_source(rhs, "rhs", ["X", "U", "F", "P"],
                                                 ["X[{i}]", "U[{i}]", "P[{i}]"], ["F[{r}]"]))
    if plant.output is not None:
        y = plant.h(x, u, params)
        ny = y.shape[0]
        outs = [ca.densify(y), ca.densify(ca.jacobian(y, x))]
        names = ["Y[{r}]", "J[{r}, {c}]"]
        if plant.output_reads_input:      # D = ∂h/∂u only where h reads u (else D stays zero)
            outs.append(ca.densify(ca.jacobian(y, u)))
            names.append("D[{r}, {c}]")
        yf = ca.Function("out", [x, u, psym], outs)
        parts.append(f"\nN_OUTPUTS = {ny}\nOUTPUT_READS_INPUT = {int(plant.output_reads_input)}\n")
        parts.append("\n@njit\n" + function_source(yf, "out", ["X", "k", "U", "ku", "Y", "J", "D", "P"],
                                                     ["X[k, {i}]", "U[ku, {i}]", "P[{i}]"], names))
    else:
        parts.append("\nN_OUTPUTS = 0\nOUTPUT_READS_INPUT = 0\n\n\n@njit\n"
                     "def out(X, k, U, ku, Y, J, D, P):\n    return 0\n")
    src = "".join(parts)
    key = hashlib.sha256((salt + src).encode()).hexdigest()[:16]
    header = f'"""Generated by idmpc for plant {plant.name!r} (RK4 × {substeps}); do not edit."""\n'
    return header + src, key
