"""Figure 5: the HIL real-time loop at 1 and 4 kHz in-process, next to a bare C loop run just before it.

One run each (10 s; 2 s in short mode) of ``hil.run.run_hil`` in real-time
mode, at 1 and 4 kHz, with and without SCHED_FIFO 80 + mlockall: SYNC
lateness (sent minus its absolute deadline), deadline misses and the
cycle's work time, also as a ratio to the period (``work_ratio``, both of
the same run: benchmarks/report.py's guard on it is a ratio). Right
before each, ``hil/bare_loop.c`` (compiled here with the system ``cc``) runs
at the same period, for the same duration, with the same scheduling and the
same wait (sleep to the deadline minus the HIL's spin, then spin): the
host's own floor, measured in the same run. On this shared VM the tails are
the host's; the HIL's are read against the bare loop's, never as absolute
figures. Where there is no compiler the baseline is missing and says why;
where SCHED_FIFO is not permitted the second case is skipped with the
reason. Timing is the figure, never an assert.
"""

from __future__ import annotations

import os

import pytest

from benchmarks.workloads import short_mode
from hil.bench_realtime import BareLoopUnavailable, build_bare_loop, measure, scenario_at_rate

PRIORITY = 80


@pytest.fixture(scope="module")
def bare_loop(tmp_path_factory):
    """(executable, None) or (None, why it is missing)."""
    try:
        return build_bare_loop(tmp_path_factory.mktemp("bare_loop")), None
    except BareLoopUnavailable as exc:
        return None, str(exc)


@pytest.mark.parametrize("rate_khz", [1.0, 4.0], ids=["1kHz", "4kHz"])
@pytest.mark.parametrize("rt_priority", [0, PRIORITY], ids=["sleep+spin", f"sched_fifo_{PRIORITY}"])
def test_hil_realtime_loop(benchmark, bare_loop, rt_priority, rate_khz):
    duration = 2.0 if short_mode() else 10.0
    resolved = scenario_at_rate("path1", rate_khz, duration)
    exe, bare_missing = bare_loop
    holder = {}

    def run():
        holder["row"] = measure(resolved, rt_priority, exe)

    benchmark.pedantic(run, rounds=1, iterations=1)
    row = holder["row"]
    if row["hil"] is None:  # SCHED_FIFO not permitted on this machine: say so, the other case still runs
        pytest.skip(row["hil_error"])
    s = row["hil"]
    bare = row["bare"]
    impl = "sleep+spin" if not rt_priority else f"SCHED_FIFO {PRIORITY} + mlockall"
    if rate_khz != 1.0:
        impl += f" {rate_khz:g} kHz"
    work = s["cycle_time_us"]
    benchmark.extra_info.update(
        figure="hil_realtime",
        impl=impl,
        duration_s=duration,
        rate_khz=row["rate_khz"],
        cycles=s["cycles"],
        deadline_misses=s["deadline_misses"],
        frames_lost=s["frames_lost"],
        lateness_us=s["lateness_us"],
        cycle_time_us=work,
        period_us=row["period_us"],
        # the cycle's work over the period, both of this run: the figure report.GUARDS checks (not a time)
        work_ratio={q: work[q] / row["period_us"] for q in ("p50", "p99")} if work else None,
        bus_load_percent=s["bus_load_percent"],
        fault=s["fault"],
        load_average=[row["load_before"], row["load_after"]],
        steal_ms=row["steal_ms"],
        bare_loop=(
            {k: bare[k] for k in ("policy", "sched_fifo", "not_permitted", "spin_us", "cycles", "lateness_us")}
            if bare is not None
            else {"missing": row["bare_error"] or bare_missing}
        ),
        cpus=os.cpu_count(),
    )
