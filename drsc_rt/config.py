"""Controller configuration: the parameter tables, their units and ranges, and the builders.

RT-safety: not RT-safe; it runs when a controller is configured and refuses bad values there
(one-line ConfigError), never inside the loop. What it builds, the CTRL_PARAMS / AXIS_PARAMS
records, is what the RT-safe kernel (drsc_rt._kernels.step) reads.

A controller is configured from two TOML-shaped tables:

* ``[controller]`` with the keys of ``CONTROLLER_FIELDS`` and one sub-table
  per axis, ``[controller.axis1]`` ... ``[controller.axisN]``, with the keys of
  ``AXIS_FIELDS`` (inner-loop gains and the nominal model the controller
  knows: the areas, volumes and valve data a manufacturer would give);
* ``[path]`` with ``start_mm``, ``start_delay_s`` and ``[[path.move]]`` (see
  drsc_rt.planner).

Validation happens here, once, with one-line errors naming the field, its
unit and the allowed range. Nothing here is RT-safe; it runs at configure time.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from drsc_rt.errors import ConfigError
from drsc_rt.fields import Choice, Field, Switch, check_choice, check_switch, check_value
from drsc_rt.layout import AXIS_PARAMS, CTRL_PARAMS, ILC_POINTS, MODE_NAMES, REACTION_NAMES
from drsc_rt.planner import build_segments

__all__ = [
    "CONTROLLER_FIELDS",
    "AXIS_FIELDS",
    "MODES",
    "Switch",
    "check_switch",
    "Choice",
    "REACTIONS",
    "resolve_controller",
    "build_params",
    "zoh_second_order",
]

MODES = {name: code for code, name in MODE_NAMES.items()}
REACTIONS = {name: code for code, name in REACTION_NAMES.items()}


_REACTION_DOC = "on a trip: warn only, stop the reference and hold in closed loop, or fault (valves safe)"

# Supervision defaults: the paper's runs (path1, path2, every mode and k) pass them with margin; measured
# on the shipped scenarios (docs/supervision.md): largest following error 12.1 mm (path2, independent axes,
# axis 2 stalled against the stiff environment: 2.7 s above 2 mm), longest commanded motion (>= 1 V) within
# 1 um 0.76 s (the same stalled axis, creeping), largest tau 2.57 s, longest chi >= 0.99 0.97 s (path2, k 0.25).
CONTROLLER_FIELDS: dict[str, Field | Choice] = {
    "k": Field(4.0, "1/(mm^2 s)", 0.0, 1e6, "DRSC gain k: chi [s/s] = k sum(delta_x e~) with mm (paper: 0.25, 1, 4)"),
    "deadband_mm": Field(0.0, "mm", 0.0, 1e3, "dead-band e_w on the tracking error, eq. 28"),
    "chi_filter_s": Field(0.0, "s", 0.0, 10.0, "time constant smoothing dtau/dt (0 = the paper's law unfiltered)"),
    "sync_error_limit_mm": Field(20.0, "mm", 0.0, 1e5, "max pairwise |x_i - x_j| before a latched fault", True),
    "delta_x_limit_mm": Field(100.0, "mm", 0.0, 1e6, "|delta_x| clamp that keeps the estimate bounded", True),
    "delta_x_forget_s": Field(0.5, "s", 0.0, 1e6, "time constant of the leaky delta_x integral (0 = pure integral)"),
    "accel_filter_hz": Field(80.0, "Hz", 0.0, 1e5, "bandwidth of the position -> acceleration filter", True),
    "accel_filter_damping": Field(0.7071, "1", 0.0, 10.0, "damping of that filter", True),
    "following_error_limit_mm": Field(25.0, "mm", 0.0, 1e5, "trip when |x_ref_i - x_i| stays above this", True),
    "following_error_time_s": Field(0.05, "s", 0.0, 1e5, "... for this long (0 = the check is off)"),
    "following_error_reaction": Choice("hold", tuple(REACTIONS), _REACTION_DOC),
    "standstill_command_v": Field(1.0, "V", 0.0, 100.0, "trip when |command| stays at least this ...", True),
    "standstill_motion_mm": Field(0.001, "mm", 0.0, 1e4, "... and the axis moves less than this ...", True),
    "standstill_time_s": Field(2.0, "s", 0.0, 1e5, "... for this long: a stuck axis or sensor (0 = off)"),
    "standstill_reaction": Choice(
        "fault", tuple(REACTIONS), "fault by default: a closed-loop hold on a stuck sensor holds nothing"
    ),
    "tau_limit_s": Field(10.0, "s", 0.0, 1e9, "trip when the DRSC delay tau exceeds this (0 = off)"),
    "tau_limit_reaction": Choice("hold", tuple(REACTIONS), _REACTION_DOC),
    "tau_rate_limit": Field(0.99, "s/s", 0.0, 1.0, "trip when dtau/dt (chi) stays at least this ...", True),
    "tau_rate_time_s": Field(3.0, "s", 0.0, 1e5, "... for this long: the reference stalled (0 = off)"),
    "tau_rate_reaction": Choice("hold", tuple(REACTIONS), _REACTION_DOC),
    # options beyond the paper (docs/options.md): each default is off, the paper's law
    "sign_aware": Switch(False, "DRSC: only lag in the direction of motion counts in e~ and delta_x"),
    "valve_gain_memory_s": Field(
        0.0, "s", 0.0, 1e6, "memory of the valve-gain estimate scaling delta_x's model (RLS; 0 = off)"
    ),
    "valve_gain_min": Field(0.3, "1", 0.0, 1.0, "lower bound of the estimated valve-gain ratio", True),
    "valve_gain_max": Field(1.5, "1", 1.0, 10.0, "upper bound of the estimated valve-gain ratio"),
    "delay_accel_limit_per_s": Field(
        0.0, "1/s", 0.0, 1e6, "limit of |d2l/dt2|: a stop of the reference is a planned deceleration (0 = none)"
    ),
    "slow_zone_from_mm": Field(-1e5, "mm", -1e5, 1e5, "look-ahead zone: where x_ref is from here ..."),
    "slow_zone_to_mm": Field(1e5, "mm", -1e5, 1e5, "... to here while the path moves (e.g. a known contact) ..."),
    "slow_zone_rate": Field(1.0, "s/s", 0.0, 1.0, "... dl/dt is at most this, reached before it (1 = off)", True),
    "dob_hz": Field(0.0, "Hz", 0.0, 1e4, "bandwidth of the disturbance observer on the velocity deficit (0 = off)"),
    "load_feedforward": Switch(False, "velocity feed-forward divided by the estimated valve-gain ratio"),
    "cross_coupling_kp_per_s": Field(
        25.0, "1/s", 0.0, 1e5, "cross-coupled mode: mm/s of command per mm of synchronisation error"
    ),
    "cross_coupling_ki_per_s2": Field(0.0, "1/s^2", 0.0, 1e7, "cross-coupled mode: its integral gain"),
    "cross_coupling": Choice(
        "relative", ("relative", "adjacent"), "couple each axis to the mean of the others, or to its ring neighbours"
    ),
}

AXIS_FIELDS: dict[str, Field | Switch] = {
    "kp_per_s": Field(40.0, "1/s", 0.0, 1e5, "position gain at mid-stroke (mm/s per mm)"),
    "ka_s": Field(1e-4, "s", 0.0, 10.0, "acceleration feedback gain at mid-stroke (mm/s per mm/s^2)"),
    "ki_per_s2": Field(200.0, "1/s^2", 0.0, 1e7, "integral gain (mm/s per mm s)"),
    "kffv": Field(1.0, "1", 0.0, 10.0, "velocity feed-forward (1 = nominal valve gain)"),
    "kffa_s": Field(0.003, "s", 0.0, 10.0, "acceleration feed-forward (mm/s per mm/s^2)"),
    "integral_limit_mm_s": Field(250.0, "mm/s", 0.0, 1e5, "integral-action clamp (anti-windup); 250 = full command"),
    "gain_schedule": Switch(True, "schedule kp, ka with omega_p(x) (eq. 11)"),
    "kvy_extend_mm_s_per_v": Field(
        50.0, "mm/s/V", 0.0, 1e5, "nominal valve gain extending (Table 1: 250 mm/s at 5 V)", True
    ),
    "kvy_retract_mm_s_per_v": Field(
        math.nan, "mm/s/V", 0.0, 1e5, "nominal valve gain retracting; default kvy_extend sqrt(A_B/A_A)", True
    ),
    "command_max_v": Field(5.0, "V", 0.0, 100.0, "command saturation +/- (Table 1: 5 V)", True),
    "safe_command_v": Field(0.0, "V", -100.0, 100.0, "command on a fault (0 = valve centred)"),
    "stroke_margin_mm": Field(5.0, "mm", 0.0, 1e4, "a measurement this far outside the stroke is a fault"),
    "bore_mm": Field(63.0, "mm", 0.0, 1000.0, "nominal bore (gain schedule)", True),
    "rod_mm": Field(45.0, "mm", 0.0, 1000.0, "nominal rod diameter (gain schedule)"),
    "stroke_mm": Field(200.0, "mm", 0.0, 10000.0, "stroke; positions are from mid-stroke", True),
    "dead_volume_a_cm3": Field(100.0, "cm^3", 0.0, 1e6, "nominal dead volume A (gain schedule)", True),
    "dead_volume_b_cm3": Field(100.0, "cm^3", 0.0, 1e6, "nominal dead volume B (gain schedule)", True),
    "valve_bandwidth_hz": Field(185.0, "Hz", 0.0, 1e4, "nominal omega_v/2pi of the y_hat model (eq. 8)", True),
    "valve_damping": Field(0.8, "1", 0.0, 10.0, "nominal xi_v of the y_hat model", True),
    "valve_rate_limit_v_per_s": Field(2500.0, "V/s", 0.0, 1e7, "nominal spool rate limit of the y_hat model", True),
}


def _check_table(where: str, given: dict, fields: dict[str, Field | Switch], extra: tuple[str, ...] = ()) -> dict:
    if not isinstance(given, dict):
        raise ConfigError(f"{where} must be a table, got {type(given).__name__}")
    unknown = sorted(k for k in given if k not in fields and k not in extra)
    if unknown:
        raise ConfigError(f"{where}: unknown parameter {unknown[0]!r}; allowed: {', '.join([*fields, *extra])}")
    out = {}
    for name, f in fields.items():
        v = given.get(name, f.default)
        if isinstance(f, Switch):
            out[name] = check_switch(where, name, v)
            continue
        if isinstance(f, Choice):
            out[name] = check_choice(where, name, v, f)
            continue
        if name not in given and isinstance(v, float) and math.isnan(v):
            out[name] = v  # derived below
            continue
        out[name] = check_value(where, name, v, f)
    return out


def resolve_controller(table: dict, n_axes: int) -> dict:
    """Validated, complete ``[controller]`` table (defaults filled, derived values set)."""
    where = "controller"
    if not isinstance(table, dict):
        raise ConfigError(f"[controller] must be a table, got {type(table).__name__}")
    axis_keys = tuple(f"axis{i}" for i in range(1, n_axes + 1))
    given = dict(table)
    mode = given.pop("mode", "drsc")
    if not isinstance(mode, str) or mode not in MODES:
        raise ConfigError(f"controller.mode = {mode!r} is unknown; allowed: {', '.join(MODES)}")
    master = given.pop("master_axis", n_axes)
    if isinstance(master, bool) or not isinstance(master, int) or not 1 <= master <= n_axes:
        raise ConfigError(f"controller.master_axis = {master!r} must be an axis number from 1 to {n_axes}")
    stray = sorted(k for k in given if k.startswith("axis") and k not in axis_keys)
    if stray:
        raise ConfigError(
            f"controller.{stray[0]} has no matching axis: this scenario has {n_axes} axes (plant.axis1..axis{n_axes})"
        )
    out = {"mode": mode, "master_axis": master}
    out.update(_check_table(where, {k: v for k, v in given.items() if k not in axis_keys}, CONTROLLER_FIELDS))
    if out["load_feedforward"] and out["valve_gain_memory_s"] <= 0.0:
        raise ConfigError("controller.load_feedforward needs the valve-gain estimate: set valve_gain_memory_s > 0 (s)")
    if out["slow_zone_from_mm"] > out["slow_zone_to_mm"]:
        raise ConfigError("controller.slow_zone_from_mm must be at most slow_zone_to_mm (mm)")
    for key in axis_keys:
        ax = _check_table(f"{where}.{key}", given.get(key, {}), AXIS_FIELDS)
        if ax["rod_mm"] >= ax["bore_mm"]:
            raise ConfigError(f"{where}.{key}.rod_mm must be smaller than bore_mm")
        if abs(ax["safe_command_v"]) > ax["command_max_v"]:
            raise ConfigError(
                f"{where}.{key}.safe_command_v must lie within +/- command_max_v = {ax['command_max_v']:g} V"
            )
        if math.isnan(ax["kvy_retract_mm_s_per_v"]):
            aa = ax["bore_mm"] ** 2
            ab = aa - ax["rod_mm"] ** 2
            ax["kvy_retract_mm_s_per_v"] = ax["kvy_extend_mm_s_per_v"] * math.sqrt(ab / aa)
        out[key] = ax
    return out


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a Taylor series (small matrices)."""
    norm = np.abs(a).sum(axis=1).max()
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    m = a / 2.0**s
    term = np.eye(len(a))
    out = np.eye(len(a))
    for k in range(1, 20):
        term = term @ m / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


@functools.lru_cache(maxsize=1024)  # a study's variants rebuild the same few valves and filters
def zoh_second_order(omega: float, zeta: float, dt: float) -> tuple[float, float, float, float, float, float]:
    """Exact zero-order-hold discretisation of z'' = w^2 (u - z) - 2 zeta w z'.

    Returns (phi11, phi12, phi21, phi22, gam1, gam2) with
    [z, z']_{k+1} = Phi [z, z']_k + Gam u_k.
    """
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0
    aug[1, 0] = -omega * omega
    aug[1, 1] = -2.0 * zeta * omega
    aug[1, 2] = omega * omega
    e = expm(aug * dt)
    return e[0, 0], e[0, 1], e[1, 0], e[1, 1], e[0, 2], e[1, 2]


def _ticks(time_s: float, dt_s: float) -> int:
    """Samples a check must see in a row to trip after ``time_s`` (at least 1; 0 = off)."""
    return 0 if time_s <= 0.0 else max(1, int(math.ceil(time_s / dt_s - 1e-9)))


def build_params(ctrl: dict, path: dict, n_axes: int, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(CTRL_PARAMS[1], AXIS_PARAMS[N], SEGMENT[n]) from resolved tables."""
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and 1e-6 <= dt_s <= 1.0):
        raise ConfigError(f"dt_s = {dt_s!r} s is out of range: allowed 1e-6 to 1 s")
    if n_axes < 2:
        raise ConfigError(f"the scenario has {n_axes} axis; DRSC needs at least 2 (plant.axis1, plant.axis2)")
    segments = build_segments(path["start_mm"], path["start_delay_s"], path["move"])
    cp = np.zeros(1, CTRL_PARAMS)
    c = cp[0]
    c["dt_s"] = dt_s
    c["n_axes"] = n_axes
    c["mode"] = MODES[ctrl["mode"]]
    c["master_axis"] = ctrl["master_axis"] - 1
    c["k_drsc"] = ctrl["k"]
    c["deadband_mm"] = ctrl["deadband_mm"]
    c["chi_filter_gain"] = 1.0 - math.exp(-dt_s / ctrl["chi_filter_s"]) if ctrl["chi_filter_s"] > 0 else 1.0
    c["sync_error_limit_mm"] = ctrl["sync_error_limit_mm"]
    c["delta_x_limit_mm"] = ctrl["delta_x_limit_mm"]
    c["delta_x_decay"] = math.exp(-dt_s / ctrl["delta_x_forget_s"]) if ctrl["delta_x_forget_s"] > 0 else 1.0
    c["n_segments"] = len(segments)
    c["path_end_s"] = segments[-1]["l1_s"]
    c["x_final_mm"] = segments[-1]["x1_mm"]
    c["ferr_limit_mm"] = ctrl["following_error_limit_mm"]
    c["ferr_ticks"] = _ticks(ctrl["following_error_time_s"], dt_s)
    c["ferr_reaction"] = REACTIONS[ctrl["following_error_reaction"]]
    c["standstill_command_v"] = ctrl["standstill_command_v"]
    c["standstill_motion_mm"] = ctrl["standstill_motion_mm"]
    c["standstill_ticks"] = _ticks(ctrl["standstill_time_s"], dt_s)
    c["standstill_reaction"] = REACTIONS[ctrl["standstill_reaction"]]
    c["tau_limit_s"] = ctrl["tau_limit_s"]
    c["tau_limit_reaction"] = REACTIONS[ctrl["tau_limit_reaction"]]
    c["tau_rate_limit"] = ctrl["tau_rate_limit"]
    c["tau_rate_ticks"] = _ticks(ctrl["tau_rate_time_s"], dt_s)
    c["tau_rate_reaction"] = REACTIONS[ctrl["tau_rate_reaction"]]
    c["sign_aware"] = int(ctrl["sign_aware"])
    mem = ctrl["valve_gain_memory_s"]
    c["vg_forget"] = math.exp(-dt_s / mem) if mem > 0 else 0.0
    c["vg_min"] = ctrl["valve_gain_min"]
    c["vg_max"] = ctrl["valve_gain_max"]
    accel = ctrl["delay_accel_limit_per_s"]
    c["chi_rate_step"] = accel * dt_s
    c["slow_zone_lo_mm"] = ctrl["slow_zone_from_mm"]
    c["slow_zone_hi_mm"] = ctrl["slow_zone_to_mm"]
    rate = ctrl["slow_zone_rate"]
    c["slow_zone_rate"] = rate
    # the l covered while dl/dt ramps from 1 to the zone's rate at the d2l/dt2 limit, plus the filter's lag
    ramp = 0.5 * (1.0 + rate) * (1.0 - rate) / accel if accel > 0 else 0.0
    c["slow_zone_lead_s"] = ramp + ctrl["chi_filter_s"]
    c["dob_gain"] = 1.0 - math.exp(-2.0 * math.pi * ctrl["dob_hz"] * dt_s) if ctrl["dob_hz"] > 0 else 0.0
    c["load_feedforward"] = int(ctrl["load_feedforward"])
    c["cc_kp_per_s"] = ctrl["cross_coupling_kp_per_s"]
    c["cc_ki_per_s2"] = ctrl["cross_coupling_ki_per_s2"]
    c["cc_adjacent"] = int(ctrl["cross_coupling"] == "adjacent")
    c["ilc_n"] = ILC_POINTS  # the learned table is off (ilc_dl_s = 0) until drsc_rt.learning sets it
    c["mv_soft_min_mm"] = -1e5  # commanded motion: no soft limits beyond the strokes until set_soft_limits
    c["mv_soft_max_mm"] = 1e5
    ap = np.zeros(n_axes, AXIS_PARAMS)
    filt = zoh_second_order(2.0 * math.pi * ctrl["accel_filter_hz"], ctrl["accel_filter_damping"], dt_s)
    for i in range(n_axes):
        a = ctrl[f"axis{i + 1}"]
        r = ap[i]
        for src, dst in (
            ("kp_per_s", "kp_per_s"),
            ("ka_s", "ka_s"),
            ("ki_per_s2", "ki_per_s2"),
            ("kffv", "kffv"),
            ("kffa_s", "kffa_s"),
            ("integral_limit_mm_s", "integral_limit_mm_s"),
            ("kvy_extend_mm_s_per_v", "kvy_ext_mm_s_per_v"),
            ("kvy_retract_mm_s_per_v", "kvy_ret_mm_s_per_v"),
            ("command_max_v", "y_max_v"),
            ("safe_command_v", "safe_command_v"),
            ("stroke_mm", "stroke_mm"),
            ("valve_rate_limit_v_per_s", "valve_rate_max_v_s"),
        ):
            r[dst] = a[src]
        r["gain_schedule"] = int(a["gain_schedule"])
        half = 0.5 * a["stroke_mm"]
        r["x_min_mm"] = -half - a["stroke_margin_mm"]
        r["x_max_mm"] = half + a["stroke_margin_mm"]
        r["area_a_mm2"] = math.pi / 4.0 * a["bore_mm"] ** 2
        r["area_b_mm2"] = r["area_a_mm2"] - math.pi / 4.0 * a["rod_mm"] ** 2
        r["dead_vol_a_mm3"] = a["dead_volume_a_cm3"] * 1e3
        r["dead_vol_b_mm3"] = a["dead_volume_b_cm3"] * 1e3
        va = r["dead_vol_a_mm3"] + r["area_a_mm2"] * half
        vb = r["dead_vol_b_mm3"] + r["area_b_mm2"] * half
        r["omega2_mid"] = r["area_a_mm2"] ** 2 / va + r["area_b_mm2"] ** 2 / vb
        v = zoh_second_order(2.0 * math.pi * a["valve_bandwidth_hz"], a["valve_damping"], dt_s)
        r["valve_phi11"], r["valve_phi12"], r["valve_phi21"], r["valve_phi22"], r["valve_gam1"], r["valve_gam2"] = v
        r["filt_omega_rad_s"] = 2.0 * math.pi * ctrl["accel_filter_hz"]
        r["filt_zeta"] = ctrl["accel_filter_damping"]
        r["filt_phi11"], r["filt_phi12"], r["filt_phi21"], r["filt_phi22"], r["filt_gam1"], r["filt_gam2"] = filt
        r["vg_norm_per_mm"] = 1.0 / (a["kvy_extend_mm_s_per_v"] * a["command_max_v"] * dt_s)
    return cp, ap, segments
