"""The step kernel: golden traces, py_func equivalence, no allocation, faults, N axes, planner, config.

The kernel's docstring (drsc_rt/_kernels.py::step) is the specification the
assertions below are taken from.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from drsc_rt import _kernels as K
from drsc_rt import scenario as S
from drsc_rt.controller import Controller
from drsc_rt.errors import ConfigError
from drsc_rt.faults import (
    FAULT_BAD_ARGUMENT,
    FAULT_NONFINITE_MEASUREMENT,
    FAULT_OUT_OF_STROKE,
    FAULT_SYNC_ERROR,
)
from drsc_rt.planner import build_segments

DATA = Path(__file__).parent / "data"


def _load_make_golden():
    spec = importlib.util.spec_from_file_location("make_golden", DATA / "make_golden.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make_golden = _load_make_golden()


def recarrays(arrays):
    """The kernel's structured arrays as np.recarray views (attribute access for py_func)."""
    return tuple(a.view(np.recarray) for a in arrays)


# ------------------------------------------------------------- golden traces


@pytest.fixture(scope="module")
def golden():
    return make_golden.read()


def golden_case(golden, mode):
    return make_golden.case(golden, mode)


@pytest.mark.parametrize("mode", make_golden.CASES)
def test_golden_trace(golden, mode):
    # Open-loop replay of the stored inputs; must reproduce the stored
    # outputs. If this fails after an intended change of the controller's
    # numerics, regenerate with tests/data/make_golden.py (see its docstring).
    g = golden_case(golden, mode)
    ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    out = make_golden.replay(ctrl.arrays, g["x_meas"], K.step)
    np.testing.assert_array_equal(out["fault"], g["fault"])
    for name in make_golden.OUTPUTS:
        np.testing.assert_allclose(out[name], g[name], rtol=1e-10, atol=1e-10, err_msg=f"{mode}: {name}")
    if mode.startswith("drsc"):
        assert g["tau"][-1] > 0.1  # the golden trace exercises the outer loop
    assert np.abs(g["y_cmd"]).max() > 1.0  # and real commands


@pytest.mark.parametrize("mode", make_golden.CASES)
def test_step_matches_its_pure_python_version(golden, mode):
    # The same inputs through step.py_func (the Python source interpreted,
    # helpers still njit): the compiled kernel must be the source's meaning.
    g = golden_case(golden, mode)
    x_meas = g["x_meas"][:600]
    a = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    b = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    out_jit = make_golden.replay(a.arrays, x_meas, K.step)
    out_py = make_golden.replay(recarrays(b.arrays), x_meas, K.step.py_func)
    np.testing.assert_array_equal(out_jit["fault"], out_py["fault"])
    for name in make_golden.OUTPUTS:
        np.testing.assert_allclose(out_jit[name], out_py[name], rtol=1e-12, atol=1e-12, err_msg=f"{mode}: {name}")
    for name in a.state.dtype.names:
        assert a.state[0][name] == pytest.approx(b.state[0][name], rel=1e-12, abs=1e-12), name


@pytest.mark.parametrize("mode", make_golden.MODES)
def test_replay_equals_the_closed_loop_run(scenarios, mode):
    # The controller is a pure function of its inputs and state: replaying the
    # positions measured in a closed-loop run gives exactly what it commanded.
    res = scenarios.simulate("path1", mode=mode, duration_s=1.2)
    x0 = np.full(res.controller.n_axes, res.meta["path"]["start_mm"])
    ctrl = make_golden.controller(res.meta, x0, res.plant.y_rest.copy())
    out = make_golden.replay(ctrl.arrays, res.x_mm, K.step)
    np.testing.assert_array_equal(out["y_cmd"], res.command_v)
    np.testing.assert_array_equal(out["tau"], res.tau_s)
    np.testing.assert_array_equal(out["l"], res.l_s)
    np.testing.assert_array_equal(out["x_ref"], res.x_ref_mm)
    np.testing.assert_array_equal(out["delta_x"], res.delta_x_mm)
    np.testing.assert_array_equal(out["fault"], res.fault)


# ------------------------------------------------------------ allocation-free

_NRT_SCRIPT = textwrap.dedent(
    """
    import numba, numpy as np
    from numba.core.runtime import rtsys
    from drsc_rt import scenario as S
    from drsc_rt._kernels import step
    from plant._kernels import advance

    @numba.njit
    def drive(cp, ap, seg, cs, ax, x, y, n):
        status = 0
        for k in range(n):
            x[0] = -55.0 + 1e-3 * (k % 500)  # a little motion, so every branch runs
            status |= step(cp, ap, seg, cs, ax, x, y)
        return status

    @numba.njit
    def drive_plant(pp, ps, y, n):
        for k in range(n):
            advance(pp, ps, y, 1e-3, 10)

    ctrl, plant = S.build(S.resolve(S.load("path1")))
    x = np.full(2, -55.0)
    y = np.zeros(2)
    drive(*ctrl.arrays, x, y, 1)  # compile
    drive_plant(plant.params, plant.state, y, 1)
    # calling a jitted function from Python wraps each array argument in an
    # NRT meminfo (counted); so compare a call doing nothing with one doing
    # the work: the kernels themselves must add no allocation at all
    s0 = rtsys.get_allocation_stats()
    drive(*ctrl.arrays, x, y, 0)
    drive_plant(plant.params, plant.state, y, 0)
    s1 = rtsys.get_allocation_stats()
    drive(*ctrl.arrays, x, y, 10000)
    drive_plant(plant.params, plant.state, y, 1000)
    s2 = rtsys.get_allocation_stats()
    print("before", tuple(s1))
    print("after", tuple(s2))
    print("empty", tuple(a - b for a, b in zip(s1, s0)))
    print("work", tuple(a - b for a, b in zip(s2, s1)))
    print("steps", ctrl.state[0]["tick"])
    """
)


def test_kernels_allocate_nothing():
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    env.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_tests")
    proc = subprocess.run([sys.executable, "-c", _NRT_SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    lines = dict(line.split(" ", 1) for line in proc.stdout.strip().splitlines())
    print(proc.stdout)
    empty, work = eval(lines["empty"]), eval(lines["work"])  # tuples of ints printed by the script
    assert int(lines["steps"]) == 10001
    assert work == empty, f"10000 steps + 1000 plant periods allocated: {work} vs {empty} for none"
    before, after = eval(lines["before"]), eval(lines["after"])
    assert after[0] - before[0] == after[1] - before[1], "alloc and free counts must balance"


# ------------------------------------------------------------ faults, property


@functools.cache
def _fault_controller(mode: str) -> Controller:
    data = S.load("path1")
    resolved = S.resolve(S.apply_overrides(data, controller=mode))
    resolved["controller"]["axis1"]["safe_command_v"] = -0.5  # distinct safe commands per axis
    resolved["controller"]["axis2"]["safe_command_v"] = 0.25
    # the outcome checks (following error, standstill, tau) have their own tests (tests/test_supervision.py);
    # off here, so the oracle below covers exactly the measurement and sync faults
    resolved["controller"].update(
        following_error_time_s=0.0, standstill_time_s=0.0, tau_limit_s=0.0, tau_rate_time_s=0.0
    )
    return Controller(resolved["controller"], resolved["path"], n_axes=2, dt_s=1e-3)


_healthy = st.floats(-60.0, -50.0)
_position = st.one_of(
    _healthy,
    _healthy,
    _healthy,
    st.floats(-106.0, 106.0),  # inside and just outside the window [-105, 105] mm
    st.floats(allow_nan=True, allow_infinity=True),  # NaN, +-inf, huge, tiny
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 105.0, 105.000001, -105.0, -105.000001]),
)


def expected_fault(x, ap, limit_mm):
    """(bits, axis) that a healthy controller must latch on the measurement x (docstring steps 1 and 5)."""
    bits, axis = 0, -1
    for i, xi in enumerate(x):
        if not math.isfinite(xi):
            bits |= FAULT_NONFINITE_MEASUREMENT
        elif xi < ap[i]["x_min_mm"] or xi > ap[i]["x_max_mm"]:
            bits |= FAULT_OUT_OF_STROKE
        else:
            continue
        if axis < 0:
            axis = i
    if bits == 0 and abs(x[0] - x[1]) > limit_mm:
        bits = FAULT_SYNC_ERROR
    return bits, axis


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    mode=st.sampled_from(make_golden.MODES),
    healthy=st.lists(st.tuples(_healthy, _healthy), max_size=60),
    ticks=st.lists(st.tuples(_position, _position), min_size=1, max_size=40),
)
def test_never_nan_never_beyond_saturation_and_faults_latch(mode, healthy, ticks):
    ticks = healthy + ticks  # a healthy stretch (jumpy: commands saturate), then anything
    ctrl = _fault_controller(mode)
    ctrl.reset([-55.0, -55.0])
    ap = ctrl.axis_params
    safe = ap["safe_command_v"]
    y_max = ap["y_max_v"]
    limit = ctrl.params[0]["sync_error_limit_mm"]
    y = np.zeros(2)
    latched, latched_axis = 0, -1
    for x in ticks:
        if latched == 0:
            latched, latched_axis = expected_fault(x, ap, limit)
        status = ctrl.step(np.array(x, dtype=np.float64), y)
        assert np.all(np.isfinite(y)), (x, y)
        assert np.all(np.abs(y) <= y_max), (x, y)
        assert status == latched == ctrl.fault, (x, status, latched)
        assert ctrl.state[0]["fault_axis"] == latched_axis
        if latched:
            np.testing.assert_array_equal(y, safe)
    event(f"fault bits {latched}")
    if latched == 0:
        return
    # the fault stays latched with healthy measurements ...
    for _ in range(3):
        assert ctrl.step(np.array([-55.0, -55.0]), y) == latched
        np.testing.assert_array_equal(y, safe)
    msg = ctrl.fault_message
    assert isinstance(msg, str) and "\n" not in msg
    if latched_axis >= 0:
        assert msg.startswith(f"axis {latched_axis + 1}:")
    # ... until reset_fault, which resumes from the last good state
    ctrl.reset_fault()
    assert ctrl.step(np.array([-55.0, -55.0]), y) == 0
    assert ctrl.fault_message is None


@pytest.mark.parametrize(
    ("x", "bit", "axis", "text"),
    [
        ([-55.0, math.nan], FAULT_NONFINITE_MEASUREMENT, 2, "not finite"),
        ([math.inf, -55.0], FAULT_NONFINITE_MEASUREMENT, 1, "not finite"),
        ([-55.0, 106.0], FAULT_OUT_OF_STROKE, 2, "outside the stroke"),
        ([-200.0, -55.0], FAULT_OUT_OF_STROKE, 1, "outside the stroke"),
    ],
)
def test_measurement_fault_message_names_the_axis(x, bit, axis, text):
    ctrl = _fault_controller("drsc")
    ctrl.reset([-55.0, -55.0])
    y = np.zeros(2)
    for _ in range(5):
        assert ctrl.step(np.array([-55.0, -55.0]), y) == 0
    assert ctrl.step(np.array(x), y) == bit
    msg = ctrl.fault_message
    assert msg.startswith(f"axis {axis}: ") and text in msg and "\n" not in msg
    assert "t = 0.005 s" in msg  # latched at tick 5
    np.testing.assert_array_equal(y, [-0.5, 0.25])


def test_sync_error_fault():
    ctrl = _fault_controller("independent")
    ctrl.reset([-55.0, -55.0])
    y = np.zeros(2)
    assert ctrl.step(np.array([-55.0, -40.0]), y) == 0  # 15 mm < 20 mm
    assert ctrl.step(np.array([-55.0, -34.9]), y) == FAULT_SYNC_ERROR  # 20.1 mm
    assert ctrl.state[0]["fault_axis"] == -1
    np.testing.assert_array_equal(y, [-0.5, 0.25])
    msg = ctrl.fault_message
    assert "sync_error_limit_mm" in msg and "\n" not in msg
    assert ctrl.step(np.array([-55.0, -55.0]), y) == FAULT_SYNC_ERROR  # latched
    ctrl.reset_fault()
    assert ctrl.fault == 0 and ctrl.fault_message is None


def test_sync_error_fault_in_closed_loop(scenarios):
    # path2 with independent axes leaves axis 2 6.3 mm short: a 5 mm limit must trip
    res = scenarios.simulate("path2", mode="independent", controller={"sync_error_limit_mm": 5.0})
    k = int(np.argmax(res.fault != 0))
    assert res.fault[k] == FAULT_SYNC_ERROR
    assert np.all(res.fault[k:] == FAULT_SYNC_ERROR)
    assert res.sync_error_mm[k] > 5.0 >= res.sync_error_mm[:k].max()
    assert np.all(res.command_v[k:] == 0.0)  # safe command: valves centred


# ------------------------------------------------------------------ N axes


def check_outer_loop(res, dt_s):
    """DRSC invariants of the docstring: tau >= 0 nondecreasing, 0 <= dl/dt <= 1, l <= t."""
    tau, l_s, t = res.tau_s, res.l_s, res.t_s
    assert tau.min() >= 0.0
    assert np.all(np.diff(tau) >= 0.0)
    dl = np.diff(l_s)
    assert dl.min() >= -1e-12 and dl.max() <= dt_s * (1 + 1e-9)
    assert np.all(l_s <= t + 1e-12)


@pytest.mark.parametrize("n_axes", [3, 4])
@pytest.mark.parametrize("mode", make_golden.MODES)
def test_more_than_two_axes(scenarios, n_axes, mode):
    # axes 3 and 4 are copies of axis 1 (plant and controller)
    res = scenarios.simulate("path1", n_axes=n_axes, mode=mode)
    assert res.x_mm.shape[1] == n_axes
    assert res.fault.max() == 0
    assert res.sync_error_mm.max() < 2.0
    assert np.abs(res.x_mm[-1] + 10.0).max() < 0.1  # every axis reached the target
    for i in range(2, n_axes):
        np.testing.assert_array_equal(res.x_mm[:, i], res.x_mm[:, 0])  # identical axes move identically
    pairwise = np.max(np.abs(res.x_mm[:, :, None] - res.x_mm[:, None, :]), axis=(1, 2))
    np.testing.assert_allclose(res.sync_error_mm, pairwise, rtol=0, atol=1e-12)
    if mode == "drsc":
        check_outer_loop(res, res.controller.dt_s)
        assert res.tau_s[-1] > 0.1
    else:
        assert np.all(res.tau_s == 0.0)
        np.testing.assert_allclose(res.l_s, res.t_s, atol=1e-12)


@pytest.mark.parametrize("name", ["path1", "path2"])
def test_l_constraints_in_drsc(scenarios, name):
    res = scenarios.simulate(name, mode="drsc")
    check_outer_loop(res, res.controller.dt_s)
    # the delayed reference of every axis is x_ref(l) of the one path
    np.testing.assert_array_equal(res.x_ref_mm[:, 0], res.x_ref_mm[:, 1])


@pytest.mark.parametrize("chi_filter_s", [0.0, 0.01])
@pytest.mark.parametrize("k", [0.25, 4.0, 1e4])
def test_l_constraints_with_and_without_the_chi_filter(scenarios, chi_filter_s, k):
    res = scenarios.simulate("path2", mode="drsc", k=k, controller={"chi_filter_s": chi_filter_s})
    check_outer_loop(res, res.controller.dt_s)
    assert res.fault.max() == 0


# ----------------------------------------------------------------- estimators


def test_valve_model_equals_the_plant_spool(scenarios):
    # Controller and plant use the same valve (185 Hz, 0.8): y_hat (eq. 8,
    # exact ZOH) must equal the plant's RK4 spool at every sample.
    ctrl, plant, _ = scenarios.build("path1", mode="drsc")
    x = np.zeros(2)
    worst = 0.0
    for _ in range(1500):
        plant.measure(x)
        ctrl.step(x)
        worst = max(worst, float(np.abs(ctrl.axis_state["y_hat_v"] - plant.state["y_v"]).max()))
        plant.advance(ctrl.command, ctrl.dt_s, 10)
    assert worst < 1e-5  # V (measured 5e-7)


def _feed_ramp(velocity_mm_s: float, n: int = 400) -> np.ndarray:
    ctrl = Controller(
        {"mode": "independent"},
        {"start_mm": 0.0, "start_delay_s": 100.0, "move": [{"to_mm": 1.0, "duration_s": 1.0}]},
        n_axes=2,
    )
    ctrl.reset(np.zeros(2))
    for k in range(n):
        ctrl.step(np.full(2, velocity_mm_s * k * ctrl.dt_s))
    return ctrl.axis_state


def test_velocity_estimate_of_a_ramp():
    ax = _feed_ramp(20.0)
    # measured 19.58 mm/s: the filter state sampled at the end of each ZOH
    # period sits 2 % below the slope (ripple of the staircase input)
    np.testing.assert_allclose(ax["v_hat_mm_s"], 20.0, rtol=0.03)


def test_acceleration_estimate_of_a_ramp_is_zero():
    # a_hat is the backward difference of the filtered velocity: no bias on a
    # ramp (the earlier form w^2 (x - z1) - 2 zeta w z2 with the advanced
    # state gave -126 1/s * v)
    ax = _feed_ramp(20.0)
    assert np.abs(ax["a_hat_mm_s2"]).max() < 50.0


# -------------------------------------------------------------------- planner

MOVES = [
    {"to_mm": -10.0, "duration_s": 0.4, "accel_fraction": 0.25, "dwell_s": 0.5},  # up, dwell
    {"to_mm": -55.0, "duration_s": 0.3, "accel_fraction": 0.5, "dwell_s": 0.2},  # down, triangular
    {"to_mm": 0.0, "duration_s": 0.5, "accel_fraction": 0.1},  # up again, long cruise
]


def test_planner_profile():
    seg = build_segments(-55.0, 0.1, MOVES)
    n = len(seg)
    assert n == 6  # start delay, 3 moves, 2 dwells
    h = 1e-5
    ls = np.arange(-0.05, seg[-1]["l1_s"] + 0.05, h)
    ev = np.array([K.path_eval(seg, n, 0, float(l_s))[1:] for l_s in ls])
    x, v, a = ev.T
    v_max = max(abs(s["v_peak_mm_s"]) for s in seg)
    a_max = max(abs(s["acc_mm_s2"]) for s in seg)
    assert np.abs(np.diff(x)).max() <= v_max * h * (1 + 1e-9)  # position continuous
    assert np.abs(np.diff(v)).max() <= a_max * h * (1 + 1e-6)  # velocity continuous (no jumps)
    fd = (x[2:] - x[:-2]) / (2 * h)  # v is dx/dl
    assert np.abs(fd - v[1:-1]).max() <= a_max * h
    assert x[0] == -55.0 and x[-1] == 0.0 and v[0] == v[-1] == 0.0
    x0 = -55.0
    for mv, s in zip(MOVES, [r for r in seg if r["acc_mm_s2"] != 0.0], strict=True):
        l0, l1 = s["l0_s"], s["l1_s"]
        assert l1 - l0 == pytest.approx(mv["duration_s"], rel=1e-12)
        # endpoints exact
        for l_s, xe in ((l0, x0), (l1, mv["to_mm"])):
            _, xr, dxr, ddxr = K.path_eval(seg, n, 0, float(l_s))
            assert xr == xe and dxr == 0.0 and ddxr == 0.0
        _, xr, _, _ = K.path_eval(seg, n, 0, float(np.nextafter(l1, 0.0)))
        assert xr == pytest.approx(mv["to_mm"], abs=1e-9)
        # acceleration: +a for ta, (0 while cruising), -a for ta; distance = a ta (T - ta)
        inside = (ls > l0) & (ls < l1)
        acc = a[inside]
        aa = s["acc_mm_s2"]
        assert set(np.unique(acc)) <= {aa, 0.0, -aa}
        t_acc, t_dec = np.sum(acc == aa) * h, np.sum(acc == -aa) * h
        ta = mv["accel_fraction"] * mv["duration_s"]
        assert t_acc == pytest.approx(ta, abs=2 * h) and t_dec == pytest.approx(ta, abs=2 * h)
        assert aa * ta * (mv["duration_s"] - ta) == pytest.approx(mv["to_mm"] - x0, rel=1e-12)
        if mv["accel_fraction"] == 0.5:  # triangular: no cruise, peak 2 d / T at the midpoint
            assert np.sum(acc == 0.0) <= 2
            _, _, vp, _ = K.path_eval(seg, n, 0, float(l0 + ta))
            assert vp == pytest.approx(2 * (mv["to_mm"] - x0) / mv["duration_s"], rel=1e-12)
        x0 = mv["to_mm"]


@pytest.mark.parametrize(
    ("move", "field"),
    [
        ({"to_mm": -10.0, "duration_s": 0.0}, "path.move[2].duration_s"),
        ({"to_mm": -10.0, "duration_s": 0.4, "accel_fraction": 0.7}, "path.move[2].accel_fraction"),
        ({"to_mm": -10.0, "duration_s": 0.4, "accel_fraction": 0.0}, "path.move[2].accel_fraction"),
        ({"to_mm": -10.0, "duration_s": 0.4, "dwell_s": -1.0}, "path.move[2].dwell_s"),
        ({"to_mm": math.nan, "duration_s": 0.4}, "path.move[2].to_mm"),
        ({"to_mm": -10.0, "duration_s": 0.4, "speed": 3.0}, "'speed'"),
        ({"duration_s": 0.4}, "to_mm"),
    ],
)
def test_bad_moves_raise_config_error(move, field):
    with pytest.raises(ConfigError) as exc:
        build_segments(-55.0, 0.1, [{"to_mm": -20.0, "duration_s": 0.3}, move])
    msg = str(exc.value)
    assert field in msg and "\n" not in msg


# ------------------------------------------------------------------ long hold


def _up_down_up(hold_s: float) -> list[dict]:
    return [
        {"to_mm": -10.0, "duration_s": 0.4, "dwell_s": 2.0},
        {"to_mm": -55.0, "duration_s": 0.4, "dwell_s": 2.0},
        {"to_mm": -10.0, "duration_s": 0.4, "dwell_s": hold_s},  # the hold under load
        {"to_mm": -55.0, "duration_s": 0.4, "dwell_s": 2.0},
        {"to_mm": -10.0, "duration_s": 0.4, "dwell_s": 2.0},  # the move compared
    ]


def _last_move(res):
    seg = res.controller.segments
    starts = [s["l0_s"] for s in seg if s["acc_mm_s2"] != 0.0]
    k = int(np.searchsorted(res.l_s, starts[-1], side="right"))
    assert res.l_s[-1] >= seg[-1]["l1_s"] - 1e-9  # the whole path ran
    track = np.abs(res.x_ref_mm - res.x_mm)[k:].max(axis=0)
    return res.sync_error_mm[k:].max(), track, res.tau_s[-1] - res.tau_s[k]


@pytest.mark.parametrize("mode", ["drsc", "independent"])
def test_long_hold_then_the_same_move_again(scenarios, mode):
    # "A 60 s hold followed by a second move behaves like the first move":
    # up, down, up, HOLD pressing into the environment, down, up. The last
    # move is compared with the same path whose hold lasts 2 s, so both runs
    # share the plant's history except the hold. (The very first move of a
    # run is not comparable: after a move the cylinder's rest pressures are
    # 42 / 85 bar instead of the initial 27 / 55 bar, a stiffer oil with
    # entrained air, and the independent-axes max sync error of a later move
    # is 0.96 mm instead of 1.26 mm; that is the plant, not the controller.)
    # Measured: drsc 0.4659 vs 0.4677 mm, independent 0.9571 vs 0.9588 mm.
    duration = 0.1 + 5 * 0.4 + 8.0 + 10.0
    short = scenarios.simulate("path1", mode=mode, moves=_up_down_up(2.0), duration_s=duration + 2.0)
    long = scenarios.simulate("path1", mode=mode, moves=_up_down_up(60.0), duration_s=duration + 60.0)
    for res in (short, long):
        assert res.fault.max() == 0
        check_outer_loop(res, res.controller.dt_s)
    e_short, track_short, dtau_short = _last_move(short)
    e_long, track_long, dtau_long = _last_move(long)
    assert e_long == pytest.approx(e_short, rel=0.02)
    np.testing.assert_allclose(track_long, track_short, rtol=0.02)
    assert dtau_long == pytest.approx(dtau_short, rel=0.02, abs=1e-6)
    # during the hold the estimate is reset and the delay does not grow
    seg = long.controller.segments
    hold = seg[[i for i, s in enumerate(seg) if s["acc_mm_s2"] == 0.0 and s["l1_s"] - s["l0_s"] > 50.0][0]]
    inside = (long.l_s > hold["l0_s"] + 3.0) & (long.l_s < hold["l1_s"])  # settled
    assert inside.sum() > 50_000
    assert np.all(long.delta_x_mm[inside] == 0.0)
    assert long.tau_s[inside][-1] == pytest.approx(long.tau_s[inside][0], abs=1e-9)
    assert long.sync_error_mm[inside].max() < 0.01
    assert np.abs(long.delta_x_mm).max() < long.controller.params[0]["delta_x_limit_mm"]


# ------------------------------------------------------------ config checks

PATH = {"start_mm": -55.0, "move": [{"to_mm": -10.0, "duration_s": 0.4}]}


@pytest.mark.parametrize(
    ("controller", "n_axes", "dt_s", "field"),
    [
        ({"k": -1.0}, 2, 1e-3, "controller.k"),
        ({"axis1": {"kp_per_s": -5.0}}, 2, 1e-3, "controller.axis1.kp_per_s"),
        ({"bogus_gain": 1.0}, 2, 1e-3, "'bogus_gain'"),
        ({"axis2": {"bogus_gain": 1.0}}, 2, 1e-3, "'bogus_gain'"),
        ({"mode": "master-slave", "master_axis": 3}, 2, 1e-3, "controller.master_axis"),
        ({"master_axis": 0}, 2, 1e-3, "controller.master_axis"),
        ({"axis2": {"rod_mm": 63.0}}, 2, 1e-3, "controller.axis2.rod_mm"),
        ({"axis1": {"rod_mm": 70.0, "bore_mm": 63.0}}, 2, 1e-3, "controller.axis1.rod_mm"),
        ({"axis3": {}}, 2, 1e-3, "controller.axis3"),
        ({"mode": "fuzzy"}, 2, 1e-3, "controller.mode"),
        ({"k": math.nan}, 2, 1e-3, "controller.k"),
        ({"k": True}, 2, 1e-3, "controller.k"),
        ({}, 1, 1e-3, "n_axes"),
        ({}, 2, 0.0, "dt_s"),
    ],
)
def test_config_validation(controller, n_axes, dt_s, field):
    with pytest.raises(ConfigError) as exc:
        Controller(controller, PATH, n_axes=n_axes, dt_s=dt_s)
    msg = str(exc.value)
    assert field in msg, msg
    assert "\n" not in msg


def test_reset_validation():
    ctrl = Controller({}, PATH, n_axes=2)
    with pytest.raises(ConfigError):
        ctrl.reset([-55.0])
    with pytest.raises(ConfigError):
        ctrl.reset([-55.0, math.nan])
    ctrl.reset([-55.0, -55.0], [0.1, -0.1])
    y = np.zeros(2)
    assert ctrl.step(np.array([-55.0, -55.0]), y) == 0
    np.testing.assert_allclose(y, [0.1, -0.1], rtol=1e-9)  # bumpless start: the first command is y0


def test_segments_shorter_than_n_segments_are_a_bad_argument():
    # bounds checking is off: the kernel must not trust params.n_segments
    from drsc_rt import Controller
    from drsc_rt.faults import FAULT_BAD_ARGUMENT

    path = {"start_mm": -55.0, "move": [{"to_mm": -10.0, "duration_s": 0.4, "dwell_s": 1.0}]}
    ctrl = Controller({}, path)
    params, ap, seg, state, ax = ctrl.arrays
    y = np.full(2, 123.0)
    status = ctrl.kernel(params, ap, seg[:1].copy(), state, ax, np.full(2, -55.0), y)
    assert status & FAULT_BAD_ARGUMENT
    assert np.all(y == 123.0)  # nothing written
    assert ctrl.fault_message is not None and "shorter" in ctrl.fault_message


@pytest.mark.parametrize(
    "make_x, make_y, what",
    [
        (lambda: np.zeros(2, np.float32), lambda: np.zeros(2), "float64"),
        (lambda: [0.0, 0.0], lambda: np.zeros(2), "numpy float64 array"),
        (lambda: np.zeros(4)[::2], lambda: np.zeros(2), "non-contiguous"),
    ],
)
def test_step_refuses_arrays_it_cannot_take_in_one_line(make_x, make_y, what):
    ctrl = _fault_controller("drsc")
    with pytest.raises(ConfigError) as info:
        ctrl.step(make_x(), make_y())
    assert what in str(info.value) and "\n" not in str(info.value)


def test_step_refuses_a_read_only_command_and_aliasing():
    ctrl = _fault_controller("drsc")
    y = np.zeros(2)
    y.setflags(write=False)
    with pytest.raises(ConfigError, match="writeable"):
        ctrl.step(np.zeros(2), y)
    xy = np.zeros(2)
    with pytest.raises(ConfigError, match="separate arrays"):
        ctrl.step(xy, xy)  # bind refuses this too


@pytest.mark.parametrize("nx, ny", [(1, 2), (3, 2), (2, 3), (2, 1)])
def test_step_refuses_arrays_of_another_length_and_steps_nothing(nx, ny):
    ctrl = _fault_controller("drsc")
    before = ctrl.state.tobytes(), ctrl.axis_state.tobytes()
    with pytest.raises(ConfigError, match=r"shape \(2,\), got float64 \(\d,\)") as info:
        ctrl.step(np.full(nx, -55.0), np.zeros(ny))
    assert "\n" not in str(info.value)
    assert (ctrl.state.tobytes(), ctrl.axis_state.tobytes()) == before  # nothing stepped


def test_the_kernel_itself_makes_too_short_arrays_a_fault_not_an_exception():
    ctrl = _fault_controller("drsc")
    assert ctrl.kernel(*ctrl.arrays, np.zeros(1), np.zeros(2)) & FAULT_BAD_ARGUMENT  # a fault bit
