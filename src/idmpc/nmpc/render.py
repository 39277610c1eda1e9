"""The compiled engine's source, assembled from named functions and rendered templates.

A plant's generated module is: the plant's derivatives (:mod:`idmpc.nmpc.codegen`),
``templates/kernel_head.py.tmpl`` (the plant's sizes as constants and the ``lq_dims``
that returns them, so numba unrolls the small loops), the LQ solvers (:mod:`idmpc.qp.riccati`,
:mod:`idmpc.qp.active_set` and :mod:`idmpc.qp.penalized` for input boxes and rates;
:mod:`idmpc.qp.ipm_newton` and :mod:`idmpc.qp.ipm`, the interior point for state and
mixed constraints), the step's helpers (:mod:`idmpc.nmpc._step_template`), the exact ZOH
(:mod:`idmpc.nmpc._zoh_template`), the "dare" terminal weight of a changed model
(:mod:`idmpc.nmpc._terminal_template`, one entry per discretization rendered from
``templates/terminal.py.tmpl``) and one MPC step per variant, rendered from
``templates/mpc_step.py.tmpl`` with :class:`string.Template`.

Each of those modules names what it contributes in its ``KERNEL`` tuple: constants are
written by value, functions by their source (:func:`kernel_part`). The modules stay
ordinary modules (the solvers are called from Python too), and nothing is cut from a
file by position. The step template's placeholders:

``entry``             the function's name
``views``             the lines that cut every array from the two flat buffers (the ZOH
                      variants' scratch too: kernel_cache.ZOH_LAYOUT)
``linearize_first``   the linearization at stage 0 (the LTI variant's only one)
``linearize_stage``   the linearization at stage k
``linearize_plan``    the linearization at every stage 0 … T−1 of the plan (one call: the C
                      target renders the RK4 one over several stages at once,
                      :mod:`idmpc.nmpc.ctarget.lanes`)
``solve``             the LQ solve: ``templates/solve_active_set.py.tmpl``, or
                      ``templates/solve_ipm.py.tmpl`` (the interior point with its
                      fallback from hard to soft rows)

Numba compiles an entry the first time it is called, so a controller compiles only the
variant it runs.
"""

from __future__ import annotations

import ast
import functools
import inspect
from pathlib import Path
from string import Template

import idmpc._jit as jit_options
import idmpc.nmpc._step_template as step_helpers
import idmpc.nmpc._terminal_template as terminal_helpers
import idmpc.nmpc._zoh_template as zoh_helpers
from idmpc.nmpc.records import PLAN_BOUND
from idmpc.qp import active_set, ipm, ipm_newton, penalized, riccati

__all__ = ["ENTRIES", "KERNEL_MODULES", "TERMINAL_ENTRIES", "closed_loop_name", "kernel_part",
           "kernel_source", "render_closed_loop", "render_step", "render_terminal", "unpack_source"]

_HERE = Path(__file__).parent

# (entry, discretization, solver) of every step variant the generated module defines
ENTRIES = (("mpc_step", "rk4", "active_set"), ("mpc_step_zoh", "zoh", "active_set"),
           ("mpc_step_ipm", "rk4", "ipm"), ("mpc_step_ipm_zoh", "zoh", "ipm"))

#: The modules whose ``KERNEL`` names make up the generated module, in its order.
KERNEL_MODULES = (riccati, active_set, penalized, ipm_newton, ipm, step_helpers, zoh_helpers,
                  terminal_helpers)

#: (entry, discretization) of the "dare" terminal weight's recomputation for a changed model
#: (templates/terminal.py.tmpl; the C target's NAME_set_parameters and NAME_set_target)
TERMINAL_ENTRIES = (("terminal_weight", "rk4"), ("terminal_weight_zoh", "zoh"))

_LINEARIZE = {
    "rk4": ("lin(xp, us, 0, Ts, A, B, c, par)", "lin(xp, up, k, Ts, A, B, c, par)",
            "lin_stages(xp, up, T, Ts, A, B, c, par)", "lin_stages(X, U, 1, Ts, A, B, c, par)"),
    "zoh": ("lin_zoh(xp, us, 0, Ts, A, B, c, zw, par)", "lin_zoh(xp, up, k, Ts, A, B, c, zw, par)",
            "lin_zoh_stages(xp, up, T, Ts, A, B, c, zw, par)",
            "lin_zoh_stages(X, U, 1, Ts, A, B, c, zw, par)"),
}

# one call site of each solver: each site is another inlined copy for LLVM to compile
_SOLVERS = ("active_set", "ipm")


@functools.cache
def _text(name: str) -> str:
    return (_HERE / "templates" / name).read_text()


def _template() -> Template:
    return Template(_text("mpc_step.py.tmpl"))


def kernel_part(module) -> str:
    """The source that ``module`` contributes to the generated module: each name of its
    ``KERNEL`` tuple, a constant as ``NAME = value`` (its repr, which must read back as
    the same value) and a function (numba's or plain) as its source with its decorator.

    Raises TypeError for a name that is neither.
    """
    parts = [f"\n\n# ---- {module.__name__}\n"]
    for name in module.KERNEL:
        obj = getattr(module, name)
        func = getattr(obj, "py_func", obj)
        if inspect.isfunction(func):
            parts.append("\n\n" + inspect.getsource(func))
            continue
        text = repr(obj)
        try:
            same = ast.literal_eval(text) == obj
        except (ValueError, SyntaxError):
            same = False
        if not same:
            raise TypeError(f"{module.__name__}.KERNEL: {name!r} is neither a function nor a constant "
                            "whose repr reads back")
        parts.append(f"{name} = {text}\n")
    return "".join(parts)


def unpack_source(layout, workspaces, buffers=("fb", "ib")) -> str:
    """The step's lines that cut every array of ``layout`` from the buffers fb and ib.

    ``layout``: (name, "f" or "i", shape in size names) entries, the order of the
    buffers; ``workspaces``: (tuple name, entry names) of the solver workspaces gathered
    into tuples after the cut; ``buffers``: the names of the float and the integer buffer.
    Sizes fixed per module become its constants (n, nx, m, ny, npar); T and nc stay
    run-time values.
    """
    consts = {"n": "N_STATES", "nx": "NX", "m": "NU", "ny": "N_OUTPUTS", "npar": "N_PARAMS"}
    lines = ["o = 0", "oi = 0"]
    for name, kind, shape in layout:
        dims = ", ".join(" ".join(consts.get(t, t) for t in e.split()) for e in shape)
        buf, off = (buffers[0], "o") if kind == "f" else (buffers[1], "oi")
        lines.append(f"{name}, {off} = take{len(shape)}({buf}, {off}, {dims})")
    for tup, names in workspaces:
        lines.append(f"{tup} = (" + ", ".join(names) + ")")
    return "".join(f"    {line}\n" for line in lines)


def render_step(entry: str, discretization: str, solver: str, views: str) -> str:
    """The source of one MPC step variant (a pure function of its arguments).

    Raises KeyError for an unknown discretization or solver and ValueError when the
    template has a placeholder this function does not fill (``Template.substitute``).
    """
    first, stage, plan, _ = _LINEARIZE[discretization]
    if solver not in _SOLVERS:
        raise KeyError(solver)
    return _template().substitute(entry=entry, views=views, linearize_first=first, linearize_stage=stage,
                                  linearize_plan=plan, solve=_text(f"solve_{solver}.py.tmpl"))


def render_terminal(entry: str, discretization: str, layout, workspaces, scratch,
                    scratch_workspaces) -> str:
    """The source of the terminal weight's entry for one discretization (a pure function):
    the step's ``layout`` and ``workspaces`` (cut from fb and ib, as the active set's step
    cuts them: the same array types, so the step's linearization serves it too) and its own
    ``scratch`` and ``scratch_workspaces`` (cut from the entry's ``work``), as for
    :func:`unpack_source`."""
    consts = {"n": "N_STATES", "nx": "NX", "m": "NU"}
    size = " + ".join("*".join(f"({' '.join(consts.get(t, t) for t in e.split())})" for e in shape)
                      for _, _, shape in scratch)
    return Template(_text("terminal.py.tmpl")).substitute(
        entry=entry, discretization=discretization,
        views=unpack_source(layout, workspaces) + unpack_source(scratch, scratch_workspaces, ("work", "ib")),
        linearize=_LINEARIZE[discretization][3], work_size=size)


def kernel_source(nx: int, m: int, layouts: dict) -> str:
    """The solvers, helpers and every step variant, specialized to (nx, m): the sizes
    become constants, so numba unrolls the small loops. ``layouts``: per solver (or per
    (solver, discretization) where that differs), the (layout, workspaces) its steps cut
    from the buffers (:func:`unpack_source`); under "terminal", the (layout, workspaces,
    scratch, scratch workspaces) of :func:`render_terminal`.

    Raises ValueError when two parts define the same name (one would hide the other).
    """
    # the compile options live in idmpc._jit: part of the source, so part of the cache key
    parts = ["\n\n# ---- idmpc._jit (the compile options)\n",
             "\n".join("# " + line for line in inspect.getsource(jit_options).splitlines()) + "\n",
             Template(_text("kernel_head.py.tmpl")).substitute(nx=nx, m=m, plan_bound=repr(PLAN_BOUND))]
    seen = {"lq_dims": "kernel_head.py.tmpl", "NX": "kernel_head.py.tmpl", "NU": "kernel_head.py.tmpl",
            "PLAN_BOUND": "kernel_head.py.tmpl"}
    for module in KERNEL_MODULES:
        for name in module.KERNEL:
            if name in seen:
                raise ValueError(f"{module.__name__}.KERNEL: {name!r} is defined by {seen[name]} too")
            seen[name] = module.__name__
        parts.append(kernel_part(module))
    views = {key: unpack_source(*lw) for key, lw in layouts.items() if key != "terminal"}
    for entry, disc, solver in ENTRIES:
        parts.append(f"\n\n# ---- step: {disc}, {solver.replace('_', ' ')}\n")
        parts.append(render_step(entry, disc, solver, views.get((solver, disc), views[solver])))
    for entry, disc in TERMINAL_ENTRIES:
        parts.append(f"\n\n# ---- terminal weight: {disc}\n")
        parts.append(render_terminal(entry, disc, *layouts["terminal"]))
    # the closed loop of each step (compiled only when called)
    for entry, _, _ in ENTRIES:
        parts.append("\n\n" + render_closed_loop(closed_loop_name(entry), entry))
    return "".join(parts)


def closed_loop_name(step_entry: str) -> str:
    """The closed loop that runs a step entry: mpc_step_ipm → closed_loop_ipm."""
    return step_entry.replace("mpc_step", "closed_loop", 1)


def render_closed_loop(entry: str, step: str) -> str:
    """The source of a closed loop around step entry ``step`` (a pure function)."""
    return Template(_text("closed_loop.py.tmpl")).substitute(entry=entry, step=step)
