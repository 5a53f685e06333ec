"""Numba kernels of the nonlinear electrohydraulic plant (private; see plant.model).

Compiled with drsc_rt._jit.rt_jit: cached, no numba runtime (NRT), so nothing here may allocate.

Per axis, six states: x, v, p_A, p_B, y, dy/dt (plant.layout.PLANT_STATE).
The axes are mechanically independent (each has its own cylinder, valve and
environment spring), so each is integrated on its own with classic RK4 on
scalar locals: no arrays, no allocation.

Model (SI, absolute pressures):
    V_A = V_A0 + A_A (x + L/2),  V_B = V_B0 + A_B (L/2 - x)              eq. 3
    1/beta(p) = 1/beta_l + (V_g/V_t) / (n p)                              eq. 4
        as printed: the air fraction V_g/V_t is a fixed share of the chamber
        volume, beta_g = n p (n = 1.4), the container is folded into beta_l
    Q_A, Q_B: eq. 6 with sqrt(dp) regularised as dp / (dp^2 + p_t^2)^(1/4)
        (equal to sign(dp) sqrt(|dp|) for |dp| >> p_t, linear near 0, so the
        flow is smooth through zero pressure drop and reverses physically)
    dp_A/dt = beta_A/V_A (Q_A - A_A v - C_extA (p_A - p_R) - C_AB (p_A - p_B))   eq. 2
    dp_B/dt = beta_B/V_B (Q_B + A_B v - C_extB (p_B - p_R) + C_AB (p_A - p_B))
    M dv/dt = p_A A_A - p_B A_B - p_amb (A_A - A_B) - D v - F_c tanh(v/v_c) - F_ext   eq. 9
    F_ext = k_e (x - x*) for x >= x*, else 0                                  eq. 30
    d2y/dt2 = omega_v^2 (u - y) - 2 xi_v omega_v dy/dt                        eq. 8
After every sub-step: |y| <= y_max and |dy/dt| <= ydot_max (eq. 8 limits),
inelastic end stops at x = +/- L/2 (position projected, velocity into the
stop zeroed), and p >= p_min (no negative absolute pressure).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from drsc_rt._jit import rt_jit
from plant.layout import P_AMBIENT_PA, PLANT_PARAMS, PLANT_STATE

_PP = numba.from_dtype(PLANT_PARAMS)[::1]
_PS = numba.from_dtype(PLANT_STATE)[::1]
ADVANCE_SIGNATURE = numba.void(_PP, _PS, numba.float64[::1], numba.float64, numba.int64)


@rt_jit
def orifice(dp, dp_t):
    """Regularised sqrt: dp / (dp^2 + dp_t^2)^(1/4), Pa^0.5."""
    return dp / math.sqrt(math.sqrt(dp * dp + dp_t * dp_t))


@rt_jit
def bulk_modulus(p, pressure_pa):
    """Effective bulk modulus with entrained air, eq. 4, Pa."""
    pc = max(pressure_pa, p.p_min_pa)
    return 1.0 / (1.0 / p.beta_liquid_pa + p.air_fraction / (p.polytropic_n * pc))


@rt_jit
def valve_flows(p, y, pa, pb):
    """Flows into chambers A and B through the 4-way valve, eq. 6, m^3/s."""
    c = p.valve_c
    dpt = p.dp_transition_pa
    if y >= 0.0:  # P -> A, B -> T
        return c * y * orifice(p.supply_pa - pa, dpt), -c * y * orifice(pb - p.tank_pa, dpt)
    # A -> T, P -> B
    return c * y * orifice(pa - p.tank_pa, dpt), -c * y * orifice(p.supply_pa - pb, dpt)


@rt_jit
def external_force(p, x):
    """Environment spring of eq. 30, N."""
    return p.env_k_n_m * (x - p.env_contact_m) if x >= p.env_contact_m else 0.0


@rt_jit
def hydraulic_force(p, pa, pb):
    """Net pressure force on the piston, N."""
    return pa * p.area_a_m2 - pb * p.area_b_m2 - P_AMBIENT_PA * (p.area_a_m2 - p.area_b_m2)


@rt_jit
def rhs(p, x, v, pa, pb, y, yd, u):
    """Time derivatives of the six states of one axis for a held command u (V)."""
    half = 0.5 * p.stroke_m
    va = p.dead_vol_a_m3 + p.area_a_m2 * (x + half)
    vb = p.dead_vol_b_m3 + p.area_b_m2 * (half - x)
    qa, qb = valve_flows(p, y, pa, pb)
    q_int = p.leak_int_m3_s_pa * (pa - pb)
    dpa = bulk_modulus(p, pa) / va * (qa - p.area_a_m2 * v - p.leak_ext_a_m3_s_pa * (pa - p.tank_pa) - q_int)
    dpb = bulk_modulus(p, pb) / vb * (qb + p.area_b_m2 * v - p.leak_ext_b_m3_s_pa * (pb - p.tank_pa) + q_int)
    friction = p.viscous_n_s_m * v
    if p.coulomb_n > 0.0:
        friction += p.coulomb_n * math.tanh(v / p.coulomb_v_m_s)
    dv = (hydraulic_force(p, pa, pb) - friction - external_force(p, x)) / p.mass_kg
    w = p.valve_omega_rad_s
    dyd = w * w * (u - y) - 2.0 * p.valve_zeta * w * yd
    return v, dv, dpa, dpb, yd, dyd


@rt_jit
def _limit(p, x, v, pa, pb, y, yd):
    """Apply the hard limits after a sub-step (end stops, spool limits, pressure floor)."""
    half = 0.5 * p.stroke_m
    if x <= -half:
        x = -half
        v = max(v, 0.0)
    elif x >= half:
        x = half
        v = min(v, 0.0)
    if y > p.valve_y_max_v:
        y = p.valve_y_max_v
        yd = min(yd, 0.0)
    elif y < -p.valve_y_max_v:
        y = -p.valve_y_max_v
        yd = max(yd, 0.0)
    r = p.valve_rate_max_v_s
    yd = -r if yd < -r else (r if yd > r else yd)
    return x, v, max(pa, p.p_min_pa), max(pb, p.p_min_pa), y, yd


@rt_jit(ADVANCE_SIGNATURE)
def advance(pp, ps, u, period_s, n_sub):
    """Advance every axis by ``period_s`` with the command u (V) held, in n_sub RK4 sub-steps.

    RT-safe. The command is clipped to the spool travel before use.
    """
    h = period_s / n_sub
    for i in range(ps.shape[0]):
        p = pp[i]
        s = ps[i]
        ui = u[i]
        if not math.isfinite(ui):
            ui = 0.0
        ui = max(-p.valve_y_max_v, min(p.valve_y_max_v, ui))
        x, v, pa, pb, y, yd = s.x_m, s.v_m_s, s.pa_pa, s.pb_pa, s.y_v, s.ydot_v_s
        for _ in range(n_sub):
            k1 = rhs(p, x, v, pa, pb, y, yd, ui)
            k2 = rhs(
                p,
                x + 0.5 * h * k1[0],
                v + 0.5 * h * k1[1],
                pa + 0.5 * h * k1[2],
                pb + 0.5 * h * k1[3],
                y + 0.5 * h * k1[4],
                yd + 0.5 * h * k1[5],
                ui,
            )
            k3 = rhs(
                p,
                x + 0.5 * h * k2[0],
                v + 0.5 * h * k2[1],
                pa + 0.5 * h * k2[2],
                pb + 0.5 * h * k2[3],
                y + 0.5 * h * k2[4],
                yd + 0.5 * h * k2[5],
                ui,
            )
            k4 = rhs(p, x + h * k3[0], v + h * k3[1], pa + h * k3[2], pb + h * k3[3], y + h * k3[4], yd + h * k3[5], ui)
            x += h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            v += h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            pa += h / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            pb += h / 6.0 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            y += h / 6.0 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            yd += h / 6.0 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
            x, v, pa, pb, y, yd = _limit(p, x, v, pa, pb, y, yd)
        s.x_m, s.v_m_s, s.pa_pa, s.pb_pa, s.y_v, s.ydot_v_s = x, v, pa, pb, y, yd


@rt_jit
def seed(value):
    """Seed numba's random generator (process-wide) used by the sensor noise. Not RT-safe."""
    np.random.seed(value)


@rt_jit
def measure(pp, ps, x_out_mm):
    """Sensor model: positions in mm, quantised and with white noise where configured."""
    for i in range(ps.shape[0]):
        x = ps[i].x_m
        if pp[i].sensor_noise_m > 0.0:
            x += pp[i].sensor_noise_m * np.random.standard_normal()
        q = pp[i].sensor_resolution_m
        if q > 0.0:
            x = q * math.floor(x / q + 0.5)
        x_out_mm[i] = 1000.0 * x
