"""V_app evaluations that survive an interruption (resumable Hessian batches)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from idmpc.io import append_record, read_records
from idmpc.parallel import parallel_map

__all__ = ["CheckpointedCost"]


class CheckpointedCost:
    """An :class:`~idmpc.application.ApplicationCost` whose batch evaluations are logged.

    Each finished evaluation is appended to a JSONL file as ``{"theta": […], "v": …}``
    (one write per line, fsynced); evaluations found there are not repeated, so an
    interrupted Hessian estimate resumes where it stopped with the same numbers (θ is
    matched exactly: the estimators choose the same points again).
    """

    def __init__(self, cost, path):
        self.cost = cost
        self.path = Path(path)
        self._cache: dict[bytes, float] = {
            np.asarray(r["theta"], float).tobytes(): float(r["v"])
            for r in read_records(self.path) if "theta" in r}

    def __getattr__(self, name):  # theta0, n_params, … of the wrapped cost
        return getattr(self.cost, name)

    def __call__(self, theta) -> float:
        return float(self.evaluate_many(np.atleast_2d(theta))[0])

    def evaluate_many(self, thetas, *, jobs=1) -> np.ndarray:
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        keys = [t.tobytes() for t in thetas]
        missing = [i for i, k in enumerate(keys) if k not in self._cache]

        def save(j, v):
            i = missing[j]
            self._cache[keys[i]] = float(v)
            append_record(self.path, {"theta": thetas[i].tolist(), "v": float(v)})

        parallel_map(self.cost, [thetas[i] for i in missing], jobs=jobs, on_result=save)
        return np.array([self._cache[k] for k in keys])
