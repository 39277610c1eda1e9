"""The ``idmpc`` command line: every command's arguments, in one light module.

Parsing imports nothing heavy: each command's ``entry`` names the module and function that
run it (``idmpc.cli.design_cmd:run``), imported only once the arguments have parsed, so a
bad argument is reported at once and ``--help`` is instant.
"""

from __future__ import annotations

import argparse

from idmpc._version import __version__
from idmpc.systems import SYSTEMS

__all__ = ["BENCHES", "SIGNAL_KINDS", "build_parser"]

EXIT_USAGE = 2

#: The benchmarks of ``idmpc bench``.
BENCHES = ("applications", "basin", "c_target", "design", "estimators", "identification", "mpc", "scaling")
#: The signal kinds of ``idmpc signal``.
SIGNAL_KINDS = ("white", "prbs", "rbs", "multisine", "design")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is one ``--help`` away) and exit code 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of the ``idmpc`` command.

    Returns
    -------
    argparse.ArgumentParser
        Each command's namespace carries ``entry`` (``"module:function"``), the function that
        runs it.
    """
    p = _Parser(
        prog="idmpc",
        description="Application-oriented optimal input design and fast MPC of nonlinear systems.",
    )
    p.add_argument("--version", action="version", version=f"idmpc {__version__}")
    p.add_argument("--debug", action="store_true",
                   help="show the Python traceback of an error (also: IDMPC_DEBUG=1)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for register in (_register_design, _register_mpc, _register_sweep, _register_signal,
                     _register_identify, _register_check, _register_bench, _register_cache, _register_export):
        register(sub)
    return p


def add_set_option(p, example: str) -> None:
    """``--set KEY=VALUE`` (repeatable), read back by :func:`parse_overrides`."""
    p.add_argument("--set", dest="overrides", action="append", metavar="KEY=VALUE",
                   help=f"override a scenario field, e.g. --set {example} (repeatable)")


def add_memory_option(p) -> None:
    """``--max-memory GB``: refuse runs estimated to need more (default: the available memory)."""
    p.add_argument("--max-memory", type=float, default=None, metavar="GB",
                   help="refuse a run estimated to need more memory [the machine's available memory]")


def add_scheduler_option(p) -> None:
    """``--scheduler ADDRESS``: the Dask cluster of the parallel map."""
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask cluster (e.g. tcp://host:8786; env IDMPC_SCHEDULER)")


def _register_cache(sub) -> None:
    p = sub.add_parser(
        "cache", help="list or clear the compiled MPC kernels",
        description="List the compiled MPC kernels (numba's: one per plant, RK4 substeps and problem "
        "size; the C engine's libraries: one per kernel and step variant; in $IDMPC_CACHE_DIR, else "
        "~/.cache/idmpc) as JSON, or remove them. Each new idmpc version or plant definition "
        "compiles new ones; old ones are never used again.",
    )
    p.add_argument("--clear", action="store_true", help="remove the kernels (all, or see --older-than)")
    p.add_argument("--older-than", type=float, default=None, metavar="DAYS",
                   help="with --clear: only kernels not used for DAYS days")
    p.add_argument("--show", default=None, metavar="PLANT",
                   help="print the generated source of PLANT's most recently used kernel")
    p.set_defaults(entry="idmpc.cli.cache_cmd:run")


def _register_bench(sub) -> None:
    p = sub.add_parser("bench", help="run a benchmark and print JSON",
                       description="Benchmarks measured in process on this machine; medians and "
                       "95th percentiles, with the targets they are held to.")
    p.add_argument("name", choices=BENCHES)
    p.add_argument("--json", dest="json_file", default=None, help="also write the JSON to FILE")
    p.add_argument("--repeats", type=int, default=20, help="repetitions of whole-run timings [20]")
    p.add_argument("--runs", type=int, default=None,
                   help="Monte Carlo runs for 'scaling' [10000], noise seeds per plant for 'estimators' [50]")
    p.add_argument("--starts", type=int, default=20,
                   help="perturbed starts of the cart-on-track task of 'mpc', random priors per spread "
                   "of 'basin' [20]")
    p.set_defaults(entry="idmpc.cli.bench_cmd:run")


def _register_check(sub) -> None:

    p = sub.add_parser(
        "check", help="check an identified model against a design scenario's application",
        description="Given an estimate (θ̂ and its covariance: idmpc identify --data's result.json or "
        "model.json) and a design scenario (its application V_app, γ, α and application-set test), "
        "rebuild the application on θ̂, estimate V''_app there, test whether the estimate's "
        "confidence ellipsoid lies in the application set as the design's SDP did, sample the "
        "probability that V_app(θ) ≤ 1/γ under θ ~ N(θ̂, cov) by closed-loop simulation, and give a "
        "yes/no verdict (yes when that probability reaches α). Writes result.json to --out.",
    )
    p.add_argument("--estimate", required=True, help="identify's result.json or model.json")
    p.add_argument("--scenario", required=True, help="the design scenario (file or built-in name)")
    add_set_option(p, "experiment.gamma=30")
    p.add_argument("--hessian-from", default=None, metavar="RESULT",
                   help="use the design's V''_app (its result.json) instead of estimating it at θ̂")
    p.add_argument("--samples", type=int, default=1000, help="draws θ ~ N(θ̂, cov) [1000]")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws [0]")
    p.add_argument("--jobs", type=int, default=1, help="processes for the simulations [1]")
    add_scheduler_option(p)
    p.add_argument("--out", "-o", default=None, help="output folder [results/check-SCENARIO]")
    p.set_defaults(entry="idmpc.cli.check_cmd:run")


def _register_identify(sub) -> None:
    p = sub.add_parser(
        "identify", help="identify a model from measured data, or a built-in system with a coverage check",
        description="With --data FILE --model SPEC: identify the structure from measured data "
        "(least squares or PEM; an order grid is ranked), validate it (simulation and k-step "
        "fit, residual whiteness and input-independence tests) and write result.json, "
        "model.json, compare.png and residuals.png to --out. With SYSTEM: run an identification "
        "experiment on a built-in true system (generate the input, simulate with noise, "
        "identify) and with --mc M repeat it M times to compare the sample covariance with "
        "λ0 (N I)⁻¹ and the ellipsoid coverage with α; writes result.json, input.csv and "
        "ellipse.png.",
    )
    p.add_argument("system", nargs="?", default=None,
                   help=f"built-in system: {', '.join(SYSTEMS)}; or a plant-identification scenario (.toml)")
    add_set_option(p, "model.lower=[0.1,0.1] (a plant-identification scenario)")
    p.add_argument("--input", choices=("prbs", "white", "rbs", "multisine"), default="prbs")
    p.add_argument("--length", "-n", type=int, default=1000, help="experiment length N [1000]")
    p.add_argument("--power", type=float, default=1.0, help="input power [1]")
    p.add_argument("--mc", type=int, default=200, help="Monte Carlo runs (0: none) [200]")
    p.add_argument("--alpha", type=float, default=0.95, help="confidence level [0.95]")
    p.add_argument("--seed", type=int, default=0, help="root seed [0]")
    p.add_argument("--jobs", type=int, default=1, help="processes for the Monte Carlo runs [1]")
    add_scheduler_option(p)
    p.add_argument("--out", "-o", default=None,
                   help="output folder [results/identify-SYSTEM or results/identify-DATA]")
    _identify_data_arguments(p)
    p.set_defaults(entry="idmpc.cli.identify_cmd:run")


def _register_signal(sub) -> None:
    p = sub.add_parser(
        "signal", help="write an input signal (white, prbs, rbs, multisine, a design's) to a file",
        description="Generate an identification input and write it to FILE (.csv with a "
        "header, .npy, .npz or .mat; the last two also hold Ts, the period and the peak "
        "amplitude). Prints a JSON line with its exact power and facts. KIND 'design' with "
        "--from result.json writes exactly the signal that `idmpc design` validated (same "
        "realization, length and period, checked against its recorded SHA-256); --length, "
        "--seed or --period ask for another realization of the design's spectrum instead.",
    )
    p.add_argument("kind", choices=SIGNAL_KINDS, help="signal type")
    p.add_argument("--length", "-n", type=int, default=None,
                   help="number of samples N (required, except for KIND 'design')")
    p.add_argument("--power", type=float, default=1.0, help="power (variance) of the signal [default 1]")
    p.add_argument("--band", type=float, nargs=2, metavar=("LO", "HI"), default=None,
                   help="pass band as fractions of Nyquist, 0 ≤ LO < HI ≤ 1 [default 0 1]")
    p.add_argument("--seed", type=int, default=None, help="random seed (reproducible output)")
    p.add_argument("--period", type=int, default=None, help="period of a multisine [default N]")
    p.add_argument("--Ts", type=float, default=None, help="sampling period [s] for the time column")
    p.add_argument("--channels", type=int, default=1,
                   help="inputs to excite at once: columns u1 … um that do not mask each other [1]")
    p.add_argument("--combine", default=None, choices=("independent", "shifted", "hadamard", "zippered"),
                   help="how the channels differ: white/rbs independent seeds; prbs shifted (default) or "
                   "hadamard; multisine zippered lines")
    p.add_argument("--from", dest="design_file", default=None,
                   help="for KIND 'design': a design JSON (idmpc design's result.json)")
    p.add_argument("--out", "-o", required=True, help="output file: .csv, .npy, .npz or .mat")

    add_memory_option(p)
    p.set_defaults(entry="idmpc.cli.signal_cmd:run")


def _register_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="design (and validate) over a grid of scenario fields",
                       description="Run the design pipeline at every point of a grid of scenario "
                       "fields and write sweep.csv, sweep.json, points.jsonl and figures. Keys are "
                       "dotted fields (experiment.gamma) or the short names gamma, N, alpha, dof, "
                       "family, order, lambda0. Finished points survive an interruption: rerun "
                       "with --resume.")
    p.add_argument("scenario", help="a TOML file or a built-in design scenario")
    p.add_argument("--grid", action="append", required=True, metavar="KEY=V1,V2,…")
    p.add_argument("--mc", type=int, default=0, help="Monte Carlo runs per point [0: design only]")
    p.add_argument("--jobs", type=int, default=1, help="processes inside each point [1]")
    add_scheduler_option(p)
    add_set_option(p, "experiment.N=500 (every point)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    p.add_argument("--out", "-o", default=None, help="output folder [results/sweep-<scenario>]")
    p.set_defaults(entry="idmpc.cli.sweep_cmd:run")


def _register_export(sub) -> None:
    p = sub.add_parser("export", help="export an MPC scenario's controller as dependency-free C",
                       description="Write the MPC of a built-in or TOML mpc scenario as C99 for a target: "
                       "the step translated from the compiled engine (no allocation, libm only), its "
                       "interface with the problem's data, an example loop (main.c), a timing harness "
                       "(bench.c), a Makefile, a CMakeLists.txt and a README. The example and the harness "
                       "are compiled when a C compiler exists. The same scenario gives byte-identical files.")
    p.add_argument("target", choices=("c",), help="the target language")
    p.add_argument("scenario", help="a TOML file or a built-in name (idmpc scenarios)")
    p.add_argument("--out", "-o", default=None, help="output folder [results/<scenario>-c]")
    p.add_argument("--name", default="idmpc_mpc",
                   help="the library's name: its files and C symbols start with it [idmpc_mpc]")
    p.add_argument("--force", action="store_true", help="replace an existing --out folder")
    p.add_argument("--no-build", action="store_true", help="only write the files (no compiler needed)")
    p.add_argument("--no-estimator", action="store_true",
                   help="leave out the scenario's [estimator] (the exported step then takes the full state)")
    p.add_argument("--bench", type=int, default=0, metavar="LOOPS",
                   help="time the step over this many closed loops with the built harness [0]")
    add_set_option(p, "mpc.horizon=30")
    p.set_defaults(entry="idmpc.cli.export_cmd:run")


def _register_mpc(sub) -> None:
    p = sub.add_parser("mpc", help="run a nonlinear MPC scenario (pendulum, arm, …)",
                       description="Simulate a built-in or TOML MPC scenario in closed loop with "
                       "the successive-linearization MPC (slmpc), its LTI variant (slmpc-lti) or "
                       "the CasADi + IPOPT reference (nmpc). Writes result.json, trajectory.csv, "
                       "trajectory.png, animation.gif and a self-contained report.html to --out.")
    p.add_argument("scenario", help="a TOML file or a built-in name (idmpc scenarios)")
    p.add_argument("--out", "-o", default=None, help="output folder [results/<scenario>-<method>]")
    p.add_argument("--method", choices=("slmpc", "slmpc-lti", "nmpc"), default="slmpc")
    p.add_argument("--engine", default=None, metavar="ENGINE",
                   help="QP engine of slmpc: c (compiled, in C), kernel (compiled by numba), osqp, "
                   "another registered engine of idmpc.nmpc.engines, or auto [scenario's mpc.engine]")
    p.add_argument("--steps", type=int, default=None, help="samples to simulate [task duration]")
    p.add_argument("--jobs", type=int, default=1,
                   help="processes of an mpcx scenario's Monte Carlo (-1: all cores) [1]")
    add_set_option(p, "mpc.horizon=80")
    p.add_argument("--model", default=None, metavar="MODEL_JSON",
                   help="an identified plant (idmpc identify --plant's model.json) as the controller's "
                   "model; the scenario's plant stays the simulated truth")
    p.add_argument("--replay", default=None, metavar="DATA",
                   help="replay the controller (and the scenario's estimator) along a record of the rig "
                   "(.csv/.npz/.mat, columns named by the plant's inputs and measured quantities): the "
                   "inputs it would have sent beside the recorded ones, nothing simulated")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF")
    p.set_defaults(entry="idmpc.cli.mpc_cmd:run")


def _register_design(sub) -> None:
    p = sub.add_parser(
        "design", help="design the cheapest experiment for an application and prove it",
        description="Run a scenario end to end: V_app Hessian → input design SDP → signal → "
        "Monte Carlo identification. Writes result.json, input.csv, figures and a self-contained "
        "report.html to --out. "
        "Exit codes: 0 success, 2 invalid scenario or arguments, 3 numerical failure.")
    p.add_argument("scenario", help="a TOML file or a built-in name (see: idmpc scenarios)")
    p.add_argument("--out", "-o", default=None, help="output folder [results/<scenario name>]")
    p.add_argument("--mc", type=int, default=None, help="Monte Carlo runs (0: no validation)")
    p.add_argument("--seed", type=int, default=None, help="root seed (default: the scenario's)")
    p.add_argument("--jobs", type=int, default=1, help="processes (-1: all cores) [1]")
    add_scheduler_option(p)
    add_set_option(p, "experiment.gamma=30")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted validation recorded in --out (validation.jsonl)")
    add_memory_option(p)
    p.set_defaults(entry="idmpc.cli.design_cmd:run")
    q = sub.add_parser("scenarios", help="list the built-in scenarios")
    q.set_defaults(entry="idmpc.cli.design_cmd:run_list")


def _identify_data_arguments(p) -> None:
    """``idmpc identify``'s options for measured data (instead of a built-in SYSTEM)."""
    g = p.add_argument_group("measured data (instead of SYSTEM)")
    g.add_argument("--data", default=None, nargs="+", metavar="FILE",
                   help="estimation data: .csv with a header, .npz or .mat; several files are several "
                   "experiments (each with its own initial state), identified together")
    g.add_argument("--model", default=None,
                   help="structure SPEC: oe(nb=2,nf=2,nk=1), arx(na=1:4,nb=1:4,nk=1) (ranges select "
                   "orders), armax(na,nb,nc,nk), bj(nb,nc,nd,nf,nk), fir(nb,nk), dcmotor, or a "
                   "scenario file whose [model] table gives the structure and starting θ; several "
                   "inputs/outputs: ss, ss(n=4), ss(n=2:6) (subspace + prediction error), n4sid(n=4), "
                   "arx(na=2,nb=2,nk=1), fir(nb,nk), quadtank(point=non-minimum-phase)")
    g.add_argument("--u", default=None, help="input column(s): a name or u1,u2 [u, else u1, u2, …]")
    g.add_argument("--y", default=None, help="output column(s): a name or y1,y2 [y, else y1, y2, …]")
    g.add_argument("--Ts", type=float, default=None, help="sampling period [s] (default: from the file)")
    g.add_argument("--validation", default=None, help="validation data file (same columns)")
    g.add_argument("--detrend", choices=("none", "constant", "linear"), default="constant",
                   help="remove each record's mean or line first [constant]")
    g.add_argument("--criterion", choices=("fit", "aic", "bic", "fpe"), default=None,
                   help="how an order grid picks its model [fit with --validation, else bic]")
    g.add_argument("--horizon", type=int, default=5, help="k of the k-step-ahead fit [5]")
    g.add_argument("--lags", type=int, default=25, help="largest lag of the residual tests [25]")
    g.add_argument("--level", type=float, default=0.99, help="confidence of bands and tests [0.99]")
    g.add_argument("--x0", choices=("estimate", "zero"), default="estimate",
                   help="several channels: estimate the initial state, or zero for data that start at "
                   "rest (a plant: at --x-op) [estimate]")
    h = p.add_argument_group("a nonlinear plant of your own (instead of --model)")
    h.add_argument("--plant", default=None, metavar="FILE[:NAME]",
                   help="a Python file defining the Plant (NAME: the Plant or a function returning it "
                   "[plant])")
    h.add_argument("--free", default=None, help="the parameters to identify: name,name,…")
    h.add_argument("--measured", default=None,
                   help="the states --y holds: name,… [--y's names when they are states, else the "
                   "plant's output map]")
    h.add_argument("--u-op", dest="u_op", default=None, help="operating input v1,… (u is applied as is; "
                   "the excitation is u − u_op) [zeros]")
    h.add_argument("--x-op", dest="x_op", default=None, help="operating state, where the initial-state "
                   "fit starts [zeros]")
    h.add_argument("--window", type=int, default=20,
                   help="samples of the validation record's initial-state fit (errors exclude them) [20]")
    h.add_argument("--starts", type=int, default=8, help="random starts besides the plant's θ [8]")
    h.add_argument("--linear", default=None, metavar="SPEC[;SPEC…]",
                   help="the linear baselines compared on the validation record, or none [ss(n=2:6);"
                   "arx(na=1:4,nb=1:4,nk=1);oe(nb=1:3,nf=1:3,nk=1)]")
    h.add_argument("--delay", default=None, metavar="D[,D…]|auto[:MAX]|auto-each[:MAX]",
                   help="input delays in samples, one for all inputs or one per input; auto: one for all "
                   "estimated by the best fit among 0 … MAX [10]; auto-each: one per input [none]")
    h.add_argument("--shooting", type=int, default=None, metavar="SAMPLES",
                   help="samples per multiple-shooting segment, each start's way to its minimum (0: plain "
                   "output error over the whole record) [N/20, at least 10]")
