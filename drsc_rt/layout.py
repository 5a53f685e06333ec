"""Memory layout of the controller: parameters, state and path segments.

Each structure is a numpy structured dtype with ``align=True``, so it maps
one-to-one onto a C struct (``dtype.fields`` gives the offsets) and numba reads
it by field name. Three kinds of memory are kept apart (acados / LinuxCNC HAL
style):

* ``CTRL_PARAMS`` (1 record) and ``AXIS_PARAMS`` (one record per axis): set at
  configure time, read-only in the loop.
* ``CTRL_STATE`` (1 record) and ``AXIS_STATE`` (one record per axis): carried
  from one period to the next, written by the step kernel.
* ``SEGMENT`` (one record per path segment): the pre-planned reference
  x_ref(l), read-only in the loop.

Units are in the field names: ``_mm``, ``_s``, ``_v`` (volt), ``_per_s`` ...
The controller works in millimetres and seconds throughout.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "MODE_INDEPENDENT",
    "MODE_MASTER_SLAVE",
    "MODE_DRSC",
    "MODE_CROSS_COUPLED",
    "MODE_NAMES",
    "REACTION_NONE",
    "REACTION_HOLD",
    "REACTION_SAFE",
    "REACTION_NAMES",
    "ILC_POINTS",
    "MV_PHASES",
    "MV_QUEUE",
    "MV_BISECT",
    "MV_LIMIT_MIN",
    "MV_LIMIT_MAX",
    "MV_CMD_NONE",
    "MV_CMD_MOVE",
    "MV_CMD_HALT",
    "MV_CMD_STOP",
    "MV_CMD_RELEASE",
    "MV_STATUS_BUSY",
    "MV_STATUS_ACTIVE",
    "MV_STATUS_DONE",
    "MV_STATUS_ABORTED",
    "MV_STATUS_ERROR",
    "MV_ERROR_NONE",
    "MV_ERROR_LIMIT",
    "MV_ERROR_POSITION",
    "MV_ERROR_STROKE",
    "MV_ERROR_SOFT_LIMIT",
    "MV_ERROR_STOPPED",
    "MV_ERROR_FAULT",
    "MV_ERROR_QUEUE_FULL",
    "ILC_DL_MIN_S",
    "ILC_L0_MAX_S",
    "CTRL_PARAMS",
    "AXIS_PARAMS",
    "CTRL_STATE",
    "AXIS_STATE",
    "SEGMENT",
]

#: Controller modes (``CTRL_PARAMS.mode``); all share the same inner loops.
MODE_INDEPENDENT = 0  # every axis follows x_ref(t); no outer loop
MODE_MASTER_SLAVE = 1  # master follows x_ref(t); the others follow the master's x
MODE_DRSC = 2  # every axis follows x_ref(l), l = t - tau (eq. 18-28)
MODE_CROSS_COUPLED = 3  # every axis follows x_ref(t), its command corrected by the others' positions (Koren)
MODE_NAMES = {
    MODE_INDEPENDENT: "independent",
    MODE_MASTER_SLAVE: "master-slave",
    MODE_DRSC: "drsc",
    MODE_CROSS_COUPLED: "cross-coupled",
}

#: Points of the per-axis learned feed-forward table (AXIS_PARAMS.ilc_ff_mm_s, drsc_rt.learning), uniform in l.
ILC_POINTS = 512
#: The table's grid: l0 + k dl with dl >= ILC_DL_MIN_S and |l0| <= ILC_L0_MAX_S (the kernel checks both,
#: FAULT_BAD_ARGUMENT otherwise): the cell is then computed from l, exactly, in constant time.
ILC_DL_MIN_S = 1e-6
ILC_L0_MAX_S = 1e6

#: Commanded motion (drsc_rt.motion): phases of one jerk-limited profile (a velocity change of at most 4,
#: a cruise, a brake of 3), commands a buffered queue holds, and the planner's fixed bisection count.
MV_PHASES = 8
MV_QUEUE = 4
MV_BISECT = 60
#: A command's velocity, acceleration, deceleration and jerk limits are refused (MV_ERROR_LIMIT) outside
#: [MV_LIMIT_MIN, MV_LIMIT_MAX] (in mm/s, mm/s^2, mm/s^3; the kernel checks them as these literals)
MV_LIMIT_MIN = 1e-6
MV_LIMIT_MAX = 1e12
#: Commands in the mailbox (CTRL_STATE.mv_cmd) and of the profile in control (CTRL_STATE.mv_kind).
MV_CMD_NONE = 0
MV_CMD_MOVE = 1  # move_absolute: to a position at rest
MV_CMD_HALT = 2  # halt: to standstill, moves accepted afterwards
MV_CMD_STOP = 3  # stop: to standstill, then moves refused until release_stop
MV_CMD_RELEASE = 4  # release_stop
#: Status bits of one command (motion_status; PLCopen's Busy, Active, Done, CommandAborted, Error).
MV_STATUS_BUSY = 1  # accepted, not yet done nor aborted (waiting, queued or in control)
MV_STATUS_ACTIVE = 2  # its profile is in control of the reference
MV_STATUS_DONE = 4  # its profile has ended at its target (a halt or stop: at standstill)
MV_STATUS_ABORTED = 8  # another command (or a later one in the mailbox) took over before it was done
MV_STATUS_ERROR = 16  # refused (CTRL_STATE.mv_error_id says why)
#: Why a command was refused (CTRL_STATE.mv_error_id; the table with the texts is drsc_rt.motion.ERRORS).
MV_ERROR_NONE = 0
MV_ERROR_LIMIT = 1  # a velocity, acceleration, deceleration or jerk limit NaN, infinite or out of [MV_LIMIT_MIN, _MAX]
MV_ERROR_POSITION = 2  # the target position NaN or infinite
MV_ERROR_STROKE = 3  # the target outside an axis's stroke (-stroke/2 .. +stroke/2)
MV_ERROR_SOFT_LIMIT = 4  # the target outside the soft limits (CTRL_PARAMS.mv_soft_min_mm .. mv_soft_max_mm)
MV_ERROR_STOPPED = 5  # a move or halt while stopped (release_stop first)
MV_ERROR_FAULT = 6  # a command while a fault or a hold is latched (reset_fault first)
MV_ERROR_QUEUE_FULL = 7  # a buffered move with MV_QUEUE moves already queued (or one waiting in the mailbox)

#: Reactions of the supervision (``CTRL_STATE.reaction`` and the ``*_reaction`` params), graded as
#: Delta RMC's halts: a higher one overrides a lower one, and only reset() or reset_fault() lowers it.
REACTION_NONE = 0  # running normally (a status-only detection sets CTRL_STATE.warning and nothing else)
REACTION_HOLD = 1  # closed-loop hold: the reference stops where it is (dl/dt = 0), the inner loops keep the axes there
REACTION_SAFE = 2  # fault: every valve gets safe_command_v (centred by default), no closed loop
REACTION_NAMES = {REACTION_NONE: "status", REACTION_HOLD: "hold", REACTION_SAFE: "fault"}

CTRL_PARAMS = np.dtype(
    [
        ("dt_s", "f8"),  # sample period
        ("n_axes", "i8"),
        ("mode", "i8"),  # MODE_*
        ("master_axis", "i8"),  # 0-based index of the master (MODE_MASTER_SLAVE)
        ("k_drsc", "f8"),  # DRSC gain k, 1/(mm^2 s): chi [s/s] = k * sum(delta_x[mm] * e~[mm])
        ("deadband_mm", "f8"),  # e_w of eq. 28
        ("chi_filter_gain", "f8"),  # 1 - exp(-dt / chi_filter_s): first-order smoothing of dtau/dt (1 = none)
        ("sync_error_limit_mm", "f8"),  # max pairwise |x_i - x_j| before a fault
        ("delta_x_limit_mm", "f8"),  # |delta_x| is clamped to this (keeps it bounded)
        ("delta_x_decay", "f8"),  # exp(-dt / delta_x_forget_s) per sample (1 = pure integral)
        ("n_segments", "i8"),
        ("path_end_s", "f8"),  # l at which the path is finished (derived)
        ("x_final_mm", "f8"),  # reference after the last segment (derived)
        # supervision: each check trips after *_ticks consecutive samples (0 = off), then reacts
        # with its *_reaction (REACTION_NONE = status only, REACTION_HOLD, REACTION_SAFE)
        ("ferr_limit_mm", "f8"),  # following error: |x_ref_i - x_i| above this ...
        ("ferr_ticks", "i8"),  # ... for this many samples
        ("ferr_reaction", "i8"),
        ("standstill_command_v", "f8"),  # standstill: |command| at least this ...
        ("standstill_motion_mm", "f8"),  # ... while x stays within this of where the count started ...
        ("standstill_ticks", "i8"),  # ... for this many samples
        ("standstill_reaction", "i8"),
        ("tau_limit_s", "f8"),  # delay tau above this (DRSC; 0 = off)
        ("tau_limit_reaction", "i8"),
        ("tau_rate_limit", "f8"),  # dtau/dt (chi) at least this ...
        ("tau_rate_ticks", "i8"),  # ... for this many samples (DRSC)
        ("tau_rate_reaction", "i8"),
        # options beyond the paper (docs/options.md); each is off at its zero / unit value
        ("sign_aware", "i8"),  # 1: only lag in the direction of motion counts in e~ and delta_x (DRSC)
        ("vg_forget", "f8"),  # valve-gain RLS forgetting factor exp(-dt / memory) per sample (0 = estimate off)
        ("vg_min", "f8"),  # bounds of the estimated valve-gain ratio theta
        ("vg_max", "f8"),
        ("chi_rate_step", "f8"),  # max change of chi (= -d2l/dt2 dt) per sample (0 = no limit)
        ("slow_zone_lo_mm", "f8"),  # look-ahead: where x_ref lies in [lo, hi] while moving ...
        ("slow_zone_hi_mm", "f8"),
        ("slow_zone_rate", "f8"),  # ... dl/dt is at most this (1 = off) ...
        ("slow_zone_lead_s", "f8"),  # ... from this far ahead in l (derived from the rate limit)
        ("dob_gain", "f8"),  # 1 - exp(-2 pi f_dob dt): disturbance-observer low-pass (0 = off)
        ("load_feedforward", "i8"),  # 1: velocity feed-forward divided by the estimated valve-gain ratio
        ("cc_kp_per_s", "f8"),  # cross-coupled mode: mm/s of command per mm of synchronisation error
        ("cc_ki_per_s2", "f8"),  # ... and its integral, mm/s per mm s
        ("cc_adjacent", "i8"),  # 1: couple to the neighbours (ring), 0: to the mean of the others
        # learned feed-forward (drsc_rt.learning): AXIS_PARAMS.ilc_ff_mm_s at l = ilc_l0_s + k ilc_dl_s
        ("ilc_l0_s", "f8"),
        ("ilc_dl_s", "f8"),  # grid step in l (0 = the table is off)
        ("ilc_n", "i8"),  # points used, 2 to ILC_POINTS
        # commanded motion (drsc_rt.motion): the window a move's target must lie in (every axis's stroke too)
        ("mv_soft_min_mm", "f8"),
        ("mv_soft_max_mm", "f8"),
    ],
    align=True,
)

AXIS_PARAMS = np.dtype(
    [
        # inner loop, eq. 29, written in velocity units (mm/s of demanded velocity)
        ("kp_per_s", "f8"),  # position gain at mid-stroke: mm/s per mm of error
        ("ka_s", "f8"),  # acceleration feedback gain at mid-stroke: mm/s per mm/s^2
        ("ki_per_s2", "f8"),  # integral gain: mm/s per mm*s of error
        ("kffv", "f8"),  # velocity feed-forward, 1 = the nominal valve gain
        ("kffa_s", "f8"),  # acceleration feed-forward: mm/s per mm/s^2
        ("integral_limit_mm_s", "f8"),  # |integral output| clamp (anti-windup)
        ("gain_schedule", "i8"),  # 1: scale kp by omega_p(x)/omega_p(0), ka by the inverse
        # ratioed gains: demanded velocity [mm/s] -> command [V] per direction
        ("kvy_ext_mm_s_per_v", "f8"),  # extension (positive command)
        ("kvy_ret_mm_s_per_v", "f8"),  # retraction (negative command)
        ("y_max_v", "f8"),  # command saturation, +/- (paper: 5 V)
        ("safe_command_v", "f8"),  # command on a fault (valve centred = 0 V)
        # measurement validity window (stroke limits plus a margin)
        ("x_min_mm", "f8"),
        ("x_max_mm", "f8"),
        # nominal hydraulics for the gain schedule (eq. 11 up to a constant)
        ("area_a_mm2", "f8"),
        ("area_b_mm2", "f8"),
        ("stroke_mm", "f8"),
        ("dead_vol_a_mm3", "f8"),
        ("dead_vol_b_mm3", "f8"),
        ("omega2_mid", "f8"),  # (A_A^2/V_A + A_B^2/V_B) at x = 0, 1/mm^2... (derived)
        # servovalve model for y_hat (eq. 8), ZOH-exact over dt (derived)
        ("valve_phi11", "f8"),
        ("valve_phi12", "f8"),
        ("valve_phi21", "f8"),
        ("valve_phi22", "f8"),
        ("valve_gam1", "f8"),
        ("valve_gam2", "f8"),
        ("valve_rate_max_v_s", "f8"),
        # acceleration estimator: 2nd-order state-variable filter, ZOH-exact (derived)
        ("filt_omega_rad_s", "f8"),
        ("filt_zeta", "f8"),
        ("filt_phi11", "f8"),
        ("filt_phi12", "f8"),
        ("filt_phi21", "f8"),
        ("filt_phi22", "f8"),
        ("filt_gam1", "f8"),
        ("filt_gam2", "f8"),
        ("vg_norm_per_mm", "f8"),  # 1 / (kvy_ext y_max dt): the valve-gain estimate's regressor scale (derived)
        ("ilc_ff_mm_s", "f8", (ILC_POINTS,)),  # learned velocity feed-forward over l, mm/s (drsc_rt.learning)
    ],
    align=True,
)

CTRL_STATE = np.dtype(
    [
        ("tick", "i8"),  # samples processed since reset
        ("t_s", "f8"),  # time of the last processed sample, tick * dt
        ("tau_s", "f8"),  # time delay tau (eq. 19-20), grown by the outer loop only
        ("hold_s", "f8"),  # time the reference stood still in a hold or a fault (0 until the first one)
        ("l_s", "f8"),  # action reference parameter l = t - tau - hold_s
        ("chi", "f8"),  # dtau/dt used at this sample, in [0, 1]
        ("chi_raw", "f8"),  # eq. 26 before the [0, 1] limit
        ("seg_idx", "i8"),  # current path segment (l never decreases)
        ("sync_error_mm", "f8"),  # max pairwise |x_i - x_j| at this sample
        ("fault", "i8"),  # latched fault bits (drsc_rt.faults), 0 = none
        ("fault_axis", "i8"),  # 0-based axis that raised the first fault, -1 = none
        ("fault_tick", "i8"),  # tick at which the fault latched, -1 = none
        ("reaction", "i8"),  # REACTION_*: what the latched bits make the controller do
        ("warning", "i8"),  # latched fault bits of status-only checks (no effect on the outputs)
        ("tau_rate_count", "i8"),  # consecutive samples with chi >= tau_rate_limit
        ("seg_idx_ahead", "i8"),  # path segment of the look-ahead point l + slow_zone_lead_s
        ("ilc_idx", "i8"),  # cell of the learned feed-forward table that holds l (l never decreases)
        # commanded motion (drsc_rt.motion). The mailbox: written by the command functions, taken by step
        ("mv_cmd", "i8"),  # MV_CMD_* waiting for the next step (MV_CMD_NONE = empty)
        ("mv_cmd_id", "i8"),  # its id (ids count up from 1 in the order the commands are given)
        ("mv_cmd_buffered", "i8"),  # 1: start when the motion in progress is done (queued), 0: abort it
        ("mv_cmd_pos_mm", "f8"),  # target position (move)
        ("mv_cmd_vel_mm_s", "f8"),  # velocity limit (move)
        ("mv_cmd_acc_mm_s2", "f8"),  # acceleration limit, |v| growing (move)
        ("mv_cmd_dec_mm_s2", "f8"),  # deceleration limit, |v| shrinking (move, halt, stop)
        ("mv_cmd_jerk_mm_s3", "f8"),  # jerk limit
        ("mv_last_id", "i8"),  # id of the last command given (0 = none yet)
        # the profile in control of the reference: x_ref(l) for l >= mv_l0_s, phase k from mv_t_s[k] (in l,
        # relative to mv_l0_s) with the jerk mv_j_mm_s3[k] from the state (mv_x_mm, mv_v_mm_s, mv_a_mm_s2)[k]
        ("mv_mode", "i8"),  # 0: the pre-planned path (SEGMENT), 1: the commanded profile
        ("mv_id", "i8"),  # id of the command the profile belongs to (0 = none)
        ("mv_kind", "i8"),  # its MV_CMD_*
        ("mv_l0_s", "f8"),
        ("mv_dur_s", "f8"),  # its duration in l
        ("mv_target_mm", "f8"),  # where it ends at rest
        ("mv_n", "i8"),  # phases used, 0 to MV_PHASES
        ("mv_t_s", "f8", (MV_PHASES,)),
        ("mv_x_mm", "f8", (MV_PHASES,)),
        ("mv_v_mm_s", "f8", (MV_PHASES,)),  # dx/dl, mm/s of l
        ("mv_a_mm_s2", "f8", (MV_PHASES,)),
        ("mv_j_mm_s3", "f8", (MV_PHASES,)),
        ("mv_stopped", "i8"),  # 1: stop was commanded: moves and halts are refused until release_stop
        # the queue of buffered moves (first in, first out), mv_q_n of MV_QUEUE used
        ("mv_q_n", "i8"),
        ("mv_q_id", "i8", (MV_QUEUE,)),
        ("mv_q_pos_mm", "f8", (MV_QUEUE,)),
        ("mv_q_vel_mm_s", "f8", (MV_QUEUE,)),
        ("mv_q_acc_mm_s2", "f8", (MV_QUEUE,)),
        ("mv_q_dec_mm_s2", "f8", (MV_QUEUE,)),
        ("mv_q_jerk_mm_s3", "f8", (MV_QUEUE,)),
        # status of the commands by id (motion_status): the last one done, the last range aborted, the last refused
        ("mv_done_id", "i8"),
        ("mv_abort_from_id", "i8"),
        ("mv_abort_to_id", "i8"),
        ("mv_error_cmd_id", "i8"),
        ("mv_error_id", "i8"),  # MV_ERROR_* (drsc_rt.motion) of that refusal
    ],
    align=True,
)

AXIS_STATE = np.dtype(
    [
        ("x_mm", "f8"),  # measurement used at this sample
        ("x_ref_mm", "f8"),  # reference the inner loop tracked (delayed in DRSC)
        ("v_ref_mm_s", "f8"),  # its time derivative (feed-forward)
        ("a_ref_mm_s2", "f8"),  # its second time derivative (feed-forward)
        ("e_mm", "f8"),  # tracking error x_ref - x
        ("v_hat_mm_s", "f8"),  # filtered velocity estimate
        ("a_hat_mm_s2", "f8"),  # filtered acceleration estimate
        ("filt_z1", "f8"),  # filter state: filtered position, mm
        ("filt_z2", "f8"),  # filter state: filtered velocity, mm/s
        ("integral_mm_s", "f8"),  # integral-action output, mm/s
        ("y_hat_v", "f8"),  # modelled spool position (eq. 8), V
        ("ydot_hat_v_s", "f8"),  # modelled spool velocity, V/s
        ("delta_x_mm", "f8"),  # disturbance estimate (eq. 24-25)
        ("y_cmd_v", "f8"),  # command sent at this sample (after saturation)
        ("saturated", "i8"),  # 1 if the command hit +/- y_max this sample
        ("ferr_count", "i8"),  # consecutive samples with |e| > ferr_limit_mm
        ("standstill_count", "i8"),  # consecutive samples of commanded motion without measured motion
        ("standstill_anchor_mm", "f8"),  # x where that count started
        ("vg_theta", "f8"),  # estimated valve-gain ratio (measured / nominal motion), 1 = nominal
        ("vg_p", "f8"),  # its RLS covariance (normalised, at most the prior's 1)
        ("dob_mm_s", "f8"),  # disturbance-observer estimate of the velocity deficit, mm/s
        ("cc_integral_mm_s", "f8"),  # cross-coupled mode: integral of the synchronisation error term
    ],
    align=True,
)

SEGMENT = np.dtype(
    [
        ("l0_s", "f8"),  # start of the segment in the l-domain
        ("l1_s", "f8"),  # end
        ("x0_mm", "f8"),  # position at l0
        ("x1_mm", "f8"),  # position at l1
        ("ta_s", "f8"),  # acceleration (= deceleration) time
        ("acc_mm_s2", "f8"),  # signed acceleration of the first phase
        ("v_peak_mm_s", "f8"),  # signed cruise velocity
    ],
    align=True,
)
