"""The plant of plant/_kernels.py written again in plain NumPy for scipy's ``solve_ivp``, and the closed loop.

``NumpyPlant.rhs(t, z)`` is the same model as ``plant._kernels.rhs`` (eq. 2-9,
30, the regularised orifice), vectorised over the axes: z is
[x(N), v(N), p_A(N), p_B(N), y(N), dy/dt(N)] in SI. It is a new NumPy RHS,
not a wrapper of the numba function (calling a numba function per axis from
scipy would measure the dispatcher, not scipy). tests/test_export.py checks
it against the numba ``rhs``.

What the ODE cannot hold: the hard limits the RK4 kernel applies after each
sub-step (end stops, spool travel and rate, pressure floor) are projections,
not part of an ODE; none of them is reached in path1 before t = 0.5 s
(the benchmark checks the reference run for it), so the comparison is of
the same equations. The command is clipped to the spool travel as in
``advance``.

``closed_loop_scipy`` runs the controller at 1 kHz with one ``solve_ivp``
per control period (the command held over the period), the controller step
(the numba kernel, ~1 us) in between: the way a user couples a discrete
controller to scipy.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from plant.layout import P_AMBIENT_PA

__all__ = ["NumpyPlant", "closed_loop_scipy"]


class NumpyPlant:
    """Per-axis parameters as float arrays of length N (from a PLANT_PARAMS array)."""

    def __init__(self, params: np.ndarray):
        self.n = len(params)
        for name in params.dtype.names:
            setattr(self, name, np.ascontiguousarray(params[name], dtype=np.float64))
        self.u = np.zeros(self.n)  # the held command, V (set per period)

    def orifice(self, dp):
        return dp / np.sqrt(np.sqrt(dp * dp + self.dp_transition_pa * self.dp_transition_pa))

    def rhs(self, t, z):
        n = self.n
        x, v, pa, pb, y, yd = z[:n], z[n : 2 * n], z[2 * n : 3 * n], z[3 * n : 4 * n], z[4 * n : 5 * n], z[5 * n :]
        half = 0.5 * self.stroke_m
        va = self.dead_vol_a_m3 + self.area_a_m2 * (x + half)
        vb = self.dead_vol_b_m3 + self.area_b_m2 * (half - x)
        ext = y >= 0.0
        c = self.valve_c
        qa = np.where(ext, c * y * self.orifice(self.supply_pa - pa), c * y * self.orifice(pa - self.tank_pa))
        qb = np.where(ext, -c * y * self.orifice(pb - self.tank_pa), -c * y * self.orifice(self.supply_pa - pb))
        q_int = self.leak_int_m3_s_pa * (pa - pb)
        beta_a = 1.0 / (
            1.0 / self.beta_liquid_pa + self.air_fraction / (self.polytropic_n * np.maximum(pa, self.p_min_pa))
        )
        beta_b = 1.0 / (
            1.0 / self.beta_liquid_pa + self.air_fraction / (self.polytropic_n * np.maximum(pb, self.p_min_pa))
        )
        dpa = beta_a / va * (qa - self.area_a_m2 * v - self.leak_ext_a_m3_s_pa * (pa - self.tank_pa) - q_int)
        dpb = beta_b / vb * (qb + self.area_b_m2 * v - self.leak_ext_b_m3_s_pa * (pb - self.tank_pa) + q_int)
        friction = self.viscous_n_s_m * v + np.where(
            self.coulomb_n > 0.0, self.coulomb_n * np.tanh(v / self.coulomb_v_m_s), 0.0
        )
        f_hyd = pa * self.area_a_m2 - pb * self.area_b_m2 - P_AMBIENT_PA * (self.area_a_m2 - self.area_b_m2)
        f_ext = np.where(x >= self.env_contact_m, self.env_k_n_m * (x - self.env_contact_m), 0.0)
        dv = (f_hyd - friction - f_ext) / self.mass_kg
        w = self.valve_omega_rad_s
        dyd = w * w * (self.u - y) - 2.0 * self.valve_zeta * w * yd
        return np.concatenate((v, dv, dpa, dpb, yd, dyd))


def _state_vector(ps: np.ndarray) -> np.ndarray:
    return np.concatenate([ps[f] for f in ("x_m", "v_m_s", "pa_pa", "pb_pa", "y_v", "ydot_v_s")])


def closed_loop_scipy(ctrl, plant, n_periods: int, method: str, rtol: float, atol: np.ndarray):
    """Closed loop with solve_ivp per period. Returns (x_mm (n, N), p_A (n, N) Pa, RHS evaluations).

    ``ctrl`` and ``plant`` must be freshly built (S.build): the plant's state
    is the initial condition, the controller's state is advanced in place.
    """
    if np.any(plant.params["sensor_noise_m"] != 0.0) or np.any(plant.params["sensor_resolution_m"] != 0.0):
        raise ValueError("closed_loop_scipy models an ideal sensor (x_mm = 1000 x)")
    model = NumpyPlant(plant.params)
    n = model.n
    z = _state_vector(plant.state)
    dt = ctrl.dt_s
    x_log = np.zeros((n_periods, n))
    pa_log = np.zeros((n_periods, n))
    x_meas = np.zeros(n)
    y_cmd = ctrl.command
    arrays = ctrl.arrays
    nfev = 0
    for k in range(n_periods):
        x_meas[:] = 1000.0 * z[:n]
        x_log[k] = x_meas
        pa_log[k] = z[2 * n : 3 * n]
        ctrl.kernel(*arrays, x_meas, y_cmd)
        model.u = np.clip(np.where(np.isfinite(y_cmd), y_cmd, 0.0), -model.valve_y_max_v, model.valve_y_max_v)
        sol = solve_ivp(model.rhs, (k * dt, (k + 1) * dt), z, method=method, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp {method} failed at period {k}: {sol.message}")
        nfev += sol.nfev
        z = sol.y[:, -1]
    return x_log, pa_log, nfev


def default_atol(n_axes: int, rtol: float) -> np.ndarray:
    """Absolute tolerances per state, scaled with rtol: 1 m, 1 m/s, 100 bar, 1 V typical magnitudes."""
    scale = np.concatenate([np.full(n_axes, s) for s in (0.1, 0.1, 1e7, 1e7, 1.0, 1e3)])
    return rtol * scale
