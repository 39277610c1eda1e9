"""The saving a Monte Carlo shows: the least white-noise (or PRBS, or the design's own
shape's) power that meets α.

A design's headline ratio compares its power with the white noise that meets the *same
sufficient condition* (the application ellipsoid), not with the white noise that actually
meets the requirement. This module measures the latter: the least power P at which
identification experiments with a white (or PRBS) input of power P give V_app(θ̂) ≤ 1/γ in
a fraction ≥ α of runs. With ``kind="design"`` the excitation is a given signal (the
realized design) scaled to power P: the *calibrated* design, the least power at which the
design's own shape meets α — compared with white noise and PRBS at equal evidence, shape
against shape.

Each of M runs draws its own unit-power input realization w_m (a white sequence, or a
maximum-length PRBS with a random phase) and its noise e_m once; the experiment at power P
uses √P·w_m with the same e_m (common random numbers), so the fraction f(P) is a smooth,
nearly monotone function of P and a bisection on log P is meaningful. The answer comes
with an interval: ``lower`` is where f(P) + z·se(P) first reaches α, ``upper`` where
f(P) − z·se(P) does (se the binomial standard error; z = 1.96 by default).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError
from idmpc.parallel import parallel_map
from idmpc.signals import prbs
from idmpc.validation.design import (
    application_value,
    channels,
    draw_noise,
    identify_run,
    is_plant_model,
    regression_skip,
    run_experiment,
)

__all__ = ["EmpiricalPower", "least_power_for_alpha"]


@dataclass(frozen=True, eq=False)
class EmpiricalPower:
    """The least power meeting α in a Monte Carlo (:func:`least_power_for_alpha`).

    Attributes
    ----------
    kind : str
        "white", "prbs" or "design" (the given signal's shape).
    value : float or None
        Least power with f(P) ≥ α, to the bisection's resolution (None when even the
        largest power tried falls short).
    lower, upper : float or None
        The interval from f ± z·se (see the module docstring).
    runs : int
        M.
    alpha : float
    evaluations : list of (float, float)
        (P, f(P)) at every power tried, in order.
    """

    kind: str
    value: float | None
    lower: float | None
    upper: float | None
    runs: int
    alpha: float
    evaluations: list = field(default_factory=list)

    def summary(self) -> dict:
        return {"value": self.value, "lower": self.lower, "upper": self.upper, "runs": self.runs,
                "alpha": self.alpha, "kind": self.kind,
                "evaluations": [[p, f] for p, f in self.evaluations]}


@dataclass(frozen=True, eq=False)
class _Runs:
    """f(P) contributions of a block of runs (picklable for the parallel map)."""

    model: object
    lambda0: float
    cost: object | None
    hessian: np.ndarray
    gamma: float
    N: int
    kind: str
    controller: object | None
    hold: int = 1
    shape: np.ndarray | None = None    # kind "design": the signal, scaled to unit power

    def _unit_input(self, rng) -> np.ndarray:
        if self.kind == "design":         # the same realized signal in every run (fresh noise)
            return self.shape
        m = channels(self.model)
        if m > 1 or is_plant_model(self.model):   # (N, m): each input channel its own sequence
            return np.column_stack([self._unit_sequence(rng) for _ in range(m)])
        return self._unit_sequence(rng)

    def _unit_sequence(self, rng) -> np.ndarray:
        if self.kind == "white":
            return rng.standard_normal(self.N)
        h = self.hold
        order = max(2, int(np.ceil(np.log2(np.ceil(self.N / h) + 1))))
        seq = prbs((2**order - 1) * h, order=order, hold=h, seed=int(rng.integers(1, 2**31))).values
        shift = int(rng.integers(seq.size))
        return np.resize(np.roll(seq, shift), self.N)   # ±1, a random phase of the m-sequence

    def __call__(self, job):
        seeds, powers = job
        th0 = np.asarray(self.model.theta, dtype=float)
        skip = regression_skip(self.model)
        out = np.zeros((len(seeds), len(powers)), dtype=bool)
        for i, s in enumerate(seeds):
            rng = np.random.default_rng(s)
            w = self._unit_input(rng)
            e = draw_noise(self.model, self.lambda0, self.N, rng)
            for j, P in enumerate(powers):
                y, u = run_experiment(self.model, self.controller, np.sqrt(P) * w, e)
                fit = identify_run(self.model, y, u, skip)
                if fit is None:
                    continue
                if self.cost is None:   # a given V''_app: the quadratic application set
                    d = fit.theta - th0
                    out[i, j] = 0.5 * d @ self.hessian @ d <= 1.0 / self.gamma
                else:
                    out[i, j] = application_value(self.cost, fit.theta) <= 1.0 / self.gamma
        return out


def _task(model, lambda0, N, gamma, cost, hessian, kind, controller, hold, signal) -> _Runs:
    """The runs of a search, its settings checked."""
    gamma = _checks.positive(gamma, "gamma")
    if kind not in ("white", "prbs", "design"):
        raise InputError(f"kind must be 'white', 'prbs' or 'design', got {kind!r}", field="kind")
    shape = _unit_shape(signal, int(N)) if kind == "design" else None
    if cost is None and hessian is None:
        raise InputError("give the application cost or its Hessian", field="cost")
    H = np.zeros((model.n_params,) * 2) if hessian is None else np.asarray(hessian, dtype=float)
    hold = _checks.integer(hold, "hold", minimum=1)
    return _Runs(model, float(lambda0), cost, H, gamma, int(N), kind, controller, hold, shape)


def _unit_shape(signal, N: int) -> np.ndarray:
    """``signal`` scaled to unit power (per sample, summed over channels)."""
    if signal is None:
        raise InputError("kind 'design' scales a given signal: pass signal=", field="signal")
    shape = np.asarray(signal, dtype=float)
    power = float(np.mean(np.sum(shape.reshape(shape.shape[0], -1) ** 2, axis=1))) if shape.size else 0.0
    if shape.ndim == 0 or shape.shape[0] != N or not np.all(np.isfinite(shape)) or not power > 0:
        raise InputError(f"signal must be {N} finite samples of nonzero power", field="signal")
    return shape / np.sqrt(power)


def least_power_for_alpha(model, lambda0: float, N: int, *, alpha: float, gamma: float, cost=None,
                          hessian=None, kind: str = "white", runs: int = 200, start: float = 1.0,
                          controller=None, seed=None, jobs: int = 1, z: float = 1.96,
                          steps: int = 7, hold: int = 1, signal=None, progress=None) -> EmpiricalPower:
    """The least power of a white, PRBS or given excitation that meets the requirement in ≥ α
    of runs.

    Parameters
    ----------
    model : idmpc model
        The true system θ₀ (also the identified structure).
    lambda0 : float
        Noise variance.
    N : int
        Experiment length.
    alpha, gamma : float
        The requirement: V_app(θ̂) ≤ 1/γ in a fraction ≥ α.
    cost : ApplicationCost, optional
        V_app; without it ``hessian`` (V''_app) defines the quadratic application set.
    kind : {"white", "prbs", "design"}
        "design": ``signal`` scaled to each power tried (its shape kept).
    runs : int
        M experiments per power (the same M realizations at every power).
    start : float
        A power to start the search from (e.g. the design's); the bracket grows by ×4
        steps from there.
    controller : LinearFeedback, optional
        Closed-loop experiment u = r − C(q) y: the excitation is the reference.
    seed : seed
    jobs : int
    z : float
        Normal quantile of the interval (1.96: 95 %).
    steps : int
        Bisection steps on log P for each of value, lower and upper (each halves the
        bracket's ratio: the answer to a factor 4^(1/2^steps) of the bracket).
    hold : int
        Samples per PRBS bit (a clock period > 1 puts the PRBS's power at low frequencies).
    signal : array_like, shape (N,) or (N, m), optional
        The excitation whose shape ``kind="design"`` scales (e.g. the realized design).
    progress : callable, optional
        Called with a line of text after each power is evaluated (the search is long).

    Returns
    -------
    EmpiricalPower
    """
    alpha = _checks.probability(alpha, "alpha")
    runs = _checks.integer(runs, "runs", minimum=2)
    start = _checks.positive(start, "start")
    task = _task(model, lambda0, N, gamma, cost, hessian, kind, controller, hold, signal)
    children = _checks.seed_sequence(seed, "seed").spawn(runs)
    blocks = [children[i:i + 25] for i in range(0, runs, 25)]
    cache: dict[float, float] = {}

    def fractions(powers):
        new = [p for p in powers if p not in cache]
        if new:
            parts = parallel_map(task, [(b, new) for b in blocks], jobs=jobs)
            f = np.vstack(parts).mean(axis=0)
            cache.update(zip(new, f.tolist(), strict=True))
            if progress is not None:
                for p, fp in zip(new, f.tolist(), strict=True):
                    progress(f"{kind} power {p:.4g}: V_app(θ̂) ≤ 1/γ in {fp:.3f} of {runs} runs")
        return [cache[p] for p in powers]

    def score(p, shift):
        f = fractions([p])[0]
        return f + shift * np.sqrt(max(f * (1 - f), 1.0 / runs) / runs)

    # a bracket [lo, hi] with f(lo) < α ≤ f(hi) for the most demanding threshold (upper)
    lo, hi = start / 4.0, start
    for _ in range(12):
        if score(hi, -z) >= alpha:
            break
        lo, hi = hi, hi * 4.0
    else:
        return EmpiricalPower(kind, None, None, None, runs, alpha, sorted(cache.items()))
    for _ in range(12):
        if score(lo, +z) < alpha:
            break
        if score(lo, -z) >= alpha:   # lo meets even the demanding threshold: a tighter bracket
            hi = lo
        lo /= 4.0
    else:   # even a tiny power meets α: the requirement is met by the noise alone
        return EmpiricalPower(kind, lo, 0.0, lo, runs, alpha, sorted(cache.items()))

    def crossing(shift):
        """(a, b): the last power below and the first above the threshold's crossing."""
        a, b = lo, hi
        for _ in range(steps):
            mid = float(np.sqrt(a * b))
            if score(mid, shift) >= alpha:
                b = mid
            else:
                a = mid
        return a, b

    # the interval's ends are taken on their outer sides (it covers the bisection's own
    # resolution), the value at the middle of its final bracket
    value = float(np.sqrt(np.prod(crossing(0.0))))
    lower, upper = crossing(+z)[0], crossing(-z)[1]
    return EmpiricalPower(kind, value, min(lower, value), max(upper, value), runs, alpha,
                          sorted(cache.items()))
