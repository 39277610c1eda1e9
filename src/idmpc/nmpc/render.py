"""The compiled engine's source, rendered from explicit templates by pure functions.

A plant's generated module is: the plant's derivatives (:mod:`idmpc.nmpc.codegen`),
the LQ solvers specialized to the problem's sizes (:mod:`idmpc.qp.riccati`, the active
set for input boxes and rates; :mod:`idmpc.qp.ipm`, the interior point for state and
mixed constraints), the step's helpers (:mod:`idmpc.nmpc._step_template`), the exact
ZOH (:mod:`idmpc.nmpc._zoh_template`) and one MPC step per variant, rendered from
``templates/mpc_step.py.tmpl`` with :class:`string.Template`. Its placeholders:

``entry``             the function's name
``views``             the lines that cut every array from the two flat buffers
``prologue``          per-step setup of the variant (the ZOH's scratch)
``linearize_first``   the linearization at stage 0 (the LTI variant's only one)
``linearize_stage``   the linearization at stage k
``solve``             the LQ solve: the active set, or the interior point with its
                      fallback from hard to soft rows

Numba compiles an entry the first time it is called, so a controller compiles only the
variant it runs.
"""

from __future__ import annotations

import functools
from pathlib import Path
from string import Template

from idmpc.nmpc.records import PLAN_BOUND

__all__ = ["ENTRIES", "closed_loop_name", "kernel_source", "render_closed_loop", "render_step",
           "unpack_source"]

_HERE = Path(__file__).parent

# (entry, discretization, solver) of every step variant the generated module defines
ENTRIES = (("mpc_step", "rk4", "active_set"), ("mpc_step_zoh", "zoh", "active_set"),
           ("mpc_step_ipm", "rk4", "ipm"), ("mpc_step_ipm_zoh", "zoh", "ipm"))

_LINEARIZE = {
    "rk4": ("lin(xp, us, 0, Ts, A, B, c, par)", "lin(xp, up, k, Ts, A, B, c, par)", ""),
    "zoh": ("lin_zoh(xp, us, 0, Ts, A, B, c, zw, par)", "lin_zoh(xp, up, k, Ts, A, B, c, zw, par)",
            "    zw = zoh_work()   # (the expm's scratch, once per step)\n"),
}

_SOLVE = {
    # one call site of each solver: each site is another inlined copy for LLVM to compile
    "active_set": """\
        # the box-and-rate active set (a Newton method on the pieces of a quadratic state
        # penalty around it; without one it is called once and returned)
        st, itq = solve_lq_penalized(x0a, A, B, c, Q, M, R, q, r, lo, hi, dlo, dhi, iu, us, xs, wb, wr,
                                     ws, max_iter, pdas_passes, xlo, xhi, wpen, region, Qd0, q0, ut, xt, 30)
""",
    "ipm": """\
        # bounded outputs: their rows are the outputs linearized along this iteration's
        # plan, y ≈ Y + J (x − x̄), on stages 1…T
        n_yrows = 0
        for a in range(ny):
            if yrows[a] >= 0:
                n_yrows += 1
        if n_yrows > 0:
            for k in range(1, T + 1):
                out(xp, k, Y, J, par)
                for a in range(ny):
                    ra = yrows[a]
                    if ra >= 0:
                        y0 = Y[a]         # (not "lin": the linearization's name)
                        for i in range(n):
                            Gx[k, ra, i] = J[a, i]
                            y0 -= J[a, i] * xp[k, i]
                        lg[k, ra] = ylo[a] - y0
                        ug[k, ra] = yhi[a] - y0
        # the interior point on every constraint row (inputs, rates, states, mixed,
        # outputs); hard rows that admit no point from this state are solved again
        # softened (their exact penalty), and flags[0] says so
        flags[0] = 0
        itq = 0
        for attempt in range(2):
            # warm: the multipliers of the previous sample (shifted a stage) or of the
            # previous SQP iteration; cold on the first sample and after a failed attempt
            tau = ipm_warm[0] if (attempt == 0 and (not first or it_sqp > 0)) else 0.0
            st, itr = solve_lq_ipm(x0a, A, B, c, Q, M, R, q, r, Gx, Gu, lg, ug,
                                   soft if attempt == 0 else soft_fb, rho1, rho2, xs, us, ws, iw,
                                   ipm_iter[0], ipm_tol[0], tau, 1 if it_sqp == 0 else 0)
            itq += itr
            if st != LQ_INFEASIBLE or has_hard[0] == 0 or attempt == 1:
                break
            flags[0] = 1
            for k in range(T):
                for a in range(m):
                    us[k, a] = up[k, a]
""",
}


@functools.cache
def _template() -> Template:
    return Template((_HERE / "templates" / "mpc_step.py.tmpl").read_text())


def unpack_source(layout, workspaces) -> str:
    """The step's lines that cut every array of ``layout`` from the buffers fb and ib.

    ``layout``: (name, "f" or "i", shape in size names) entries, the order of the
    buffers; ``workspaces``: (tuple name, entry names) of the solver workspaces gathered
    into tuples after the cut. Sizes fixed per module become its constants (n, nx, m,
    ny, npar); T and nc stay run-time values.
    """
    consts = {"n": "N_STATES", "nx": "NX", "m": "NU", "ny": "N_OUTPUTS", "npar": "N_PARAMS"}
    lines = ["o = 0", "oi = 0"]
    for name, kind, shape in layout:
        dims = ", ".join(" ".join(consts.get(t, t) for t in e.split()) for e in shape)
        buf, off = ("fb", "o") if kind == "f" else ("ib", "oi")
        lines.append(f"{name}, {off} = take{len(shape)}({buf}, {off}, {dims})")
    for tup, names in workspaces:
        lines.append(f"{tup} = (" + ", ".join(names) + ")")
    return "".join(f"    {line}\n" for line in lines)


def render_step(entry: str, discretization: str, solver: str, views: str) -> str:
    """The source of one MPC step variant (a pure function of its arguments).

    Raises KeyError for an unknown discretization or solver and ValueError when the
    template has a placeholder this function does not fill (``Template.substitute``).
    """
    first, stage, prologue = _LINEARIZE[discretization]
    return _template().substitute(entry=entry, views=views, prologue=prologue, linearize_first=first,
                                  linearize_stage=stage, solve=_SOLVE[solver])


def _drop_imports(src: str, prefix: str = "from idmpc.qp.") -> str:
    """``src`` without its ``from idmpc.qp… import …`` statements (one line, or several in
    parentheses): in the generated module those names are defined above."""
    out, skipping = [], False
    for line in src.splitlines():
        if skipping:
            skipping = ")" not in line
            continue
        if line.startswith(prefix):
            skipping = "(" in line and ")" not in line
            continue
        out.append(line)
    return "\n".join(out)


def _body(path: Path, marker: str) -> str:
    text = path.read_text()
    return text[text.index(marker) + len(marker):]


def kernel_source(nx: int, m: int, layouts: dict) -> str:
    """The solvers, helpers and every step variant, specialized to (nx, m): the sizes
    become constants, so numba unrolls the small loops. ``layouts``: per solver, the
    (layout, workspaces) its steps cut from the buffers (:func:`unpack_source`)."""
    qp = _HERE.parent / "qp"
    jit = (_HERE.parent / "_jit.py").read_text()
    # the compile options live in idmpc._jit: part of the source, so part of the cache key
    parts = ["\n\n# ---- idmpc._jit (the compile options)\n",
             "\n".join("# " + line for line in jit.splitlines()) + "\n"]
    for name in ("riccati", "ipm"):
        src = (qp / f"{name}.py").read_text().replace("from __future__ import annotations\n", "")
        src = _drop_imports(src)
        parts.append(f"\n\n# ---- idmpc.qp.{name} (specialized)\n{src}\n")
    parts.append(f"\n\nNX = {nx}\nNU = {m}\nPLAN_BOUND = {PLAN_BOUND!r}\n\n\n@njit\n"
                 "def lq_dims(B):  # noqa: F811\n"
                 "    return B.shape[0], NX, NU\n")
    helpers = _body(_HERE / "_step_template.py", "# --- kernel ---\n")
    helpers = _drop_imports(helpers)
    parts.append(f"\n\n# ---- the step's helpers\n{helpers}\n")
    parts.append("\n\n# ---- exact ZOH\n" + _body(_HERE / "_zoh_template.py", "# --- zoh ---\n"))
    views = {solver: unpack_source(*lw) for solver, lw in layouts.items()}
    for entry, disc, solver in ENTRIES:
        parts.append(f"\n\n# ---- step: {disc}, {solver.replace('_', ' ')}\n")
        parts.append(render_step(entry, disc, solver, views[solver]))
    # the closed loop of each step (compiled only when called)
    for entry, _, _ in ENTRIES:
        parts.append("\n\n" + render_closed_loop(closed_loop_name(entry), entry))
    return "".join(parts)


def closed_loop_name(step_entry: str) -> str:
    """The closed loop that runs a step entry: mpc_step_ipm → closed_loop_ipm."""
    return step_entry.replace("mpc_step", "closed_loop", 1)


def render_closed_loop(entry: str, step: str) -> str:
    """The source of a closed loop around step entry ``step`` (a pure function)."""
    text = (_HERE / "templates" / "closed_loop.py.tmpl").read_text()
    return Template(text).substitute(entry=entry, step=step)
