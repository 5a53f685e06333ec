"""The batch engine: variants of a scenario, validated first, run on a backend, one row per run. Not RT-safe.

    rows = evaluate("path1", [{"controller.k": 0.25}, {"controller.k": 4.0}], backend=PoolBackend())

``evaluate(base, assignments, backend=None, ...)`` is the whole API a
caller (``drsc sweep``, a tuner) needs: ``base`` a scenario name, path or
resolved dict; ``assignments`` one ``{dotted key: value}`` per run (the
keys may differ from run to run); the rows come back sorted by ``index``,
the position of the run's assignment, whatever the backend and its number
of workers. A row is ``{"index": i, **assignment, **summary}``: every key
of drsc_rt.scenario.summary (so ``added_time_s`` and ``settle_time_s``).

Every variant is built and validated before the first run
(``build_variants``: the same drsc_rt.scenario.resolve as ``drsc
simulate``), so a bad key or value is one ConfigError naming the run, the
key and the value, and nothing has run. Memory (``check_study_memory``):
only each run's summary is kept (a worker drops a run's logs once it is
summarised), so a study needs the logs of one run per worker at a time plus
its rows; both are checked against drsc_rt.simulation.memory_limit before
anything runs.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

from drsc_rt import scenario
from drsc_rt.errors import ConfigError
from drsc_rt.simulation import check_log_memory, log_bytes_per_sample, memory_limit
from drsc_rt.study import spec as _spec
from drsc_rt.study._worker import EXTRA_METRICS
from drsc_rt.study.backends import Backend, SerialBackend

__all__ = [
    "evaluate",
    "run_variants",
    "build_variants",
    "resolve_base",
    "check_study_memory",
    "batches_of",
    "ROW_BYTES",
]

#: Memory one row takes in the parent (a dict of about 20 keys and their values), bytes; measured ~1.5 KB.
ROW_BYTES = 2048
#: Runs per task: enough that a task's ~6 ms runs outweigh its scheduling (a Dask task costs ~1 ms), few
#: enough that every worker gets several tasks (the load balances) and a progress bar moves.
MAX_BATCH = 50


def resolve_base(base) -> dict:
    """A scenario name or path (loaded), raw data or a resolved dict -> the resolved scenario."""
    data = scenario.load(base) if isinstance(base, str) else base
    try:
        return scenario.resolve(copy.deepcopy(data))
    except TypeError as exc:  # as drsc_rt.runs.resolve_case: a value of the wrong TOML type
        raise ConfigError(f"the scenario has a value of the wrong type: {exc}") from None


def _describe(assignment: dict) -> str:
    text = ", ".join(f"{k} = {v!r}" for k, v in assignment.items())
    return text if len(text) <= 160 else text[:157] + "..."


_ATOMS = (str, int, float, bool, type(None))


def _copy_tree(node):
    """A copy of a scenario's tables: new dicts and lists, the same (immutable) leaves; anything else deep-copied.

    What copy.deepcopy gives for TOML data, at a quarter of its cost (no memo: a scenario shares no node).
    """
    if type(node) is dict:
        return {k: v if type(v) in _ATOMS else _copy_tree(v) for k, v in node.items()}
    if type(node) is list:
        return [v if type(v) in _ATOMS else _copy_tree(v) for v in node]
    return node if type(node) in _ATOMS else copy.deepcopy(node)


def build_variants(base: dict, assignments: list[dict]) -> list[dict]:
    """The resolved scenario of every assignment, all validated before returning (ConfigError at the first bad).

    ``base`` is resolved; each variant is a copy with its keys set and
    resolved again, so every range and cross-check of ``drsc simulate``
    applies (RK4 step, loop sampling, path inside the stroke, ...).
    """
    keys_checked: set[str] = set()
    out = []
    for index, assignment in enumerate(assignments):
        variant = _copy_tree(base)
        for key, value in assignment.items():
            if key not in keys_checked:
                _spec.check_key(base, key)
                keys_checked.add(key)
            _spec.set_key(variant, key, value)
        try:
            out.append(scenario.resolve(variant))
        except ConfigError as exc:
            raise ConfigError(f"run {index} ({_describe(assignment)}): {exc}") from None
        except TypeError:  # a text where a number belongs, e.g. controller.k=fast
            raise ConfigError(f"run {index} ({_describe(assignment)}): a value of the wrong type") from None
    return out


def check_study_memory(variants: list[dict], workers: int) -> None:
    """Refuse (one-line ConfigError) a study whose rows, or whose concurrent runs' logs, would not fit.

    The logs: the longest variant's (drsc_rt.scenario.check_memory's
    estimate) times the runs held at once (one per local worker); the rows:
    ROW_BYTES each. Remote Dask workers check their own runs (each batch's
    longest, _worker.run_batch).
    """
    if not variants:
        return
    longest = max(variants, key=lambda r: r["scenario"]["duration_s"] / r["scenario"]["dt_s"] * len(r["plant"]))
    sc = longest["scenario"]
    n_axes = len(longest["plant"])
    check_log_memory(
        int(round(sc["duration_s"] / sc["dt_s"])) * max(1, workers),
        n_axes,
        log_bytes_per_sample(n_axes),
        sc["dt_s"],
        what=f"the study's longest run ({sc['name']!r}) on {workers} worker(s) at a time",
    )
    need = len(variants) * ROW_BYTES
    limit, source = memory_limit()
    if need > limit:
        raise ConfigError(
            f"the study's {len(variants)} rows would need about {need / 1e9:.1f} GB (only summaries are kept, "
            f"{ROW_BYTES} bytes per run) but the limit is {limit / 1e9:.1f} GB ({source}): plan fewer runs"
        )


def batches_of(items: list, workers: int, batch_size: int | None = None) -> list[list]:
    """``items`` cut into batches: ``batch_size`` each; by default about 4 per worker (at most MAX_BATCH runs),
    then smaller towards the end, so the workers finish together.

    The default tail: once fewer than two rounds of full batches are left,
    each batch is half of what is left per worker (down to one run),
    so the last worker to finish waits for a run or two, not for a whole
    batch of 50 (0.4 s of path1) while the others idle.
    """
    if batch_size is not None:
        return [items[i : i + batch_size] for i in range(0, len(items), batch_size)]
    workers = max(1, workers)
    size = max(1, min(MAX_BATCH, math.ceil(len(items) / (4 * workers))))
    out, i = [], 0
    while i < len(items):
        left = len(items) - i
        n = size if left >= 2 * size * workers else max(1, min(size, math.ceil(left / (2 * workers))))
        out.append(items[i : i + n])
        i += n
    return out


def evaluate(
    base,
    assignments: list[dict],
    *,
    backend: Backend | None = None,
    batch_size: int | None = None,
    settle_tolerance_mm: float = scenario.SETTLE_TOLERANCE_MM,
    progress: Callable[[int], None] | None = None,
    extra: tuple[str, ...] = (),
) -> list[dict]:
    """Run one variant of ``base`` per assignment; return the rows sorted by index (module docstring).

    ``backend``: SerialBackend (the default), PoolBackend, DaskBackend; it
    is not closed here, so a caller may evaluate again on warm workers.
    ``progress(n)`` is called with the number of runs of each batch as it
    completes. ``extra``: figures beyond the summary, by name of
    drsc_rt.study._worker.EXTRA_METRICS (``("saturated_time_s",)``: the
    tuner's). Raises ConfigError (nothing has run) for a bad variant or a
    study that would not fit in memory.
    """
    variants = build_variants(resolve_base(base), assignments)
    backend = backend if backend is not None else SerialBackend()
    check_study_memory(variants, backend.workers if backend.local else 1)
    return run_variants(
        variants,
        assignments,
        backend=backend,
        batch_size=batch_size,
        settle_tolerance_mm=settle_tolerance_mm,
        progress=progress,
        extra=extra,
    )


def run_variants(
    variants: list[dict],
    assignments: list[dict],
    *,
    backend: Backend,
    batch_size: int | None = None,
    settle_tolerance_mm: float = scenario.SETTLE_TOLERANCE_MM,
    progress: Callable[[int], None] | None = None,
    extra: tuple[str, ...] = (),
) -> list[dict]:
    """``evaluate`` of variants ``build_variants`` already gave (for a caller that checks before it starts).

    Interrupted (KeyboardInterrupt, or drsc_rt._interrupt.Terminated for SIGTERM), the exception carries
    the rows of the runs that finished as ``exc.rows`` (in run order) before it propagates."""
    batches = batches_of(list(enumerate(variants)), max(1, backend.workers or 1), batch_size)
    rows: list[dict | None] = [None] * len(variants)
    unknown = [name for name in extra if name not in EXTRA_METRICS]
    if unknown:
        raise ConfigError(f"unknown extra figure {unknown[0]!r}; known: {', '.join(EXTRA_METRICS)}")
    # without an extra figure, the call every backend has always taken (a Backend of a caller's own too)
    if extra:
        completed = backend.run_batches(batches, settle_tolerance_mm, tuple(extra))
    else:
        completed = backend.run_batches(batches, settle_tolerance_mm)
    try:
        for results in completed:
            for index, summary in results:
                rows[index] = {"index": index, **assignments[index], **summary}
            if progress is not None:
                progress(len(results))
    except KeyboardInterrupt as exc:  # SIGINT, or SIGTERM as drsc_rt._interrupt.Terminated
        exc.rows = [r for r in rows if r is not None]  # the runs that finished, in run order, for the caller to keep
        raise
    return rows  # type: ignore[return-value]
