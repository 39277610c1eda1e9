"""The one parallel map every batch of independent evaluations goes through.

``jobs`` chooses the backend:

* ``1`` — serial, in this process;
* an integer ``n > 1`` (or ``-1``: all cores) — local processes through joblib (loky);
* a ``dask.distributed.Client``, or a scheduler address such as ``"tcp://host:8786"`` —
  the tasks run on a Dask cluster (``pip install idmpc[dask]`` on every worker).

Results come back in the order of the inputs, and every task gets its inputs explicitly
(seeds included), so the numbers do not depend on the backend or on the number of
workers. Because ``jobs`` is passed through unchanged, every function that takes a
``jobs`` argument (Hessians, V_app batches, validation, the pipeline) scales out the same way.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Iterable

from idmpc import _interrupt
from idmpc.errors import InputError

__all__ = ["dask_client", "parallel_map"]


def dask_client(address_or_client):
    """A dask.distributed Client for an address (or the client itself)."""
    try:
        from dask.distributed import Client
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("a Dask scheduler needs dask[distributed]: pip install 'idmpc[dask]'") from exc
    if isinstance(address_or_client, Client):
        return address_or_client
    return Client(address_or_client)


class _OneBlasThread:
    """fn under one BLAS thread: Dask workers, unlike joblib's loky workers, do not limit
    BLAS threads, and on small matrices extra threads only contend (see idmpc.cli)."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, x):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return self.fn(x)


def _is_dask(jobs) -> bool:
    if isinstance(jobs, str):
        return True
    return type(jobs).__name__ == "Client" and type(jobs).__module__.startswith("distributed")


def parallel_map(fn: Callable, items: Iterable, *, jobs=1, batch_size="auto",
                 progress: Callable[[int], None] | None = None,
                 on_result: Callable[[int, object], None] | None = None) -> list:
    """[fn(x) for x in items] on the backend chosen by ``jobs`` (see the module docstring).

    ``fn`` and the items must be picklable (module-level functions, frozen
    dataclasses) unless ``jobs == 1``. ``progress(k)`` is called as results arrive
    (k = how many more are done), e.g. a tqdm bar's ``update``; ``on_result(i, r)`` is
    called with each result as it arrives (checkpointing).

    Parameters
    ----------
    fn : callable
        Applied to each item.
    items : iterable
    jobs : int or str
        1 (serial), n processes, −1 all cores, or a Dask scheduler address.
    batch_size : int or "auto"
        Items per task sent to a worker.
    progress : callable, optional
        ``progress(k)`` with the number of results that just arrived.
    on_result : callable, optional
        ``on_result(i, result)`` as each result arrives (checkpoints).

    Returns
    -------
    list
        ``[fn(x) for x in items]`` in the order of ``items``.
    """
    items = list(items)
    count = [0]

    def done(i, res):
        if on_result is not None:
            on_result(i, res)   # checkpointed first: an interrupt below keeps this result
        if progress is not None:
            progress(1)
        count[0] += 1
        _interrupt.check(f"{count[0]} of {len(items)} evaluations")

    if _is_dask(jobs):
        from dask.distributed import as_completed

        client = dask_client(jobs)
        futures = client.map(_OneBlasThread(fn), items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        if progress is not None or on_result is not None:
            for fut in as_completed(futures):
                done(index[fut.key], fut.result())
        return client.gather(futures)
    if isinstance(jobs, bool) or not isinstance(jobs, numbers.Integral) or jobs == 0 or jobs < -1:
        raise InputError(f"jobs must be ≥ 1, -1 (all cores), a Dask Client or a scheduler address, "
                         f"got {jobs!r}", field="jobs")
    jobs = int(jobs)
    if jobs == 1 or len(items) <= 1:
        out = []
        for i, x in enumerate(items):
            out.append(fn(x))
            done(i, out[-1])
        return out
    from joblib import Parallel, delayed

    par = Parallel(n_jobs=jobs, batch_size=batch_size, return_as="generator")
    out = []
    for i, res in enumerate(par(delayed(fn)(x) for x in items)):
        out.append(res)
        done(i, res)
    return out
