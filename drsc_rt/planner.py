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
from drsc_rt.fields import Field
from drsc_rt.layout import SEGMENT

__all__ = ["build_segments", "resolve_path", "PATH_FIELDS", "MOVE_FIELDS", "MOVE_KEYS"]

REQUIRED = math.nan  # the default of a key that has none: it must be given

PATH_FIELDS: dict[str, Field] = {
    "start_mm": Field(REQUIRED, "mm", -1e5, 1e5, "rest position of every axis at t = 0 (mid-stroke = 0), required"),
    "start_delay_s": Field(0.1, "s", 0.0, 1e6, "time at rest before the first move"),
}

MOVE_FIELDS: dict[str, Field] = {
    "to_mm": Field(REQUIRED, "mm", -1e5, 1e5, "end position of the move, required"),
    "duration_s": Field(REQUIRED, "s", 0.0, 1e6, "duration of the move in l, required", True),
    "accel_fraction": Field(
        0.25,
        "(fraction of duration)",
        0.0,
        0.5,
        "share of duration_s accelerating, as long braking; 0.5 = triangle",
        True,
    ),
    "dwell_s": Field(0.0, "s", 0.0, 1e6, "time at rest after the move"),
}

MOVE_KEYS = tuple(MOVE_FIELDS)


def _num(where: str, value, f: Field) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ConfigError(f"{where} must be a finite number in {f.unit}, got {value!r}")
    v = float(value)
    if (v <= f.lo if f.lo_open else v < f.lo) or v > f.hi:
        rel = ">" if f.lo_open else ">="
        raise ConfigError(
            f"{where} = {value!r} {f.unit} is out of range: allowed {rel} {f.lo:g} and <= {f.hi:g} {f.unit}"
        )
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
        f = MOVE_FIELDS
        to = _num(f"{where}.to_mm", mv["to_mm"], f["to_mm"])
        T = _num(f"{where}.duration_s", mv["duration_s"], f["duration_s"])
        frac = _num(
            f"{where}.accel_fraction", mv.get("accel_fraction", f["accel_fraction"].default), f["accel_fraction"]
        )
        dwell = _num(f"{where}.dwell_s", mv.get("dwell_s", f["dwell_s"].default), f["dwell_s"])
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
        "start_mm": _num("path.start_mm", table["start_mm"], PATH_FIELDS["start_mm"]),
        "start_delay_s": _num(
            "path.start_delay_s",
            table.get("start_delay_s", PATH_FIELDS["start_delay_s"].default),
            PATH_FIELDS["start_delay_s"],
        ),
        "move": [],
    }
    build_segments(out["start_mm"], out["start_delay_s"], moves)  # validates every move
    for mv in moves:
        out["move"].append({key: float(mv.get(key, f.default)) for key, f in MOVE_FIELDS.items()})
    return out
