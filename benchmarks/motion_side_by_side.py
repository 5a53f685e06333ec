"""Issue 20 item 4: path1's trapezoidal move against a jerk-limited move of the same duration, per controller.

    python -m benchmarks.motion_side_by_side            # the table of docs/motion.md (markdown)

path1: -55 -> -10 mm in 0.4 s of l from l = 0.1 s, accel_fraction 0.25 (1500 mm/s^2, 150 mm/s, infinite
jerk at four corners). The commanded move: move_absolute(-10, 150 mm/s, 3000 mm/s^2, 3000 mm/s^2,
60000 mm/s^3) given at t = 0.1 s from rest: 0.3 + 0.05 + 0.05 = 0.4 s, the same duration, the same peak
velocity. Added time: when the last axis stays within drsc_rt.scenario.SETTLE_TOLERANCE_MM of -10 mm,
minus 0.5 s (where both references arrive undelayed). Peak pressure: the largest chamber pressure of
either axis, bar absolute.
"""

from __future__ import annotations

import copy
import sys

import numpy as np

from drsc_rt import scenario as S

MOVE = {"command": "move_absolute", "at_s": 0.1, "position_mm": -10.0, "velocity_mm_s": 150.0}
MOVE |= {"acceleration_mm_s2": 3000.0, "deceleration_mm_s2": 3000.0, "jerk_mm_s3": 60000.0}
MODES = ("independent", "master-slave", "cross-coupled", "drsc")


def run(mode: str, jerk_limited: bool) -> dict:
    data = copy.deepcopy(S.load("path1"))
    data["controller"]["mode"] = mode
    if jerk_limited:
        data["path"] = {"start_mm": -55.0, "start_delay_s": 0.1, "move": [{"to_mm": -55.0, "duration_s": 0.01}]}
        data["commands"] = [dict(MOVE)]
    resolved = S.resolve(data)
    r = S.simulate(resolved)
    settle = S.settle_time(r.t_s, r.x_mm, -10.0, S.SETTLE_TOLERANCE_MM)
    return {
        "max_sync_error_mm": float(r.sync_error_mm.max()),
        "peak_pressure_bar": float(np.nanmax(np.maximum(r.pa_pa, r.pb_pa))) / 1e5,
        "added_time_s": None if settle is None else settle - 0.5,
        "fault": r.controller.fault_message,
    }


def main() -> int:
    print("| controller | move | max sync error (mm) | peak pressure (bar abs) | added time (s) |")
    print("| --- | --- | ---: | ---: | ---: |")
    for mode in MODES:
        for jl in (False, True):
            m = run(mode, jl)
            added = "not settled" if m["added_time_s"] is None else f"{m['added_time_s']:.3f}"
            name = "jerk-limited (command)" if jl else "trapezoid (path1)"
            fault = f" ({m['fault']})" if m["fault"] else ""
            print(f"| {mode} | {name} | {m['max_sync_error_mm']:.3f} | {m['peak_pressure_bar']:.1f} | {added}{fault} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
