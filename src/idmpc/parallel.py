"""The one parallel map every batch of independent evaluations goes through.

Serial for ``jobs=1``; local processes through joblib (loky) otherwise. Results
come back in the order of the inputs, and every task gets its inputs explicitly
(seeds included), so the numbers do not depend on the backend or on ``jobs``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

__all__ = ["parallel_map"]


def parallel_map(fn: Callable, items: Iterable, *, jobs: int = 1, batch_size="auto",
                 progress: Callable[[int], None] | None = None) -> list:
    """[fn(x) for x in items], in parallel with ``jobs`` processes (-1: all cores).

    ``fn`` and the items must be picklable (module-level functions, frozen
    dataclasses) when ``jobs != 1``. ``progress(k)`` is called as results arrive
    (k = how many more are done), e.g. a tqdm bar's ``update``.
    """
    items = list(items)
    if jobs == 1 or len(items) <= 1:
        out = []
        for x in items:
            out.append(fn(x))
            if progress is not None:
                progress(1)
        return out
    from joblib import Parallel, delayed

    par = Parallel(n_jobs=jobs, batch_size=batch_size, return_as="generator")
    out = []
    for res in par(delayed(fn)(x) for x in items):
        out.append(res)
        if progress is not None:
            progress(1)
    return out
