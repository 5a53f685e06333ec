"""Benchmark (not a test): real-time HIL at 1 kHz on the virtual bus, with and without SCHED_FIFO.

    python3 -m hil.bench_realtime [--duration 10] [--priority 80] [--scenario path1]

Prints the SYNC lateness (sent minus absolute deadline) and the cycle's work
time (SYNC -> TPDOs -> step -> RPDOs, in-process drives included) as
p50 / p99 / p99.9 / max in us, the cycles over 1 ms late, deadline misses and
the bus load. Timing depends on the machine and its load: figures, not asserts.
"""

from __future__ import annotations

import argparse
import json

from drsc_rt import scenario as S
from hil.errors import RealtimeError
from hil.run import hil_summary, prepare, run_hil


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--priority", type=int, default=80)
    ap.add_argument("--scenario", default="path1")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    r = prepare(S.resolve(S.apply_overrides(S.load(args.scenario), duration_s=args.duration)))
    rows = {}
    for label, prio in (("sleep+spin", None), (f"SCHED_FIFO {args.priority} + mlockall", args.priority)):
        try:
            s = hil_summary(run_hil(r, mode="realtime", rt_priority=prio))
        except RealtimeError as exc:
            print(f"{label}: not permitted here: {exc}")
            continue
        rows[label] = {
            k: s[k]
            for k in (
                "cycles",
                "deadline_misses",
                "frames_lost",
                "lateness_us",
                "cycle_time_us",
                "bus_load_percent",
                "fault",
            )
        }
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{args.scenario}, {args.duration:g} s at 1 kHz, virtual bus, drives in-process (one thread)")
    print(f"{'':34} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>8} {'>1ms':>5} {'misses':>6}")
    for label, row in rows.items():
        for what in ("lateness_us", "cycle_time_us"):
            v = row[what]
            print(
                f"{label + ' ' + what.split('_')[0]:34} {v['p50']:8.1f} {v['p99']:8.1f} {v['p99.9']:8.1f} "
                f"{v['max']:8.1f} {v['over_1ms']:5d} {row['deadline_misses'] if what == 'lateness_us' else '':>6}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
