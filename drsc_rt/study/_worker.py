"""What a worker runs: one batch of resolved variants -> one summary per run. Not RT-safe.

Imported by every backend's workers (a pool's spawned process, a Dask
worker), so it imports nothing heavy at module level: numba and the
kernels come in on the first ``run_batch`` or ``warm_up``, after
``init_worker`` has set NUMBA_CACHE_DIR, so a worker loads the compiled
kernels from the cache instead of compiling them.

Only the summary of a run is kept (drsc_rt.scenario.summary): its logs
are dropped as soon as it has been summarised, so a worker holds one run's
logs at a time, whatever the number of runs.
"""

from __future__ import annotations

import os

__all__ = ["init_worker", "warm_up", "run_batch"]

_warm = False


def init_worker(numba_cache_dir: str | None) -> None:
    """A pool worker's initializer: NUMBA_CACHE_DIR as the parent's (before numba is imported), then warm up."""
    if numba_cache_dir:
        os.environ["NUMBA_CACHE_DIR"] = numba_cache_dir
    warm_up()


def warm_up() -> str:
    """Load (or, the first time on a machine, compile) the closed-loop kernels once in this process.

    Runs 10 ms of path1; later calls return at once. Returns where numba caches (for a check).
    """
    global _warm
    if not _warm:
        from drsc_rt import scenario

        resolved = scenario.resolve(scenario.load("path1"))
        resolved["scenario"]["duration_s"] = 0.01
        scenario.summary(scenario.simulate(resolved))
        _warm = True
    return os.environ.get("NUMBA_CACHE_DIR", "")


def run_batch(batch: list[tuple[int, dict]], settle_tolerance_mm: float) -> list[tuple[int, dict]]:
    """Simulate each ``(index, resolved scenario)`` of ``batch``; return ``(index, summary)`` in the same order."""
    from drsc_rt import scenario

    warm_up()
    out = []
    for index, resolved in batch:
        result = scenario.simulate(resolved)
        out.append((index, scenario.summary(result, settle_tolerance_mm=settle_tolerance_mm)))
        del result  # the logs go now: only the summary is kept
    return out
