"""The nonlinear plant against physics: rest states, valve flow gain, natural frequency, leakage, end stops.

Every expected value is computed here from the model's equations (eq. 2-9 of
the paper, as written out in plant/_kernels.py), not read back from the
package, so a change in the plant that breaks the physics shows up.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

import drsc_rt  # noqa: F401  (import order: see test_plant_imports_on_its_own)
from drsc_rt import scenario as S
from plant import _kernels as PK
from plant.model import Plant, axis_params, equilibrium, no_load_velocity

NO_LEAKAGE = {
    "internal_leakage_lpm_per_bar": 0.0,
    "external_leakage_a_lpm_per_bar": 0.0,
    "external_leakage_b_lpm_per_bar": 0.0,
}
NO_ENVIRONMENT = {"environment_stiffness_kn_per_mm": 0.0}


def axis(scenario: str = "path1", n: int = 1, **changes) -> np.void:
    """PLANT_PARAMS record of axis n of a built-in scenario, with changes (engineering units)."""
    table = dict(S.load(scenario)["plant"][f"axis{n}"])
    table.update(changes)
    return axis_params(f"plant.axis{n}", table)


def chambers(p, x_m: float, pa: float, pb: float) -> tuple[float, float, float, float]:
    """(V_A, V_B, beta_A, beta_B) at position x (eq. 3 and eq. 4)."""
    half = 0.5 * p["stroke_m"]
    va = p["dead_vol_a_m3"] + p["area_a_m2"] * (x_m + half)
    vb = p["dead_vol_b_m3"] + p["area_b_m2"] * (half - x_m)
    return va, vb, float(PK.bulk_modulus(p, pa)), float(PK.bulk_modulus(p, pb))


def run(plant: Plant, command_v: float, duration_s: float, period_s: float = 1e-3, substeps: int = 10) -> np.ndarray:
    """Advance one axis with a held command; return the state after every period (PLANT_STATE rows)."""
    n = int(round(duration_s / period_s))
    u = np.full(len(plant.params), float(command_v))
    out = np.zeros(n, dtype=plant.state.dtype)
    for k in range(n):
        PK.advance(plant.params, plant.state, u, period_s, substeps)
        out[k] = plant.state[0]
    return out


# ------------------------------------------------------------------ rest states


def test_closed_valve_without_leakage_holds_position_and_pressures():
    # With zero leakage the rest pressures are not unique; Plant() takes the
    # limit of vanishing cross-port leakage, a pressurised state. A closed
    # valve (command 0) then traps the oil: nothing may change.
    p = axis(**NO_LEAKAGE, **NO_ENVIRONMENT)
    plant = Plant([p], [-20.0])
    s0 = plant.state[0].copy()
    assert s0["pa_pa"] > 10e5 and s0["pb_pa"] > 10e5, "expected a pressurised rest state"
    trace = run(plant, 0.0, 1.0)
    assert np.all(np.isfinite(trace["pa_pa"])) and np.all(np.isfinite(trace["pb_pa"]))
    assert np.max(np.abs(trace["x_m"] - s0["x_m"])) < 1e-9
    assert np.max(np.abs(trace["pa_pa"] / s0["pa_pa"] - 1.0)) < 1e-6
    assert np.max(np.abs(trace["pb_pa"] / s0["pb_pa"] - 1.0)) < 1e-6


@pytest.mark.parametrize("name", ["path1", "path2"])
@pytest.mark.parametrize("x_mm", [-55.0, -20.0])
def test_equilibrium_is_a_rest_state_of_the_rhs(name, x_mm):
    # -55 mm: free (the path's start); -20 mm: pressing 10 mm into the environment
    for n in (1, 2):
        p = axis(name, n)
        pa, pb, y = equilibrium(p, x_mm * 1e-3)
        assert p["tank_pa"] < pb < p["supply_pa"] and p["tank_pa"] < pa < p["supply_pa"]
        dx, dv, dpa, dpb, dy, dyd = PK.rhs(p, x_mm * 1e-3, 0.0, pa, pb, y, 0.0, y)
        assert dx == 0.0 and dy == 0.0 and dyd == 0.0
        assert abs(dv) < 1e-6, f"axis {n}: dv/dt = {dv} m/s^2 at rest"
        assert abs(dpa) < 1.0 and abs(dpb) < 1.0, f"axis {n}: dp/dt = {dpa}, {dpb} Pa/s at rest"


@pytest.mark.parametrize("name", ["path1", "path2"])
@pytest.mark.parametrize("mode", ["independent", "drsc"])
def test_closed_loop_at_rest_does_not_move(scenarios, name, mode):
    # The path never starts within the run: the pistons must not move by
    # themselves at t = 0 (plant equilibrium + bumpless controller start).
    res = scenarios.simulate(name, mode=mode, start_delay_s=100.0, duration_s=1.0)
    assert np.max(np.abs(res.x_mm - res.x_mm[0])) < 1e-6
    assert res.fault.max() == 0


@pytest.mark.parametrize("name", ["path1", "path2"])
def test_master_slave_at_rest_stays_put(scenarios, name):
    # The slave's velocity feed-forward is the master's whole demand; at rest
    # that is the master's leakage trim (about -0.4 mm/s), so the slave sits
    # a bounded few um off until its own integral takes the trim over.
    res = scenarios.simulate(name, mode="master-slave", start_delay_s=100.0, duration_s=4.0)
    drift = np.abs(res.x_mm - res.x_mm[0])
    assert drift.max() < 0.03  # mm
    assert drift[-1].max() < 0.5 * drift.max()  # and it comes back
    assert np.all(drift[:, 1] < 1e-6)  # the master (axis 2) does not move


# ------------------------------------------------------------- valve flow gain


def test_full_command_no_load_velocity_is_the_rated_one_by_construction():
    p = axis("path1", 1)
    assert no_load_velocity(p, 5.0) == pytest.approx(0.250, rel=1e-9)
    # retraction with a symmetric valve: sqrt(A_B/A_A) slower, minus the friction
    ratio = math.sqrt(p["area_b_m2"] / p["area_a_m2"])
    assert -no_load_velocity(p, -5.0) == pytest.approx(0.250 * ratio, rel=0.01)


@pytest.mark.parametrize(
    ("scenario", "n", "changes"),
    [
        ("path1", 1, {}),  # 1000 cm^3 dead volumes, 2 % air: slow pressure transients
        ("path1", 2, {}),  # 4 % air, 20 % more leakage
        ("path2", 2, {}),  # 60 bar supply on a valve sized at 100 bar
        ("path1", 1, {"dead_volume_a_cm3": 100.0, "dead_volume_b_cm3": 100.0, "air_fraction_percent": 0.0}),
    ],
    ids=["path1-axis1", "path1-axis2", "path2-axis2", "stiff"],
)
@pytest.mark.parametrize("command_v", [5.0, -5.0])
def test_steady_velocity_matches_the_valve_flow_gain(scenario, n, changes, command_v):
    # Full command from near one end; after the pressure transients the
    # velocity is plant.model.no_load_velocity (closed form of eq. 6 + 9 with
    # no load and no leakage; the leakage changes it by < 0.5 %). Tolerance 1 %.
    # The stroke is stretched to 600 mm (same dead volumes) so that the slow
    # transient of the low-pressure chamber (entrained air makes beta ~ 1.4 p /
    # air fraction tiny there: 0.3 s time constant with 4 % air) has died out
    # before the far end; with 200 mm the 4 % air case is still 1 % fast.
    p = axis(scenario, n, **NO_ENVIRONMENT, stroke_mm=600.0, **changes)
    expected = no_load_velocity(p, command_v)
    x0 = -295.0 if command_v > 0 else 295.0
    trace = run(Plant([p], [x0]), command_v, 0.5 / abs(expected))  # 500 mm of travel
    assert abs(trace["x_m"][-1]) < 0.5 * p["stroke_m"]
    v = trace["v_m_s"][-100:].mean()  # the last 100 ms
    assert v == pytest.approx(expected, rel=0.01), f"v = {v * 1e3:.2f} mm/s, expected {expected * 1e3:.2f} mm/s"


# ------------------------------------------------------------ natural frequency


@pytest.mark.parametrize("air_percent", [0.0, 2.0, 4.0])
@pytest.mark.parametrize("x_mm", [-55.0, 0.0, 60.0])
def test_hydraulic_natural_frequency(air_percent, x_mm):
    # Compared with the standard two-chamber formula
    #     omega_h^2 = (beta_A A_A^2 / V_A + beta_B A_B^2 / V_B) / M,
    # beta from eq. 4 at the rest pressures (the exact linearisation of eq. 2
    # and 9 about a rest state: the flows balance there, so neither dV/dx nor
    # dbeta/dp enter). The paper's eq. 11 as printed,
    # (beta_A A_A^2 + beta_B A_B^2) / (V_A + V_B), lumps the volumes and has
    # no mass (it is a stiffness, N/m); it is computed for the message only.
    # Excitation: a 0.1 mm/s velocity kick with the valve held at its rest
    # opening; no viscous friction, a stiff valve (2 kHz) for good measure.
    p = axis(
        "path1",
        1,
        **NO_ENVIRONMENT,
        air_fraction_percent=air_percent,
        viscous_friction_n_s_per_m=0.0,
        valve_bandwidth_hz=2000.0,
    )
    plant = Plant([p], [x_mm])
    s = plant.state[0]
    va, vb, ba, bb = chambers(p, s["x_m"], s["pa_pa"], s["pb_pa"])
    aa, ab, m = p["area_a_m2"], p["area_b_m2"], p["mass_kg"]
    f_standard = math.sqrt((ba * aa**2 / va + bb * ab**2 / vb) / m) / (2 * math.pi)
    f_printed = math.sqrt((ba * aa**2 + bb * ab**2) / (va + vb) / m) / (2 * math.pi)

    plant.state["v_m_s"] = 1e-4
    dt = 2e-5
    n = 10000  # 0.2 s: 7 .. 26 periods
    u = plant.y_rest.copy()
    v = np.empty(n)
    for k in range(n):
        PK.advance(plant.params, plant.state, u, dt, 1)
        v[k] = plant.state["v_m_s"][0]
    t = (np.arange(n) + 1) * dt
    neg = np.signbit(v)
    i = np.nonzero(neg[1:] != neg[:-1])[0]
    t_zero = t[i] - v[i] * (t[i + 1] - t[i]) / (v[i + 1] - v[i])  # linear interpolation
    f_measured = (len(t_zero) - 1) / (2.0 * (t_zero[-1] - t_zero[0]))
    assert len(t_zero) > 10
    # tolerance 1 %: the kick is small, so the linearisation is accurate (measured: 1e-7)
    assert f_measured == pytest.approx(f_standard, rel=0.01), (
        f"measured {f_measured:.2f} Hz, standard formula {f_standard:.2f} Hz, eq. 11 as printed {f_printed:.2f} Hz"
    )
    assert abs(f_printed / f_measured - 1.0) > 0.2  # the printed eq. 11 is not what the model does


# --------------------------------------------------------------- leakage drift


def quasi_static_drift(p, s) -> float:
    """Piston velocity (m/s) of a closed-valve, loaded piston drifting through its leakage.

    Valve closed (Q_A = Q_B = 0), eq. 2:
        V_A/beta_A dp_A/dt = -A_A v - L_A,   L_A = C_extA (p_A - p_R) + C_AB (p_A - p_B)
        V_B/beta_B dp_B/dt =  A_B v - L_B,   L_B = C_extB (p_B - p_R) - C_AB (p_A - p_B)
    The drift is slow, so eq. 9 holds quasi-statically: M dv/dt ~ 0 and
    A_A dp_A/dt - A_B dp_B/dt = k_e v (the spring force follows the piston;
    the D dv/dt term is negligible). The pressure derivatives do not vanish
    (the spring unloads as the piston drifts); eliminating them:
        v = -(A_A beta_A/V_A L_A - A_B beta_B/V_B L_B) / (beta_A A_A^2/V_A + beta_B A_B^2/V_B + k_e)
    For internal leakage only this is -C_AB dp (beta_A A_A/V_A + beta_B A_B/V_B) / (k_h + k_e),
    not the naive -C_AB dp / A_A (which ignores that chamber B gains what A loses).
    """
    x, pa, pb = s["x_m"], s["pa_pa"], s["pb_pa"]
    va, vb, ba, bb = chambers(p, x, pa, pb)
    aa, ab, pt = p["area_a_m2"], p["area_b_m2"], p["tank_pa"]
    q_int = p["leak_int_m3_s_pa"] * (pa - pb)
    la = p["leak_ext_a_m3_s_pa"] * (pa - pt) + q_int
    lb = p["leak_ext_b_m3_s_pa"] * (pb - pt) - q_int
    ke = p["env_k_n_m"] if x >= p["env_contact_m"] else 0.0
    k_h = ba * aa**2 / va + bb * ab**2 / vb
    return -(aa * ba / va * la - ab * bb / vb * lb) / (k_h + ke)


@pytest.mark.parametrize("air_percent", [0.0, 2.0])
@pytest.mark.parametrize("leakage", ["internal only", "path1"])
def test_leakage_drift_of_a_loaded_closed_valve_piston(air_percent, leakage):
    # Rest at -10 mm, 20 mm into the 0.85 kN/mm environment (17 kN, ~38 bar
    # across the piston), then the valve closes (command 0) and the piston
    # drifts back through its leakage. Compared with the quasi-static rate
    # from the current pressures after the closing transient (20 ms damping
    # time); tolerance 1 % (measured: 2e-5).
    changes = {"air_fraction_percent": air_percent}
    if leakage == "internal only":
        changes.update(external_leakage_a_lpm_per_bar=0.0, external_leakage_b_lpm_per_bar=0.0)
    p = axis("path1", 1, **changes)
    plant = Plant([p], [-10.0])
    trace = run(plant, 0.0, 1.2)
    assert trace["x_m"][-1] < -0.0101, "the loaded piston should drift back"
    for k in (199, 599, 1199):
        s = trace[k]
        predicted = quasi_static_drift(p, s)
        naive = -p["leak_int_m3_s_pa"] * (s["pa_pa"] - s["pb_pa"]) / p["area_a_m2"]
        assert s["v_m_s"] == pytest.approx(predicted, rel=0.01), (
            f"t = {(k + 1) * 1e-3:.1f} s: v = {s['v_m_s'] * 1e3:.4f} mm/s, predicted {predicted * 1e3:.4f} mm/s "
            f"(naive -C_AB dp/A_A: {naive * 1e3:.4f} mm/s)"
        )


# -------------------------------------------------------------------- end stops


@pytest.mark.parametrize("command_v", [5.0, -5.0])
def test_end_stops(command_v):
    p = axis("path1", 1, **NO_ENVIRONMENT)
    half = 0.5 * p["stroke_m"]
    trace = run(Plant([p], [0.0]), command_v, 1.5)
    for f in ("x_m", "v_m_s", "pa_pa", "pb_pa", "y_v", "ydot_v_s"):
        assert np.all(np.isfinite(trace[f])), f
    assert trace["pa_pa"].min() >= p["p_min_pa"] and trace["pb_pa"].min() >= p["p_min_pa"]
    assert np.all(np.abs(trace["x_m"]) <= half)
    stop = math.copysign(half, command_v)
    at_stop = np.nonzero(trace["x_m"] == stop)[0]
    assert len(at_stop) > 0, "never reached the end stop"
    first = at_stop[0]
    assert first < 1000  # 100 mm at >= 174 mm/s
    assert np.all(trace["x_m"][first:] == stop), "left the end stop under a held full command"
    assert np.all(trace["v_m_s"][first:] == 0.0)
    # pressed into the stop: the pressurised chamber goes to supply, the other to tank
    end = trace[-1]
    high, low = ("pa_pa", "pb_pa") if command_v > 0 else ("pb_pa", "pa_pa")
    assert end[high] > end[low]
    assert end[high] <= p["supply_pa"] * (1 + 1e-9)


# --------------------------------------------------------- integrator sub-steps


@pytest.mark.parametrize("mode", ["independent", "drsc"])
def test_convergence_in_substeps_picks_the_default(scenarios, mode):
    # The scenario files use substeps = 10 (0.1 ms RK4 steps). Halving the
    # step must not change the result that matters (max sync error) by 1 %.
    # Measured (path1): independent 5/10/20/40 -> 1.2630315 / 1.2630317 /
    # 1.2630317 / 1.2630317 mm; drsc k=4 -> 0.4282076 / 0.4282083 / 0.4282103 /
    # 0.4282098 mm (relative changes < 1e-5).
    err = {}
    for n in (5, 10, 20, 40):
        res = scenarios.simulate("path1", mode=mode, substeps=n)
        err[n] = float(res.sync_error_mm.max())
    print(f"path1 {mode}: max sync error by substeps: " + ", ".join(f"{n}: {e:.9f} mm" for n, e in err.items()))
    assert abs(err[20] / err[10] - 1.0) < 0.01


# ------------------------------------------------------------ package hygiene


def _python(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_tests")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)


def test_plant_imports_on_its_own():
    proc = _python("import plant; print(plant.Plant.__name__)")
    assert proc.returncode == 0, proc.stderr.strip().splitlines()[-1]


def test_noisy_scenario_is_reproducible():
    code = (
        "import copy, drsc_rt\n"
        "from drsc_rt import scenario as S\n"
        "d = copy.deepcopy(S.load('path1'))\n"
        "for a in d['plant'].values(): a['sensor_noise_mm'] = 0.01\n"
        "d['scenario']['duration_s'] = 0.5\n"
        "print(repr(S.summary(S.simulate(S.resolve(d)))['max_sync_error_mm']))\n"
    )
    a, b = _python(code), _python(code)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    assert a.stdout == b.stdout
