"""Commanded motion (issue 20): the kernel's jerk-limited planner against Ruckig, its limits and continuity.

Ruckig (PyPI ``ruckig``, the reference for time-optimal jerk-limited online trajectories) is a test
oracle only (the dev extra). Limits are drawn over three decades; states "from motion" are points of a
Ruckig trajectory with the same limits, so they are states a controller can be in.
"""

from __future__ import annotations

import numpy as np
import pytest

from drsc_rt import _kernels as K
from drsc_rt.layout import CTRL_STATE, MV_PHASES

ruckig = pytest.importorskip("ruckig")

N_RANDOM = 1200  # commands per test (the issue asks for at least 1000)


def _ruckig(x0, v0, a0, xt, vmax, amax, jmax, amin=None):
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [x0], [v0], [a0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [xt], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [vmax], [amax], [jmax]
    if amin is not None:
        inp.min_acceleration = [amin]
    traj = ruckig.Trajectory(1)
    result = ruckig.Ruckig(1).calculate(inp, traj)
    assert result in (ruckig.Result.Working, ruckig.Result.Finished), result
    return traj


def _plan(x0, v0, a0, xt, vmax, amax, dmax, jmax, l0=0.0):
    state = np.zeros(1, CTRL_STATE)
    xe = K._mv_plan(state, l0, x0, v0, a0, xt, vmax, amax, dmax, jmax)
    return state, xe


def _profile_checks(state, x0, v0, a0, xt, vmax, amax, dmax, jmax, direction=0):
    """Continuity at every phase boundary, the end at the target exactly, and the limits (sampled)."""
    cs = state[0]
    n, dur, l0 = int(cs["mv_n"]), float(cs["mv_dur_s"]), float(cs["mv_l0_s"])
    assert 0 <= n <= MV_PHASES
    end = l0 + dur
    while end - l0 < dur:  # the first l at which the profile is over (l0 + dur may round below it)
        end = float(np.nextafter(end, np.inf))
    assert K._mv_eval(state, end) == (xt, 0.0, 0.0)
    assert K._mv_eval(state, l0 + 2.0 * dur + 1.0) == (xt, 0.0, 0.0)
    assert K._mv_eval(state, l0) == ((x0, v0, a0) if n else (xt, 0.0, 0.0))
    scale_x = max(abs(x0), abs(xt), abs(xt - x0), 1e-3)
    scale_v, scale_a = max(vmax, abs(v0)), max(amax, dmax, abs(a0))
    edges = [l0 + float(t) for t in cs["mv_t_s"][1:n]] + [l0 + dur]
    for edge in edges:  # each phase's end meets the next one's start (and the last one's end is the target)
        eps = 1e-12 * max(1.0, edge)
        left = K._mv_eval(state, edge - eps)
        right = K._mv_eval(state, edge)
        assert abs(left[0] - right[0]) <= 1e-9 * scale_x + scale_v * 2 * eps
        assert abs(left[1] - right[1]) <= 1e-9 * scale_v + scale_a * 2 * eps
        assert abs(left[2] - right[2]) <= 1e-9 * scale_a + jmax * 2 * eps
    assert np.all(np.abs(cs["mv_j_mm_s3"][:n]) <= jmax)
    tol = 1 + 1e-9
    for u in np.linspace(l0, l0 + dur, 400):
        x, v, a = K._mv_eval(state, float(u))
        assert abs(v) <= max(vmax, abs(v0) + abs(a0) ** 2 / (2 * jmax)) * tol
        if direction == 0:
            assert abs(a) <= max(amax, dmax, abs(a0)) * tol
        else:  # a monotone move from rest: a_max while speeding up, d_max while braking
            assert -dmax * tol <= direction * a <= amax * tol


def _limits(rng):
    scale = 10.0 ** rng.uniform(-1.5, 1.5)
    vmax = scale * 10.0 ** rng.uniform(0.0, 1.5)
    amax = vmax * 10.0 ** rng.uniform(0.0, 1.5)
    jmax = amax * 10.0 ** rng.uniform(0.0, 1.5)
    return scale, vmax, amax, jmax


def test_rest_to_rest_closed_form():
    # 100 mm at 50 mm/s, 200 mm/s^2, 2000 mm/s^3: T = d/v + v/a + a/j = 2 + 0.25 + 0.1 s, 7 phases
    state, xe = _plan(0.0, 0.0, 0.0, 100.0, 50.0, 200.0, 200.0, 2000.0)
    assert xe == pytest.approx(100.0, abs=1e-12)
    assert state[0]["mv_n"] == 7
    assert state[0]["mv_dur_s"] == pytest.approx(2.35, rel=1e-14)
    assert K._mv_eval(state, 1.0) == pytest.approx((41.25, 50.0, 0.0), rel=1e-14)


def test_symmetric_limits_match_ruckig_from_rest_and_from_motion():
    rng = np.random.default_rng(20)
    dt_s = 1e-3
    worst = 0.0
    for k in range(N_RANDOM):
        scale, vmax, amax, jmax = _limits(rng)
        x0, xt = rng.uniform(-100.0, 100.0, 2) * scale
        v0 = a0 = 0.0
        if k % 3:  # from motion: a point of another move with the same limits, often aborted toward behind
            traj = _ruckig(x0, 0.0, 0.0, rng.uniform(-100.0, 100.0) * scale, vmax, amax, jmax)
            p, v, a = traj.at_time(rng.uniform(0.0, traj.duration))
            x0, v0, a0 = p[0], v[0], a[0]
        state, _ = _plan(x0, v0, a0, xt, vmax, amax, amax, jmax)
        # a state from Ruckig's own profile sits on its limits up to rounding: Ruckig then takes it as a
        # violated limit and brakes first, so the oracle gets v_max 1e-12 larger (no effect elsewhere)
        ref = _ruckig(x0, v0, a0, xt, vmax * (1 + 1e-12), amax, jmax).duration
        dur = float(state[0]["mv_dur_s"])
        assert abs(dur - ref) <= max(0.005 * ref, dt_s), (k, x0, v0, a0, xt, vmax, amax, jmax, dur, ref)
        worst = max(worst, abs(dur - ref) / max(ref, 1e-12))
        _profile_checks(state, x0, v0, a0, xt, vmax, amax, amax, jmax)
    assert worst < 1e-9  # measured: ~2e-14 (the same profiles, rounding apart)


def test_asymmetric_limits_match_ruckig_on_monotone_moves_from_rest():
    # Ruckig's limits are directional (max/min acceleration); a_max (|v| growing) and d_max (|v| shrinking)
    # map onto them exactly on a monotone move from rest: forward a_max up, d_max down, backward mirrored
    rng = np.random.default_rng(21)
    for k in range(N_RANDOM):
        scale, vmax, amax, jmax = _limits(rng)
        dmax = amax * 10.0 ** rng.uniform(-1.0, 1.0)
        jmax = max(jmax, dmax)
        x0, xt = rng.uniform(-100.0, 100.0, 2) * scale
        state, _ = _plan(x0, 0.0, 0.0, xt, vmax, amax, dmax, jmax)
        fwd = xt > x0
        ref = _ruckig(x0, 0.0, 0.0, xt, vmax, amax if fwd else dmax, jmax, amin=-(dmax if fwd else amax)).duration
        dur = float(state[0]["mv_dur_s"])
        assert abs(dur - ref) <= max(0.005 * ref, 1e-3), (k, x0, xt, vmax, amax, dmax, jmax, dur, ref)
        _profile_checks(state, x0, 0.0, 0.0, xt, vmax, amax, dmax, jmax, direction=1 if fwd else -1)


@pytest.mark.parametrize(
    "case",
    [
        (0.0, 40.0, 0.0, 100.0),  # target ahead, moving toward it
        (0.0, 40.0, 150.0, 5.0),  # too close to stop: brake, overshoot, come back
        (0.0, 40.0, -150.0, -50.0),  # target behind: brake, reverse
        (0.0, -10.0, -400.0, 60.0),  # moving away, accelerating away beyond a_max (from a faster command)
        (0.0, 49.0, 180.0, 300.0),  # accelerating into v_max
        (0.0, 60.0, 0.0, 300.0),  # faster than v_max (a lower v_max commanded mid-move)
        (0.0, 30.0, -190.0, 30.0),  # already braking, target beyond the stop point (the "gap" members)
        (5.0, 0.0, 0.0, 5.0),  # at the target, at rest: no phase
    ],
)
def test_cases_end_at_rest_on_the_target_continuously(case):
    x0, v0, a0, xt = case
    vmax, amax, dmax, jmax = 50.0, 200.0, 200.0, 2000.0
    state, xe = _plan(x0, v0, a0, xt, vmax, amax, dmax, jmax, l0=3.0)
    assert xe == pytest.approx(xt, abs=1e-9)
    _profile_checks(state, x0, v0, a0, xt, vmax, amax, dmax, jmax)


def test_brake_to_standstill():
    state = np.zeros(1, CTRL_STATE)
    xs = K._mv_brake(state, 1.0, 10.0, 40.0, 100.0, 200.0, 2000.0)
    cs = state[0]
    assert xs > 10.0 and cs["mv_target_mm"] == xs
    assert K._mv_eval(state, 1.0 + cs["mv_dur_s"]) == (xs, 0.0, 0.0)
    _profile_checks(state, 10.0, 40.0, 100.0, xs, 40.0, 200.0, 200.0, 2000.0)
    # the time-optimal brake from (40 mm/s, 100 mm/s^2): ramp a to -200, hold, ramp to 0
    traj = _ruckig(10.0, 40.0, 100.0, xs, 1e9, 200.0, 2000.0)
    assert cs["mv_dur_s"] == pytest.approx(traj.duration, rel=1e-9)


def test_numba_and_plain_python_agree_bit_for_bit():
    rng = np.random.default_rng(22)
    for _ in range(50):
        scale, vmax, amax, jmax = _limits(rng)
        x0, xt = rng.uniform(-100.0, 100.0, 2) * scale
        v0, a0 = rng.uniform(-1, 1) * vmax, rng.uniform(-1, 1) * amax
        s1, s2 = np.zeros(1, CTRL_STATE), np.zeros(1, CTRL_STATE).view(np.recarray)
        K._mv_plan(s1, 0.5, x0, v0, a0, xt, vmax, amax, 0.7 * amax, jmax)
        _py_plan(s2, 0.5, x0, v0, a0, xt, vmax, amax, 0.7 * amax, jmax)
        assert s1.tobytes() == s2.tobytes()
        for u in rng.uniform(0.0, 1.2 * s1[0]["mv_dur_s"] + 0.5, 20):
            assert K._mv_eval(s1, float(u)) == _py(K._mv_eval, s2, float(u))


def _py_plan(state, *args):
    """K._mv_plan with every callee as plain Python (numba's py_func), to compare the bits."""
    import drsc_rt._kernels as mod

    saved = {n: getattr(mod, n) for n in ("_mv_advance", "_mv_phase", "_mv_vel_change", "_mv_member")}
    try:
        for n, f in saved.items():
            setattr(mod, n, f.py_func)
        return mod._mv_plan.py_func(state, *args)
    finally:
        for n, f in saved.items():
            setattr(mod, n, f)


def _py(kernel, *args):
    """kernel's plain-Python body with _mv_advance plain too."""
    import drsc_rt._kernels as mod

    saved = mod._mv_advance
    mod._mv_advance = saved.py_func
    try:
        return kernel.py_func(*args)
    finally:
        mod._mv_advance = saved
