"""Memory layout of the plant: per-axis parameters and state, SI units inside.

The plant works in SI (m, s, Pa, m^3, N); the parameter builder in
``plant.model`` converts from the engineering units of a scenario file (mm,
bar, L/min, kN/mm). Positions are measured from mid-stroke, as in the paper:
x in [-stroke/2, +stroke/2], x > 0 extends the rod.
Pressures are absolute.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PLANT_PARAMS", "PLANT_STATE", "P_AMBIENT_PA"]

#: Ambient (atmospheric) pressure, Pa absolute; acts on the rod's annulus.
P_AMBIENT_PA = 101325.0

PLANT_PARAMS = np.dtype(
    [
        ("area_a_m2", "f8"),  # piston (cap) side area A_A
        ("area_b_m2", "f8"),  # annulus (rod) side area A_B
        ("stroke_m", "f8"),  # L
        ("dead_vol_a_m3", "f8"),  # V_A0: chamber A volume at x = -L/2, lines included
        ("dead_vol_b_m3", "f8"),  # V_B0: chamber B volume at x = +L/2, lines included
        ("mass_kg", "f8"),  # M, piston + load
        ("viscous_n_s_m", "f8"),  # D
        ("coulomb_n", "f8"),  # Coulomb friction force (0 = off)
        ("coulomb_v_m_s", "f8"),  # tanh regularisation velocity of the Coulomb term
        ("beta_liquid_pa", "f8"),  # beta_l (liquid + container) of eq. 4
        ("air_fraction", "f8"),  # V_g / V_t of eq. 4 (entrained air, a fixed share)
        ("polytropic_n", "f8"),  # beta_g = n p (paper: 1.4 p)
        ("supply_pa", "f8"),  # p_s, absolute
        ("tank_pa", "f8"),  # p_R, absolute
        ("valve_c", "f8"),  # c_a = c_b of eq. 6, m^3/s per (V sqrt(Pa))
        ("dp_transition_pa", "f8"),  # orifice regularisation pressure (laminar region)
        ("leak_int_m3_s_pa", "f8"),  # C_L^AB
        ("leak_ext_a_m3_s_pa", "f8"),  # C_LA^ext
        ("leak_ext_b_m3_s_pa", "f8"),  # C_LB^ext
        ("valve_omega_rad_s", "f8"),  # omega_v of eq. 8
        ("valve_zeta", "f8"),  # xi_v of eq. 8
        ("valve_y_max_v", "f8"),  # |y| <= y_max (spool travel, in command volts)
        ("valve_rate_max_v_s", "f8"),  # |dy/dt| <= ydot_max
        ("env_k_n_m", "f8"),  # k_e of eq. 30
        ("env_contact_m", "f8"),  # x* of eq. 30
        ("p_min_pa", "f8"),  # floor of the absolute pressure (no negative pressure)
        ("sensor_resolution_m", "f8"),  # position quantisation step (0 = off)
        ("sensor_noise_m", "f8"),  # standard deviation of white position noise (0 = off)
    ],
    align=True,
)

PLANT_STATE = np.dtype(
    [
        ("x_m", "f8"),  # piston position from mid-stroke
        ("v_m_s", "f8"),  # piston velocity
        ("pa_pa", "f8"),  # chamber A pressure, absolute
        ("pb_pa", "f8"),  # chamber B pressure, absolute
        ("y_v", "f8"),  # spool position, in command volts (eq. 8 scaling)
        ("ydot_v_s", "f8"),  # spool velocity
    ],
    align=True,
)
