"""An input delay of a plant model estimated from the data: the delay whose fit explains them best.

A delay is a whole number of samples, so it is not one of the parameters a gradient search
moves. For each candidate d (the same for every input) the plant is fitted by output error
from the model's θ; the delay with the least loss wins. A FIR fit's first significant lag
(:func:`~idmpc.identification.delays.estimate_delays`) would count the plant's own slow
start (two integrators respond at lag 2 in noise) as delay; a fit of the physical model
does not, because its dynamics are in the model.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from idmpc import _checks
from idmpc.errors import IdmpcError, InputError
from idmpc.identification.plant import PlantModel
from idmpc.identification.plant_fit import identify_plant

__all__ = ["DelayEstimate", "estimate_plant_delay"]


@dataclass(frozen=True)
class DelayEstimate:
    """The delay search's answer.

    Attributes
    ----------
    delay : int
        The delay [samples] of least loss (the same for every input).
    losses : dict
        Candidate delay → the output-error fit's loss (None where the fit failed).
    ratio : float
        The second-least loss over the least (≫ 1: the data tell the delays apart).
    """

    delay: int
    losses: dict
    ratio: float

    def to_dict(self) -> dict:
        """Plain data for result.json.

        Returns
        -------
        dict
        """
        return {"delay": self.delay, "losses": {str(k): v for k, v in self.losses.items()},
                "second_over_least": self.ratio}


def estimate_plant_delay(model: PlantModel, u, y, *, max_delay: int = 10, x0="given",
                         max_iterations: int = 100) -> DelayEstimate:
    """The input delay of ``model`` that fits (u, y) best, among 0 … ``max_delay`` samples.

    Parameters
    ----------
    model : PlantModel
        The structure at its starting θ (its own delay is ignored); not under feedback.
    u, y : array_like
        The record (or lists of records), as :func:`~idmpc.identification.plant_fit.identify_plant`.
    max_delay : int
        The largest delay tried.
    x0 : "given", "estimate" or sequence of str
        The initial state in each fit (as ``identify_plant``).
    max_iterations : int
        Cap on the evaluations of each fit.

    Returns
    -------
    DelayEstimate

    Raises
    ------
    InputError
        Under feedback, or when no candidate could be fitted.
    """
    max_delay = _checks.integer(max_delay, "max_delay", minimum=0)
    if model.feedback is not None:
        raise InputError("delay: an experiment under feedback delays the loop's input; the delay search "
                         "runs on open-loop data", field="delay")
    losses = {}
    for d in range(max_delay + 1):
        try:
            est = identify_plant(dataclasses.replace(model, delay=d), u, y, n_starts=0, x0=x0,
                                 criterion="output-error", max_iterations=max_iterations)
            losses[d] = float(est.loss)
        except (IdmpcError, ValueError, ArithmeticError):
            losses[d] = None
    ok = sorted((v, d) for d, v in losses.items() if v is not None and np.isfinite(v))
    if not ok:
        raise InputError(f"delay: no candidate of 0 … {max_delay} samples could be fitted", field="delay")
    ratio = ok[1][0] / ok[0][0] if len(ok) > 1 and ok[0][0] > 0 else float("inf")
    return DelayEstimate(int(ok[0][1]), losses, float(ratio))
