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

Common random numbers make each run's outcome nearly monotone in P too (exactly so for an
FIR model in open loop, whose estimation error is that of unit power divided by √P), so a
run is not run again at a power where its outcome follows from the powers it was run at:
the bisection takes the same path as evaluating every run at every power, for about a sixth
of the experiments (fir-mpc-constrained: 548 of 3600 per search, the same three answers).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idmpc import _checks
from idmpc.errors import InputError
from idmpc.io import append_record, read_records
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

__all__ = ["EmpiricalPower", "least_power_for_alpha", "least_runs"]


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
        (P, f(P)) at every power tried, in order of P.
    experiments : int
        Identification experiments run (at most runs × powers: a run's outcome at a power
        that follows from its outcomes at others is not run again).
    """

    kind: str
    value: float | None
    lower: float | None
    upper: float | None
    runs: int
    alpha: float
    evaluations: list = field(default_factory=list)
    experiments: int = 0

    def summary(self) -> dict:
        """The result as plain JSON types (result.json)."""
        return {"value": self.value, "lower": self.lower, "upper": self.upper, "runs": self.runs,
                "alpha": self.alpha, "kind": self.kind, "experiments": self.experiments,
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


class _Outcomes:
    """Each run's outcome as a function of the power, learned as the search asks.

    With common random numbers a run that meets the requirement at a power meets it at every
    larger one (its estimation error shrinks as 1/√P, exactly so for an FIR model in open
    loop), so a run is summed by two numbers: ``fail[i]``, the largest power where it was seen
    to fail, and ``ok[i]``, the smallest where it was seen to pass. f(P) counts every run
    whose outcome at P follows from those and evaluates only the rest: the bisection takes the
    path it would take evaluating every run, at a fraction of the experiments.

    With a ``log`` (a JSONL file) each power's outcomes are appended as they arrive and
    those found there are not run again: an interrupted search resumes where it stopped,
    with the same numbers.
    """

    def __init__(self, task, children, jobs, kind, progress, log=None):
        self.task, self.children, self.jobs, self.kind, self.progress = task, children, jobs, kind, progress
        self.fail = np.zeros(len(children))
        self.ok = np.full(len(children), np.inf)
        self.cache: dict[float, float] = {}
        self.experiments = 0
        self.log = None if log is None else Path(log)
        self.logged = {} if self.log is None else {
            float(r["power"]): (r["runs"], r["passed"]) for r in read_records(self.log)
            if r.get("search") == kind and "power" in r}

    def _run(self, p: float, todo: np.ndarray) -> np.ndarray:
        """Whether each run in ``todo`` meets the requirement at power p (logged, or run)."""
        runs, passed = self.logged.get(p, (None, None))
        if runs == todo.tolist():
            return np.asarray(passed, dtype=bool)
        chunks = [todo[i:i + 25] for i in range(0, todo.size, 25)]
        parts = parallel_map(self.task, [([self.children[i] for i in c], [p]) for c in chunks],
                             jobs=self.jobs)
        passed = np.concatenate([part[:, 0] for part in parts])
        self.experiments += int(todo.size)
        if self.log is not None:
            append_record(self.log, {"search": self.kind, "power": p, "runs": todo.tolist(),
                                     "passed": passed.tolist()})
        return passed

    def fraction(self, p: float) -> float:
        if p in self.cache:
            return self.cache[p]
        todo = np.flatnonzero((self.fail < p) & (self.ok > p))
        if todo.size:
            passed = self._run(p, todo)
            self.ok[todo[passed]] = p
            self.fail[todo[~passed]] = p
        f = float(np.mean(self.ok <= p))
        self.cache[p] = f
        if self.progress is not None:
            self.progress(f"{self.kind} power {p:.4g}: V_app(θ̂) ≤ 1/γ in {f:.3f} of {self.fail.size} runs "
                          f"({todo.size} evaluated)")
        return f

    def score(self, p: float, shift: float) -> float:
        f, m = self.fraction(p), self.fail.size
        return f + shift * np.sqrt(max(f * (1 - f), 1.0 / m) / m)


def least_runs(alpha: float, z: float = 1.96) -> int:
    """The fewest runs M whose interval can show α when every run passes: 1 − z/M ≥ α."""
    return int(np.ceil(z / (1.0 - alpha) - 1e-9)) if alpha < 1 else 2**31


def least_power_for_alpha(model, lambda0: float, N: int, *, alpha: float, gamma: float, cost=None,
                          hessian=None, kind: str = "white", runs: int = 200, start: float = 1.0,
                          controller=None, seed=None, jobs: int = 1, z: float = 1.96,
                          steps: int = 7, hold: int = 1, signal=None, progress=None,
                          checkpoint=None) -> EmpiricalPower:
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
    checkpoint : path, optional
        A JSONL file: each power's outcomes are appended there, and those found there (of
        the same ``kind``) are not run again, so an interrupted search resumes with the same
        numbers. The caller keys the file to the settings (it is not checked here).

    Returns
    -------
    EmpiricalPower
        With ``experiments``, the identification experiments the search ran: a run is not
        repeated at a power where its outcome follows from its outcomes at other powers
        (:class:`_Outcomes`).
    """
    alpha = _checks.probability(alpha, "alpha")
    runs = _checks.integer(runs, "runs", minimum=2)
    start = _checks.positive(start, "start")
    fewest = least_runs(alpha, z)
    if runs < fewest:
        # f − z·se ≥ α needs 1 − z/M ≥ α even when every run passes
        raise InputError(f"runs = {runs} cannot show a fraction ≥ α = {alpha} at z = {z:g} (even if every "
                         f"run meets the requirement); use at least {fewest} runs", field="runs")
    task = _task(model, lambda0, N, gamma, cost, hessian, kind, controller, hold, signal)
    out = _Outcomes(task, _checks.seed_sequence(seed, "seed").spawn(runs), jobs, kind, progress,
                    checkpoint)
    bracket, answer = _bracket(out, start, alpha, z)
    if bracket is None:
        return _result(out, kind, answer, runs, alpha)
    # the interval's ends are taken on their outer sides (it covers the bisection's own
    # resolution), the value at the middle of its final bracket
    value = float(np.sqrt(np.prod(_crossing(out, bracket, 0.0, alpha, steps))))
    lower, upper = _crossing(out, bracket, +z, alpha, steps)[0], _crossing(out, bracket, -z, alpha, steps)[1]
    return _result(out, kind, (value, min(lower, value), max(upper, value)), runs, alpha)


def _crossing(out: _Outcomes, bracket, shift: float, alpha: float, steps: int) -> tuple[float, float]:
    """(a, b): the last power below and the first above the crossing of f + shift·se = α."""
    a, b = bracket
    for _ in range(steps):
        mid = float(np.sqrt(a * b))
        if out.score(mid, shift) >= alpha:
            b = mid
        else:
            a = mid
    return a, b


def _bracket(out: _Outcomes, start: float, alpha: float, z: float):
    """((lo, hi), None) with f(lo) < α ≤ f(hi) for the most demanding threshold (upper); or
    (None, answer) with the answer (value, lower, upper) when no bracket exists: None × 3 when
    even a large power falls short, (lo, 0, lo) when even a tiny one meets α (the noise
    alone does)."""
    lo, hi = start / 4.0, start
    for _ in range(12):
        if out.score(hi, -z) >= alpha:
            break
        lo, hi = hi, hi * 4.0
    else:
        return None, (None, None, None)
    for _ in range(12):
        if out.score(lo, +z) < alpha:
            return (lo, hi), None
        if out.score(lo, -z) >= alpha:   # lo meets even the demanding threshold: a tighter bracket
            hi = lo
        lo /= 4.0
    return None, (lo, 0.0, lo)


def _result(out: _Outcomes, kind, answer, runs, alpha) -> EmpiricalPower:
    value, lower, upper = answer
    return EmpiricalPower(kind, value, lower, upper, runs, alpha, sorted(out.cache.items()),
                          out.experiments)
