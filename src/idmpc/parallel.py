"""The one parallel map every batch of independent evaluations goes through.

Serial for ``jobs=1``; local processes through joblib (loky) otherwise. Results
come back in the order of the inputs, and every task gets its inputs explicitly
(seeds included), so the numbers do not depend on the backend or on ``jobs``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

__all__ = ["parallel_map"]


def parallel_map(fn: Callable, items: Iterable, *, jobs: int = 1, batch_size="auto") -> list:
    """[fn(x) for x in items], in parallel with ``jobs`` processes (-1: all cores).

    ``fn`` and the items must be picklable (module-level functions, frozen
    dataclasses) when ``jobs != 1``.
    """
    items = list(items)
    if jobs == 1 or len(items) <= 1:
        return [fn(x) for x in items]
    from joblib import Parallel, delayed

    return Parallel(n_jobs=jobs, batch_size=batch_size)(delayed(fn)(x) for x in items)
