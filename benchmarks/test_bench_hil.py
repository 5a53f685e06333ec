"""Figure 5: the HIL real-time loop at 1 kHz on the virtual bus, with and without SCHED_FIFO.

One run each (10 s; 2 s in short mode) of ``hil.run.run_hil`` in real-time
mode: SYNC lateness (sent minus its absolute deadline) and deadline misses.
Plain sleep-then-spin is the alternative measured in the same run. Where
SCHED_FIFO is not permitted the second run is skipped with the reason.
Timing is the figure, never an assert.
"""

from __future__ import annotations

import pytest

from benchmarks.workloads import short_mode
from drsc_rt import scenario as S
from hil.errors import RealtimeError
from hil.run import hil_summary, prepare, run_hil

PRIORITY = 80


@pytest.mark.parametrize("rt_priority", [None, PRIORITY], ids=["sleep+spin", f"sched_fifo_{PRIORITY}"])
def test_hil_realtime_loop(benchmark, rt_priority):
    duration = 2.0 if short_mode() else 10.0
    resolved = prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=duration)))
    holder = {}

    def run():
        try:
            holder["summary"] = hil_summary(run_hil(resolved, mode="realtime", rt_priority=rt_priority))
        except RealtimeError as exc:  # not permitted on this machine: say so, measure the rest
            holder["error"] = str(exc)

    benchmark.pedantic(run, rounds=1, iterations=1)
    if "error" in holder:
        pytest.skip(f"SCHED_FIFO not permitted here: {holder['error']}")
    s = holder["summary"]
    impl = "sleep+spin" if rt_priority is None else f"SCHED_FIFO {PRIORITY} + mlockall"
    benchmark.extra_info.update(
        figure="hil_realtime",
        impl=impl,
        duration_s=duration,
        cycles=s["cycles"],
        deadline_misses=s["deadline_misses"],
        frames_lost=s["frames_lost"],
        lateness_us=s["lateness_us"],
        bus_load_percent=s["bus_load_percent"],
    )
