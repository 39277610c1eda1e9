"""A catalogue of bad inputs: every one a clear error, every failure an honest exit code.

Through the CLI (a real subprocess each: exit code, at most three lines on stderr naming
the field, never a Python traceback) and through the API (an IdmpcError subclass whose
message names the field). Classes: unknown or inapplicable fields, wrong types, NaN/inf,
ranges, sizes, cross-field consistency, options, files, output paths, resources,
numerical failures (exit 3), interrupts (exit 130) and concurrent runs.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import idmpc
from idmpc.errors import IdmpcError, InputError, NumericalError
from idmpc.nmpc.ctarget.build import c_compiler

ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "IDMPC_DEBUG": ""}
HANG = 3600      # a subprocess's timeout only guards against a hang: no test depends on speed
D = "fir-mpc-unconstrained"          # a quick design scenario
M = "pendulum-balance"               # an MPC scenario

# (id, argv, exit code, text the message must contain)
CLI_CASES = [
    # -- scenario fields: unknown, typo, inapplicable, types
    ("unknown-key", ["design", D, "--set", "experiment.gama=30"], 2, "did you mean 'gamma'"),
    ("unknown-section", ["design", D, "--set", "desing.order=3"], 2, "desing"),
    ("fir-with-a", ["design", D, "--set", "model.a=[0.5]"], 2, "model.a"),
    ("fir-with-f", ["design", D, "--set", "model.f=[0.5]"], 2, "model.f"),
    ("fir-with-Ts", ["design", D, "--set", "model.Ts=0.1"], 2, "model.Ts"),
    ("arx-no-a", ["design", D, "--set", "model.structure=arx", "--set", "design.family=moving_average"],
     2, "model.a"),
    ("oe-no-f", ["design", D, "--set", "model.structure=oe", "--set", "design.family=moving_average"],
     2, "model.f"),
    ("pc-for-arx", ["design", D, "--set", "model.structure=arx", "--set", "model.a=[-0.5]"], 2,
     "design.family"),
    ("bad-structure", ["design", D, "--set", "model.structure=ar"], 2, "model.structure"),
    ("gamma-nan", ["design", D, "--set", "experiment.gamma=nan"], 2, "experiment.gamma"),
    ("gamma-inf", ["design", D, "--set", "experiment.gamma=inf"], 2, "experiment.gamma"),
    ("gamma-string", ["design", D, "--set", "experiment.gamma=high"], 2, "experiment.gamma"),
    ("gamma-negative", ["design", D, "--set", "experiment.gamma=-3"], 2, "experiment.gamma"),
    ("alpha-one", ["design", D, "--set", "experiment.alpha=1.0"], 2, "experiment.alpha"),
    ("alpha-nan", ["design", D, "--set", "experiment.alpha=nan"], 2, "experiment.alpha"),
    ("N-float", ["design", D, "--set", "experiment.N=300.5"], 2, "experiment.N"),
    ("N-bool", ["design", D, "--set", "experiment.N=true"], 2, "experiment.N"),
    ("N-one", ["design", D, "--set", "experiment.N=1"], 2, "experiment.N"),
    ("N-below-params", ["design", D, "--set", "experiment.N=2"], 2, "experiment.N"),
    ("lambda0-zero", ["design", D, "--set", "model.lambda0=0"], 2, "model.lambda0"),
    ("lambda0-nan", ["design", D, "--set", "model.lambda0=nan"], 2, "model.lambda0"),
    ("b-nan", ["design", D, "--set", "model.b=[1.0, nan]"], 2, "model.b[1]"),
    ("b-string", ["design", D, "--set", "model.b=['x']"], 2, "model.b[0]"),
    ("b-scalar", ["design", D, "--set", "model.b=1.0"], 2, "model.b"),
    ("nk-negative", ["design", D, "--set", "model.nk=-1"], 2, "model.nk"),
    ("dof-bad", ["design", D, "--set", "experiment.dof=half"], 2, "experiment.dof"),
    ("loop-bad", ["design", D, "--set", "experiment.loop=semi"], 2, "experiment.loop"),
    ("open-loop-controller", ["design", D, "--set", "experiment.controller_num=[0.5]"], 2,
     "experiment.controller_num"),
    ("controller-den-zero", ["design", D, "--set", "experiment.loop=closed", "--set",
                             "experiment.controller_den=[0.0, 1.0]"], 2, "experiment.controller_den"),
    ("order-600", ["design", D, "--set", "design.order=600"], 2, "design.order"),
    ("order-zero", ["design", D, "--set", "design.order=0"], 2, "design.order"),
    ("family-bad", ["design", D, "--set", "design.family=pink"], 2, "design.family"),
    ("period-pc", ["design", D, "--set", "design.period=100"], 2, "design.period"),
    ("band-pc", ["design", D, "--set", "design.band=[0.0, 0.5]"], 2, "design.band"),
    ("band-reversed", ["design", D, "--set", "design.family=multisine", "--set", "design.band=[0.5, 0.2]"],
     2, "design.band"),
    ("band-above-1", ["design", D, "--set", "design.family=multisine", "--set", "design.band=[0.0, 1.5]"],
     2, "design.band"),
    ("period-zero", ["design", D, "--set", "design.family=multisine", "--set", "design.period=0"], 2,
     "design.period"),
    ("objective-bad", ["design", D, "--set", "design.objective=cheap"], 2, "design.objective"),
    ("budget-negative", ["design", D, "--set", "design.power_budget=-1"], 2, "design.power_budget"),
    ("realization-bad", ["design", D, "--set", "design.realization=magic"], 2, "design.realization"),
    ("appset-bad", ["design", D, "--set", "design.application_set=cloud"], 2, "design.application_set"),
    ("boundary-dirs-zero", ["design", D, "--set", "design.boundary_directions=0"], 2,
     "design.boundary_directions"),
    ("constraint-kind", ["design", D, "--set", "design.constraints=[{kind='power2'}]"], 2,
     "design.constraints[0].kind"),
    ("constraint-freq-above-pi", ["design", D, "--set",
                                  "design.constraints=[{kind='variance', bound=1.0, frequencies=[0.1, 4.0]}]"],
     2, "design.constraints[0].frequencies[1]"),
    ("constraint-freq-negative", ["design", D, "--set",
                                  "design.constraints=[{kind='spectrum', upper=1.0, frequencies=[-0.1]}]"],
     2, "design.constraints[0].frequencies[0]"),
    ("constraint-freq-dup", ["design", D, "--set",
                             "design.constraints=[{kind='variance', bound=1.0, frequencies=[0.1, 0.1]}]"],
     2, "more than once"),
    ("constraint-power-none", ["design", D, "--set", "design.constraints=[{kind='power'}]"], 2,
     "design.constraints[0]"),
    ("constraint-lower-gt-upper", ["design", D, "--set",
                                   "design.constraints=[{kind='power', lower=2.0, upper=1.0}]"], 2,
     "design.constraints[0].lower"),
    ("constraint-inapplicable", ["design", D, "--set",
                                 "design.constraints=[{kind='amplitude', amplitude=1.0, epsilon=0.1}]"], 2,
     "design.constraints[0].epsilon"),
    ("constraint-signal", ["design", D, "--set", "design.constraints=[{kind='power', signal='noise', upper=1.0}]"],
     2, "design.constraints[0].signal"),
    ("amplitude-negative", ["design", D, "--set", "design.constraints=[{kind='amplitude', amplitude=-1.0}]"],
     2, "design.constraints[0].amplitude"),
    ("hessian-level", ["design", D, "--set", "hessian.level=2"], 2, "hessian.level"),
    ("hessian-method", ["design", D, "--set", "hessian.method=forward"], 2, "hessian.method"),
    ("hessian-points-central", ["design", D, "--set", "hessian.points=10"], 2, "hessian.points"),
    ("validation-runs-one", ["design", D, "--set", "validation.runs=1"], 2, "validation.runs"),
    ("horizon-zero", ["design", D, "--set", "application.horizon=0"], 2, "application.horizon"),
    ("input-weight-negative", ["design", D, "--set", "application.input_weight=-0.1"], 2,
     "application.input_weight"),
    ("rate-weight-nan", ["design", D, "--set", "application.rate_weight=nan"], 2, "application.rate_weight"),
    ("u-bounds-reversed", ["design", D, "--set", "application.u_bounds=[1.0, -1.0]"], 2,
     "application.u_bounds"),
    ("u-bounds-length", ["design", D, "--set", "application.u_bounds=[1.0]"], 2, "application.u_bounds"),
    ("du-bounds-no-zero", ["design", D, "--set", "application.du_bounds=[0.1, 0.5]"], 2,
     "application.du_bounds"),
    ("gain-for-mpc", ["design", D, "--set", "application.gain=2.0"], 2, "application.gain"),
    ("controller-bad", ["design", D, "--set", "application.controller=pid"], 2, "application.controller"),
    ("semantics-bad", ["design", D, "--set", "application.semantics=both"], 2, "application.semantics"),
    ("metric-bad", ["design", D, "--set", "application.metric=max"], 2, "application.metric"),
    ("engine-bad", ["design", D, "--set", "application.engine=gpu"], 2, "application.engine"),
    ("reference-kind", ["design", D, "--set", "application.reference.kind=ramp"], 2,
     "application.reference.kind"),
    ("reference-values-zero", ["design", D, "--set", "application.reference=[0, 0, 0]"], 2,
     "application.reference.values"),
    ("reference-values-short", ["design", D, "--set", "application.reference=[1.0]"], 2,
     "application.reference.values"),
    ("reference-values-period", ["design", D, "--set",
                                 "application.reference={kind='values', values=[1, -1], period=4}"], 2,
     "application.reference.period"),
    ("reference-values-missing", ["design", D, "--set", "application.reference={kind='values'}"], 2,
     "application.reference.values"),
    ("reference-period-long", ["design", D, "--set", "application.reference.period=500"], 2,
     "application.reference.period"),
    ("reference-amplitude-zero", ["design", D, "--set", "application.reference.amplitude=0.0"], 2,
     "application.reference.amplitude"),
    ("hessian-ragged", ["design", D, "--set", "application.controller=hessian", "--set",
                        "application.hessian=[[1.0, 0.0], [0.0]]"], 2, "application.hessian"),
    ("hessian-wrong-size", ["design", D, "--set", "application.controller=hessian", "--set",
                            "application.hessian=[[1.0]]"], 2, "application.hessian"),
    ("hessian-asymmetric", ["design", D, "--set", "application.controller=hessian", "--set",
                            "application.hessian=[[1.0, 1.0], [0.0, 1.0]]"], 2, "symmetric"),
    ("hessian-indefinite", ["design", D, "--set", "application.controller=hessian", "--set",
                            "application.hessian=[[1.0, 0.0], [0.0, -1.0]]"], 2, "semidefinite"),
    ("hessian-zero", ["design", D, "--set", "application.controller=hessian", "--set",
                      "application.hessian=[[0.0, 0.0], [0.0, 0.0]]"], 2, "application.hessian"),
    ("hessian-nan", ["design", D, "--set", "application.controller=hessian", "--set",
                     "application.hessian=[[nan, 0.0], [0.0, 1.0]]"], 2, "application.hessian[0][0]"),
    ("hessian-boundary", ["design", D, "--set", "application.controller=hessian", "--set",
                          "application.hessian=[[1.0, 0.0], [0.0, 1.0]]", "--set",
                          "design.application_set=boundary"], 2, "design.application_set"),
    ("name-escape", ["design", D, "--set", "name=../../x"], 2, "name"),
    ("name-slash", ["design", D, "--set", "name=a/b"], 2, "name"),
    ("seed-negative-field", ["design", D, "--set", "seed=-1"], 2, "seed"),
    ("dcmotor-free-typo", ["design", "dcmotor-mpc", "--set", "model.free=['kS', 'fs']"], 2,
     "model.free[1]"),
    ("dcmotor-free-dup", ["design", "dcmotor-mpc", "--set", "model.free=['kS', 'kS']"], 2, "model.free"),
    ("dcmotor-Ts-zero", ["design", "dcmotor-mpc", "--set", "model.Ts=0.0"], 2, "model.Ts"),
    ("override-into-value", ["design", D, "--set", "experiment.N.x=3"], 2, "experiment.N.x"),
    # -- options
    ("set-no-equals", ["design", D, "--set", "gamma"], 2, "--set"),
    ("set-twice", ["design", D, "--set", "experiment.gamma=3", "--set", "experiment.gamma=4"], 2, "twice"),
    ("set-empty-key", ["design", D, "--set", "=3"], 2, "--set"),
    ("mc-negative", ["design", D, "--mc", "-1"], 2, "--mc"),
    ("mc-text", ["design", D, "--mc", "many"], 2, "--mc"),
    ("jobs-zero", ["design", D, "--jobs", "0"], 2, "--jobs"),
    ("jobs-minus-two", ["design", D, "--jobs", "-2"], 2, "--jobs"),
    ("seed-negative", ["design", D, "--seed", "-7", "--mc", "0"], 2, "seed"),
    ("max-memory-zero", ["design", D, "--max-memory", "0"], 2, "--max-memory"),
    ("unknown-option", ["design", D, "--fast"], 2, "unrecognized"),
    ("unknown-command", ["desing", D], 2, "invalid choice"),
    ("missing-scenario", ["design"], 2, "scenario"),
    ("unknown-builtin", ["design", "fir-mpc-unconstraind"], 2, "did you mean"),
    ("mpc-scenario-to-design", ["design", M], 2, "idmpc mpc"),
    ("design-scenario-to-mpc", ["mpc", D], 2, "idmpc design"),
    # -- resources
    ("N-1e9", ["design", D, "--set", "experiment.N=1000000000"], 2, "experiment.N"),
    ("N-1e8", ["design", D, "--set", "experiment.N=100000000", "--max-memory", "16"], 2, "experiment.N"),
    ("order-200-memory", ["design", D, "--set", "design.order=200", "--max-memory", "8"], 2, "design.order"),
    ("max-memory-tiny", ["design", D, "--max-memory", "0.000001", "--mc", "0"], 2, "--max-memory"),
    ("signal-huge", ["signal", "white", "--length", "10000000000", "--out", "{tmp}/u.csv"], 2, "--length"),
    # -- MPC scenario fields
    ("du-bounds-negative", ["mpc", M, "--steps", "5", "--set", "mpc.du_bounds=[-1.0]"], 2, "mpc.du_bounds"),
    ("du-bounds-length", ["mpc", M, "--steps", "5", "--set", "mpc.du_bounds=[1.0, 2.0]"], 2,
     "mpc.du_bounds"),
    ("rate-weight-length", ["mpc", M, "--steps", "5", "--set", "mpc.rate_weight=[1.0, 2.0]"], 2,
     "mpc.rate_weight"),
    ("state-weight-negative", ["mpc", M, "--steps", "5", "--set", "mpc.state_weight=[-1.0, 1.0, 0.0, 0.0]"],
     2, "mpc.state_weight"),
    ("state-weight-length", ["mpc", M, "--steps", "5", "--set", "mpc.state_weight=[1.0]"], 2,
     "mpc.state_weight"),
    ("input-weight-negative-mpc", ["mpc", M, "--steps", "5", "--set", "mpc.input_weight=[-0.1]"], 2,
     "mpc.input_weight"),
    ("wrap-out-of-range", ["mpc", M, "--steps", "5", "--set", "mpc.wrap=[7]"], 2, "mpc.wrap"),
    ("wrap-negative", ["mpc", M, "--steps", "5", "--set", "mpc.wrap=[-1]"], 2, "mpc.wrap"),
    ("substeps-zero", ["mpc", M, "--steps", "5", "--set", "mpc.substeps=0"], 2, "mpc.substeps"),
    ("sim-substeps-zero", ["mpc", M, "--steps", "5", "--set", "simulation.substeps=0"], 2,
     "simulation.substeps"),
    ("Ts-longer-than-run", ["mpc", M, "--set", "mpc.Ts=10.0"], 2, "task.duration"),
    ("Ts-zero", ["mpc", M, "--steps", "5", "--set", "mpc.Ts=0.0"], 2, "mpc.Ts"),
    ("horizon-zero-mpc", ["mpc", M, "--steps", "5", "--set", "mpc.horizon=0"], 2, "mpc.horizon"),
    ("iterations-zero", ["mpc", M, "--steps", "5", "--set", "mpc.iterations=0"], 2, "mpc.iterations"),
    ("eps-negative", ["mpc", M, "--steps", "5", "--set", "mpc.eps=-1e-5"], 2, "mpc.eps"),
    ("terminal-bad", ["mpc", M, "--steps", "5", "--set", "mpc.terminal=lqr"], 2, "mpc.terminal"),
    ("x-lower-length", ["mpc", M, "--steps", "5", "--set", "mpc.x_lower=[0.0]"], 2, "mpc.x_lower"),
    ("x-bounds-crossed", ["mpc", M, "--steps", "5", "--set", "mpc.x_lower=[0.0, 0.0, 0.0, 0.0]", "--set",
                          "mpc.x_upper=[-1.0, 1.0, 1.0, 1.0]"], 2, "mpc.x_lower"),
    ("bound-weight-zero", ["mpc", M, "--steps", "5", "--set", "mpc.state_bound_weight=0.0"], 2,
     "mpc.state_bound_weight"),
    ("Q-ragged", ["mpc", M, "--steps", "5", "--set", "mpc.Q=[[1,2],[3]]"], 2, "mpc.Q"),
    ("P-size", ["mpc", M, "--steps", "5", "--set", "mpc.P=[[1,0],[0,1]]"], 2, "mpc.P"),
    ("C-without-sides", ["mpc", M, "--steps", "5", "--set", "mpc.C=[[0,1,0,0]]"], 2, "mpc.C"),
    ("C-columns", ["mpc", M, "--steps", "5", "--set", "mpc.C=[[0,1]]", "--set", "mpc.c_upper=[1]"], 2,
     "mpc.C"),
    ("terminal-lower-length", ["mpc", M, "--steps", "5", "--set", "mpc.terminal_lower=[0,0]"], 2,
     "mpc.terminal_lower"),
    ("output-bounds-no-outputs", ["mpc", M, "--steps", "5", "--set", "mpc.output_lower=[0]"], 2,
     "mpc.output_lower"),
    ("output-bounds-length", ["mpc", "arm-reach", "--steps", "5", "--set", "mpc.output_upper=[1,1,1]"], 2,
     "mpc.output_upper"),
    ("S-shape", ["mpc", M, "--steps", "5", "--set", "mpc.S=[[0.1,0.0]]"], 2, "mpc.S"),
    ("estimator-kind", ["mpc", M, "--steps", "5", "--set", "estimator.kind=kalman"], 2, "estimator.kind"),
    ("estimator-no-measured", ["mpc", M, "--steps", "5", "--set", "estimator.kind=ekf"], 2,
     "estimator.measured"),
    ("estimator-bad-state", ["mpc", M, "--steps", "5", "--set", "estimator.kind=ekf", "--set",
                             "estimator.measured=['theta']", "--set", "simulation.measurement_noise=[1e-3]"], 2,
     "estimator.measured"),
    ("measurement-noise-without-estimator", ["mpc", M, "--steps", "5", "--set",
                                             "simulation.measurement_noise=[1e-3]"], 2,
     "simulation.measurement_noise"),
    ("measurement-noise-length", ["mpc", M, "--steps", "5", "--set", "estimator.kind=ekf", "--set",
                                  "estimator.measured=['theta_p']", "--set", "simulation.measurement_noise=[1e-3,1]"],
     2, "simulation.measurement_noise"),
    ("penalty-bad", ["mpc", M, "--steps", "5", "--set", "mpc.state_bound_penalty=l1"], 2,
     "mpc.state_bound_penalty"),
    ("discretization-bad", ["mpc", M, "--steps", "5", "--set", "mpc.discretization=euler"], 2,
     "mpc.discretization"),
    ("mpc-engine-bad", ["mpc", M, "--steps", "5", "--set", "mpc.engine=gpu"], 2, "mpc.engine"),
    ("x0-length", ["mpc", M, "--steps", "5", "--set", "task.x0=[0.0]"], 2, "task.x0"),
    ("x0-nan", ["mpc", M, "--steps", "5", "--set", "task.x0=[nan, 0.0, 0.0, 0.0]"], 2, "task.x0[0]"),
    ("target-length", ["mpc", M, "--steps", "5", "--set", "task.target=[0.0, 0.0]"], 2, "task.target"),
    ("duration-negative", ["mpc", M, "--set", "task.duration=-1.0"], 2, "task.duration"),
    ("hold-zero", ["mpc", M, "--set", "task.hold=0.0"], 2, "task.hold"),
    ("tolerance-negative", ["mpc", M, "--set", "task.tolerance=[-1.0, 1.0, 1.0, 1.0]"], 2, "task.tolerance[0]"),
    ("radius-without-circle", ["mpc", M, "--set", "task.radius=0.3"], 2, "task.radius"),
    ("noise-negative", ["mpc", M, "--steps", "5", "--set", "simulation.noise=-0.1"], 2, "simulation.noise"),
    ("sim-seed-negative", ["mpc", M, "--steps", "5", "--set", "simulation.seed=-1"], 2, "simulation.seed"),
    ("mismatch-unknown", ["mpc", M, "--steps", "5", "--set", "simulation.mismatch={JJ=1.0}"], 2,
     "simulation.mismatch"),
    ("mismatch-nan", ["mpc", M, "--steps", "5", "--set", "simulation.mismatch={J=nan}"], 2,
     "simulation.mismatch.J"),
    ("plant-param-unknown", ["mpc", M, "--steps", "5", "--set", "plant.parameters={mass=1.0}"], 2,
     "plant.parameters"),
    ("plant-unknown", ["mpc", M, "--steps", "5", "--set", "plant.name=rocket"], 2, "plant.name"),
    ("divergence-bound-zero", ["mpc", M, "--steps", "5", "--set", "simulation.divergence_bound=0.0"], 2,
     "simulation.divergence_bound"),
    ("mpc-name-escape", ["mpc", M, "--steps", "5", "--set", "name=../up"], 2, "name"),
    ("engine-with-nmpc", ["mpc", M, "--method", "nmpc", "--engine", "kernel"], 2, "--engine"),
    ("steps-zero", ["mpc", M, "--steps", "0"], 2, "--steps"),
    ("method-bad", ["mpc", M, "--method", "mpc"], 2, "invalid choice"),
    # -- signals
    ("signal-period-prbs", ["signal", "prbs", "--length", "100", "--period", "10", "--out", "{tmp}/u.csv"], 2,
     "--period"),
    ("signal-period-long", ["signal", "multisine", "--length", "100", "--period", "200", "--out",
                            "{tmp}/u.csv"], 2, "--period"),
    ("signal-period-zero", ["signal", "multisine", "--length", "100", "--period", "0", "--out", "{tmp}/u.csv"],
     2, "--period"),
    ("signal-band-white", ["signal", "white", "--length", "100", "--band", "0", "0.5", "--out", "{tmp}/u.csv"],
     2, "--band"),
    ("signal-band-reversed", ["signal", "rbs", "--length", "100", "--band", "0.5", "0.1", "--out",
                              "{tmp}/u.csv"], 2, "--band"),
    ("signal-band-above", ["signal", "multisine", "--length", "100", "--band", "0", "2", "--out",
                           "{tmp}/u.csv"], 2, "--band"),
    ("signal-power-zero", ["signal", "white", "--length", "100", "--power", "0", "--out", "{tmp}/u.csv"], 2,
     "--power"),
    ("signal-power-inf", ["signal", "white", "--length", "100", "--power", "inf", "--out", "{tmp}/u.csv"], 2,
     "--power"),
    ("signal-power-nan", ["signal", "white", "--length", "100", "--power", "nan", "--out", "{tmp}/u.csv"], 2,
     "--power"),
    ("signal-length-zero", ["signal", "white", "--length", "0", "--out", "{tmp}/u.csv"], 2, "--length"),
    ("signal-seed-negative", ["signal", "white", "--length", "10", "--seed", "-1", "--out", "{tmp}/u.csv"], 2,
     "--seed"),
    ("signal-Ts-negative", ["signal", "white", "--length", "10", "--Ts", "-1", "--out", "{tmp}/u.csv"], 2,
     "--Ts"),
    ("signal-suffix", ["signal", "white", "--length", "10", "--out", "{tmp}/u.txt"], 2, "--out"),
    ("signal-out-folder", ["signal", "white", "--length", "10", "--out", "{tmp}"], 2, "--out"),
    ("signal-out-under-file", ["signal", "white", "--length", "10", "--out", "{tmp}/afile/u.csv"], 2, "--out"),
    ("signal-design-no-from", ["signal", "design", "--length", "10", "--out", "{tmp}/u.csv"], 2, "--from"),
    ("signal-design-missing", ["signal", "design", "--length", "10", "--from", "{tmp}/none.json", "--out",
                               "{tmp}/u.csv"], 2, "--from"),
    ("signal-design-garbage", ["signal", "design", "--length", "10", "--from", "{tmp}/afile", "--out",
                               "{tmp}/u.csv"], 2, "--from"),
    ("signal-from-for-white", ["signal", "white", "--length", "10", "--from", "{tmp}/afile", "--out",
                               "{tmp}/u.csv"], 2, "--from"),
    # -- identify, sweep, bench, cache
    ("identify-unknown", ["identify", "fir9"], 2, "system"),
    ("identify-mc-one", ["identify", "fir2", "--mc", "1"], 2, "--mc"),
    ("identify-alpha", ["identify", "fir2", "--alpha", "1.5"], 2, "--alpha"),
    ("identify-length", ["identify", "arx", "--length", "3"], 2, "--length"),
    ("identify-power", ["identify", "fir2", "--power", "-1"], 2, "--power"),
    ("identify-jobs", ["identify", "fir2", "--jobs", "-5"], 2, "--jobs"),
    ("sweep-grid-twice", ["sweep", D, "--grid", "gamma=10,30", "--grid", "gamma=100"], 2, "twice"),
    ("sweep-grid-dup-values", ["sweep", D, "--grid", "gamma=10,10"], 2, "repeated"),
    ("sweep-grid-no-values", ["sweep", D, "--grid", "gamma="], 2, "no values"),
    ("sweep-grid-no-equals", ["sweep", D, "--grid", "gamma"], 2, "--grid"),
    ("sweep-grid-bad-point", ["sweep", D, "--grid", "gamma=10,-3"], 2, "experiment.gamma"),
    ("sweep-grid-unknown", ["sweep", D, "--grid", "experiment.gama=10"], 2, "gama"),
    ("sweep-grid-and-set", ["sweep", D, "--grid", "gamma=10,30", "--set", "experiment.gamma=3"], 2, "--grid"),
    ("sweep-mc-one", ["sweep", D, "--grid", "gamma=10", "--mc", "1"], 2, "--mc"),
    ("bench-repeats", ["bench", "mpc", "--repeats", "0"], 2, "--repeats"),
    ("bench-runs", ["bench", "scaling", "--runs", "0"], 2, "--runs"),
    ("bench-unknown", ["bench", "gpu"], 2, "invalid choice"),
    ("cache-older-no-clear", ["cache", "--older-than", "3"], 2, "--clear"),
    ("cache-older-negative", ["cache", "--clear", "--older-than", "-1"], 2, "--older-than"),
    ("cache-show-unknown", ["cache", "--show", "rocket"], 2, "--show rocket"),
    ("cache-show-and-clear", ["cache", "--show", "cart_pole", "--clear"], 2, "--show"),
    # -- files and output paths
    ("scenario-missing-file", ["design", "{tmp}/none.toml"], 2, "none.toml"),
    ("scenario-bad-toml", ["design", "{tmp}/bad.toml"], 2, "invalid TOML"),
    ("scenario-folder", ["design", "{tmp}/folder.toml"], 2, "folder.toml"),
    ("out-is-file", ["design", D, "--out", "{tmp}/afile", "--mc", "0"], 2, "--out"),
    ("out-under-file", ["design", D, "--out", "{tmp}/afile/x", "--mc", "0"], 2, "--out"),
    ("out-proc", ["design", D, "--out", "/proc/idmpc-x", "--mc", "0"], 2, "--out"),
    ("out-sysfs", ["design", D, "--out", "/sys/idmpc-x", "--mc", "0"], 2, "--out"),
    ("mpc-out-is-file", ["mpc", M, "--steps", "2", "--out", "{tmp}/afile"], 2, "--out"),
    ("resume-other-scenario", ["design", D, "--mc", "50", "--resume", "--out", "{tmp}/resume-other"], 2,
     "refusing to resume"),
    # -- numerical failures: exit 3
    ("unstable-experiment-loop", ["design", "fir-p-closedloop", "--mc", "0", "--set", "experiment.loop=closed",
                                  "--set", "experiment.controller_num=[5.0]"], 3, "unstable"),
    ("mpc-diverges", ["mpc", M, "--steps", "30", "--engine", "osqp", "--no-animation", "--set",
                      "simulation.mismatch={J=1e-300}", "--out", "{tmp}/diverge"], 3, "diverged"),
    ("infeasible-design", ["design", D, "--mc", "0", "--set",
                           "design.constraints=[{kind='power', upper=1e-6}]"], 3, "infeasible"),
]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("catalogue")
    (tmp / "afile").write_text("not a folder, not JSON\n")
    (tmp / "bad.toml").write_text("name = 'x'\n[model\nb = [1.0]\n")
    (tmp / "folder.toml").mkdir()
    # a finished validation log of another scenario, for --resume
    other = tmp / "resume-other"
    other.mkdir()
    (other / "validation.jsonl").write_text('{"hash": "0000000000000000", "scenario": "other"}\n')
    return tmp


def _idmpc(args, cwd, timeout=HANG, **kw):
    return subprocess.run([sys.executable, "-m", "idmpc.cli", *args], capture_output=True, text=True,
                          env=ENV, cwd=cwd, timeout=timeout, **kw)


class _Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def _in_process(argv, cwd) -> _Result:
    """``idmpc ARGS`` through the CLI's own entry point in this process (its exit code and
    streams), with argparse's SystemExit taken as the exit code it carries."""
    import contextlib
    import io

    from idmpc.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(argv))
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 2
    finally:
        os.chdir(old)
    return _Result(code, out.getvalue(), err.getvalue())


def _argv(case, workdir):
    return [a.replace("{tmp}", str(workdir)) for a in case[1]]


@pytest.fixture(scope="module")
def cli_results(workdir):
    """Every CLI case once, through the CLI's entry point in this process (the imports are
    paid once); a sample of them also runs as real processes (test_cli_subprocess_sample)."""
    results = {}
    for case in CLI_CASES:
        cwd = workdir / "cwd" / case[0]
        cwd.mkdir(parents=True, exist_ok=True)
        results[case[0]] = _in_process(_argv(case, workdir), cwd)
    return results


#: One case of each class, run as a real `python -m idmpc.cli` process each.
SUBPROCESS_SAMPLE = ["unknown-key", "fir-with-a", "gamma-nan", "hessian-ragged", "name-escape", "set-twice",
                     "unknown-option", "N-1e9", "du-bounds-negative", "engine-with-nmpc", "signal-period-prbs",
                     "sweep-grid-twice", "out-is-file", "out-proc", "unstable-experiment-loop", "mpc-diverges"]


def _check(case, r):
    _, _, code, text = case
    err = r.stderr.strip()
    assert "Traceback" not in r.stderr + r.stdout, err
    assert r.returncode == code, f"exit {r.returncode} (expected {code}): {err}"
    # the message: from its first line ("idmpc COMMAND: …") on; progress lines come before it
    lines = [ln for ln in err.splitlines() if ln.strip()]
    start = next((i for i, ln in enumerate(lines) if ln.startswith("idmpc")), None)
    assert start is not None, err
    assert 1 <= len(lines) - start <= 3, err
    assert text in err, err


@pytest.mark.parametrize("name", SUBPROCESS_SAMPLE)
def test_cli_subprocess_sample(name, workdir, tmp_path):
    case = next(c for c in CLI_CASES if c[0] == name)
    argv = [a.replace(str(workdir / "diverge"), str(tmp_path / "diverge")) for a in _argv(case, workdir)]
    _check(case, _idmpc(argv, tmp_path))


def test_catalogue_is_large():
    assert len(CLI_CASES) + len(API_CASES) >= 120
    assert len({c[0] for c in CLI_CASES}) == len(CLI_CASES)


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input(case, cli_results):
    _check(case, cli_results[case[0]])


# (id, callable, error class, text)
def _mpc_settings(**kw):
    from idmpc.nmpc import NMPCSettings

    base = {"Ts": 0.02, "horizon": 10, "state_weight": [1, 1, 0, 0], "input_weight": [0.1],
            "target": [np.pi, 0, 0, 0]}
    return NMPCSettings(**{**base, **kw})


def _controller(**kw):
    from idmpc.nmpc import SLMPC
    from idmpc.plants import get_plant

    return SLMPC(get_plant("reaction_wheel_pendulum"), _mpc_settings(**kw))


def _plant(dynamics, **kw):
    from idmpc.plants import Plant

    return Plant("user", ("p", "v"), ("f",), dynamics, **kw)


def _spec(cls, **kw):
    from idmpc.scenario import schema

    return getattr(schema, cls)(**kw)


API_CASES = [
    ("api-gamma-nan", lambda: _spec("ExperimentSpec", gamma=float("nan")), InputError, "experiment.gamma"),
    ("api-N-below", lambda: _spec("ExperimentSpec", N=1), InputError, "experiment.N"),
    ("api-fir-a", lambda: _spec("ModelSpec", structure="fir", b=(1.0,), a=(0.5,)), InputError, "model.a"),
    ("api-order-float", lambda: _spec("DesignSpec", order=2.5), InputError, "design.order"),
    ("api-band", lambda: _spec("DesignSpec", family="multisine", band=(0.0, 3.0)), InputError, "design.band"),
    ("api-freq", lambda: _spec("DesignSpec", constraints=({"kind": "variance", "bound": 1.0,
                                                           "frequencies": (5.0,)},)), InputError,
     "design.constraints[0].frequencies[0]"),
    ("api-hessian-ragged", lambda: _spec("ApplicationSpec", controller="hessian", hessian=((1.0, 2.0), (1.0,))),
     InputError, "ragged"),
    ("api-negative-state-weight", lambda: _mpc_settings(state_weight=[-1, 1, 0, 0]), InputError,
     "state_weight"),
    ("api-du-bounds-negative", lambda: _mpc_settings(du_bounds=[-1.0]), InputError, "du_bounds"),
    ("api-du-bounds-length", lambda: _controller(du_bounds=[1.0, 1.0]), InputError, "du_bounds"),
    ("api-rate-weight-length", lambda: _controller(rate_weight=[1.0, 1.0]), InputError, "rate_weight"),
    ("api-x-bounds-length", lambda: _controller(x_bounds=([-1.0], [1.0])), InputError, "x_bounds"),
    ("api-wrap", lambda: _controller(wrap=(9,)), InputError, "wrap"),
    ("api-substeps", lambda: _mpc_settings(substeps=0), InputError, "substeps"),
    ("api-terminal-not-psd", lambda: _mpc_settings(terminal=-np.eye(4)), InputError, "terminal"),
    ("api-terminal-size", lambda: _controller(terminal=np.eye(2)), InputError, "terminal"),
    ("api-Q-and-state-weight", lambda: _mpc_settings(Q=np.eye(4)), InputError, "Q"),
    ("api-horizon-float", lambda: _mpc_settings(horizon=2.5), InputError, "horizon"),
    ("api-Ts-nan", lambda: _mpc_settings(Ts=float("nan")), InputError, "Ts"),
    ("api-plant-math-sin", lambda: _plant(lambda x, u, p: [x[1], __import__("math").sin(x[0]) + u[0]]),
     InputError, "math"),
    ("api-plant-param-nan", lambda: _plant(lambda x, u, p: [x[1], u[0]], parameters={"m": float("nan")}),
     InputError, "parameter m"),
    ("api-plant-unknown-param", lambda: idmpc.plants.get_plant("cart_pole", mass=1.0) if hasattr(idmpc, "plants")
     else __import__("idmpc.plants", fromlist=["get_plant"]).get_plant("cart_pole", mass=1.0), InputError,
     "mass"),
    ("api-seed-negative", lambda: idmpc.white_noise(10, 1.0, seed=-1), InputError, "seed"),
    ("api-design-runs-one", lambda: __import__("idmpc.studies", fromlist=["x"]).design_experiment(
        "fir-mpc-unconstrained", runs=1), InputError, "runs"),
    ("api-steps-zero", lambda: __import__("idmpc.sim.nonlinear", fromlist=["x"]).simulate_mpc(
        _controller().plant, _controller(), [np.pi, 0, 0, 0], 0), InputError, "steps"),
]


@pytest.mark.parametrize("case", API_CASES, ids=[c[0] for c in API_CASES])
def test_api_bad_input(case):
    _, fn, cls, text = case
    with pytest.raises(cls) as info:
        fn()
    assert isinstance(info.value, IdmpcError)
    assert text in str(info.value)


def test_error_categories_map_to_exit_codes():
    from idmpc.design import InfeasibleDesignError
    from idmpc.errors import DivergenceError, Interrupted, SolverError, UnstableClosedLoopError
    from idmpc.nmpc import KernelUnsupported
    from idmpc.scenario import ScenarioError

    for cls in (ScenarioError, KernelUnsupported):
        assert issubclass(cls, InputError) and cls.exit_code == 2
    for cls in (InfeasibleDesignError, SolverError, UnstableClosedLoopError, DivergenceError):
        assert issubclass(cls, NumericalError) and cls.exit_code == 3
    assert Interrupted.exit_code == 130


# ------------------------------------------------------------------ runs, locks, interrupts
def test_rerun_removes_stale_figures_and_records_provenance(tmp_path):
    import json

    out = tmp_path / "r"
    a = _idmpc(["design", D, "--mc", "0", "--seed", "7", "--out", str(out)], tmp_path)
    assert a.returncode == 0, a.stderr
    assert (out / "spectrum.png").exists()
    b = _idmpc(["design", D, "--mc", "0", "--seed", "7", "--no-figures", "--out", str(out)], tmp_path)
    assert b.returncode == 0, b.stderr
    assert not (out / "spectrum.png").exists() and not (out / "ellipses.png").exists()
    res = json.loads((out / "result.json").read_text())
    prov = res["provenance"]
    assert prov["seed"] == 7 and prov["runs"] == 0
    assert prov["packages"]["numpy"] == np.__version__ and prov["idmpc"] == idmpc.__version__
    assert "--no-figures" in prov["command"]
    # only the fields an FIR model reads
    assert set(res["scenario"]["model"]) == {"structure", "b", "nk", "lambda0"}
    assert not (out / ".idmpc.lock").exists()


def test_second_run_into_a_locked_folder_is_refused_and_a_stale_lock_taken_over(tmp_path):
    import json
    import socket

    out = tmp_path / "locked"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / ".idmpc.lock").write_text(json.dumps({"pid": holder.pid, "host": socket.gethostname(),
                                                     "command": "idmpc design x", "started": "now"}))
        r = _idmpc(["design", D, "--mc", "0", "--out", str(out)], tmp_path)
        assert r.returncode == 2 and f"pid {holder.pid}" in r.stderr, r.stderr
    finally:
        holder.kill()
        holder.wait()
    r = _idmpc(["design", D, "--mc", "0", "--no-figures", "--out", str(out)], tmp_path)   # now stale
    assert r.returncode == 0, r.stderr
    assert (out / "result.json").exists() and not (out / ".idmpc.lock").exists()


def _interrupt_after(args, cwd, marker, sig=signal.SIGINT, timeout=HANG):
    """Start idmpc, send ``sig`` once ``marker`` exists (or stderr shows it), return the result."""
    p = subprocess.Popen([sys.executable, "-m", "idmpc.cli", *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=ENV, cwd=cwd)
    t0 = time.time()
    while not marker() and time.time() - t0 < timeout and p.poll() is None:
        time.sleep(0.05)
    assert p.poll() is None, "finished before the interrupt"
    p.send_signal(sig)
    out, err = p.communicate(timeout=HANG)
    return p.returncode, out, err


# 31 s: a slow study; in CI the interrupted validation is held by test_pipeline's
# test_killed_validation_resumes_to_the_uninterrupted_result (SIGINT and SIGKILL)
@pytest.mark.slow
def test_sigint_during_validation_keeps_chunks_and_resumes(tmp_path):
    from idmpc.io import read_records

    out = tmp_path / "v"
    log = out / "validation.jsonl"
    code, _, err = _interrupt_after(["design", D, "--mc", "600", "--no-figures", "--out", str(out)],
                                    tmp_path, lambda: len(read_records(log)) >= 3)
    assert code == 130, err
    assert "Traceback" not in err and "--resume" in err, err
    kept = len(read_records(log))
    assert kept >= 3
    r = _idmpc(["design", D, "--mc", "600", "--no-figures", "--resume", "--out", str(out)], tmp_path)
    assert r.returncode == 0, r.stderr
    assert len(read_records(log)) == 1 + 600 // 25   # header + every chunk exactly once


def _interrupt_in_loop(args, cwd, sig):
    """Start ``idmpc mpc``, send ``sig`` once its closed loop runs (the loop's progress bar has
    started: not after a guess at how long the imports take on this machine); the finished
    process and its stderr."""
    p = subprocess.Popen([sys.executable, "-m", "idmpc.cli", *args], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, env=ENV, cwd=cwd)
    chunks = []

    def read():   # raw chunks as they come: the bar's first line ends in "\r", not a newline
        while data := os.read(p.stderr.fileno(), 4096):
            chunks.append(data)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    t0 = time.time()
    while b"closed loop" not in b"".join(chunks) and p.poll() is None and time.time() - t0 < HANG:
        time.sleep(0.05)
    assert p.poll() is None, "finished before the interrupt"
    p.send_signal(sig)
    p.wait(timeout=HANG)
    reader.join(timeout=HANG)
    return p, b"".join(chunks).decode(errors="replace")


def test_sigterm_during_mpc_writes_the_partial_trajectory(tmp_path):
    import json

    out = tmp_path / "m"
    # the OSQP engine: no kernel compile inside the test; a long run so the signal lands mid-way
    args = ["mpc", M, "--engine", "osqp", "--steps", "100000", "--no-animation", "--out", str(out)]
    p, err = _interrupt_in_loop(args, tmp_path, signal.SIGTERM)
    assert p.returncode == 130, err
    assert "Traceback" not in err and "samples" in err, err
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "interrupted"
    rows = (out / "trajectory.csv").read_text().splitlines()
    assert len(rows) == res["steps_done"] + 2     # header + x0 + one row per sample done


# the compiled engine in CI; OSQP (its own SIGINT catch: tests/test_valid_inputs.py) and IPOPT
# as slow studies (each a process start of ~30 s)
@pytest.mark.parametrize("engine", [["--engine", "c" if c_compiler() else "kernel"],
                                    pytest.param(["--engine", "osqp"], marks=pytest.mark.slow),
                                    pytest.param(["--method", "nmpc"], marks=pytest.mark.slow)],
                         ids=["compiled", "osqp", "ipopt"])
def test_ctrl_c_during_mpc_stops_promptly_on_every_engine(tmp_path, engine):
    """SIGINT once the loop runs: exit 130, the partial trajectory written, on the compiled,
    OSQP and IPOPT engines (the signal waits for the loop's bar, not for a clock)."""
    import json

    out = tmp_path / "m"
    args = ["mpc", M, *engine, "--steps", "100000", "--no-animation", "--out", str(out)]
    p, err = _interrupt_in_loop(args, tmp_path, signal.SIGINT)
    assert p.returncode == 130, err
    assert "Traceback" not in err, err
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "interrupted" and res["steps_done"] < 100000
    rows = (out / "trajectory.csv").read_text().splitlines()
    assert len(rows) == res["steps_done"] + 2


# ------------------------------------------------------------------ fuzz
def test_fuzzed_scenario_tables_give_only_0_2_3(tmp_path):
    """Random (mostly bad) values in scenario fields, through the parser and the CLI's error
    mapping in process: nothing but an InputError or a valid scenario, and the CLI's exit
    code for the ones that parse is 0, 2 or 3 (run in a subprocess for a sample)."""
    import tomllib

    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from idmpc.scenario import parse_scenario
    from idmpc.scenario.builtin import builtin_path

    base = tomllib.loads(builtin_path(D).read_text())
    fields = ["experiment.N", "experiment.gamma", "experiment.alpha", "experiment.dof", "experiment.loop",
              "model.structure", "model.b", "model.a", "model.lambda0", "model.nk", "design.family",
              "design.order", "design.period", "design.band", "application.controller",
              "application.horizon", "application.input_weight", "application.u_bounds",
              "application.max_iter", "application.soft_penalty", "application.eps", "application.polish",
              "application.engine", "application.gain",
              "application.reference.period", "hessian.method", "hessian.level", "validation.runs",
              "name", "seed", "design.constraints"]
    scalars = st.one_of(st.integers(-10, 2000), st.floats(allow_nan=True, allow_infinity=True),
                        st.text(max_size=5), st.booleans())
    values = st.one_of(scalars, st.lists(scalars, max_size=4),
                       st.lists(st.dictionaries(st.sampled_from(["kind", "upper", "lower", "signal"]),
                                                scalars, max_size=3), max_size=2))
    seen = {"ok": 0, "error": 0}

    @settings(max_examples=200, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.dictionaries(st.sampled_from(fields), values, min_size=1, max_size=3))
    def check(overrides):
        try:
            parse_scenario(base, overrides=overrides)
        except InputError as exc:
            assert str(exc)
            seen["error"] += 1
            return
        seen["ok"] += 1
        # the first few that parse run end to end (design only): exit 0, 2 or 3 — among the
        # fields whose cost stays bounded (a valid horizon of 2000 is legitimate but slow)
        cheap = all(k.split(".")[0] in ("experiment", "validation", "name", "seed")
                    or k in ("model.lambda0", "model.b", "design.constraints") for k in overrides)
        if cheap and seen["ok"] <= 4:
            import contextlib
            import io

            from idmpc.cli import main
            from idmpc.io import to_jsonable

            argv = ["design", D, "--mc", "0", "--no-figures", "--out", str(tmp_path / f"f{seen['ok']}")]
            for k, v in overrides.items():
                argv += ["--set", f"{k}={_toml(to_jsonable(v))}"]
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                code = main(argv)
            assert code in (0, 2, 3), err.getvalue()

    check()
    assert seen["error"] > 0


def _toml(v) -> str:
    """A value written as TOML (for --set)."""
    import json
    import math

    if isinstance(v, float) and math.isnan(v):
        return "nan"
    if isinstance(v, str) and v in ("inf", "-inf"):
        return v
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    return json.dumps(v)
