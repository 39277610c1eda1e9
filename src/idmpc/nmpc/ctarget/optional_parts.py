"""The C of an export's optional parts, each written where its option is set.

* An output reference over time (:func:`reference_rows`, :func:`reference_parts`): the
  setter of the window the next step plans over, and the example loops' table of the
  scenario's reference.
* The LTI plan's check (:func:`lti_parts`): the plan rolled out through the model, and
  solved again along the trajectory where it strays.
* Input delays (:func:`delay_parts`): the inputs in flight in the workspace, the public
  reset and step around the plan's (the prediction of :mod:`idmpc.nmpc.delay`, in C), and
  the example loops' delayed plant.
* A "dare" terminal weight (:func:`terminal_parts`): its scratch in the workspace and its
  recomputation for the changed model where the parameters or the target change.

Each returns the template values of its part (empty strings when the option is off).
"""

from __future__ import annotations

from pathlib import Path
from string import Template

import numpy as np

from idmpc.nmpc.ctarget.c_types import c_literal
from idmpc.nmpc.delay import input_delays
from idmpc.nmpc.kernel_cache import terminal_work_size
from idmpc.nmpc.problem import output_reference_rows

__all__ = ["delay_parts", "lti_parts", "reference_parts", "reference_rows", "render", "terminal_parts"]

_HERE = Path(__file__).parent / "templates"


def render(template: str, **values) -> str:
    """A template of the exported folder (``templates/``) with its values substituted."""
    return Template((_HERE / template).read_text()).substitute(**values)


def reference_rows(settings, T: int, steps: int):
    """The output reference at t = 0, Ts, …, (steps + T − 1)·Ts (None without one): the
    exported problem's first window and the example loops' table."""
    if settings.output_weight is None or settings.output_reference is None:
        return None
    t = np.arange(steps + T) * settings.Ts
    return output_reference_rows(settings.output_reference, t, len(settings.output_weight))[0]


def reference_parts(rows, off, T: int, common: dict) -> dict:
    """The C of an output reference over time: its declarations, its setter, and the
    example loops' table and per-sample update (all empty without one)."""
    if rows is None:
        return {"declarations": "", "api": "", "table": "", "update": "", "note": ""}
    name, NAME = common["name"], common["NAME"]
    ny = rows.shape[1]
    values = ",\n    ".join(", ".join(c_literal(float(v)) for v in r) for r in rows)
    setter = (f"void {name}_set_output_reference({name}_workspace *w, "
              f"const double yref[({NAME}_T + 1) * {NAME}_NOUT])")
    return {
        "declarations": (f"#define {NAME}_NOUT {ny}           /* outputs of the output reference */\n"
                         f"#define {NAME}_HAS_OUTPUT_REFERENCE 1\n"
                         "/* The output reference over the horizon from this sample: T + 1 rows of NOUT,\n"
                         " * at t, t + Ts, …, t + T·Ts (the exported problem holds the scenario's from\n"
                         " * t = 0). */\n"
                         f"{setter};\n"),
        "api": (f"\n{setter}\n{{\n    int64_t i;\n    for (i = 0; i < ({NAME}_T + 1) * {NAME}_NOUT; i++) "
                f"w->fb[{off['yref']} + i] = yref[i];\n}}\n"),
        "table": (f"\n/* the scenario's output reference at t = 0, Ts, …: {rows.shape[0]} rows of {ny} */\n"
                  f"static const double example_yref[{rows.size}] = {{\n    {values}}};\n"),
        "update": f"        {name}_set_output_reference(&w, example_yref + (size_t)k * {NAME}_NOUT);\n",
        "note": (f"\n- `{name}_set_output_reference` sets the output reference over the horizon before a "
                 "step:"
                 f"\n  T + 1 rows of {NAME}_NOUT values, at t, t + Ts, …, t + T·Ts. The exported problem"
                 "\n  holds the scenario's from t = 0; `main.c` and `bench.c` set it every sample from a"
                 "\n  table of the scenario's reference."),
    }


def delay_parts(settings, m: int, applied: str, common: dict) -> dict:
    """The C of input delays (idmpc.nmpc.delay, the same prediction): the inputs decided but
    not yet acting in the workspace, the public reset and step around the plan's, and the
    example loops' delayed plant. Without delays: the plan's reset and step are the public
    ones."""
    name, N = common["name"], common["NAME"]
    delay = input_delays(settings, m)
    D = max(delay)
    parts = {"plan_storage": "", "plan_reset": f"{name}_reset", "plan_step": f"{name}_step",
             "plan_indent": " " * len(f"int {name}_step("), "delay_member": "", "delay_declarations": "",
             "delay_api": "", "delay_sim_setup": "", "delay_sim_reset_main": "",
             "delay_sim_reset_bench": "", "delay_sim": "", "delay_sim_bench": "", "plant_input": applied,
             "plant_input_bench": "u", "delay_note": ""}
    if D == 0:
        return parts
    listed = ", ".join(map(str, delay))
    parts.update(
        plan_storage="static ", plan_reset="plan_reset", plan_step="plan_step",
        plan_indent=" " * len("static int plan_step("), plant_input="act", plant_input_bench="act",
        delay_member=f"    double decided[{N}_D * {N}_M];   /* decided at t − D … t − 1, not yet acting */\n",
        delay_declarations=(f"#define {N}_D {D}             /* the largest input delay (samples) */\n"
                            f"#define {N}_DELAYS {{{listed}}}   /* each input's delay */\n"),
        delay_api=render("delay_api.c.tmpl", delays=listed, model_substeps=settings.substeps, **common),
        delay_sim_setup=(f"    const int delays[{N}_M] = {N}_DELAYS;\n"
                         f"    double line[({N}_D + 1) * {N}_M], act[{N}_M];    "
                         "/* the plant's delay lines: sent inputs, newest first */\n    int d_;\n"),
        delay_note=(f"\n- Input delays {list(delay)} samples: `{name}_step` plans from the model rolled"
                    f" out from the\n  measured state through the {D} inputs in flight (kept in the "
                    f"workspace), and holds\n  each input to the largest delay ({D}): give it the measured "
                    "state, send u at once.\n  `main.c` and `bench.c` simulate the delayed plant."))
    fill = (f"for (d_ = 0; d_ <= {N}_D; d_++)\n{{ind}}    for (i = 0; i < {N}_M; i++) "
            f"line[d_ * {N}_M + i] = {{u}}[i];\n")
    sim = (f"for (d_ = {N}_D; d_ > 0; d_--)\n{{ind}}    for (i = 0; i < {N}_M; i++) "
           f"line[d_ * {N}_M + i] = line[(d_ - 1) * {N}_M + i];\n"
           f"{{ind}}for (i = 0; i < {N}_M; i++) line[i] = u[i];\n"
           f"{{ind}}for (i = 0; i < {N}_M; i++) act[i] = line[delays[i] * {N}_M + i];\n")
    for key, code, ind, u in (("delay_sim_reset_main", fill, 4, "u_prev"),
                              ("delay_sim_reset_bench", fill, 8, "u0"), ("delay_sim", sim, 8, ""),
                              ("delay_sim_bench", sim, 12, "")):
        parts[key] = " " * ind + code.replace("{ind}", " " * ind).replace("{u}", u)
    return parts


def lti_parts(settings, plant, common: dict) -> dict:
    """The C of the LTI plan's check (``lti_tolerance`` < ∞; :mod:`idmpc.nmpc.lti`): after an
    LTI solve, the plan is rolled out through the model and solved again along the
    trajectory where it strays beyond the tolerance (``info.relinearized``)."""
    if not settings.lti_checked:
        return {"lti_check_fn": "", "lti_check": ""}
    name, N = common["name"], common["NAME"]
    scale = ", ".join(c_literal(float(v)) for v in np.asarray(plant.x_scale, float))
    fn = f"""
/* the LTI plan's check: its states against the model's RK4 rollout of its inputs, in units of
 * the states' scales (idmpc.nmpc.lti); beyond the tolerance the sample is solved again */
#define LTI_TOLERANCE {c_literal(float(settings.lti_tolerance))}
static const double lti_scale[{N}_N] = {{{scale}}};

static double lti_deviation({name}_workspace *w, const double *x, int nxt)
{{
    double X[{N}_N], U[{N}_M], A[{N}_N * {N}_N], B[{N}_N * {N}_M], c[{N}_N];
    return {name}_k_lti_deviation(
        fview((double *)x, {N}_N, 1, 1), fview(w->up[nxt], {N}_T, {N}_M, 1),
        fview(w->xp[nxt], {N}_T + 1, {N}_N, 1), {N}_TS, fview(w->fb + PAR_OFFSET, {N}_NPAR, 1, 1),
        fview((double *)lti_scale, {N}_N, 1, 1), fview(X, 1, {N}_N, 1), fview(U, 1, {N}_M, 1),
        fview(A, 1, {N}_N, {N}_N), fview(B, 1, {N}_N, {N}_M), fview(c, 1, {N}_N, 1));
}}
"""
    check = (f"    if (r.e0 < {N}_INFEASIBLE && !(lti_deviation(w, x, nxt) <= LTI_TOLERANCE)) {{\n"
             "        r = plan(w, x, cur, nxt, false);\n        relinearized = true;\n    }\n")
    return {"lti_check_fn": fn, "lti_check": check}


def terminal_parts(function: str, common: dict) -> dict:
    """The C of a "dare" terminal weight (``function``: the kernel's translated terminal
    entry; "" for a weight that does not depend on the model): its scratch in the
    workspace and the update that ``NAME_set_parameters`` and ``NAME_set_target`` end
    with — the weight of the changed model, as a new controller in Python has."""
    name, N = common["name"], common["NAME"]
    if not function:
        return {"terminal_member": "", "terminal_declarations": "", "terminal_fn": "", "terminal_call": "0",
                "terminal_doc": "the terminal weight is fixed", "terminal_note": ""}
    size = common["n"] + common["m"] + terminal_work_size(common["n"], common["m"])
    fn = f"""
/* the "dare" terminal weight of the model now in the workspace (its parameters, its target):
 * the DARE at the target's equilibrium input, as idmpc builds it for a new controller (the
 * step's A, B, c serve as scratch: every step writes them anew) */
static int terminal_update({name}_workspace *w)
{{
    int64_t r = {function}(
        fview(w->tw, 1, {N}_N, 1), fview(w->tw + {N}_N, 1, {N}_M, 1),
        fview(w->fb, {N}_NF, 1, 1), iview(w->ib, {N}_NI, 1, 1), {N}_T, {N}_TS,
        fview(w->tw + {N}_N + {N}_M, {N}_TW - {N}_N - {N}_M, 1, 1));
    return r == 0 ? 0 : {N}_NO_DARE;
}}
"""
    return {
        "terminal_member": f"    double tw[{N}_TW];{' ' * 26}/* the terminal weight's scratch */\n",
        "terminal_declarations": f"#define {N}_TW {size}   /* the terminal weight's scratch (doubles) */\n",
        "terminal_fn": fn, "terminal_call": "terminal_update(w)",
        "terminal_doc": f"the DARE terminal weight is the new model's; {N}_NO_DARE: it has none, Q is used",
        "terminal_note": ("\n  Both end by solving the DARE of the changed model at the target (its"
                          "\n  equilibrium input; the terminal weight):"
                          f" `{N}_NO_DARE` where it has no stabilizing"
                          "\n  solution and the terminal weight is the state weight Q, as idmpc does."),
    }
