"""An input delay of a plant model estimated from the data: the delay whose fit explains them best.

A delay is a whole number of samples, so it is not one of the parameters a gradient search
moves. For each candidate d (the same for every input) the plant is fitted by output error
from the model's θ; the delay with the least loss wins. With ``per_input`` each input then
gets its own delay by coordinate descent from that common one: one input's delay at a time
over 0 … max with the others held, sweeping the inputs until no delay changes (each delay
vector is fitted once). Exhaustive search would cost (max + 1)^m fits; a sweep costs
m (max + 1). A FIR fit's first significant lag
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

__all__ = ["DELAY_SEARCHES", "DelayEstimate", "estimate_plant_delay"]

#: The delay searches by name: "auto", one delay for every input; "auto-each", one per input
#: (the value: :func:`estimate_plant_delay`'s ``per_input``). The CLI's ``--delay``, the API's
#: ``delay`` and a scenario's ``model.delay_search`` take these names.
DELAY_SEARCHES = {"auto": False, "auto-each": True}


@dataclass(frozen=True)
class DelayEstimate:
    """The delay search's answer.

    Attributes
    ----------
    delay : int or tuple of int
        The delay [samples] of least loss: one for every input, or one per input (the
        search ``per_input``).
    losses : dict
        Candidate delay (an int, or a tuple per input) → the output-error fit's loss (None
        where the fit failed).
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
        delay = list(self.delay) if isinstance(self.delay, tuple) else self.delay
        return {"delay": delay, "losses": {_key(k): v for k, v in self.losses.items()},
                "second_over_least": self.ratio}


def _key(delay) -> str:
    return ",".join(str(d) for d in delay) if isinstance(delay, tuple) else str(delay)


def estimate_plant_delay(model: PlantModel, u, y, *, max_delay: int = 10, x0="given",
                         max_iterations: int = 100, per_input: bool = False) -> DelayEstimate:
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
    per_input : bool
        One delay per input (coordinate descent from the best common delay) instead of one
        for every input.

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

    def loss(delay):
        try:
            est = identify_plant(dataclasses.replace(model, delay=delay), u, y, n_starts=0, x0=x0,
                                 criterion="output-error", max_iterations=max_iterations)
            v = float(est.loss)
            return v if np.isfinite(v) else None
        except (IdmpcError, ValueError, ArithmeticError):
            return None

    losses = {d: loss(d) for d in range(max_delay + 1)}
    best = _least(losses)
    if best is None:
        raise InputError(f"delay: no candidate of 0 … {max_delay} samples could be fitted", field="delay")
    m = model.plant.m
    if per_input and m > 1:
        current = (best,) * m
        losses = {current: losses[best], **{(d,) * m: v for d, v in losses.items() if d != best}}
        for _ in range(max_delay + 1):          # (each sweep lowers the loss or stops)
            before = current
            for j in range(m):
                for d in range(max_delay + 1):
                    cand = (*current[:j], d, *current[j + 1:])
                    if cand not in losses:
                        losses[cand] = loss(cand)
                current = _least({c: v for c, v in losses.items() if c[:j] + c[j + 1:] == current[:j]
                                  + current[j + 1:]})
            if current == before:
                break
        best = current
    ok = sorted(v for v in losses.values() if v is not None)
    ratio = ok[1] / ok[0] if len(ok) > 1 and ok[0] > 0 else float("inf")
    return DelayEstimate(best, losses, float(ratio))


def _least(losses: dict):
    """The candidate of least loss (the first of equal ones), or None when none was fitted."""
    ok = [(v, i, c) for i, (c, v) in enumerate(losses.items()) if v is not None]
    return min(ok)[2] if ok else None
