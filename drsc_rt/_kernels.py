"""Real-time kernels of the DRSC controller (private; see controller.py).

Compiled with drsc_rt._jit.rt_jit: cached, no numba runtime (NRT), so nothing here may allocate.

Every function here is RT-safe: it allocates nothing, never raises, and takes
every array it touches as an argument. The public entry point is ``step``.

Array arguments (numpy structured arrays, see drsc_rt.layout):
    params  CTRL_PARAMS[1]      ap  AXIS_PARAMS[N]    seg  SEGMENT[n_segments]
    state   CTRL_STATE[1]       ax  AXIS_STATE[N]
    x_meas  float64[N]  measured positions, mm      (input)
    y_cmd   float64[N]  valve commands, V            (output)
"""

from __future__ import annotations

import math

import numba

from drsc_rt._jit import rt_jit
from drsc_rt.faults import (
    FAULT_BAD_ARGUMENT,
    FAULT_FOLLOWING_ERROR,
    FAULT_NONFINITE_INTERNAL,
    FAULT_NONFINITE_MEASUREMENT,
    FAULT_OUT_OF_STROKE,
    FAULT_STANDSTILL,
    FAULT_SYNC_ERROR,
    FAULT_TAU_LIMIT,
    FAULT_TAU_RATE,
)
from drsc_rt.layout import (
    AXIS_PARAMS,
    AXIS_STATE,
    CTRL_PARAMS,
    CTRL_STATE,
    ILC_POINTS,
    MODE_CROSS_COUPLED,
    MODE_DRSC,
    MODE_MASTER_SLAVE,
    MV_BISECT,
    MV_CMD_HALT,
    MV_CMD_MOVE,
    MV_CMD_NONE,
    MV_CMD_STOP,
    MV_ERROR_FAULT,
    MV_ERROR_LIMIT,
    MV_ERROR_NONE,
    MV_ERROR_POSITION,
    MV_ERROR_QUEUE_FULL,
    MV_ERROR_SOFT_LIMIT,
    MV_ERROR_STOPPED,
    MV_ERROR_STROKE,
    MV_PHASES,
    MV_QUEUE,
    MV_STATUS_ABORTED,
    MV_STATUS_ACTIVE,
    MV_STATUS_BUSY,
    MV_STATUS_DONE,
    MV_STATUS_ERROR,
    REACTION_HOLD,
    REACTION_NONE,
    REACTION_SAFE,
    SEGMENT,
)

_CP = numba.from_dtype(CTRL_PARAMS)[::1]
_AP = numba.from_dtype(AXIS_PARAMS)[::1]
_SG = numba.from_dtype(SEGMENT)[::1]
_CS = numba.from_dtype(CTRL_STATE)[::1]
_AS = numba.from_dtype(AXIS_STATE)[::1]
_F8 = numba.float64[::1]

STEP_SIGNATURE = numba.int64(_CP, _AP, _SG, _CS, _AS, _F8, _F8)
RESET_SIGNATURE = numba.void(_CP, _AP, _SG, _CS, _AS, _F8, _F8)
RESET_FAULT_SIGNATURE = numba.void(_CP, _AP, _SG, _CS, _AS)
MOVE_SIGNATURE = numba.int64(
    _CP, _AP, _CS, numba.float64, numba.float64, numba.float64, numba.float64, numba.float64, numba.int64
)
BRAKE_SIGNATURE = numba.int64(_CS, numba.float64, numba.float64)
RELEASE_SIGNATURE = numba.int64(_CS)
STATUS_SIGNATURE = numba.int64(_CS, numba.int64)


@rt_jit(inline="always")
def _clip(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


@rt_jit(inline="always")
def path_eval(seg, n_segments, idx, l_s):
    """Return (segment index, x_ref(l), dx_ref/dl, d2x_ref/dl2) of the path ``seg``.

    ``idx`` is where to start looking: l never decreases, so the search only
    moves forward (O(1) per sample). Before the first segment the reference
    is the path's start, after the last its end; position and velocity are
    continuous everywhere (rest-to-rest moves, symmetric constant
    acceleration and deceleration).
    """
    while idx < n_segments - 1 and l_s >= seg[idx].l1_s:
        idx += 1
    s = seg[idx]
    if l_s <= s.l0_s:
        return idx, s.x0_mm, 0.0, 0.0
    if l_s >= s.l1_s:
        return idx, s.x1_mm, 0.0, 0.0
    u = l_s - s.l0_s
    T = s.l1_s - s.l0_s
    if u < s.ta_s:  # accelerating
        return idx, s.x0_mm + 0.5 * s.acc_mm_s2 * u * u, s.acc_mm_s2 * u, s.acc_mm_s2
    if u <= T - s.ta_s:  # cruising
        x = s.x0_mm + 0.5 * s.acc_mm_s2 * s.ta_s * s.ta_s + s.v_peak_mm_s * (u - s.ta_s)
        return idx, x, s.v_peak_mm_s, 0.0
    r = T - u  # decelerating, written from the end so x(l1) = x1 exactly
    return idx, s.x1_mm - 0.5 * s.acc_mm_s2 * r * r, s.acc_mm_s2 * r, -s.acc_mm_s2


# ----------------------------------------------------------------- commanded motion: the planner
#
# A command's profile is planned in l (DRSC's action parameter; l = t outside DRSC) from the reference's
# state (x, v = dx/dl, a = d2x/dl2) to rest at the target, piecewise-constant jerk, under v_max, a_max
# (|v| growing), d_max (|v| shrinking) and j_max. Every member of the family below is a velocity change
# to a peak velocity vp (at most 4 phases: a beyond the limit brought back, ramp, hold, ramp back to 0),
# a cruise at vp, and a brake to rest (3 phases); the member whose distance is the target's is found by
# MV_BISECT bisection steps on one parameter sigma (fixed work, the same bits on every target):
#   sigma in [0, 1) ("gap", only while already braking toward the target: a < 0 with the velocity at a = 0
#     still > 0): a is first raised toward 0 by sigma of the way, then the brake;
#   sigma in [1, 2]: vp = vlo + (sigma - 1) (v_max - vlo), vlo = max(0, the velocity at which a reaches 0);
#   beyond sigma = 2 the remaining distance is a cruise at v_max.
# Written in the frame where the target lies ahead of the point a brake from the state would stop at
# (dirn = +1 or -1), so a target behind, or too close to stop before, is a brake, a reversal and a move
# back. At sigma = lo the member is that brake; the distance grows with sigma. After the bisection the
# residual (below the bisection's resolution) is a cruise at vp, and the last phase is evaluated from the
# end, so x_ref ends at the target exactly. The phases' start states are stored at plan time.


@rt_jit(inline="always")
def _mv_advance(x, v, a, j, t):
    """The state (x, v, a) after t (s of l) at constant jerk j (mm/s^3)."""
    x1 = x + t * (v + t * (0.5 * a + t * (j / 6.0)))
    v1 = v + t * (a + 0.5 * j * t)
    a1 = a + j * t
    return x1, v1, a1


@rt_jit
def _mv_phase(state, write, x, v, a, j, t):
    """One phase of t seconds at jerk j from (x, v, a): stored in the profile if write, and the end state."""
    if t <= 0.0:
        return x, v, a
    if write != 0:
        cs = state[0]
        k = cs.mv_n
        if k < MV_PHASES:
            cs.mv_t_s[k] = cs.mv_dur_s
            cs.mv_x_mm[k] = x
            cs.mv_v_mm_s[k] = v
            cs.mv_a_mm_s2[k] = a
            cs.mv_j_mm_s3[k] = j
            cs.mv_n = k + 1
            cs.mv_dur_s = cs.mv_dur_s + t
    x1, v1, a1 = _mv_advance(x, v, a, j, t)
    return x1, v1, a1


@rt_jit
def _mv_vel_change(state, write, x, v, a, vt, amax, jmax):
    """Time-optimal jerk-limited change from (v, a) to (vt, 0) with |a| <= amax; returns the end state.

    At most 4 phases: an a beyond +/- amax brought back at jmax, a ramp to the peak acceleration, a hold
    there (when amax is reached), a ramp back to 0. The velocity and the acceleration end exactly at vt, 0.
    """
    if a > amax:
        x, v, a = _mv_phase(state, write, x, v, a, -jmax, (a - amax) / jmax)
        a = amax
    elif a < -amax:
        x, v, a = _mv_phase(state, write, x, v, a, jmax, (-amax - a) / jmax)
        a = -amax
    vz = v + a * abs(a) / (2.0 * jmax)  # the velocity when a is ramped straight to 0
    sgn = 1.0 if vt >= vz else -1.0
    w = sgn * (vt - v)  # velocity to gain in the direction sgn
    b = sgn * a
    ap2 = jmax * w + 0.5 * b * b
    ap = math.sqrt(ap2) if ap2 > 0.0 else 0.0
    t2 = 0.0
    if ap > amax:
        ap = amax
        t2 = (w - (ap * ap - 0.5 * b * b) / jmax) / ap
        if t2 < 0.0:
            t2 = 0.0
    t1 = (ap - b) / jmax
    if t1 < 0.0:
        t1 = 0.0
    x, v, a = _mv_phase(state, write, x, v, a, sgn * jmax, t1)
    a = sgn * ap
    x, v, a = _mv_phase(state, write, x, v, a, 0.0, t2)
    x, v, a = _mv_phase(state, write, x, v, a, -sgn * jmax, ap / jmax)
    return x, vt, 0.0


@rt_jit
def _mv_member(state, write, x, v, a, dirn, sigma, vlo, vmax, amax, dmax, jmax, cruise_s):
    """End position of the family's member sigma (see above), stored in the profile if write."""
    w = dirn * v
    b = dirn * a
    if sigma < 1.0:  # already braking: raise a toward 0 by sigma of the way, then brake
        x, v, a = _mv_phase(state, write, x, v, a, dirn * jmax, sigma * (-b) / jmax)
        x, v, a = _mv_vel_change(state, write, x, v, a, 0.0, dmax, jmax)
        return x
    vp = vmax if sigma >= 2.0 else vlo + (sigma - 1.0) * (vmax - vlo)
    lim = min(amax, dmax)  # a velocity change through 0 (a reversal): the lower of the two
    if w >= 0.0:
        lim = amax if vp >= w else dmax
    x, v, a = _mv_vel_change(state, write, x, v, a, dirn * vp, lim, jmax)
    x, v, a = _mv_phase(state, write, x, v, a, 0.0, cruise_s)
    x, v, a = _mv_vel_change(state, write, x, v, a, 0.0, dmax, jmax)
    return x


@rt_jit
def _mv_plan(state, l_s, x, v, a, xt, vmax, amax, dmax, jmax):
    """Plan the time-optimal profile from (x, v, a) at l to rest at xt into the state's profile. RT-safe.

    Fixed work: one brake, one member at sigma = 2 and MV_BISECT bisection steps (each a member: at most
    8 phases and 2 square roots). The limits must be finite and > 0 (the caller checks them).
    """
    cs = state[0]
    cs.mv_n = 0
    cs.mv_dur_s = 0.0
    cs.mv_l0_s = l_s
    cs.mv_target_mm = xt
    xs, vs, a_s = _mv_vel_change(state, 0, x, v, a, 0.0, dmax, jmax)  # where a brake would stop
    dirn = 1.0 if xt > xs else -1.0
    w = dirn * v
    b = dirn * a
    vz = w + b * abs(b) / (2.0 * jmax)
    vlo = max(0.0, vz)
    lo = 0.0 if (b < 0.0 and vz > 0.0) else 1.0
    hi = 2.0
    dist = dirn * (xt - x)
    cruise = 0.0
    d_hi = dirn * (_mv_member(state, 0, x, v, a, dirn, hi, vlo, vmax, amax, dmax, jmax, 0.0) - x)
    if d_hi <= dist:
        sigma = hi
        cruise = (dist - d_hi) / vmax
    else:
        for it in range(MV_BISECT):  # noqa: B007 (a fixed count; the translator needs a named loop variable)
            s_mid = 0.5 * (lo + hi)
            d = dirn * (_mv_member(state, 0, x, v, a, dirn, s_mid, vlo, vmax, amax, dmax, jmax, 0.0) - x)
            if d <= dist:
                lo = s_mid
            else:
                hi = s_mid
        sigma = lo
        if sigma >= 1.0:
            vp = vlo + (sigma - 1.0) * (vmax - vlo)
            if vp > 0.0:
                d_lo = dirn * (_mv_member(state, 0, x, v, a, dirn, sigma, vlo, vmax, amax, dmax, jmax, 0.0) - x)
                if dist > d_lo:
                    cruise = (dist - d_lo) / vp
    xe = _mv_member(state, 1, x, v, a, dirn, sigma, vlo, vmax, amax, dmax, jmax, cruise)
    if not (math.isfinite(xe) and math.isfinite(cs.mv_dur_s)):  # never with checked limits; no NaN ever leaves
        cs.mv_n = 0
        cs.mv_dur_s = 0.0
        cs.mv_target_mm = x


@rt_jit
def _mv_brake(state, l_s, x, v, a, dmax, jmax):
    """Plan the time-optimal brake from (x, v, a) at l to standstill (halt, stop). RT-safe."""
    cs = state[0]
    cs.mv_n = 0
    cs.mv_dur_s = 0.0
    cs.mv_l0_s = l_s
    xs, vs, a_s = _mv_vel_change(state, 1, x, v, a, 0.0, dmax, jmax)
    cs.mv_target_mm = xs


@rt_jit(inline="always")
def _mv_eval(state, l_s):
    """(x_ref, dx_ref/dl, d2x_ref/dl2) of the commanded profile at l: the start state before it, the target after."""
    cs = state[0]
    n = cs.mv_n
    u = l_s - cs.mv_l0_s
    if n == 0 or u >= cs.mv_dur_s:
        return cs.mv_target_mm, 0.0, 0.0
    if u <= 0.0:
        return cs.mv_x_mm[0], cs.mv_v_mm_s[0], cs.mv_a_mm_s2[0]
    k = 0
    for i in range(1, MV_PHASES):
        if i < n and u >= cs.mv_t_s[i]:
            k = i
    j = cs.mv_j_mm_s3[k]
    if k == n - 1:  # the last phase, written from its end (at rest): x_ref ends at the target exactly
        r = cs.mv_dur_s - u
        return cs.mv_target_mm - r * r * (r * (j / 6.0)), 0.5 * j * r * r, -j * r
    x, v, a = _mv_advance(cs.mv_x_mm[k], cs.mv_v_mm_s[k], cs.mv_a_mm_s2[k], j, u - cs.mv_t_s[k])
    return x, v, a


# ----------------------------------------------------------------- commanded motion: commands and status


@rt_jit(inline="always")
def _mv_clear(state):
    """No command waiting, queued or in control: the pre-planned path has the reference (reset)."""
    cs = state[0]
    cs.mv_cmd = MV_CMD_NONE
    cs.mv_mode = 0
    cs.mv_id = 0
    cs.mv_kind = MV_CMD_NONE
    cs.mv_n = 0
    cs.mv_q_n = 0
    cs.mv_stopped = 0


@rt_jit(inline="always")
def _mv_refuse(state, cmd_id, error_id):
    cs = state[0]
    cs.mv_error_cmd_id = cmd_id
    cs.mv_error_id = error_id


@rt_jit(inline="always")
def _mv_limit_ok(v):
    # within [1e-6, 1e12] (layout.MV_LIMIT_MIN, MV_LIMIT_MAX): the planner's every product, quotient and
    # duration stays finite and normal there (a subnormal or huge limit raised FE_INVALID / FE_OVERFLOW);
    # isfinite first: an ordered comparison of a NaN raises FE_INVALID in C
    return math.isfinite(v) and v >= 1e-6 and v <= 1e12


@rt_jit(inline="always")
def _mv_new_id(state):
    cs = state[0]
    cs.mv_last_id += 1
    return cs.mv_last_id


@rt_jit(inline="always")
def _mv_post(state, kind, cmd_id, pos, vel, acc, dec, jerk):
    """Put a command in the mailbox for the next step; a command still waiting there is aborted unstarted."""
    cs = state[0]
    if cs.mv_cmd != MV_CMD_NONE:
        cs.mv_abort_from_id = cs.mv_cmd_id
        cs.mv_abort_to_id = cs.mv_cmd_id
    cs.mv_cmd = kind
    cs.mv_cmd_id = cmd_id
    cs.mv_cmd_pos_mm = pos
    cs.mv_cmd_vel_mm_s = vel
    cs.mv_cmd_acc_mm_s2 = acc
    cs.mv_cmd_dec_mm_s2 = dec
    cs.mv_cmd_jerk_mm_s3 = jerk


@rt_jit(MOVE_SIGNATURE)
def move_absolute(
    params, ap, state, position_mm, velocity_mm_s, acceleration_mm_s2, deceleration_mm_s2, jerk_mm_s3, buffered
):
    """Command a jerk-limited move to rest at position_mm (PLCopen MC_MoveAbsolute). RT-safe. Returns its id.

    Checked here, in this order (the first that fails refuses the command: CTRL_STATE.mv_error_cmd_id = its
    id, mv_error_id = MV_ERROR_*; the motion in progress is unchanged): a fault or hold latched, stopped,
    a limit NaN, infinite or outside [1e-6, 1e12], the position NaN or infinite, outside an axis's stroke, outside the
    soft limits, the queue full (buffered). Accepted, it waits in the mailbox and the next step plans it
    from the reference there (aborting the motion in progress and the queue), or, buffered != 0, it joins
    the queue and starts when the motion before it is done.
    """
    cs = state[0]
    cmd_id = _mv_new_id(state)
    n = params[0].n_axes
    err = MV_ERROR_NONE
    if ap.shape[0] < n:
        err = MV_ERROR_LIMIT  # arrays too short to check the strokes: refused, nothing read
    elif cs.reaction != REACTION_NONE:
        err = MV_ERROR_FAULT
    elif cs.mv_stopped != 0:
        err = MV_ERROR_STOPPED
    elif not (
        _mv_limit_ok(velocity_mm_s)
        and _mv_limit_ok(acceleration_mm_s2)
        and _mv_limit_ok(deceleration_mm_s2)
        and _mv_limit_ok(jerk_mm_s3)
    ):
        err = MV_ERROR_LIMIT
    elif not math.isfinite(position_mm):
        err = MV_ERROR_POSITION
    else:
        for i in range(n):
            if position_mm < -0.5 * ap[i].stroke_mm or position_mm > 0.5 * ap[i].stroke_mm:
                err = MV_ERROR_STROKE
        if err == MV_ERROR_NONE and (position_mm < params[0].mv_soft_min_mm or position_mm > params[0].mv_soft_max_mm):
            err = MV_ERROR_SOFT_LIMIT
    if err == MV_ERROR_NONE and buffered != 0:
        k = cs.mv_q_n
        if k >= MV_QUEUE:
            err = MV_ERROR_QUEUE_FULL
        else:
            cs.mv_q_id[k] = cmd_id
            cs.mv_q_pos_mm[k] = position_mm
            cs.mv_q_vel_mm_s[k] = velocity_mm_s
            cs.mv_q_acc_mm_s2[k] = acceleration_mm_s2
            cs.mv_q_dec_mm_s2[k] = deceleration_mm_s2
            cs.mv_q_jerk_mm_s3[k] = jerk_mm_s3
            cs.mv_q_n = k + 1
            return cmd_id
    if err != MV_ERROR_NONE:
        _mv_refuse(state, cmd_id, err)
        return cmd_id
    _mv_post(state, MV_CMD_MOVE, cmd_id, position_mm, velocity_mm_s, acceleration_mm_s2, deceleration_mm_s2, jerk_mm_s3)
    return cmd_id


@rt_jit(BRAKE_SIGNATURE)
def halt(state, deceleration_mm_s2, jerk_mm_s3):
    """Command a jerk-limited brake to standstill (PLCopen MC_Halt): moves stay accepted. RT-safe. Returns its id.

    Refused (as move_absolute) with a fault or hold latched, while stopped, or a limit NaN, infinite or
    outside [1e-6, 1e12].
    """
    cs = state[0]
    cmd_id = _mv_new_id(state)
    if cs.reaction != REACTION_NONE:
        _mv_refuse(state, cmd_id, MV_ERROR_FAULT)
    elif cs.mv_stopped != 0:
        _mv_refuse(state, cmd_id, MV_ERROR_STOPPED)
    elif not (_mv_limit_ok(deceleration_mm_s2) and _mv_limit_ok(jerk_mm_s3)):
        _mv_refuse(state, cmd_id, MV_ERROR_LIMIT)
    else:
        _mv_post(state, MV_CMD_HALT, cmd_id, 0.0, 0.0, 0.0, deceleration_mm_s2, jerk_mm_s3)
    return cmd_id


@rt_jit(BRAKE_SIGNATURE)
def stop(state, deceleration_mm_s2, jerk_mm_s3):
    """Command a brake to standstill, then refuse moves and halts until release_stop (PLCopen MC_Stop). RT-safe.

    Refused with a fault or hold latched or a limit NaN, infinite or outside [1e-6, 1e12]; accepted while stopped.
    Returns its id.
    """
    cs = state[0]
    cmd_id = _mv_new_id(state)
    if cs.reaction != REACTION_NONE:
        _mv_refuse(state, cmd_id, MV_ERROR_FAULT)
    elif not (_mv_limit_ok(deceleration_mm_s2) and _mv_limit_ok(jerk_mm_s3)):
        _mv_refuse(state, cmd_id, MV_ERROR_LIMIT)
    else:
        cs.mv_stopped = 1
        _mv_post(state, MV_CMD_STOP, cmd_id, 0.0, 0.0, 0.0, deceleration_mm_s2, jerk_mm_s3)
    return cmd_id


@rt_jit(RELEASE_SIGNATURE)
def release_stop(state):
    """Accept moves and halts again after a stop (the stop's brake runs to its end). RT-safe. Returns 0."""
    cs = state[0]
    cs.mv_stopped = 0
    return 0


@rt_jit(STATUS_SIGNATURE)
def motion_status(state, cmd_id):
    """The status bits of command cmd_id (MV_STATUS_*: busy, active, done, aborted, error; 0 = unknown). RT-safe.

    Exact for the last command given and for every command on the step its state changes (a function
    block that reads its status each cycle latches it); an older command's done may read as 0.
    """
    cs = state[0]
    if cmd_id <= 0 or cmd_id > cs.mv_last_id:
        return 0
    if cmd_id == cs.mv_error_cmd_id:
        return MV_STATUS_ERROR
    if cs.mv_abort_from_id <= cmd_id and cmd_id <= cs.mv_abort_to_id:
        return MV_STATUS_ABORTED
    if cmd_id == cs.mv_done_id:
        return MV_STATUS_DONE
    if cmd_id == cs.mv_id and cs.mv_mode != 0:
        return MV_STATUS_BUSY | MV_STATUS_ACTIVE
    if cmd_id == cs.mv_cmd_id and cs.mv_cmd != MV_CMD_NONE:
        return MV_STATUS_BUSY
    for k in range(MV_QUEUE):
        if k < cs.mv_q_n and cs.mv_q_id[k] == cmd_id:
            return MV_STATUS_BUSY
    return 0


@rt_jit(inline="always")
def _mv_reference(params, seg, state, l_s):
    """(x, dx/dl, d2x/dl2) to plan from at l: the commanded profile's, or the pre-planned path's with d2x/dl2 = 0.

    The path's acceleration is piecewise constant with jumps (infinite jerk): a profile planned from it
    takes its position and velocity and starts at zero acceleration (at its end it is at rest anyway;
    carried over, the trapezoid's -a of the sample before its end would make a jerk-limited profile
    overshoot by a^3 / (6 j^2)).
    """
    if state[0].mv_mode != 0:
        x, v, a = _mv_eval(state, l_s)
        return x, v, a
    idx, x, v, a = path_eval(seg, params[0].n_segments, state[0].seg_idx, l_s)
    state[0].seg_idx = idx  # (l_s is never before the step's l: the index stays where the step put it)
    return x, v, 0.0


@rt_jit(inline="always")
def _mv_queue_move(state, dst, src):
    """Copy queue entry src to dst."""
    cs = state[0]
    cs.mv_q_id[dst] = cs.mv_q_id[src]
    cs.mv_q_pos_mm[dst] = cs.mv_q_pos_mm[src]
    cs.mv_q_vel_mm_s[dst] = cs.mv_q_vel_mm_s[src]
    cs.mv_q_acc_mm_s2[dst] = cs.mv_q_acc_mm_s2[src]
    cs.mv_q_dec_mm_s2[dst] = cs.mv_q_dec_mm_s2[src]
    cs.mv_q_jerk_mm_s3[dst] = cs.mv_q_jerk_mm_s3[src]


@rt_jit
def _mv_take(params, seg, state, l_s):
    """Step's part of commanded motion at l (RT-safe): the profile's end, the next queued move, the mailbox."""
    cp = params[0]
    cs = state[0]
    # the motion in control is over: the profile (or the pre-planned path) has ended at rest
    if cs.mv_mode != 0:
        l_end = cs.mv_l0_s + cs.mv_dur_s
        over = l_s - cs.mv_l0_s >= cs.mv_dur_s
        if over and cs.mv_id > 0 and cs.mv_done_id != cs.mv_id:
            cs.mv_done_id = cs.mv_id  # done (an aborted one never gets here: mv_id moved on)
    else:
        l_end = cp.path_end_s
        over = l_s >= cp.path_end_s
    if cs.mv_cmd == MV_CMD_NONE and not (over and cs.mv_q_n > 0):
        return
    if cs.mv_cmd != MV_CMD_NONE:
        # a new command takes over from where the reference is now, aborting the motion and the queue
        x, v, a = _mv_reference(params, seg, state, l_s)
        first = cs.mv_cmd_id
        if cs.mv_mode != 0 and cs.mv_id > 0 and not over:
            first = cs.mv_id
        elif cs.mv_q_n > 0:
            first = cs.mv_q_id[0]
        if first != cs.mv_cmd_id:
            cs.mv_abort_from_id = first
            cs.mv_abort_to_id = cs.mv_cmd_id - 1
        # the queue loses the moves given before this command; those given after it (buffered behind it) stay
        kept = 0
        for k in range(MV_QUEUE):
            if k < cs.mv_q_n and cs.mv_q_id[k] > cs.mv_cmd_id:
                _mv_queue_move(state, kept, k)
                kept += 1
        cs.mv_q_n = kept
        kind = cs.mv_cmd
        cs.mv_cmd = MV_CMD_NONE
        cs.mv_mode = 1
        cs.mv_id = cs.mv_cmd_id
        cs.mv_kind = kind
        if kind == MV_CMD_MOVE:
            _mv_plan(
                state,
                l_s,
                x,
                v,
                a,
                cs.mv_cmd_pos_mm,
                cs.mv_cmd_vel_mm_s,
                cs.mv_cmd_acc_mm_s2,
                cs.mv_cmd_dec_mm_s2,
                cs.mv_cmd_jerk_mm_s3,
            )
        else:
            _mv_brake(state, l_s, x, v, a, cs.mv_cmd_dec_mm_s2, cs.mv_cmd_jerk_mm_s3)
        return
    # the next buffered move, from the end (at rest) of the motion before it
    x, v, a = _mv_reference(params, seg, state, l_end)
    cs.mv_mode = 1
    cs.mv_id = cs.mv_q_id[0]
    cs.mv_kind = MV_CMD_MOVE
    _mv_plan(
        state,
        l_end,
        x,
        0.0,
        0.0,
        cs.mv_q_pos_mm[0],
        cs.mv_q_vel_mm_s[0],
        cs.mv_q_acc_mm_s2[0],
        cs.mv_q_dec_mm_s2[0],
        cs.mv_q_jerk_mm_s3[0],
    )
    for k in range(MV_QUEUE - 1):
        _mv_queue_move(state, k, k + 1)
    cs.mv_q_n -= 1


@rt_jit(inline="always")
def _schedule(p, x_mm):
    """omega_p(x) / omega_p(0) from the nominal hydraulics (eq. 11, with V_A, V_B separate)."""
    s = x_mm + 0.5 * p.stroke_mm  # distance from the retracted end
    va = p.dead_vol_a_mm3 + p.area_a_mm2 * _clip(s, 0.0, p.stroke_mm)
    vb = p.dead_vol_b_mm3 + p.area_b_mm2 * (p.stroke_mm - _clip(s, 0.0, p.stroke_mm))
    w2 = p.area_a_mm2 * p.area_a_mm2 / va + p.area_b_mm2 * p.area_b_mm2 / vb
    return _clip(math.sqrt(w2 / p.omega2_mid), 0.5, 2.0)


@rt_jit(inline="always")
def _kvy(p, y_v):
    """Nominal valve gain k_vy for the sign of the command (ratioed gains), mm/s per V."""
    return p.kvy_ext_mm_s_per_v if y_v >= 0.0 else p.kvy_ret_mm_s_per_v


@rt_jit(inline="always")
def _trip(state, bit, axis, reaction):
    """Latch fault ``bit`` (first axis and tick kept) with ``reaction``; REACTION_NONE only warns."""
    cs = state[0]
    if reaction == REACTION_NONE:
        cs.warning |= bit
        return
    if cs.fault == 0:
        cs.fault_axis = axis
        cs.fault_tick = cs.tick
    cs.fault |= bit
    if reaction > cs.reaction:
        cs.reaction = reaction


@rt_jit(inline="always")
def _clear_faults(state):
    """Unlatch every fault and warning, and restart the outer loop's rate (reset and reset_fault)."""
    cs = state[0]
    cs.fault = 0
    cs.fault_axis = -1
    cs.fault_tick = -1
    cs.reaction = REACTION_NONE
    cs.warning = 0
    cs.tau_rate_count = 0
    cs.chi = 0.0
    cs.chi_raw = 0.0


@rt_jit(inline="always")
def _measurement_ok(p, x):
    return math.isfinite(x) and p.x_min_mm <= x <= p.x_max_mm


@rt_jit(RESET_SIGNATURE)
def reset(params, ap, seg, state, ax, x_meas, y0):
    """Initialise the state for a start at rest at positions ``x_meas`` (mm).

    ``y0`` (V) is the command that holds the axes there (bumpless start): the
    integral action is preset so that the first command equals it. Not RT-safe
    in spirit (call it before the loop), though it allocates nothing.
    """
    cs = state[0]
    cs.tick = 0
    cs.t_s = 0.0
    cs.tau_s = 0.0
    cs.hold_s = 0.0
    cs.l_s = 0.0
    cs.seg_idx = 0
    cs.sync_error_mm = 0.0
    _clear_faults(state)
    cs.seg_idx_ahead = 0
    cs.ilc_idx = 0
    _mv_clear(state)
    for i in range(params[0].n_axes):
        p = ap[i]
        a = ax[i]
        a.x_mm = x_meas[i]
        a.x_ref_mm = x_meas[i]
        a.v_ref_mm_s = 0.0
        a.a_ref_mm_s2 = 0.0
        a.e_mm = 0.0
        a.v_hat_mm_s = 0.0
        a.a_hat_mm_s2 = 0.0
        a.filt_z1 = x_meas[i]
        a.filt_z2 = 0.0
        a.integral_mm_s = _clip(_kvy(p, y0[i]) * y0[i], -p.integral_limit_mm_s, p.integral_limit_mm_s)
        a.y_hat_v = y0[i]
        a.ydot_hat_v_s = 0.0
        a.delta_x_mm = 0.0
        a.y_cmd_v = y0[i]
        a.saturated = 0
        a.ferr_count = 0
        a.standstill_count = 0
        a.standstill_anchor_mm = x_meas[i]
        a.vg_theta = 1.0
        a.vg_p = 1.0
        a.dob_mm_s = 0.0
        a.cc_integral_mm_s = 0.0


@rt_jit(RESET_FAULT_SIGNATURE)
def reset_fault(params, ap, seg, state, ax):
    """Clear the latched faults and warnings and resume from the last good state. Not RT-safe in spirit.

    What resumes: the path from where the reference stopped (l was frozen
    while held or faulted, so nothing jumps ahead), the estimators from the
    last measurement that passed the checks (a NaN or out-of-stroke sample
    never entered them), the integral action as it was, and the outcome
    checks' counts (following error, standstill: they were frozen while
    faulted). What restarts: delta_x (its memory is of the motion before the
    stop), chi and with it the count of the delay's rate (dtau/dt starts
    again from 0, so a stalled reference is measured anew over
    tau_rate_time_s). The next step checks everything again, so a cause
    that persists (a sample still out of stroke, tau still above
    tau_limit_s, the following error still above its limit, an axis still
    commanded and not moving) latches again at once; only reset() starts
    afresh from given positions.
    """
    _clear_faults(state)
    n = params[0].n_axes
    if ax.shape[0] < n:
        return
    for i in range(n):
        ax[i].delta_x_mm = 0.0


@rt_jit(STEP_SIGNATURE)
def step(params, ap, seg, state, ax, x_meas, y_cmd):
    """One sample period of the DRSC controller. RT-safe. Returns the fault bits.

    Order of operations at sample k (t_k = k dt), all lengths in mm:

    0. Arrays shorter than n_axes (or than n_segments): FAULT_BAD_ARGUMENT, nothing else is done
       (the caller's arrays are not touched; bounds checking is off); the next proper call is safe.
    1. Check every x_i: finite and inside [x_min_mm, x_max_mm], else latch a
       fault. In the safe state (CTRL_STATE.reaction = REACTION_SAFE) every
       axis gets safe_command_v, the reference stands still (hold_s grows)
       and step returns after 2.
    2. Per axis, estimators driven by x_i and by the command sent at k-1
       (a sample that failed 1, NaN or out of stroke, never enters them: they
       take the last good one):
       * state-variable filter (2nd order low-pass, omega_f, zeta_f, exact
         ZOH with x_k held over the period): v_hat = z', the filtered
         velocity; a_hat = (z'_k - z'_{k-1}) / dt, the filtered acceleration
         (a backward difference: no bias on a ramp, half a sample of lag);
       * servovalve model (eq. 8, exact ZOH, then rate and position limits):
         y_hat advanced over [t_{k-1}, t_k] with the held command;
       * disturbance estimate (eq. 24), a leaky integral:
         delta_x = d delta_x + k_vy(y) y_hat dt - (x_k - x_{k-1}),
         trapezoidal in y_hat, d = exp(-dt / delta_x_forget_s) (d = 1: the
         paper's pure integral). A steady velocity deficit v_d (leakage
         under a held load) then settles at delta_x = v_d delta_x_forget_s
         instead of growing without bound, while a stall (v_d = the full
         valve velocity) still gives a large delta_x. While the planned path
         is at rest (dx_ref/dl = d2x_ref/dl2 = 0: a dwell or the end)
         delta_x is reset to 0, and it is always clamped to
         +/- delta_x_limit_mm.
    3. Outer loop. In a hold (REACTION_HOLD) l stays where it was, dl/dt = 0
       and chi = 0 (the reference stops; hold_s takes the time, tau is
       unchanged); otherwise l = t - tau - hold_s and, by mode:
       * DRSC: e_i = x_ref(l_k) - x_i; e~_i with the dead-band of eq. 28;
         chi_raw = k sum_i delta_x_i e~_i (eq. 26). The rate dtau/dt is
         chi_raw limited to [0, 1], so 0 <= dl/dt <= 1: l never runs
         backwards nor ahead of time; then, if chi_filter_s > 0, smoothed
         by a first-order lag, chi_k = chi_{k-1} + g (clip(chi_raw) - chi_{k-1}),
         g = 1 - exp(-dt / chi_filter_s) (g = 1: the paper's law). The limit
         turns the outer loop into a relay when k delta_x e is large; the
         lag keeps the reference from stop-and-go chatter (see
         docs/calibration.md). tau_{k+1} = tau_k + chi_k dt (explicit Euler
         of eq. 20); a convex combination keeps chi_k in [0, 1].
         The feed-forward uses the time derivatives x_ref'(l) dl/dt and
         x_ref''(l) (dl/dt)^2 (the d2l/dt2 term is dropped: it is the
         derivative of a switching signal).
       * independent: l = t, every axis tracks x_ref(t).
       * master/slave: the master tracks x_ref(t); every other axis tracks
         the master's measured x, with the master's velocity demand u_m of
         this sample as its velocity feed-forward (at rest that includes the
         master's leakage trim: the slave then sits a few um off, until its
         own integral takes over) and the master's
         x_ref''(t) as acceleration feed-forward (electronic gearing to the
         master; no differentiation of a measured signal).
    4. Inner loop per axis (eq. 29), in demanded velocity u [mm/s]:
       u = kp(x) e + ka(x) (a_ref - a_hat) + I + kffv v_ref + kffa a_ref,
       I += ki e dt (not while the command is saturated in the direction
       of e; |I| <= integral_limit_mm_s). kp, ka are scheduled with
       omega_p(x) / omega_p(0) (kp times, ka divided). The command is
       y = u / k_vy(sign u) (ratioed gains), saturated at +/- y_max_v.
    5. Supervision (each check counts consecutive samples and trips with its
       configured reaction: status only -> CTRL_STATE.warning, hold, fault):
       following error |e_i| > ferr_limit_mm for ferr_ticks samples
       (FAULT_FOLLOWING_ERROR); standstill, |y_i| >= standstill_command_v while
       x_i stays within standstill_motion_mm of where the count began, for
       standstill_ticks samples (FAULT_STANDSTILL: a stuck axis or sensor);
       in DRSC outside a hold, tau > tau_limit_s (FAULT_TAU_LIMIT) and
       chi >= tau_rate_limit for tau_rate_ticks samples (FAULT_TAU_RATE).
    6. Sync check: max_ij |x_i - x_j| > sync_error_limit_mm latches a fault
       (always the safe state), as does a non-finite tau or command.

    Commanded motion (docs/motion.md): in 3, right after x_ref(l) of the path, a command waiting in the
    mailbox is planned from the reference at l (aborting the motion in progress), a profile that has
    ended is marked done and the next buffered move starts; from the first command on, x_ref(l),
    dx_ref/dl, d2x_ref/dl2 are the commanded profile's (sign-aware and the slow zone's look-ahead read
    it too). A command waiting while a fault or a hold is latched is refused. Without a command nothing
    of this runs (the path's bits are unchanged).

    Options beyond the paper (docs/options.md has the equations), each off at
    its default so that the paper's law is computed bit for bit:
    in 2, the valve-gain estimate theta (scalar RLS, vg_forget > 0) scales the
    model's motion in delta_x, and the disturbance observer (dob_gain > 0)
    low-passes the velocity deficit k_vy y_hat - v_hat; in 3 (DRSC), sign_aware
    drops the e~ and delta_x that point against the direction of motion, the
    slow zone floors chi at 1 - slow_zone_rate where x_ref(l) or x_ref(l + lead)
    lies in it, and chi_rate_step limits |chi_k - chi_k-1| (a planned stop;
    the x_ref' d2l/dt2 term then enters the acceleration feed-forward); in 4,
    load_feedforward divides the velocity feed-forward by theta, the observer's
    estimate is added to u, and MODE_CROSS_COUPLED adds (Koren)
    cc_kp es_i + integral(cc_ki es_i) with es_i the mean of the other axes (or
    of the two ring neighbours) minus x_i, every axis tracking x_ref(t).
    """
    cp = params[0]
    cs = state[0]
    n = cp.n_axes
    dt = cp.dt_s
    short = x_meas.shape[0] < n or y_cmd.shape[0] < n or ap.shape[0] < n or ax.shape[0] < n
    # a learned table's grid: 2 to ILC_POINTS points, dl >= 1e-6 s and |l0| <= 1e6 s (layout.ILC_DL_MIN_S,
    # ILC_L0_MAX_S), within which the cell computed from l below is the exact one and (l - l0) / dl is finite
    short = short or (
        cp.ilc_dl_s > 0.0 and (cp.ilc_n < 2 or cp.ilc_n > ILC_POINTS or cp.ilc_dl_s < 1e-6 or abs(cp.ilc_l0_s) > 1e6)
    )
    if short or cp.n_segments < 1 or seg.shape[0] < cp.n_segments:
        # arrays too short to touch safely: nothing is read or written
        cs.fault |= FAULT_BAD_ARGUMENT
        cs.reaction = REACTION_SAFE
        return cs.fault
    cs.t_s = cs.tick * dt

    # 1. measurement checks (always a fault: nothing can be held on a bad sample)
    if cs.reaction != REACTION_SAFE:
        for i in range(n):
            x = x_meas[i]
            if not math.isfinite(x):
                _trip(state, FAULT_NONFINITE_MEASUREMENT, i, REACTION_SAFE)
            elif x < ap[i].x_min_mm or x > ap[i].x_max_mm:
                _trip(state, FAULT_OUT_OF_STROKE, i, REACTION_SAFE)

    # a command waiting while a fault or a hold is latched is refused (the motion, frozen, stays as it was)
    if cs.reaction != REACTION_NONE and cs.mv_cmd != MV_CMD_NONE:
        _mv_refuse(state, cs.mv_cmd_id, MV_ERROR_FAULT)
        cs.mv_cmd = MV_CMD_NONE

    # 2. estimators (these run in a fault too, so the valve model stays true)
    for i in range(n):
        p = ap[i]
        a = ax[i]
        x = x_meas[i]
        good = _measurement_ok(p, x)
        if not good:
            x = a.x_mm  # hold the last good value for the estimators (NaN, inf and out of stroke alike)
        # servovalve model over the last period with the command held
        y_prev = a.y_hat_v
        u = a.y_cmd_v
        y1 = p.valve_phi11 * a.y_hat_v + p.valve_phi12 * a.ydot_hat_v_s + p.valve_gam1 * u
        y2 = p.valve_phi21 * a.y_hat_v + p.valve_phi22 * a.ydot_hat_v_s + p.valve_gam2 * u
        y2 = _clip(y2, -p.valve_rate_max_v_s, p.valve_rate_max_v_s)
        if y1 > p.y_max_v or y1 < -p.y_max_v:
            y1 = _clip(y1, -p.y_max_v, p.y_max_v)
            y2 = 0.0
        a.y_hat_v = y1
        a.ydot_hat_v_s = y2
        # disturbance estimate, eq. 24 (trapezoidal integral of k_vy y_hat), the model's motion scaled by
        # the estimated valve-gain ratio theta (1 unless the estimate is on)
        v_model = _kvy(p, y1) * y1  # the modelled valve velocity now, mm/s
        flow = 0.5 * (_kvy(p, y_prev) * y_prev + v_model)
        theta = a.vg_theta
        dx = cp.delta_x_decay * a.delta_x_mm + theta * flow * dt - (x - a.x_mm)
        a.delta_x_mm = _clip(dx, -cp.delta_x_limit_mm, cp.delta_x_limit_mm)
        # valve-gain estimate: scalar recursive least squares of the measured motion on the modelled one,
        # with forgetting, a prior of 1 (its covariance never grows past the prior's) and bounds
        if cp.vg_forget > 0.0 and good:
            phi = flow * dt * p.vg_norm_per_mm
            z = (x - a.x_mm) * p.vg_norm_per_mm
            pv = a.vg_p
            gain = pv * phi / (cp.vg_forget + phi * pv * phi)
            a.vg_theta = _clip(theta + gain * (z - theta * phi), cp.vg_min, cp.vg_max)
            a.vg_p = min((pv - gain * phi * pv) / cp.vg_forget, 1.0)
        # state-variable filter: z1 -> x, z2 = dz1/dt; a_hat is the backward
        # difference of z2 (unbiased on ramps, half a sample late)
        z1 = a.filt_z1
        z2 = a.filt_z2
        a.filt_z1 = p.filt_phi11 * z1 + p.filt_phi12 * z2 + p.filt_gam1 * x
        a.filt_z2 = p.filt_phi21 * z1 + p.filt_phi22 * z2 + p.filt_gam2 * x
        a.v_hat_mm_s = a.filt_z2
        a.a_hat_mm_s2 = (a.filt_z2 - z2) / dt
        a.x_mm = x
        # disturbance observer: low-pass of the velocity deficit, modelled valve velocity minus measured
        if cp.dob_gain > 0.0:
            deficit = v_model - a.v_hat_mm_s
            a.dob_mm_s = _clip(
                a.dob_mm_s + cp.dob_gain * (deficit - a.dob_mm_s), -p.integral_limit_mm_s, p.integral_limit_mm_s
            )

    if cs.reaction == REACTION_SAFE:
        for i in range(n):
            y_cmd[i] = ap[i].safe_command_v
            ax[i].y_cmd_v = ap[i].safe_command_v
            ax[i].saturated = 0
        cs.chi = 0.0
        cs.hold_s = cs.t_s - cs.tau_s - cs.l_s  # the reference stands still while faulted
        cs.tick += 1
        return cs.fault

    # 3. outer loop: the reference of every axis
    held = cs.reaction == REACTION_HOLD
    if held:
        l_s = cs.l_s  # the reference stands still
        cs.hold_s = cs.t_s - cs.tau_s - l_s
    else:
        l_s = cs.t_s - cs.tau_s - cs.hold_s  # tau = 0 outside DRSC; hold_s = 0 until a hold or a fault
    cs.l_s = l_s
    # learned feed-forward: the table cell [k, k + 1] that holds l, and where l lies in it. The cell is
    # computed from l in constant time: k = floor((l - l0) / dl) within [0, n - 2], then one check against
    # each neighbouring grid point l0 + k dl as the table defines it (rounding can put k one cell off at a
    # grid point, never more: with dl >= 1e-6 s and |l0| <= 1e6 s a grid point's rounding is below 2^-12
    # of a cell), and never behind the last tick's cell (l never decreases, though an ulp of rounding might);
    # the cell of the forward walk this replaced, bit for bit (tests/test_export.py)
    ilc_frac = 0.0
    if cp.ilc_dl_s > 0.0:
        r = (l_s - cp.ilc_l0_s) / cp.ilc_dl_s  # l in cells from l0
        q = _clip(r, 0.0, cp.ilc_n - 2.0)
        k = int(q)
        if k > q:
            k -= 1  # a conversion that rounds (IEC's LREAL_TO_LINT) instead of truncating (C, numba)
        if k > cs.ilc_idx and l_s < cp.ilc_l0_s + k * cp.ilc_dl_s:
            k -= 1
        if k < cp.ilc_n - 2 and l_s >= cp.ilc_l0_s + (k + 1) * cp.ilc_dl_s:
            k += 1
        cs.ilc_idx = max(cs.ilc_idx, k)
        ilc_frac = _clip(r - cs.ilc_idx, 0.0, 1.0)
    idx, xr, dxr, ddxr = path_eval(seg, cp.n_segments, cs.seg_idx, l_s)
    cs.seg_idx = idx
    # commanded motion: a new command, the end of a profile or the next queued move; once a command has
    # taken over, the reference is its profile (drsc_rt.motion)
    if cs.mv_cmd != MV_CMD_NONE or cs.mv_mode != 0 or cs.mv_q_n > 0:
        _mv_take(params, seg, state, l_s)
        if cs.mv_mode != 0:
            xr, dxr, ddxr = _mv_eval(state, l_s)
    path_at_rest = dxr == 0.0 and ddxr == 0.0
    if path_at_rest:
        for i in range(n):
            ax[i].delta_x_mm = 0.0

    dl_dt = 1.0
    d2l_dt2 = 0.0
    if held:
        dl_dt = 0.0
        cs.chi_raw = 0.0
        cs.chi = 0.0
    elif cp.mode == MODE_DRSC:
        # sign-aware: the direction of motion of the current segment (0 in a dwell)
        dirn = 0.0
        if cp.sign_aware != 0 and cs.mv_mode != 0:
            dirn = 1.0 if dxr > 0.0 else (-1.0 if dxr < 0.0 else 0.0)  # a profile: the sign of its velocity
        elif cp.sign_aware != 0:
            s = seg[idx]
            dirn = 1.0 if s.x1_mm > s.x0_mm else (-1.0 if s.x1_mm < s.x0_mm else 0.0)
        chi_raw = 0.0
        for i in range(n):
            e = xr - ax[i].x_mm
            if e > cp.deadband_mm:
                et = e - cp.deadband_mm
            elif e < -cp.deadband_mm:
                et = e + cp.deadband_mm
            else:
                et = 0.0
            d = ax[i].delta_x_mm
            if cp.sign_aware != 0:
                if et * dirn < 0.0:
                    et = 0.0  # ahead of the reference: no reason to wait
                if d * dirn < 0.0:
                    d = 0.0  # moving faster than modelled: no lag to wait for
            chi_raw += d * et
        chi_raw *= cp.k_drsc
        chi_c = _clip(chi_raw, 0.0, 1.0) if math.isfinite(chi_raw) else 1.0
        # look-ahead: slow down to slow_zone_rate where x_ref(l) or x_ref(l + lead) lies in the zone
        if cp.slow_zone_rate < 1.0:
            ia, xa, dxa, ddxa = path_eval(seg, cp.n_segments, cs.seg_idx_ahead, l_s + cp.slow_zone_lead_s)
            cs.seg_idx_ahead = ia
            if cs.mv_mode != 0:
                xa, dxa, ddxa = _mv_eval(state, l_s + cp.slow_zone_lead_s)
            ahead = dxa != 0.0 and cp.slow_zone_lo_mm <= xa <= cp.slow_zone_hi_mm
            here = dxr != 0.0 and cp.slow_zone_lo_mm <= xr <= cp.slow_zone_hi_mm
            if ahead or here:
                chi_c = max(chi_c, 1.0 - cp.slow_zone_rate)
        chi = cs.chi + cp.chi_filter_gain * (chi_c - cs.chi)
        # smooth delay rate: |d2l/dt2| <= chi_rate_step / dt, so a stop is a planned deceleration
        if cp.chi_rate_step > 0.0:
            chi = cs.chi + _clip(chi - cs.chi, -cp.chi_rate_step, cp.chi_rate_step)
            d2l_dt2 = (cs.chi - chi) / dt
        cs.chi_raw = chi_raw
        cs.chi = chi
        dl_dt = 1.0 - chi
        cs.tau_s += chi * dt
    else:
        cs.chi_raw = 0.0
        cs.chi = 0.0

    # 4. inner loops; in master/slave the master goes first, because each
    #    slave tracks the master's measured x with the master's velocity
    #    demand u_m as its feed-forward (electronic gearing to the master)
    ms = cp.mode == MODE_MASTER_SLAVE
    m = cp.master_axis if ms else 0
    u_master = 0.0
    cc = cp.mode == MODE_CROSS_COUPLED
    x_sum = 0.0
    if cc:
        for i in range(n):
            x_sum += ax[i].x_mm
    for j in range(n):
        i = m + j  # (m + j) mod n, without a division (a 64-bit one costs ~110 instructions on a Cortex-M7)
        if i >= n:
            i -= n
        p = ap[i]
        a = ax[i]
        if ms and i != m:
            a.x_ref_mm = ax[m].x_mm
            a.v_ref_mm_s = u_master
            a.a_ref_mm_s2 = ax[m].a_ref_mm_s2
        else:
            a.x_ref_mm = xr
            a.v_ref_mm_s = dxr * dl_dt
            a.a_ref_mm_s2 = ddxr * dl_dt * dl_dt
            if cp.chi_rate_step > 0.0:
                a.a_ref_mm_s2 += dxr * d2l_dt2  # bounded now, so kept in the feed-forward
        e = a.x_ref_mm - a.x_mm
        a.e_mm = e
        g = _schedule(p, a.x_mm) if p.gain_schedule != 0 else 1.0
        ffv = p.kffv * a.v_ref_mm_s
        if cp.load_feedforward != 0:
            ffv = ffv / a.vg_theta  # theta >= vg_min > 0: the feed-forward the valve needs under this load
        u = (
            p.kp_per_s * g * e
            + (p.ka_s / g) * (a.a_ref_mm_s2 - a.a_hat_mm_s2)
            + a.integral_mm_s
            + ffv
            + p.kffa_s * a.a_ref_mm_s2
        )
        if cp.dob_gain > 0.0:
            u += a.dob_mm_s
        if cp.ilc_dl_s > 0.0:
            k = cs.ilc_idx
            u += p.ilc_ff_mm_s[k] + ilc_frac * (p.ilc_ff_mm_s[k + 1] - p.ilc_ff_mm_s[k])
        if cc:
            # synchronisation error of axis i: the mean of the others minus x_i, or of its two ring neighbours
            if cp.cc_adjacent != 0:
                i_prev = i - 1 if i > 0 else n - 1
                i_next = i + 1 if i < n - 1 else 0
                es = 0.5 * ((ax[i_prev].x_mm - a.x_mm) + (ax[i_next].x_mm - a.x_mm))
            else:
                es = (x_sum - a.x_mm) / (n - 1) - a.x_mm
            a.cc_integral_mm_s = _clip(
                a.cc_integral_mm_s + cp.cc_ki_per_s2 * es * dt, -p.integral_limit_mm_s, p.integral_limit_mm_s
            )
            u += cp.cc_kp_per_s * es + a.cc_integral_mm_s
        if i == m:
            u_master = u
        y = u / _kvy(p, u)
        sat = 0
        if y > p.y_max_v:
            y = p.y_max_v
            sat = 1
        elif y < -p.y_max_v:
            y = -p.y_max_v
            sat = -1
        # conditional integration (anti-windup): freeze while pushing into the limit
        if not ((sat > 0 and e > 0.0) or (sat < 0 and e < 0.0)):
            a.integral_mm_s = _clip(
                a.integral_mm_s + p.ki_per_s2 * e * dt, -p.integral_limit_mm_s, p.integral_limit_mm_s
            )
        if not math.isfinite(y):
            _trip(state, FAULT_NONFINITE_INTERNAL, i, REACTION_SAFE)
            y = p.safe_command_v
        a.y_cmd_v = y
        a.saturated = 1 if sat != 0 else 0
        y_cmd[i] = y

    # 5. supervision of the outcome, per axis: following error, standstill
    for i in range(n):
        a = ax[i]
        if cp.ferr_ticks > 0:
            a.ferr_count = a.ferr_count + 1 if abs(a.e_mm) > cp.ferr_limit_mm else 0
            if a.ferr_count >= cp.ferr_ticks:
                _trip(state, FAULT_FOLLOWING_ERROR, i, cp.ferr_reaction)
        if cp.standstill_ticks > 0:
            moving = abs(a.x_mm - a.standstill_anchor_mm) >= cp.standstill_motion_mm
            if abs(a.y_cmd_v) >= cp.standstill_command_v and not moving:
                a.standstill_count += 1
            else:
                a.standstill_count = 0
                a.standstill_anchor_mm = a.x_mm
            if a.standstill_count >= cp.standstill_ticks:
                _trip(state, FAULT_STANDSTILL, i, cp.standstill_reaction)
    #    and of the delay (DRSC): its size, and a rate that stays at the stop
    if cp.mode == MODE_DRSC and not held:
        if cp.tau_limit_s > 0.0 and cs.tau_s > cp.tau_limit_s:
            _trip(state, FAULT_TAU_LIMIT, -1, cp.tau_limit_reaction)
        if cp.tau_rate_ticks > 0:
            cs.tau_rate_count = cs.tau_rate_count + 1 if cs.chi >= cp.tau_rate_limit else 0
            if cs.tau_rate_count >= cp.tau_rate_ticks:
                _trip(state, FAULT_TAU_RATE, -1, cp.tau_rate_reaction)

    # 6. synchronisation check
    # the largest pairwise |x_i - x_j| is max(x) - min(x): O(N), same value
    x_hi = ax[0].x_mm
    x_lo = ax[0].x_mm
    for i in range(1, n):
        x_hi = max(x_hi, ax[i].x_mm)
        x_lo = min(x_lo, ax[i].x_mm)
    emax = x_hi - x_lo
    cs.sync_error_mm = emax
    if emax > cp.sync_error_limit_mm:
        _trip(state, FAULT_SYNC_ERROR, -1, REACTION_SAFE)
    if not math.isfinite(cs.tau_s):
        _trip(state, FAULT_NONFINITE_INTERNAL, -1, REACTION_SAFE)
    if cs.reaction == REACTION_SAFE:
        for i in range(n):
            y_cmd[i] = ap[i].safe_command_v
            ax[i].y_cmd_v = ap[i].safe_command_v
    cs.tick += 1
    return cs.fault
