"""The simulation the HIL run must equal: drsc_rt's step and the plant, with the frames' rounding between.

Compiled with drsc_rt._jit.rt_jit: cached, no numba runtime (NRT), so nothing here may allocate.

A thin numba loop (private) around the unchanged core kernels
(``drsc_rt._kernels.step``, ``plant._kernels.measure`` / ``advance``): per
period the measured position goes through the TPDO's 0.1 um counts and the
command through the RPDO's integer setpoint, with the same formulas as
hil.codec (floor(v / lsb + 0.5), clamped), so a lockstep HIL run reproduces it
sample for sample.
"""

from __future__ import annotations

import math

from drsc_rt import _kernels
from drsc_rt._jit import rt_jit
from plant import _kernels as plant_kernels


@rt_jit
def reference_loop(
    cp,
    ap,
    seg,
    cs,
    ax,
    pp,
    ps,
    n_sub,
    pos_lsb_mm,
    cmd_lsb_v,
    cmd_max_counts,
    x_meas,
    y_cmd,
    y_applied,
    log_x,
    log_ref,
    log_y,
    log_dx,
    log_tau,
    log_l,
    log_sync,
    log_fault,
):
    """Run len(log_tau) periods; returns the number of samples run (stops after the sample a fault latches)."""
    n = cp[0].n_axes
    dt = cp[0].dt_s
    for k in range(log_tau.shape[0]):
        plant_kernels.measure(pp, ps, x_meas)
        for i in range(n):  # TPDO: position counts of 0.1 um, rounded half up
            x_meas[i] = math.floor(x_meas[i] / pos_lsb_mm + 0.5) * pos_lsb_mm
        status = _kernels.step(cp, ap, seg, cs, ax, x_meas, y_cmd)
        for i in range(n):  # RPDO: integer setpoint, rounded half up, clamped
            c = math.floor(y_cmd[i] / cmd_lsb_v[i] + 0.5)
            if c > cmd_max_counts:
                c = cmd_max_counts
            elif c < -cmd_max_counts:
                c = -cmd_max_counts
            y_applied[i] = c * cmd_lsb_v[i]
            log_x[k, i] = x_meas[i]
            log_ref[k, i] = ax[i].x_ref_mm
            log_y[k, i] = y_cmd[i]
            log_dx[k, i] = ax[i].delta_x_mm
        log_tau[k] = cs[0].tau_s
        log_l[k] = cs[0].l_s
        log_sync[k] = cs[0].sync_error_mm
        log_fault[k] = status
        if status != 0:
            return k + 1
        plant_kernels.advance(pp, ps, y_applied, dt, n_sub)
    return log_tau.shape[0]
