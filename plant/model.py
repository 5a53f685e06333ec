"""The nonlinear dual- (or multi-) cylinder plant: parameters, equilibrium, stepping.

A scenario gives each axis's parameters in engineering units (table
``AXIS_FIELDS``: mm, bar, cm^3, L/min/bar, kN/mm); ``axis_params`` validates
them and converts to the SI record of ``plant.layout.PLANT_PARAMS``.
``Plant`` holds the records, starts from a consistent equilibrium and advances
with the numba RK4 kernel.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from drsc_rt.errors import ConfigError
from drsc_rt.fields import Field, check_value  # the schema of AXIS_FIELDS
from plant import _kernels
from plant.layout import P_AMBIENT_PA, PLANT_PARAMS, PLANT_STATE

__all__ = [
    "AXIS_FIELDS",
    "Field",
    "axis_params",
    "equilibrium",
    "Plant",
    "no_load_velocity",
    "fastest_rate",
    "RK4_STEP_BOUND",
]

BAR = 1e5
LPM_PER_BAR = 1e-3 / 60.0 / BAR  # (L/min)/bar -> m^3/(s Pa)


AXIS_FIELDS: dict[str, Field] = {
    "bore_mm": Field(63.0, "mm", 0.0, 1000.0, "cylinder (piston) diameter, Table 1", True),
    "rod_mm": Field(45.0, "mm", 0.0, 1000.0, "rod diameter, Table 1 (must be < bore_mm)"),
    "stroke_mm": Field(200.0, "mm", 0.0, 10000.0, "cylinder stroke L, Table 1", True),
    "dead_volume_a_cm3": Field(100.0, "cm^3", 0.0, 1e6, "chamber A volume at full retraction, lines included", True),
    "dead_volume_b_cm3": Field(100.0, "cm^3", 0.0, 1e6, "chamber B volume at full extension, lines included", True),
    "moving_mass_kg": Field(18.0, "kg", 0.0, 1e6, "total moving mass M, Table 1", True),
    "viscous_friction_n_s_per_m": Field(2000.0, "N s/m", 0.0, 1e9, "viscous friction D of eq. 9"),
    "coulomb_friction_n": Field(0.0, "N", 0.0, 1e7, "Coulomb friction force (0 = off)"),
    "bulk_modulus_bar": Field(12000.0, "bar", 0.0, 1e6, "nominal bulk modulus beta_l of the oil, Table 1", True),
    "air_fraction_percent": Field(0.5, "%", 0.0, 50.0, "entrained air V_g/V_t of eq. 4 (fixed share of the volume)"),
    "polytropic_exponent": Field(1.4, "1", 1.0, 1.67, "beta_g = n p for the air (paper: 1.4)"),
    "supply_pressure_bar": Field(100.0, "bar gauge", 0.0, 1000.0, "supply pressure p_s", True),
    "tank_pressure_bar": Field(0.0, "bar gauge", 0.0, 100.0, "return pressure p_R (must be < supply)"),
    "max_velocity_mm_s": Field(
        250.0, "mm/s", 0.0, 1e5, "no-load extension velocity at command_max_v (sets c_a = c_b)", True
    ),
    "max_velocity_supply_bar": Field(
        100.0, "bar gauge", 0.0, 1000.0, "supply pressure at which max_velocity_mm_s holds (sizes the valve)", True
    ),
    "command_max_v": Field(5.0, "V", 0.0, 100.0, "full valve command and spool travel y_max, Table 1", True),
    "valve_bandwidth_hz": Field(185.0, "Hz", 0.0, 1e4, "servovalve natural frequency omega_v/2pi, Table 1", True),
    "valve_damping": Field(0.8, "1", 0.0, 10.0, "servovalve damping ratio xi_v (paper: > 0.7)", True),
    "valve_rate_limit_v_per_s": Field(2500.0, "V/s", 0.0, 1e7, "spool rate limit ydot_max (2 ms full travel)", True),
    "orifice_transition_bar": Field(
        0.5, "bar", 0.0, 100.0, "orifice flow regularisation near zero pressure drop", True
    ),
    "internal_leakage_lpm_per_bar": Field(0.002, "L/min/bar", 0.0, 100.0, "cross-port leakage C_L^AB"),
    "external_leakage_a_lpm_per_bar": Field(0.0002, "L/min/bar", 0.0, 100.0, "external leakage of chamber A"),
    "external_leakage_b_lpm_per_bar": Field(0.0002, "L/min/bar", 0.0, 100.0, "external leakage of chamber B"),
    "environment_contact_mm": Field(-30.0, "mm", -1e5, 1e5, "contact position x* of eq. 30"),
    "environment_stiffness_kn_per_mm": Field(0.0, "kN/mm", 0.0, 1e5, "environment stiffness k_e of eq. 30"),
    "pressure_floor_bar_abs": Field(0.01, "bar abs", 0.0, 1.0, "lowest absolute pressure (no negative pressure)", True),
    "sensor_resolution_mm": Field(0.0, "mm", 0.0, 10.0, "position quantisation step (0 = ideal sensor)"),
    "sensor_noise_mm": Field(0.0, "mm", 0.0, 10.0, "position noise standard deviation (0 = off)"),
}


def resolve_axis(table: str, given: dict) -> dict[str, float]:
    """Fill defaults, validate ranges and cross-field rules; return the complete table."""
    unknown = sorted(set(given) - set(AXIS_FIELDS))
    if unknown:
        raise ConfigError(f"{table}: unknown parameter {unknown[0]!r}; allowed: {', '.join(AXIS_FIELDS)}")
    out = {name: check_value(table, name, given.get(name, f.default), f) for name, f in AXIS_FIELDS.items()}
    if out["rod_mm"] >= out["bore_mm"]:
        raise ConfigError(f"{table}.rod_mm = {out['rod_mm']:g} mm must be smaller than bore_mm = {out['bore_mm']:g} mm")
    if out["tank_pressure_bar"] >= out["supply_pressure_bar"]:
        raise ConfigError(f"{table}.tank_pressure_bar must be below supply_pressure_bar")
    return out


def no_load_c(area_a, area_b, dp_pa, damping, v, y):
    """Valve coefficient c giving velocity v (m/s) at command y with no load (closed form).

    Extending with no load and no leakage: Q_A = A_A v = c y sqrt(p_s - p_A),
    A_B v = c y sqrt(p_B - p_R), (p_A - p_R) A_A - (p_B - p_R) A_B = D v, so
    (v / (c y))^2 (A_A^3 + A_B^3) = dp A_A - D v.
    """
    rhs = dp_pa * area_a - damping * v
    if rhs <= 0.0:
        raise ConfigError("max_velocity_mm_s is unreachable: viscous friction exceeds the supply force")
    return v / (y * math.sqrt(rhs / (area_a**3 + area_b**3)))


def axis_params(table: str, given: dict) -> np.void:
    """Validated engineering-unit table -> one PLANT_PARAMS record (SI)."""
    a = resolve_axis(table, given)
    rec = np.zeros(1, PLANT_PARAMS)[0]
    area_a = math.pi / 4.0 * (a["bore_mm"] * 1e-3) ** 2
    area_b = area_a - math.pi / 4.0 * (a["rod_mm"] * 1e-3) ** 2
    rec["area_a_m2"] = area_a
    rec["area_b_m2"] = area_b
    rec["stroke_m"] = a["stroke_mm"] * 1e-3
    rec["dead_vol_a_m3"] = a["dead_volume_a_cm3"] * 1e-6
    rec["dead_vol_b_m3"] = a["dead_volume_b_cm3"] * 1e-6
    rec["mass_kg"] = a["moving_mass_kg"]
    rec["viscous_n_s_m"] = a["viscous_friction_n_s_per_m"]
    rec["coulomb_n"] = a["coulomb_friction_n"]
    rec["coulomb_v_m_s"] = 1e-3
    rec["beta_liquid_pa"] = a["bulk_modulus_bar"] * BAR
    rec["air_fraction"] = a["air_fraction_percent"] / 100.0
    rec["polytropic_n"] = a["polytropic_exponent"]
    rec["supply_pa"] = P_AMBIENT_PA + a["supply_pressure_bar"] * BAR
    rec["tank_pa"] = P_AMBIENT_PA + a["tank_pressure_bar"] * BAR
    rec["valve_c"] = no_load_c(
        area_a,
        area_b,
        (a["max_velocity_supply_bar"] - a["tank_pressure_bar"]) * BAR,
        rec["viscous_n_s_m"],
        a["max_velocity_mm_s"] * 1e-3,
        a["command_max_v"],
    )
    rec["dp_transition_pa"] = a["orifice_transition_bar"] * BAR
    rec["leak_int_m3_s_pa"] = a["internal_leakage_lpm_per_bar"] * LPM_PER_BAR
    rec["leak_ext_a_m3_s_pa"] = a["external_leakage_a_lpm_per_bar"] * LPM_PER_BAR
    rec["leak_ext_b_m3_s_pa"] = a["external_leakage_b_lpm_per_bar"] * LPM_PER_BAR
    rec["valve_omega_rad_s"] = 2.0 * math.pi * a["valve_bandwidth_hz"]
    rec["valve_zeta"] = a["valve_damping"]
    rec["valve_y_max_v"] = a["command_max_v"]
    rec["valve_rate_max_v_s"] = a["valve_rate_limit_v_per_s"]
    rec["env_k_n_m"] = a["environment_stiffness_kn_per_mm"] * 1e6
    rec["env_contact_m"] = a["environment_contact_mm"] * 1e-3
    rec["p_min_pa"] = a["pressure_floor_bar_abs"] * BAR
    rec["sensor_resolution_m"] = a["sensor_resolution_mm"] * 1e-3
    rec["sensor_noise_m"] = a["sensor_noise_mm"] * 1e-3
    return rec


#: Largest h * omega_max the scenario accepts for the plant's RK4 step h (``fastest_rate``). Classic RK4 is
#: stable for h |lambda| up to 2.785 on the negative real axis and 2.828 on the imaginary axis, for a
#: linear system. This plant is not linear: on path1 with the mass lowered until h * omega_p reaches
#: 1.4 the run still matches, at 1.6 the pressures go to NaN within 5 ms (measured, dt_s = 1 ms,
#: substeps = 10). 1.0 keeps a factor 1.5 to that edge, and at h omega = 1 RK4 still follows an
#: undamped oscillation within 0.6 % amplitude and 0.5 % phase per step (|R(i)| = 0.994).
RK4_STEP_BOUND = 1.0


def fastest_rate(p: np.void) -> tuple[float, str]:
    """(omega_max, what it is): an upper bound of the fastest linear mode of one axis, rad/s (or 1/s). Not RT-safe.

    ``p`` is an ``axis_params`` record. The candidates, each the magnitude
    of an eigenvalue of the model linearised somewhere in its range:

    * the hydraulic natural frequency of eq. 11 with the environment spring,
      omega_p^2 = beta/M (A_A^2/V_A + A_B^2/V_B) + k_e/M, at the stroke end
      where it is largest (V_A or V_B at its dead volume; the sum is convex
      in x, so one of the two ends), with the oil's bulk modulus beta_l (the
      entrained air only lowers beta, eq. 4);
    * the servovalve's natural frequency omega_v (eq. 8);
    * the viscous friction rate D/M and the leakage rate
      beta (C_ext + 2 C_AB) / V_min (real modes, usually slow).

    The orifice regularisation near zero pressure drop and the Coulomb
    friction's tanh are stiff only in a small band and saturate outside it
    (path1 with 1000 N Coulomb friction, h * F_c/(M v_c) = 5.5, changes its
    sync error by 1 %), so they are not counted.
    """
    aa, ab, stroke = p["area_a_m2"], p["area_b_m2"], p["stroke_m"]
    va0, vb0 = p["dead_vol_a_m3"], p["dead_vol_b_m3"]
    beta, mass = p["beta_liquid_pa"], p["mass_kg"]
    stiffness = max(aa**2 / va0 + ab**2 / (vb0 + ab * stroke), aa**2 / (va0 + aa * stroke) + ab**2 / vb0)
    rates = {
        "hydraulic natural frequency omega_p (eq. 11 at the stroke end: areas, dead volumes, bulk modulus, "
        "moving_mass_kg, environment stiffness)": math.sqrt(beta / mass * stiffness + p["env_k_n_m"] / mass),
        "valve natural frequency omega_v (valve_bandwidth_hz)": float(p["valve_omega_rad_s"]),
        "viscous friction rate D/M (viscous_friction_n_s_per_m / moving_mass_kg)": p["viscous_n_s_m"] / mass,
        "leakage rate beta C/V (leakages, bulk modulus, dead volumes)": beta
        * (max(p["leak_ext_a_m3_s_pa"], p["leak_ext_b_m3_s_pa"]) + 2.0 * p["leak_int_m3_s_pa"])
        / min(va0, vb0),
    }
    what = max(rates, key=rates.get)
    return float(rates[what]), what


def _orifice(p, dp):
    return float(_kernels.orifice(dp, p["dp_transition_pa"]))


def equilibrium(p: np.void, x_m: float) -> tuple[float, float, float]:
    """(p_A, p_B, y) that hold the axis at rest at x with every flow balanced. Not RT-safe.

    Memoised on the record's bytes and x (``_equilibrium``, EQUILIBRIUM_CACHE
    entries): the search costs about 3 ms of Python, as much as a whole
    closed-loop run of path1, and a sweep over controller keys builds the
    same plant thousands of times (drsc_rt.study). A pure function of its
    arguments, so a cached answer is the same floats.

    With v = 0: the pressure force balances the environment force, and the
    valve flow into each chamber equals its leakage. For a given p_B the force
    balance gives p_A, chamber A's balance gives y, and chamber B's balance is
    the residual; p_B is found by bisection over [p_R, p_s]. Without any
    leakage the rest pressures are not unique; the limit of vanishing
    cross-port leakage is taken.
    """
    record = np.asarray(p, dtype=PLANT_PARAMS)  # a view of the same bytes; a copy only if the dtype differs
    return _equilibrium(record.tobytes(), float(x_m))


#: Rest states ``equilibrium`` keeps (a few hundred bytes each).
EQUILIBRIUM_CACHE = 4096


@functools.lru_cache(maxsize=EQUILIBRIUM_CACHE)
def _equilibrium(record: bytes, x_m: float) -> tuple[float, float, float]:
    """``equilibrium`` of the PLANT_PARAMS record given as its bytes (hashable, so memoised)."""
    p = np.frombuffer(record, dtype=PLANT_PARAMS)[0]
    aa, ab = p["area_a_m2"], p["area_b_m2"]
    ps, pt, c = p["supply_pa"], p["tank_pa"], p["valve_c"]
    ci = p["leak_int_m3_s_pa"]
    cea, ceb = p["leak_ext_a_m3_s_pa"], p["leak_ext_b_m3_s_pa"]
    if ci == 0.0 and cea == 0.0 and ceb == 0.0:
        ci = 1e-18
    f_ext = float(_kernels.external_force(p, x_m))

    def solve_y(pb):
        pa = (f_ext + pb * ab + P_AMBIENT_PA * (aa - ab)) / aa
        leak_a = cea * (pa - pt) + ci * (pa - pb)  # flow that must enter A
        if leak_a >= 0.0:
            y = leak_a / (c * _orifice(p, ps - pa))
        else:
            y = leak_a / (c * _orifice(p, pa - pt))
        return pa, y

    def residual(pb):
        pa, y = solve_y(pb)
        qa, qb = _kernels.valve_flows(p, y, pa, pb)
        return qb - (ceb * (pb - pt) - ci * (pa - pb))

    # interior points only: p_A = p_B = p_R with the valve shut is a trivial,
    # stiffness-free rest state, not the pressurised one wanted here
    grid = np.linspace(pt, ps, 402)[1:-1]
    ok = [(pb, residual(pb)) for pb in grid if pt < solve_y(pb)[0] < ps]
    bracket = next(((a, b) for (a, ra), (b, rb) in zip(ok, ok[1:], strict=False) if ra * rb < 0.0), None)
    if bracket is None:
        raise ConfigError(
            f"no rest equilibrium at x = {x_m * 1e3:g} mm: the environment force {f_ext / 1e3:.1f} kN "
            "exceeds what the supply pressure can hold"
        )
    lo, hi = bracket
    r_lo = residual(lo)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        r_mid = residual(mid)
        if r_lo * r_mid <= 0.0:
            hi = mid
        else:
            lo, r_lo = mid, r_mid
    pb = 0.5 * (lo + hi)
    pa, y = solve_y(pb)
    return float(pa), float(pb), float(y)


def no_load_velocity(p: np.void, y: float) -> float:
    """Steady no-load velocity (m/s) at command y, extension or retraction, leakage neglected."""
    aa, ab = p["area_a_m2"], p["area_b_m2"]
    dp = p["supply_pa"] - p["tank_pa"]
    cy = p["valve_c"] * abs(y)
    d = p["viscous_n_s_m"]
    # extension: (v/cy)^2 (aa^3 + ab^3) = dp aa - d v ; retraction: (v/cy)^2 (aa^3 + ab^3) = dp ab - d v
    area = aa if y >= 0 else ab
    k = (aa**3 + ab**3) / (cy * cy)
    v = (-d + math.sqrt(d * d + 4.0 * k * dp * area)) / (2.0 * k)
    return v if y >= 0 else -v


class Plant:
    """N axes of the nonlinear model, started at rest. Not RT-safe to construct; ``advance`` is.

    >>> plant = Plant([axis_params("plant.axis1", {}), axis_params("plant.axis2", {})], [-55.0, -55.0])
    >>> plant.advance(np.zeros(2), 1e-3, 10)
    """

    def __init__(self, params: list[np.void], x0_mm, substeps: int = 10, seed: int = 0):
        self.params = np.array(params, dtype=PLANT_PARAMS)
        self.state = np.zeros(len(params), dtype=PLANT_STATE)
        self.y_rest = np.zeros(len(params))
        for i, p in enumerate(self.params):
            x = float(x0_mm[i]) * 1e-3
            pa, pb, y = equilibrium(p, x)
            self.state[i] = (x, 0.0, pa, pb, y, 0.0)
            self.y_rest[i] = y
        self.substeps = substeps
        _kernels.seed(seed)  # sensor noise is reproducible (numba's generator is process-wide)

    def advance(self, command_v: np.ndarray, period_s: float, substeps: int | None = None) -> None:
        """Advance by one control period with the command held. RT-safe."""
        _kernels.advance(self.params, self.state, command_v, period_s, substeps or self.substeps)

    def measure(self, out_mm: np.ndarray) -> np.ndarray:
        """Write the sensed positions (mm) into ``out_mm`` and return it. RT-safe."""
        _kernels.measure(self.params, self.state, out_mm)
        return out_mm
