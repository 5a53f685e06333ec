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
