"""Fault codes of the step kernel and the messages the Python layer shows.

The kernel never raises: it ORs one of these bits into ``CTRL_STATE.fault``,
records the axis and the tick, and reacts (``CTRL_STATE.reaction``, see
drsc_rt.layout REACTION_*) until ``reset_fault`` or ``reset`` is called:

* fault (REACTION_SAFE): every axis gets its safe command
  (``AXIS_PARAMS.safe_command_v``, valve centred by default), no closed loop.
  Bad measurements, the sync error, non-finite values and bad arguments always
  react so; a check configured ``"fault"`` does too.
* hold (REACTION_HOLD): the reference stops where it is (l frozen) and the
  inner loops hold the axes there in closed loop; a later fault still
  escalates to the safe state.
* status only: the bit goes to ``CTRL_STATE.warning`` instead; nothing else
  changes.

``step`` returns the latched fault bits (0 = running normally; warnings are
not in it).
"""

from __future__ import annotations

__all__ = [
    "FAULT_TEXT",
    "REACTION_TEXT",
    "FAULT_NONE",
    "FAULT_NONFINITE_MEASUREMENT",
    "FAULT_OUT_OF_STROKE",
    "FAULT_SYNC_ERROR",
    "FAULT_NONFINITE_INTERNAL",
    "FAULT_BAD_ARGUMENT",
    "FAULT_FOLLOWING_ERROR",
    "FAULT_STANDSTILL",
    "FAULT_TAU_LIMIT",
    "FAULT_TAU_RATE",
    "fault_message",
]

FAULT_NONE = 0
FAULT_NONFINITE_MEASUREMENT = 1  # a measured position is NaN or inf
FAULT_OUT_OF_STROKE = 2  # a measured position is outside [x_min_mm, x_max_mm]
FAULT_SYNC_ERROR = 4  # max pairwise |x_i - x_j| above sync_error_limit_mm
FAULT_NONFINITE_INTERNAL = 8  # a command or the delay came out non-finite
FAULT_BAD_ARGUMENT = 16  # step() was given arrays shorter than n_axes (or segments than n_segments)
FAULT_FOLLOWING_ERROR = 32  # |x_ref_i - x_i| above following_error_limit_mm for following_error_time_s
FAULT_STANDSTILL = 64  # commanded motion, no measured motion for standstill_time_s (stuck axis or sensor)
FAULT_TAU_LIMIT = 128  # the delay tau went above tau_limit_s
FAULT_TAU_RATE = 256  # dtau/dt stayed at or above tau_rate_limit for tau_rate_time_s (the reference stalled)

#: The message of each fault bit (fault_message joins those of a code; the C export's header lists them).
FAULT_TEXT = {
    FAULT_NONFINITE_MEASUREMENT: "measured position is not finite (NaN or inf)",
    FAULT_OUT_OF_STROKE: "measured position is outside the stroke window",
    FAULT_SYNC_ERROR: "synchronisation error exceeded sync_error_limit_mm",
    FAULT_NONFINITE_INTERNAL: "controller computed a non-finite value",
    FAULT_BAD_ARGUMENT: "step() was called with arrays shorter than the number of axes or of path segments",
    FAULT_FOLLOWING_ERROR: "following error above following_error_limit_mm for following_error_time_s",
    FAULT_STANDSTILL: "commanded motion without measured motion for standstill_time_s (stuck axis or sensor)",
    FAULT_TAU_LIMIT: "delay tau above tau_limit_s",
    FAULT_TAU_RATE: "delay rate dtau/dt at or above tau_rate_limit for tau_rate_time_s (reference stalled)",
}

#: What each reaction of the supervision does (the C export's header lists them too).
REACTION_TEXT = {
    0: "status only, the run goes on",
    1: "reference stopped, axes held in closed loop",
    2: "all valves commanded to their safe position",
}


def fault_message(code: int, axis: int = -1, tick: int = -1, dt_s: float = 0.0, reaction: int = 2) -> str | None:
    """One line naming every fault bit in ``code`` and the reaction; None when ``code`` is 0.

    ``axis`` is the 0-based axis of the first fault (shown 1-based, as in the
    paper); ``tick`` and ``dt_s`` give the time it latched; ``reaction`` is
    CTRL_STATE.reaction (drsc_rt.layout REACTION_*; 2, the safe state, by default).
    """
    if code == FAULT_NONE:
        return None
    parts = [text for bit, text in FAULT_TEXT.items() if code & bit]
    unknown = code & ~sum(FAULT_TEXT)
    if unknown:
        parts.append(f"unknown fault bits 0x{unknown:x}")
    where = f"axis {axis + 1}: " if axis >= 0 else ""
    when = f" at t = {tick * dt_s:.3f} s" if tick >= 0 and dt_s > 0 else ""
    then = REACTION_TEXT.get(reaction, f"unknown reaction {reaction}")
    return f"{where}{'; '.join(parts)}{when}; {then}"
