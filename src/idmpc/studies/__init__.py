"""Studies: the end-to-end runs of a scenario, each returning a result object.

=========================  ===================================================
:func:`design_experiment`   a linear design: V''_app → SDP → signal → Monte Carlo
:func:`design_plant_experiment`  a nonlinear plant's design under its own MPC
:func:`run_mpc`             an MPC scenario in closed loop
:func:`run_mpcx`            MPC with excitation (a linear plant or, with a [plant]
                            table, a nonlinear one: :func:`run_mpcx_plant`)
:func:`sweep`               a design scenario over a grid of fields
:func:`check_against_scenario`  is an identified model good enough?
=========================  ===================================================

The names load lazily (PEP 562): a study imports only the engines it runs.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "ExperimentDesign": "idmpc.studies.design_result",
    "design_experiment": "idmpc.studies.design",
    "write_outputs": "idmpc.studies.design",
    "PlantDesignResult": "idmpc.studies.plant_design",
    "design_plant_experiment": "idmpc.studies.plant_design",
    "write_plant_outputs": "idmpc.studies.plant_design",
    "MPCRunResult": "idmpc.studies.mpc",
    "build_controller": "idmpc.studies.mpc",
    "run_mpc": "idmpc.studies.mpc",
    "run_mpcx": "idmpc.studies.mpcx",
    "run_mpcx_plant": "idmpc.studies.mpcx_plant",
    "sweep": "idmpc.studies.sweep",
    "check_against_scenario": "idmpc.studies.check",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'idmpc.studies' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
