"""What a worker runs: one batch of resolved variants -> one summary per run. Not RT-safe.

Imported by every backend's workers (a pool's forked or spawned process, a
Dask worker), so it imports nothing heavy at module level: numba and the
kernels come in on the first ``run_batch`` or ``warm_up``, after
``init_worker`` has set NUMBA_CACHE_DIR, so a worker loads the compiled
kernels from the cache instead of compiling them.

Each run is drsc_rt.runs.run_case's, the one drsc simulate makes (learning
included). Only the summary of a run is kept (drsc_rt.scenario.summary): its logs
are dropped as soon as it has been summarised, so a worker holds one run's
logs at a time, whatever the number of runs.
"""

from __future__ import annotations

import os
import signal

__all__ = ["init_worker", "warm_up", "run_batch", "saturated_time_s", "EXTRA_METRICS"]

_warm = False


def init_worker(numba_cache_dir: str | None) -> None:
    """A pool worker's initializer: NUMBA_CACHE_DIR as the parent's (before numba is imported), SIGTERM's
    default action (a forked worker inherits the parent's handler), then warm up (a forked worker: done)."""
    if numba_cache_dir:
        os.environ["NUMBA_CACHE_DIR"] = numba_cache_dir
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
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


def saturated_time_s(result) -> float:
    """Time during which at least one axis's valve command sits at its limit +/- ``command_max_v``, s.

    The limit is the controller's (``controller.axisN.command_max_v``): the
    command is clamped to it, so a saturated sample equals it (to 1e-9 of it).
    """
    import numpy as np

    ctrl = result.meta["controller"]
    n_axes = result.command_v.shape[1]
    limit = np.array([ctrl[f"axis{i}"]["command_max_v"] for i in range(1, n_axes + 1)])
    at_limit = np.any(np.abs(result.command_v) >= limit * (1.0 - 1e-9), axis=1)
    return float(np.count_nonzero(at_limit) * result.meta["scenario"]["dt_s"])


#: Figures a caller may ask for beyond the summary (``run_batch(..., extra=NAMES)``), by row key. The
#: tuner (drsc_rt.study.tune) needs the saturated time for its constraint; a sweep asks for none, so its
#: rows are exactly the summary's keys.
EXTRA_METRICS = {"saturated_time_s": saturated_time_s}


def _samples(resolved: dict) -> float:
    """Log samples x axes of a run: the batch's largest needs the most memory (a study's variants share
    their axes; scenario.check_memory has the bytes per sample)."""
    return resolved["scenario"]["duration_s"] / resolved["scenario"]["dt_s"] * len(resolved["plant"])


def run_batch(
    batch: list[tuple[int, dict]], settle_tolerance_mm: float, extra: tuple[str, ...] = ()
) -> list[tuple[int, dict]]:
    """Run each ``(index, resolved scenario)`` of ``batch`` as drsc simulate does; return ``(index, summary)`` in order.

    A scenario with ``[learning] repeat > 1`` runs its cycles (drsc_rt.runs.run_case); its row is the
    last cycle's summary, with ``cycles`` the number of cycles run (a list of dicts is no table cell).

    ``extra``: names of EXTRA_METRICS added to each summary (computed from
    the run's logs before they are dropped).
    """
    from drsc_rt import runs, scenario

    warm_up()
    if batch:  # the memory once per batch, for its longest run (a worker holds one run's logs at a time)
        scenario.check_memory(max((r for _, r in batch), key=_samples))
    out = []
    for index, resolved in batch:
        # the run drsc simulate makes, [learning]'s cycles included (drsc_rt.runs)
        result, summary = runs.run_case(resolved, memory_checked=True, settle_tolerance_mm=settle_tolerance_mm)
        if "cycles" in summary:  # a row holds scalars: the cycles it ran, the summary is the last one's
            summary["cycles"] = len(summary["cycles"])
        for name in extra:
            summary[name] = EXTRA_METRICS[name](result)
        out.append((index, summary))
        del result  # the logs go now: only the summary is kept
    return out
