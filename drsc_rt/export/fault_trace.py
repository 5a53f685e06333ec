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

__all__ = ["TINY_VALUES", "BAD_VALUES", "fault_positions", "replay", "write_c_golden", "write_st_golden"]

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


def replay(ctrl, x_mm: np.ndarray) -> dict[str, np.ndarray]:
    """The outputs of ``ctrl`` (a Controller as scenario.build returns it, at its rest state) for every
    row of ``x_mm``: the dict of drsc_rt.export.bundle.golden_run (x_mm, y_v, tau_s, l_s, fault)."""
    ticks, n = x_mm.shape
    out = {"x_mm": np.ascontiguousarray(x_mm), "y_v": np.zeros((ticks, n)), "tau_s": np.zeros(ticks)}
    out["l_s"] = np.zeros(ticks)
    out["fault"] = np.zeros(ticks, dtype=np.int64)
    y = np.zeros(n)
    state = ctrl.state
    for k in range(ticks):
        out["fault"][k] = ctrl.kernel(*ctrl.arrays, np.ascontiguousarray(x_mm[k]), y)
        out["y_v"][k] = y
        out["tau_s"][k] = state[0]["tau_s"]
        out["l_s"][k] = state[0]["l_s"]
    return out


def write_c_golden(folder, g: dict) -> None:
    """Replace the golden CSVs of a ``drsc export c`` folder with ``g`` (test/golden_in.csv, _out.csv)."""
    from pathlib import Path

    from drsc_rt.export.bundle import golden_csv

    golden_in, golden_out = golden_csv(g)
    (Path(folder) / "test" / "golden_in.csv").write_text(golden_in)
    (Path(folder) / "test" / "golden_out.csv").write_text(golden_out)


def write_st_golden(folder, g: dict, x0: np.ndarray, y0: np.ndarray) -> None:
    """Replace the golden CSVs of a ``drsc export st`` folder with ``g`` (the FB resets at x0, y0)."""
    from pathlib import Path

    from drsc_rt.export.st import golden_csvs

    files = golden_csvs({"x": g["x_mm"], "y": g["y_v"], "tau": g["tau_s"], "l": g["l_s"], "fault": g["fault"],
                         "x0": x0, "y0": y0})  # fmt: skip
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
    axes mid-move: errors, a hold); at 2000 a fault reset with its cause still there (the hold latches
    again at once); from 2300 the fault trace's bad values; at 2700 another fault reset while they go on."""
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

    x = bundle.golden_run(resolved, ticks, configure=configure)["x_mm"]
    x = fault_positions(x, 2300 * ticks // 3000)
    resets = np.array([[1200, 1], [2000, 2], [2700, 2]], dtype=np.int64) * [ticks // 3000 or 1, 1]
    ctrl, _ = S.build(resolved)
    configure(ctrl)
    rest_x = np.full(n_axes, float(resolved["path"]["start_mm"]))
    rest_y = np.ascontiguousarray(S.build(resolved)[1].y_rest, dtype=np.float64)
    out = {"x_mm": x, "y_v": np.zeros_like(x), "tau_s": np.zeros(ticks), "l_s": np.zeros(ticks)}
    out["fault"] = np.zeros(ticks, dtype=np.int64)
    y = np.zeros(n_axes)
    todo = {int(t): int(kind) for t, kind in resets}
    for t in range(ticks):
        if todo.get(t) == 1:
            ctrl.reset(rest_x, rest_y)
        elif todo.get(t) == 2:
            ctrl.reset_fault()
        out["fault"][t] = ctrl.kernel(*ctrl.arrays, np.ascontiguousarray(x[t]), y)
        out["y_v"][t] = y
        out["tau_s"][t] = ctrl.state[0]["tau_s"]
        out["l_s"][t] = ctrl.state[0]["l_s"]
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
