"""Numba kernel of the identification: the plant of one axis driven by a logged command (private).

Compiled with drsc_rt._jit.rt_jit: cached, no numba runtime (NRT), so nothing here allocates; the
caller (drsc_rt.identify.fit) passes every array. Not a real-time path, but it keeps the kernels'
rule: it never raises and never leaves NaN in its outputs (a state that goes non-finite ends the
replay; the return value says where).
"""

from __future__ import annotations

import math

from drsc_rt._jit import rt_jit
from plant import _kernels as plant_kernels
from plant.layout import P_AMBIENT_PA


@rt_jit
def replay(pp, ps, command_v, x_start_m, horizon, period_s, n_sub, u_buf, x_out_mm, pa_out_pa, pb_out_pa):
    """Replay ``command_v`` (n,) on the one-axis plant ``pp``/``ps`` (records of shape (1,)), period ``period_s``.

    Sample k: the outputs record the state at sample k, then the plant
    advances one period with command_v[k] held (as drsc_rt.simulation's
    loop logs and steps). Every ``horizon`` samples, from k = 0, the
    position is re-initialised to ``x_start_m[k]`` (the logged position,
    smoothed), so the prediction error of the integrating axis is that of
    at most ``horizon`` samples: a prediction horizon (multiple shooting on
    the position; the pressures, velocity and spool carry on). ``u_buf`` is
    a (1,) scratch array. Returns n, or the first sample whose state is not
    finite (the outputs from there on are left as they were).
    """
    n = command_v.shape[0]
    s = ps[0]
    for k in range(n):
        if k % horizon == 0:
            s.x_m = x_start_m[k]
        if not (math.isfinite(s.x_m) and math.isfinite(s.pa_pa) and math.isfinite(s.pb_pa) and math.isfinite(s.v_m_s)):
            return k
        x_out_mm[k] = 1000.0 * s.x_m
        pa_out_pa[k] = s.pa_pa
        pb_out_pa[k] = s.pb_pa
        u_buf[0] = command_v[k]
        plant_kernels.advance(pp, ps, u_buf, period_s, n_sub)
    return n


@rt_jit
def _solve_y(p, f_ext, pb):
    """plant.model._equilibrium's solve_y: (p_A, y) that balance the force and chamber A at p_B."""
    aa = p.area_a_m2
    ab = p.area_b_m2
    ci = p.leak_int_m3_s_pa
    if ci == 0.0 and p.leak_ext_a_m3_s_pa == 0.0 and p.leak_ext_b_m3_s_pa == 0.0:
        ci = 1e-18
    pa = (f_ext + pb * ab + P_AMBIENT_PA * (aa - ab)) / aa
    leak_a = p.leak_ext_a_m3_s_pa * (pa - p.tank_pa) + ci * (pa - pb)
    if leak_a >= 0.0:
        y = leak_a / (p.valve_c * plant_kernels.orifice(p.supply_pa - pa, p.dp_transition_pa))
    else:
        y = leak_a / (p.valve_c * plant_kernels.orifice(pa - p.tank_pa, p.dp_transition_pa))
    return pa, y


@rt_jit
def _rest_residual(p, f_ext, pb):
    ci = p.leak_int_m3_s_pa
    if ci == 0.0 and p.leak_ext_a_m3_s_pa == 0.0 and p.leak_ext_b_m3_s_pa == 0.0:
        ci = 1e-18
    pa, y = _solve_y(p, f_ext, pb)
    qa, qb = plant_kernels.valve_flows(p, y, pa, pb)
    return qb - (p.leak_ext_b_m3_s_pa * (pb - p.tank_pa) - ci * (pa - pb))


@rt_jit
def rest_state(pp, x_m, out):
    """plant.model.equilibrium of the record pp[0] at x_m, in numba: out = (p_A, p_B, y); returns 1, or 0 when
    there is no rest state. The same grid, bracket and 200 bisections in the same float operations, so the
    same numbers (tests/test_identify.py compares them bit for bit); 17 ms of Python per call there."""
    p = pp[0]
    pt = p.tank_pa
    ps = p.supply_pa
    f_ext = plant_kernels.external_force(p, x_m)
    step = (ps - pt) / 401.0  # np.linspace(pt, ps, 402): i * step + pt; interior points 1..400
    have_prev = False
    prev_pb = 0.0
    prev_r = 0.0
    lo = 0.0
    hi = 0.0
    found = False
    for i in range(1, 401):
        pb = i * step + pt
        pa, _ = _solve_y(p, f_ext, pb)
        if not (pt < pa < ps):
            continue
        r = _rest_residual(p, f_ext, pb)
        if have_prev and prev_r * r < 0.0:
            lo = prev_pb
            hi = pb
            found = True
            break
        have_prev = True
        prev_pb = pb
        prev_r = r
    if not found:
        return 0
    r_lo = _rest_residual(p, f_ext, lo)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        r_mid = _rest_residual(p, f_ext, mid)
        if r_lo * r_mid <= 0.0:
            hi = mid
        else:
            lo = mid
            r_lo = r_mid
    pb = 0.5 * (lo + hi)
    pa, y = _solve_y(p, f_ext, pb)
    out[0] = pa
    out[1] = pb
    out[2] = y
    return 1
