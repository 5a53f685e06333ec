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
