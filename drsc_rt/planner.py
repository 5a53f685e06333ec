"""Reference planner: rest-to-rest moves -> SEGMENT records for the step kernel.

A path starts at rest at ``start_mm``; each move goes to ``to_mm`` in
``duration_s`` (in the l-domain) with a symmetric, piecewise-constant
acceleration: it accelerates for ``accel_fraction * duration_s``, cruises,
and decelerates for the same time (``accel_fraction = 0.5`` is a triangular
velocity profile). After a move the path dwells ``dwell_s`` at rest. The
first move starts at l = ``start_delay_s``. Not RT-safe (runs at configure
time); the kernel evaluates the segments with ``_kernels.path_eval``.
"""

from __future__ import annotations

import math

import numpy as np

from drsc_rt.errors import ConfigError
from drsc_rt.layout import SEGMENT

__all__ = ["build_segments", "resolve_path", "MOVE_KEYS"]

MOVE_KEYS = ("to_mm", "duration_s", "accel_fraction", "dwell_s")


def _num(where: str, value, lo: float, hi: float, unit: str, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ConfigError(f"{where} must be a finite number in {unit}, got {value!r}")
    v = float(value)
    if (v <= lo if lo_open else v < lo) or v > hi:
        rel = ">" if lo_open else ">="
        raise ConfigError(f"{where} = {value!r} {unit} is out of range: allowed {rel} {lo:g} and <= {hi:g} {unit}")
    return v


def build_segments(start_mm: float, start_delay_s: float, moves: list[dict]) -> np.ndarray:
    """Return a SEGMENT array for the path; raise ConfigError on a bad move.

    Every move becomes one moving segment, and every dwell (and the start
    delay) one segment at rest, so the kernel knows the path is at rest when
    both l-derivatives are zero.
    """
    if not moves:
        raise ConfigError("path.move: at least one move is required")
    rows = []
    l_s = 0.0
    x = float(start_mm)
    if start_delay_s > 0.0:
        rows.append((0.0, start_delay_s, x, x, 0.0, 0.0, 0.0))
        l_s = start_delay_s
    for n, mv in enumerate(moves, start=1):
        where = f"path.move[{n}]"
        unknown = sorted(set(mv) - set(MOVE_KEYS))
        if unknown:
            raise ConfigError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(MOVE_KEYS)}")
        if "to_mm" not in mv or "duration_s" not in mv:
            raise ConfigError(f"{where}: to_mm (mm) and duration_s (s) are required")
        to = _num(f"{where}.to_mm", mv["to_mm"], -1e5, 1e5, "mm")
        T = _num(f"{where}.duration_s", mv["duration_s"], 0.0, 1e6, "s", lo_open=True)
        frac = _num(f"{where}.accel_fraction", mv.get("accel_fraction", 0.25), 0.0, 0.5, "(fraction of duration)", True)
        dwell = _num(f"{where}.dwell_s", mv.get("dwell_s", 0.0), 0.0, 1e6, "s")
        ta = frac * T
        dist = to - x
        # distance = a ta^2 + a ta (T - 2 ta) = a ta (T - ta)
        acc = dist / (ta * (T - ta))
        rows.append((l_s, l_s + T, x, to, ta, acc, acc * ta))
        l_s += T
        x = to
        if dwell > 0.0:
            rows.append((l_s, l_s + dwell, x, x, 0.0, 0.0, 0.0))
            l_s += dwell
    return np.array(rows, dtype=SEGMENT)


def resolve_path(table: dict) -> dict:
    """Validated, complete ``[path]`` table: start_mm, start_delay_s and every move's keys."""
    if not isinstance(table, dict):
        raise ConfigError("path must be a table with start_mm, start_delay_s and [[path.move]]")
    unknown = sorted(set(table) - {"start_mm", "start_delay_s", "move"})
    if unknown:
        raise ConfigError(f"path: unknown key {unknown[0]!r}; allowed: start_mm, start_delay_s, move")
    if "start_mm" not in table:
        raise ConfigError("path.start_mm (mm, the rest position at t = 0) is required")
    moves = table.get("move", [])
    if not isinstance(moves, list) or not all(isinstance(m, dict) for m in moves):
        raise ConfigError("path.move must be an array of tables ([[path.move]])")
    out = {
        "start_mm": _num("path.start_mm", table["start_mm"], -1e5, 1e5, "mm"),
        "start_delay_s": _num("path.start_delay_s", table.get("start_delay_s", 0.1), 0.0, 1e6, "s"),
        "move": [],
    }
    build_segments(out["start_mm"], out["start_delay_s"], moves)  # validates every move
    for mv in moves:
        out["move"].append(
            {
                "to_mm": float(mv["to_mm"]),
                "duration_s": float(mv["duration_s"]),
                "accel_fraction": float(mv.get("accel_fraction", 0.25)),
                "dwell_s": float(mv.get("dwell_s", 0.0)),
            }
        )
    return out
