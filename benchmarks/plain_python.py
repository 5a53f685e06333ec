"""The DRSC controller step in plain Python: floats, dicts and lists, ``math`` only, one sample per call.

This is the version a user writes first, before reaching for numpy or
numba: the parameters and the state of each axis are dicts keyed by the
field names of drsc_rt.layout, and ``step`` takes a list of measured
positions (mm) and returns the fault bits, writing the commands (V) into a
list. It follows the kernel's docstring (drsc_rt/_kernels.py::step) with the
same formulas in the same order, so it reproduces the golden trace to the
last bit (tests/test_export.py); it is the "plain Python" alternative of
benchmark figure 2. No numpy inside the step; ``from_arrays`` only converts
a configured Controller's arrays to Python floats once.
"""

from __future__ import annotations

import math

# the constants of drsc_rt.layout / drsc_rt.faults, repeated so the step needs nothing but math
MODE_MASTER_SLAVE = 1
MODE_DRSC = 2
MODE_CROSS_COUPLED = 3
FAULT_NONFINITE_MEASUREMENT = 1
FAULT_OUT_OF_STROKE = 2
FAULT_SYNC_ERROR = 4
FAULT_NONFINITE_INTERNAL = 8
FAULT_BAD_ARGUMENT = 16
FAULT_FOLLOWING_ERROR = 32
FAULT_STANDSTILL = 64
FAULT_TAU_LIMIT = 128
FAULT_TAU_RATE = 256
REACTION_NONE = 0
REACTION_HOLD = 1
REACTION_SAFE = 2
ILC_POINTS = 512


def _record(rec) -> dict:
    """One numpy structured record -> {field: Python float or int}."""
    return {name: rec[name].tolist() for name in rec.dtype.names}  # a float, an int, or a list (a table)


def clip(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


class PlainController:
    """params / axis params / segments / state / axis states as dicts of floats."""

    def __init__(self, params: dict, axis_params: list[dict], segments: list[dict], state: dict, axes: list[dict]):
        self.params = params
        self.axis_params = axis_params
        self.segments = segments
        self.state = state
        self.axes = axes

    @classmethod
    def from_arrays(cls, params, axis_params, segments, state, axis_state) -> PlainController:
        """Copy a configured controller's structured arrays (``Controller.arrays``) into dicts."""
        return cls(
            _record(params[0]),
            [_record(r) for r in axis_params],
            [_record(r) for r in segments],
            _record(state[0]),
            [_record(r) for r in axis_state],
        )

    # ------------------------------------------------------------------ helpers

    def kvy(self, p, y):
        return p["kvy_ext_mm_s_per_v"] if y >= 0.0 else p["kvy_ret_mm_s_per_v"]

    def schedule(self, p, x_mm):
        s = x_mm + 0.5 * p["stroke_mm"]
        va = p["dead_vol_a_mm3"] + p["area_a_mm2"] * clip(s, 0.0, p["stroke_mm"])
        vb = p["dead_vol_b_mm3"] + p["area_b_mm2"] * (p["stroke_mm"] - clip(s, 0.0, p["stroke_mm"]))
        w2 = p["area_a_mm2"] * p["area_a_mm2"] / va + p["area_b_mm2"] * p["area_b_mm2"] / vb
        return clip(math.sqrt(w2 / p["omega2_mid"]), 0.5, 2.0)

    def reference(self, l_s, index="seg_idx"):
        """(x_ref, dx_ref/dl, d2x_ref/dl2) at l; moves the segment index ``state[index]`` forward."""
        seg = self.segments
        idx = self.state[index]
        while idx < self.params["n_segments"] - 1 and l_s >= seg[idx]["l1_s"]:
            idx += 1
        self.state[index] = idx
        s = seg[idx]
        if l_s <= s["l0_s"]:
            return s["x0_mm"], 0.0, 0.0
        if l_s >= s["l1_s"]:
            return s["x1_mm"], 0.0, 0.0
        u = l_s - s["l0_s"]
        T = s["l1_s"] - s["l0_s"]
        acc = s["acc_mm_s2"]
        ta = s["ta_s"]
        if u < ta:
            return s["x0_mm"] + 0.5 * acc * u * u, acc * u, acc
        if u <= T - ta:
            return s["x0_mm"] + 0.5 * acc * ta * ta + s["v_peak_mm_s"] * (u - ta), s["v_peak_mm_s"], 0.0
        r = T - u
        return s["x1_mm"] - 0.5 * acc * r * r, acc * r, -acc

    def trip(self, bit, axis, reaction):
        st = self.state
        if reaction == REACTION_NONE:
            st["warning"] |= bit
            return
        if st["fault"] == 0:
            st["fault_axis"] = axis
            st["fault_tick"] = st["tick"]
        st["fault"] |= bit
        if reaction > st["reaction"]:
            st["reaction"] = reaction

    def safe_outputs(self, y_cmd):
        for p, a, i in zip(self.axis_params, self.axes, range(len(self.axes)), strict=False):
            y_cmd[i] = p["safe_command_v"]
            a["y_cmd_v"] = p["safe_command_v"]

    def reset_fault(self):
        """Clear faults and warnings; resume from the last good state (see _kernels.reset_fault)."""
        st = self.state
        st.update(fault=0, fault_axis=-1, fault_tick=-1, reaction=REACTION_NONE, warning=0, tau_rate_count=0)
        st.update(chi=0.0, chi_raw=0.0)
        for a in self.axes[: self.params["n_axes"]]:
            a.update(delta_x_mm=0.0)  # the outcome counts go on: a cause still present latches at once

    # --------------------------------------------------------------------- step

    def step(self, x_meas: list[float], y_cmd: list[float]) -> int:
        """One sample period; writes y_cmd (V), returns the fault bits (see _kernels.step)."""
        cp = self.params
        st = self.state
        n = cp["n_axes"]
        dt = cp["dt_s"]
        short = len(x_meas) < n or len(y_cmd) < n or len(self.axis_params) < n or len(self.axes) < n
        short = short or (
            cp["ilc_dl_s"] > 0.0
            and (cp["ilc_n"] < 2 or cp["ilc_n"] > ILC_POINTS or cp["ilc_dl_s"] < 1e-6 or abs(cp["ilc_l0_s"]) > 1e6)
        )
        if short or cp["n_segments"] < 1 or len(self.segments) < cp["n_segments"]:
            st["fault"] |= FAULT_BAD_ARGUMENT
            st["reaction"] = REACTION_SAFE
            return st["fault"]
        st["t_s"] = st["tick"] * dt

        # 1. measurement checks
        if st["reaction"] != REACTION_SAFE:
            for i in range(n):
                x = x_meas[i]
                if not math.isfinite(x):
                    self.trip(FAULT_NONFINITE_MEASUREMENT, i, REACTION_SAFE)
                elif x < self.axis_params[i]["x_min_mm"] or x > self.axis_params[i]["x_max_mm"]:
                    self.trip(FAULT_OUT_OF_STROKE, i, REACTION_SAFE)

        # 2. estimators: valve model, disturbance estimate, state-variable filter
        for i in range(n):
            p = self.axis_params[i]
            a = self.axes[i]
            x = x_meas[i]
            good = math.isfinite(x) and p["x_min_mm"] <= x <= p["x_max_mm"]
            if not good:
                x = a["x_mm"]  # the last good value
            y_prev = a["y_hat_v"]
            u = a["y_cmd_v"]
            y1 = p["valve_phi11"] * a["y_hat_v"] + p["valve_phi12"] * a["ydot_hat_v_s"] + p["valve_gam1"] * u
            y2 = p["valve_phi21"] * a["y_hat_v"] + p["valve_phi22"] * a["ydot_hat_v_s"] + p["valve_gam2"] * u
            y2 = clip(y2, -p["valve_rate_max_v_s"], p["valve_rate_max_v_s"])
            if y1 > p["y_max_v"] or y1 < -p["y_max_v"]:
                y1 = clip(y1, -p["y_max_v"], p["y_max_v"])
                y2 = 0.0
            a["y_hat_v"] = y1
            a["ydot_hat_v_s"] = y2
            v_model = self.kvy(p, y1) * y1
            flow = 0.5 * (self.kvy(p, y_prev) * y_prev + v_model)
            theta = a["vg_theta"]
            dx = cp["delta_x_decay"] * a["delta_x_mm"] + theta * flow * dt - (x - a["x_mm"])
            a["delta_x_mm"] = clip(dx, -cp["delta_x_limit_mm"], cp["delta_x_limit_mm"])
            if cp["vg_forget"] > 0.0 and good:  # valve-gain estimate (scalar RLS)
                phi = flow * dt * p["vg_norm_per_mm"]
                z = (x - a["x_mm"]) * p["vg_norm_per_mm"]
                pv = a["vg_p"]
                gain = pv * phi / (cp["vg_forget"] + phi * pv * phi)
                a["vg_theta"] = clip(theta + gain * (z - theta * phi), cp["vg_min"], cp["vg_max"])
                a["vg_p"] = min((pv - gain * phi * pv) / cp["vg_forget"], 1.0)
            z1 = a["filt_z1"]
            z2 = a["filt_z2"]
            a["filt_z1"] = p["filt_phi11"] * z1 + p["filt_phi12"] * z2 + p["filt_gam1"] * x
            a["filt_z2"] = p["filt_phi21"] * z1 + p["filt_phi22"] * z2 + p["filt_gam2"] * x
            a["v_hat_mm_s"] = a["filt_z2"]
            a["a_hat_mm_s2"] = (a["filt_z2"] - z2) / dt
            a["x_mm"] = x
            if cp["dob_gain"] > 0.0:  # disturbance observer on the velocity deficit
                deficit = v_model - a["v_hat_mm_s"]
                a["dob_mm_s"] = clip(
                    a["dob_mm_s"] + cp["dob_gain"] * (deficit - a["dob_mm_s"]),
                    -p["integral_limit_mm_s"],
                    p["integral_limit_mm_s"],
                )

        if st["reaction"] == REACTION_SAFE:
            self.safe_outputs(y_cmd)
            for a in self.axes:
                a["saturated"] = 0
            st["chi"] = 0.0
            st["hold_s"] = st["t_s"] - st["tau_s"] - st["l_s"]
            st["tick"] += 1
            return st["fault"]

        # 3. outer loop
        held = st["reaction"] == REACTION_HOLD
        if held:
            l_s = st["l_s"]
            st["hold_s"] = st["t_s"] - st["tau_s"] - l_s
        else:
            l_s = st["t_s"] - st["tau_s"] - st["hold_s"]
        st["l_s"] = l_s
        ilc_frac = 0.0
        if cp["ilc_dl_s"] > 0.0:  # learned feed-forward: the table cell that holds l (the kernel computes it
            # from l; this forward walk is the definition it is tested against, tests/test_export.py)
            while st["ilc_idx"] < cp["ilc_n"] - 2 and l_s >= cp["ilc_l0_s"] + (st["ilc_idx"] + 1) * cp["ilc_dl_s"]:
                st["ilc_idx"] += 1
            ilc_frac = clip((l_s - cp["ilc_l0_s"]) / cp["ilc_dl_s"] - st["ilc_idx"], 0.0, 1.0)
        xr, dxr, ddxr = self.reference(l_s)
        if dxr == 0.0 and ddxr == 0.0:
            for a in self.axes:
                a["delta_x_mm"] = 0.0
        dl_dt = 1.0
        d2l_dt2 = 0.0
        if held:
            dl_dt = 0.0
            st["chi_raw"] = 0.0
            st["chi"] = 0.0
        elif cp["mode"] == MODE_DRSC:
            s = self.segments[st["seg_idx"]]
            dirn = 1.0 if s["x1_mm"] > s["x0_mm"] else (-1.0 if s["x1_mm"] < s["x0_mm"] else 0.0)
            chi_raw = 0.0
            for a in self.axes[:n]:
                e = xr - a["x_mm"]
                if e > cp["deadband_mm"]:
                    et = e - cp["deadband_mm"]
                elif e < -cp["deadband_mm"]:
                    et = e + cp["deadband_mm"]
                else:
                    et = 0.0
                d = a["delta_x_mm"]
                if cp["sign_aware"] != 0:  # only lag in the direction of motion counts
                    if et * dirn < 0.0:
                        et = 0.0
                    if d * dirn < 0.0:
                        d = 0.0
                chi_raw += d * et
            chi_raw *= cp["k_drsc"]
            chi_c = clip(chi_raw, 0.0, 1.0) if math.isfinite(chi_raw) else 1.0
            if cp["slow_zone_rate"] < 1.0:  # look-ahead: slow down before and in the zone
                xa, dxa, _ = self.reference(l_s + cp["slow_zone_lead_s"], "seg_idx_ahead")
                lo, hi = cp["slow_zone_lo_mm"], cp["slow_zone_hi_mm"]
                if (dxa != 0.0 and lo <= xa <= hi) or (dxr != 0.0 and lo <= xr <= hi):
                    chi_c = max(chi_c, 1.0 - cp["slow_zone_rate"])
            chi = st["chi"] + cp["chi_filter_gain"] * (chi_c - st["chi"])
            if cp["chi_rate_step"] > 0.0:  # smooth delay rate: |d2l/dt2| limited
                chi = st["chi"] + clip(chi - st["chi"], -cp["chi_rate_step"], cp["chi_rate_step"])
                d2l_dt2 = (st["chi"] - chi) / dt
            st["chi_raw"] = chi_raw
            st["chi"] = chi
            dl_dt = 1.0 - chi
            st["tau_s"] += chi * dt
        else:
            st["chi_raw"] = 0.0
            st["chi"] = 0.0

        # 4. inner loops (master first in master/slave)
        ms = cp["mode"] == MODE_MASTER_SLAVE
        m = cp["master_axis"] if ms else 0
        u_master = 0.0
        cc = cp["mode"] == MODE_CROSS_COUPLED
        x_sum = 0.0
        if cc:
            for a in self.axes[:n]:
                x_sum += a["x_mm"]
        for j in range(n):
            i = m + j  # (m + j) mod n, as the kernel writes it
            if i >= n:
                i -= n
            p = self.axis_params[i]
            a = self.axes[i]
            if ms and i != m:
                a["x_ref_mm"] = self.axes[m]["x_mm"]
                a["v_ref_mm_s"] = u_master
                a["a_ref_mm_s2"] = self.axes[m]["a_ref_mm_s2"]
            else:
                a["x_ref_mm"] = xr
                a["v_ref_mm_s"] = dxr * dl_dt
                a["a_ref_mm_s2"] = ddxr * dl_dt * dl_dt
                if cp["chi_rate_step"] > 0.0:
                    a["a_ref_mm_s2"] += dxr * d2l_dt2
            e = a["x_ref_mm"] - a["x_mm"]
            a["e_mm"] = e
            g = self.schedule(p, a["x_mm"]) if p["gain_schedule"] != 0 else 1.0
            ffv = p["kffv"] * a["v_ref_mm_s"]
            if cp["load_feedforward"] != 0:
                ffv = ffv / a["vg_theta"]
            u = (
                p["kp_per_s"] * g * e
                + (p["ka_s"] / g) * (a["a_ref_mm_s2"] - a["a_hat_mm_s2"])
                + a["integral_mm_s"]
                + ffv
                + p["kffa_s"] * a["a_ref_mm_s2"]
            )
            if cp["dob_gain"] > 0.0:
                u += a["dob_mm_s"]
            if cp["ilc_dl_s"] > 0.0:
                tab = p["ilc_ff_mm_s"]
                k = st["ilc_idx"]
                u += tab[k] + ilc_frac * (tab[k + 1] - tab[k])
            if cc:  # cross-coupling: the mean of the others (or the two ring neighbours) minus x_i
                if cp["cc_adjacent"] != 0:
                    xp = self.axes[i - 1 if i > 0 else n - 1]["x_mm"]
                    xn = self.axes[i + 1 if i < n - 1 else 0]["x_mm"]
                    es = 0.5 * ((xp - a["x_mm"]) + (xn - a["x_mm"]))
                else:
                    es = (x_sum - a["x_mm"]) / (n - 1) - a["x_mm"]
                a["cc_integral_mm_s"] = clip(
                    a["cc_integral_mm_s"] + cp["cc_ki_per_s2"] * es * dt,
                    -p["integral_limit_mm_s"],
                    p["integral_limit_mm_s"],
                )
                u += cp["cc_kp_per_s"] * es + a["cc_integral_mm_s"]
            if i == m:
                u_master = u
            y = u / self.kvy(p, u)  # k_vy > 0 is checked at configure time
            sat = 0
            if y > p["y_max_v"]:
                y = p["y_max_v"]
                sat = 1
            elif y < -p["y_max_v"]:
                y = -p["y_max_v"]
                sat = -1
            if not ((sat > 0 and e > 0.0) or (sat < 0 and e < 0.0)):
                a["integral_mm_s"] = clip(
                    a["integral_mm_s"] + p["ki_per_s2"] * e * dt, -p["integral_limit_mm_s"], p["integral_limit_mm_s"]
                )
            if not math.isfinite(y):
                self.trip(FAULT_NONFINITE_INTERNAL, i, REACTION_SAFE)
                y = p["safe_command_v"]
            a["y_cmd_v"] = y
            a["saturated"] = 1 if sat != 0 else 0
            y_cmd[i] = y

        # 5. supervision: following error, standstill, delay and delay rate
        for i in range(n):
            a = self.axes[i]
            if cp["ferr_ticks"] > 0:
                a["ferr_count"] = a["ferr_count"] + 1 if abs(a["e_mm"]) > cp["ferr_limit_mm"] else 0
                if a["ferr_count"] >= cp["ferr_ticks"]:
                    self.trip(FAULT_FOLLOWING_ERROR, i, cp["ferr_reaction"])
            if cp["standstill_ticks"] > 0:
                moving = abs(a["x_mm"] - a["standstill_anchor_mm"]) >= cp["standstill_motion_mm"]
                if abs(a["y_cmd_v"]) >= cp["standstill_command_v"] and not moving:
                    a["standstill_count"] += 1
                else:
                    a["standstill_count"] = 0
                    a["standstill_anchor_mm"] = a["x_mm"]
                if a["standstill_count"] >= cp["standstill_ticks"]:
                    self.trip(FAULT_STANDSTILL, i, cp["standstill_reaction"])
        if cp["mode"] == MODE_DRSC and not held:
            if cp["tau_limit_s"] > 0.0 and st["tau_s"] > cp["tau_limit_s"]:
                self.trip(FAULT_TAU_LIMIT, -1, cp["tau_limit_reaction"])
            if cp["tau_rate_ticks"] > 0:
                st["tau_rate_count"] = st["tau_rate_count"] + 1 if st["chi"] >= cp["tau_rate_limit"] else 0
                if st["tau_rate_count"] >= cp["tau_rate_ticks"]:
                    self.trip(FAULT_TAU_RATE, -1, cp["tau_rate_reaction"])

        # 6. synchronisation check
        emax = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                d = abs(self.axes[i]["x_mm"] - self.axes[j]["x_mm"])
                if d > emax:
                    emax = d
        st["sync_error_mm"] = emax
        if emax > cp["sync_error_limit_mm"]:
            self.trip(FAULT_SYNC_ERROR, -1, REACTION_SAFE)
        if not math.isfinite(st["tau_s"]):
            self.trip(FAULT_NONFINITE_INTERNAL, -1, REACTION_SAFE)
        if st["reaction"] == REACTION_SAFE:
            self.safe_outputs(y_cmd)
        st["tick"] += 1
        return st["fault"]
