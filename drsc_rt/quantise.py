"""Fixed-point counts: a value as the integer counts a fieldbus frame carries. RT-safe; standard library only.

The one definition of a frame's rounding and its guards: half up (floor(value / lsb + 0.5)),
clamped to the count's range, a non-finite value mapped to a given count (never a crash). Used by
hil.codec for the TPDO's position and the RPDO's setpoint (in Python), and compiled into
drsc_rt.simulation.simulate_loop for the closed loop with the frames' rounding (the reference a
lockstep HIL run equals, hil.run.simulate_reference).
"""

from __future__ import annotations

import math

__all__ = ["to_counts", "INT32_MIN", "INT32_MAX"]

#: The range of a 32-bit count (a TPDO's position, CANopen INTEGER32).
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def to_counts(value: float, lsb: float, lo: int, hi: int, nonfinite: int) -> int:
    """``value`` in counts of ``lsb``: floor(value / lsb + 0.5), clamped to [lo, hi]; ``nonfinite`` for NaN or inf.

    The clamp is decided on the float before it becomes an integer (the same result for integer
    bounds, and no overflow of a 64-bit integer for an absurd value in compiled code). RT-safe.
    """
    if not math.isfinite(value):
        return nonfinite
    q = value / lsb + 0.5
    if q < lo:
        return lo
    if q >= hi + 1:
        return hi
    return math.floor(q)
