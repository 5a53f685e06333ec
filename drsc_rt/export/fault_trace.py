"""Fault traces: the golden runs of the exports fed every kind of bad double (issue 23, item 1). Not RT-safe.

A fault trace is a scenario's closed-loop positions (the golden run's) with, from a given tick on, the
values a sensor, a bus or a bad conversion can deliver: subnormals and signed zeros (in stroke: they go
through the whole control law), then NaN of either sign, +/-inf and the largest doubles (each latches a
fault; the estimators, which run in a fault too, check every one that follows). ``replay`` feeds it to a
fresh controller (the numba kernel) and returns what the C and ST goldens must answer, bit for bit,
without a floating-point exception (tests/test_fp_traps.py, the harnesses' drsc_fpe.h).
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = [
    "TINY_VALUES",
    "BAD_VALUES",
    "TRACE_COMMANDS",
    "command_events",
    "commanded_positions",
    "fault_positions",
    "replay",
    "write_c_golden",
    "write_st_golden",
]

_MAX = sys.float_info.max
_MIN_NORMAL = sys.float_info.min  # 2.2250738585072014e-308
_SUB_MIN = 5e-324  # the least subnormal
#: values inside any stroke: the controller takes them as measurements (both axes get the same one)
TINY_VALUES = (_SUB_MIN, -_SUB_MIN, 1e-310, -1e-310, _MIN_NORMAL, -_MIN_NORMAL, -0.0, 0.0)
#: values no stroke holds: each latches FAULT_NONFINITE_MEASUREMENT or FAULT_OUT_OF_STROKE
BAD_VALUES = (float("nan"), -float("nan"), float("inf"), -float("inf"), _MAX, -_MAX, 1e308, -1e300)


def fault_positions(x_mm: np.ndarray, start: int, tiny_ticks: int = 24) -> np.ndarray:
    """``x_mm`` (ticks, N) with, from tick ``start``, ``tiny_ticks`` ticks of TINY_VALUES (every axis the
    same value, cycling), then BAD_VALUES to the end (axis i at the j-th tick of them BAD_VALUES[(j + 3 i)
    % 8]: axis 1 starts with NaN, axis 2 with -inf, and every axis sees every kind beside every other)."""
    x = np.array(x_mm, dtype=np.float64, copy=True)
    ticks, n = x.shape
    if not 0 <= start < ticks:
        raise ValueError(f"start tick {start} outside the trace's {ticks} ticks")
    for k in range(start, min(ticks, start + tiny_ticks)):
        x[k, :] = TINY_VALUES[(k - start) % len(TINY_VALUES)]
    first_bad = start + tiny_ticks
    for k in range(first_bad, ticks):
        for i in range(n):
            x[k, i] = BAD_VALUES[(k - first_bad + 3 * i) % len(BAD_VALUES)]
    return x


_NAN, _INF = float("nan"), float("inf")
_MOVE = {"command": "move_absolute", "position_mm": -40.0, "velocity_mm_s": 50.0, "acceleration_mm_s2": 250.0,
         "deceleration_mm_s2": 250.0, "jerk_mm_s3": 2500.0, "buffered": False}  # fmt: skip
_BRAKE = {"deceleration_mm_s2": 400.0, "jerk_mm_s3": 4000.0}
#: the commands of a fault trace (issue 23 item 1 over commands; tick of a 3000-tick run, command): valid
#: moves, an aborting one, a halt, a buffered pair, a stop with a move refused while stopped and its
#: release, every kind of bad limit (NaN of either sign, +/-inf, 0, -0, negative, the least subnormal,
#: just outside [MV_LIMIT_MIN, MV_LIMIT_MAX], the largest double) and bad target, each refused (error_id
#: 1-3), and limits at the ends of that range, planned; none may raise a floating-point exception; those
#: after the bad positions are refused (a fault latched). Two ticks apart where the same command FB of the
#: ST face gives them (its Execute falls in between: drsc_rt.export.st._commands_csv)
TRACE_COMMANDS: tuple[tuple[int, dict], ...] = (
    (150, _MOVE),
    (200, {**_MOVE, "velocity_mm_s": _NAN}),
    (202, {**_MOVE, "acceleration_mm_s2": _INF}),
    (204, {**_MOVE, "jerk_mm_s3": 0.0}),
    (206, {**_MOVE, "deceleration_mm_s2": -1.0}),
    (208, {**_MOVE, "position_mm": _NAN}),
    (210, {**_MOVE, "position_mm": -_INF}),
    (212, {**_MOVE, "position_mm": 1e308}),
    (214, {"command": "halt", **_BRAKE, "deceleration_mm_s2": -_NAN}),
    (216, {"command": "halt", **_BRAKE, "jerk_mm_s3": _INF}),
    (218, {"command": "stop", **_BRAKE, "deceleration_mm_s2": -0.0}),
    (220, {**_MOVE, "velocity_mm_s": -_INF, "buffered": True}),
    (260, {**_MOVE, "position_mm": -20.0, "velocity_mm_s": 5e-324}),
    (262, {**_MOVE, "position_mm": -20.0, "jerk_mm_s3": 9.9e-7}),
    (264, {**_MOVE, "position_mm": -20.0, "acceleration_mm_s2": 1.0000001e12}),
    (270, {**_MOVE, "position_mm": -20.0, "velocity_mm_s": 1e-6, "deceleration_mm_s2": 1e-6}),
    (300, {**_MOVE, "position_mm": -30.0}),
    (400, {"command": "halt", **_BRAKE}),
    (500, {**_MOVE, "position_mm": -20.0}),
    (500, {**_MOVE, "position_mm": -45.0, "buffered": True}),
    (505, {**_MOVE, "jerk_mm_s3": -_NAN, "buffered": True}),
    (700, {"command": "stop", **_BRAKE}),
    (750, {**_MOVE, "position_mm": -25.0}),
    (900, {"command": "release_stop"}),
    (950, {**_MOVE, "position_mm": -35.0, "velocity_mm_s": 1.7976931348623157e308,
           "acceleration_mm_s2": 1.7976931348623157e308, "jerk_mm_s3": 1.7976931348623157e308}),
    (960, {**_MOVE, "position_mm": -30.0, "velocity_mm_s": 1e6, "acceleration_mm_s2": 1e12,
           "deceleration_mm_s2": 1e12, "jerk_mm_s3": 1e12}),
    (1000, {"command": "halt", "deceleration_mm_s2": 1e-6, "jerk_mm_s3": 1e12}),
    (1050, {**_MOVE, "position_mm": -45.0, "jerk_mm_s3": 1e-6}),
    (1100, {**_MOVE, "position_mm": -30.0}),
    (1400, {**_MOVE, "position_mm": -50.0, "buffered": True}),
    (2100, {**_MOVE, "position_mm": -30.0}),
    (2400, {**_MOVE, "velocity_mm_s": _NAN}),
    (2450, {**_MOVE}),
    (2701, {**_MOVE}),
)  # fmt: skip


def command_events(ticks: int) -> list[tuple[int, str, dict]]:
    """TRACE_COMMANDS for a run of ``ticks`` (their ticks scaled from 3000), as bundle.replay's events."""
    return [(t * ticks // 3000, "command", c) for t, c in TRACE_COMMANDS if t * ticks // 3000 < ticks]


class _Commands:
    """command_events as the script of drsc_rt.simulation.run_closed_loop (next_tick, give)."""

    def __init__(self, events):
        self.todo = sorted((k, i, c) for i, (k, _kind, c) in enumerate(events))
        self.j = 0

    def next_tick(self, tick: int) -> int | None:
        return self.todo[self.j][0] if self.j < len(self.todo) else None

    def give(self, ctrl, tick: int) -> None:
        from drsc_rt.export.bundle import give_command

        while self.j < len(self.todo) and self.todo[self.j][0] <= tick:
            give_command(ctrl, self.todo[self.j][2])
            self.j += 1


def commanded_positions(resolved: dict, ticks: int, configure=None) -> np.ndarray:
    """The closed loop's positions (ticks, N) with the plant, the trace's commands (command_events) given at
    their ticks: the axes follow the commanded reference, so the commands after them are planned (not
    refused for a following error)."""
    from drsc_rt import scenario as S
    from drsc_rt.simulation import run_closed_loop

    ctrl, plant = S.build(resolved)
    if configure is not None:
        configure(ctrl)
    sc = resolved["scenario"]
    result = run_closed_loop(ctrl, plant, ticks * sc["dt_s"], sc["substeps"], _Commands(command_events(ticks)))
    return np.ascontiguousarray(result.x_mm, dtype=np.float64)


def replay(ctrl, x_mm: np.ndarray, events=None) -> dict:
    """The outputs of ``ctrl`` (a Controller as scenario.build returns it, at its rest state) for every
    row of ``x_mm``, with ``events`` (resets, commands) before their ticks: drsc_rt.export.bundle.replay."""
    from drsc_rt.export.bundle import replay as bundle_replay

    return bundle_replay(ctrl, x_mm, events=events)


def write_c_golden(folder, g: dict) -> None:
    """Replace the golden CSVs of a ``drsc export c`` folder with ``g`` (test/golden_in.csv, _out.csv,
    _commands.csv)."""
    from pathlib import Path

    from drsc_rt.export.bundle import commands_csv, golden_csv

    golden_in, golden_out = golden_csv(g)
    (Path(folder) / "test" / "golden_in.csv").write_text(golden_in)
    (Path(folder) / "test" / "golden_out.csv").write_text(golden_out)
    (Path(folder) / "test" / "golden_commands.csv").write_text(commands_csv(g.get("commands", [])))


def write_st_golden(folder, g: dict, x0: np.ndarray, y0: np.ndarray) -> None:
    """Replace the golden CSVs of a ``drsc export st`` folder with ``g`` (the FB resets at x0, y0)."""
    from pathlib import Path

    from drsc_rt.export.st import golden_csvs

    files = golden_csvs({"x": g["x_mm"], "y": g["y_v"], "tau": g["tau_s"], "l": g["l_s"], "fault": g["fault"],
                         "sync_error": g["sync_error_mm"], "x0": x0, "y0": y0,
                         "commands": g.get("commands", [])})  # fmt: skip
    for name, text in files.items():
        (Path(folder) / "test" / name).write_text(text)


# ----------------------------------------------------------------- the adversarial timing trace

#: the table grid of the timing trace: l = 0 (every start) lies 500 cells into the table, where the
#: forward walk of the cell (before issue 23) took 500 iterations in one step
ADVERSARIAL_L0_S = -2.0
ADVERSARIAL_DL_S = 0.004


def adversarial_scenario() -> dict:
    """path1_learned's rig, path and every option beyond the paper (its own learning off: the table is
    the timing trace's), resolved."""
    from drsc_rt import runs
    from drsc_rt import scenario as S

    data = S.load("path1_learned")
    data["learning"] = {**data.get("learning", {}), "repeat": 1}
    return runs.resolve_case(data)


def adversarial_export(folder) -> dict:
    """Write ``drsc export c`` of adversarial_scenario() with a 512-point table at l0 = -2 s into
    ``folder`` and replace its golden with the timing trace; return the export's summary.

    The trace (3000 ticks, replayed through the numba kernel with the same resets, the golden the
    targets compare bit for bit, test/golden_resets.csv for the resets): the closed loop with the
    table from l = 0 (the cell 500 cells in); at 1200 a reset at rest (l and the cell back to 0, the
    axes mid-move: errors, a hold); at 2000 a fault reset (a cause still there latches again at once);
    from 2300 the fault trace's bad values; at 2700 another fault reset while they go on; and
    TRACE_COMMANDS, test/golden_commands.csv (steps that plan a move, a brake, a queued move, and bad
    limits refused)."""
    from pathlib import Path

    from drsc_rt import scenario as S
    from drsc_rt.export import bundle
    from drsc_rt.export.learned import table_csv

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    resolved = adversarial_scenario()
    n_axes = len(resolved["plant"])
    k = np.arange(512)
    table = np.vstack([0.5 * np.sin(k / 9.0 + i) for i in range(n_axes)])
    src = folder.parent / f"{folder.name}_table.csv"
    src.write_text(table_csv(table, ADVERSARIAL_L0_S, ADVERSARIAL_DL_S))
    summary = bundle.export_c(resolved, folder, learned_file=src)
    ticks = summary["golden_ticks"]

    def configure(ctrl):
        ctrl.set_feedforward(table, ADVERSARIAL_L0_S, ADVERSARIAL_DL_S)

    x = fault_positions(commanded_positions(resolved, ticks, configure), 2300 * ticks // 3000)
    resets = np.array([[1200, 1], [2000, 2], [2700, 2]], dtype=np.int64) * [ticks // 3000 or 1, 1]
    ctrl, plant = S.build(resolved)
    configure(ctrl)
    rest = (np.full(n_axes, float(resolved["path"]["start_mm"])), np.ascontiguousarray(plant.y_rest, dtype=np.float64))
    kinds = {1: "reset", 2: "reset_fault"}
    events = [(int(t), kinds[int(kind)], rest) for t, kind in resets] + command_events(ticks)
    out = replay(ctrl, x, sorted(events, key=lambda e: (e[0], e[1] == "command")))  # resets first in a tick
    write_c_golden(folder, out)
    rows = ["tick,kind"] + [f"{int(t)},{int(kind)}" for t, kind in resets]
    (folder / "test" / "golden_resets.csv").write_text("\n".join(rows) + "\n")
    src.unlink()
    return summary


def main(argv=None) -> int:
    """python -m drsc_rt.export.fault_trace --adversarial DIR: write the timing trace's export."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m drsc_rt.export.fault_trace", description=main.__doc__)
    ap.add_argument("--adversarial", metavar="DIR", required=True, help="the folder to write")
    a = ap.parse_args(argv)
    summary = adversarial_export(a.adversarial)
    print(f"wrote {summary['out']}: the timing trace, {summary['golden_ticks']} ticks (test/golden_resets.csv)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
