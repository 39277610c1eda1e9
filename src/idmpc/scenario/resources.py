"""Resource guards: estimate a run's memory before allocating it, refuse what cannot fit.

The estimates are deliberately simple upper-side counts of the largest arrays a run
holds at once (signals, regressors and simulations of one Monte Carlo run per process,
the design's information basis, the multisine grid); they exist to turn an allocation
that would abort the process, or swap for an hour, into an immediate, explained refusal
(exit 2) that names the fields to reduce.
"""

from __future__ import annotations

from idmpc.errors import ResourceError

__all__ = ["available_memory", "check_design_resources", "check_memory"]


def available_memory() -> int:
    """Bytes of memory available to a new allocation (Linux MemAvailable; else physical memory)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        import os

        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):   # pragma: no cover - exotic platforms
        return 1 << 62


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def check_memory(estimate: float, what: str, fields: str, max_memory_gb: float | None = None) -> None:
    """Raise :class:`ResourceError` when ``estimate`` bytes exceed the limit.

    The limit is ``max_memory_gb`` (``--max-memory``) or the machine's available memory.
    """
    if max_memory_gb is not None and not max_memory_gb > 0:
        raise ResourceError(f"--max-memory must be > 0 GB, got {max_memory_gb}", field="--max-memory")
    limit = max_memory_gb * 1e9 if max_memory_gb is not None else available_memory()
    if estimate > limit:
        source = "--max-memory" if max_memory_gb is not None else "the memory available on this machine"
        raise ResourceError(f"{what} needs about {_gb(estimate)}, more than {source} ({_gb(limit)}); "
                            f"reduce {fields}" + ("" if max_memory_gb is not None else
                                                   " or raise --max-memory if you know better"),
                            field=fields.split(",")[0].strip())


def design_memory(scenario, runs: int, jobs: int = 1) -> float:
    """Estimated peak bytes of :func:`~idmpc.studies.design_experiment` for ``scenario``."""
    m, ex, d = scenario.model, scenario.experiment, scenario.design
    k = max(m.n_params, 1)
    N = ex.N
    # input, output, noise, predictions, regressors/Jacobian (k columns) and their copies
    per_run = 8.0 * N * (4 * k + 24)
    procs = max(int(jobs), 1) if isinstance(jobs, int) and jobs > 0 else 2
    signal = 8.0 * N * 8                              # realization, its spectrum estimate
    if d.family == "multisine":
        lines = (d.period or N) // 2 + 1
        design = 8.0 * lines * k * k * 6              # one information matrix per line, SDP copies
    else:
        # measured: cvxpy's canonicalization of the (order+1)² Toeplitz/trace constraints holds
        # ~16 (order+1)⁴ bytes (order 100: 1.6 GB; order 200: over 20 GB)
        design = 8.0 * (d.order + 1) * k * k * 6 + 16.0 * (d.order + 1) ** 4
    return signal + design + (per_run * procs if runs else per_run)


def check_design_resources(scenario, *, runs: int, jobs: int = 1, max_memory: float | None = None) -> None:
    """Refuse a design run whose memory estimate exceeds the limit (see :func:`check_memory`)."""
    est = design_memory(scenario, runs, jobs)
    fields = "experiment.N" + (", design.period" if scenario.design.family == "multisine" else
                               ", design.order")
    check_memory(est, f"the design of {scenario.name!r} (N = {scenario.experiment.N})", fields, max_memory)
