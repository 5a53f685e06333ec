"""Fault codes of the step kernel and the messages the Python layer shows.

The kernel never raises: it ORs one of these bits into ``CTRL_STATE.fault``,
records the axis and the tick, commands every axis to its safe command
(``AXIS_PARAMS.safe_command_v``, valve centred by default) and keeps doing so
until ``reset_fault`` is called. ``step`` returns the latched fault bits
(0 = running normally).
"""

from __future__ import annotations

__all__ = [
    "FAULT_NONE",
    "FAULT_NONFINITE_MEASUREMENT",
    "FAULT_OUT_OF_STROKE",
    "FAULT_SYNC_ERROR",
    "FAULT_NONFINITE_INTERNAL",
    "FAULT_BAD_ARGUMENT",
    "fault_message",
]

FAULT_NONE = 0
FAULT_NONFINITE_MEASUREMENT = 1  # a measured position is NaN or inf
FAULT_OUT_OF_STROKE = 2  # a measured position is outside [x_min_mm, x_max_mm]
FAULT_SYNC_ERROR = 4  # max pairwise |x_i - x_j| above sync_error_limit_mm
FAULT_NONFINITE_INTERNAL = 8  # a command or the delay came out non-finite
FAULT_BAD_ARGUMENT = 16  # step() was given arrays shorter than n_axes (or segments than n_segments)

_TEXT = {
    FAULT_NONFINITE_MEASUREMENT: "measured position is not finite (NaN or inf)",
    FAULT_OUT_OF_STROKE: "measured position is outside the stroke window",
    FAULT_SYNC_ERROR: "synchronisation error exceeded sync_error_limit_mm",
    FAULT_NONFINITE_INTERNAL: "controller computed a non-finite value",
    FAULT_BAD_ARGUMENT: "step() was called with arrays shorter than the number of axes or of path segments",
}


def fault_message(code: int, axis: int = -1, tick: int = -1, dt_s: float = 0.0) -> str | None:
    """One line naming every fault bit in ``code``; None when ``code`` is 0.

    ``axis`` is the 0-based axis of the first fault (shown 1-based, as in the
    paper); ``tick`` and ``dt_s`` give the time it latched.
    """
    if code == FAULT_NONE:
        return None
    parts = [text for bit, text in _TEXT.items() if code & bit]
    unknown = code & ~sum(_TEXT)
    if unknown:
        parts.append(f"unknown fault bits 0x{unknown:x}")
    where = f"axis {axis + 1}: " if axis >= 0 else ""
    when = f" at t = {tick * dt_s:.3f} s" if tick >= 0 and dt_s > 0 else ""
    return f"{where}{'; '.join(parts)}{when}; all valves commanded to their safe position"
