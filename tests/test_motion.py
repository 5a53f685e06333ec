"""Commanded motion (issue 20): the kernel's jerk-limited planner against Ruckig, its limits and continuity.

Ruckig (PyPI ``ruckig``, the reference for time-optimal jerk-limited online trajectories) is a test
oracle only (the dev extra). Limits are drawn over three decades; states "from motion" are points of a
Ruckig trajectory with the same limits, so they are states a controller can be in.
"""

from __future__ import annotations

import json
import re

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
    K._mv_plan(state, l0, x0, v0, a0, xt, vmax, amax, dmax, jmax)
    return state, K._mv_eval(state, l0 + 2.0 * float(state[0]["mv_dur_s"]) + 1.0)[0]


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
    K._mv_brake(state, 1.0, 10.0, 40.0, 100.0, 200.0, 2000.0)
    cs = state[0]
    xs = float(cs["mv_target_mm"])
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


# ----------------------------------------------------------------- commands through the step (issue 20 items 2-3)

from drsc_rt import layout  # noqa: E402
from drsc_rt.controller import Controller  # noqa: E402
from drsc_rt.errors import ConfigError  # noqa: E402

MOVE = (50.0, 300.0, 300.0, 3000.0)  # velocity, acceleration, deceleration, jerk


def _ctrl(mode="independent"):
    c = Controller({"mode": mode}, {"start_mm": -55.0, "move": [{"to_mm": -50.0, "duration_s": 0.2}]}, n_axes=2)
    return c


def _run(c, ticks, refs=None):
    """Steps with the axes on the reference of the step before (a perfect plant: l = t in every mode)."""
    x = np.array([c.axis_state[i]["x_ref_mm"] for i in range(2)])
    for _ in range(ticks):
        c.step(x)
        x[:] = c.axis_state["x_ref_mm"]
        if refs is not None:
            refs.append(c.reference())
    return x


def test_a_move_then_an_aborting_reversal_keeps_the_reference_continuous():
    c = _ctrl()
    refs = []
    _run(c, 100, refs)  # the pre-planned path: -55 -> -50 at l = 0.1 .. 0.3 s
    first = c.move_absolute(0.0, *MOVE)
    assert c.motion.busy and not c.motion.active  # waits for the next step
    _run(c, 150, refs)  # mid-way through the path's move when it is taken, then moving up
    assert c.motion == c.motion_status(first) and c.motion.active
    second = c.move_absolute(-40.0, *MOVE)  # back, while moving up at speed
    _run(c, 1, refs)
    assert c.motion_status(first).command_aborted and not c.motion_status(first).busy
    assert c.motion_status(second).active
    _run(c, 2000, refs)
    st = c.motion_status(second)
    assert st.done and not st.busy and not st.active and st.target_mm == -40.0
    r = np.array(refs)
    assert r[-1, 1] == -40.0 and r[-1, 2] == 0.0 and r[-1, 3] == 0.0
    dt = c.dt_s
    dx, dv = np.abs(np.diff(r[:, 1])), np.abs(np.diff(r[:, 2]))
    assert dx.max() <= 50.0 * dt * 1.001  # no jump in position: at most v_max for one period
    assert dv.max() <= 300.0 * dt * 1.001  # nor in velocity: at most a_max for one period
    da = np.abs(np.diff(r[:, 3]))
    # acceleration: at most j_max for one period (the path's trapezoid before the first command excepted)
    assert da[101:].max() <= 3000.0 * dt * 1.001
    assert np.abs(r[101:, 2]).max() <= 50.0 * (1 + 1e-9)


def test_halt_stop_and_release():
    c = _ctrl()
    _run(c, 300)
    c.move_absolute(0.0, *MOVE)
    _run(c, 300)
    h = c.halt(600.0, 6000.0)
    _run(c, 500)
    assert c.motion_status(h).done and c.reference()[2] == 0.0
    held = c.reference()[1]
    assert -55.0 < held < 0.0
    m = c.move_absolute(-10.0, *MOVE)  # a halt leaves moves accepted
    _run(c, 100)
    assert c.motion_status(m).active
    s = c.stop(600.0, 6000.0)
    refused = c.move_absolute(-30.0, *MOVE)
    assert c.motion_status(refused).error and c.motion.error_id == layout.MV_ERROR_STOPPED
    _run(c, 600)
    assert c.motion_status(s).done
    assert c.halt(600.0, 6000.0) and c.motion.error_id == layout.MV_ERROR_STOPPED
    c.release_stop()
    ok = c.move_absolute(-30.0, *MOVE)
    _run(c, 2000)
    assert c.motion_status(ok).done and c.reference()[1] == -30.0


def test_buffered_moves_run_in_order_and_the_queue_has_four_places():
    c = _ctrl()
    _run(c, 400)
    a = c.move_absolute(-20.0, *MOVE)
    ids = [c.move_absolute(p, *MOVE, buffered=True) for p in (-30.0, -10.0, -40.0, -25.0)]
    full = c.move_absolute(-5.0, *MOVE, buffered=True)
    assert c.motion_status(full).error and c.motion.error_id == layout.MV_ERROR_QUEUE_FULL
    seen = []
    for _ in range(6000):
        _run(c, 1)
        cur = int(c.state[0]["mv_id"])
        if not seen or seen[-1] != cur:
            seen.append(cur)
    assert seen == [a, *ids]
    assert c.motion_status(ids[-1]).done and c.reference()[1] == -25.0


# one test per refusal (issue 20 item 3): the command is refused with its error_id, the motion goes on unchanged
BAD = {
    "velocity NaN": ((0.0, np.nan, 300.0, 300.0, 3000.0), layout.MV_ERROR_LIMIT),
    "acceleration inf": ((0.0, 50.0, np.inf, 300.0, 3000.0), layout.MV_ERROR_LIMIT),
    "deceleration negative": ((0.0, 50.0, 300.0, -300.0, 3000.0), layout.MV_ERROR_LIMIT),
    "jerk zero": ((0.0, 50.0, 300.0, 300.0, 0.0), layout.MV_ERROR_LIMIT),
    # outside [MV_LIMIT_MIN, MV_LIMIT_MAX]: a subnormal or huge limit raised FE_INVALID / FE_OVERFLOW in the planner
    "velocity subnormal": ((0.0, 5e-324, 300.0, 300.0, 3000.0), layout.MV_ERROR_LIMIT),
    "jerk below the least limit": ((0.0, 50.0, 300.0, 300.0, 0.99e-6), layout.MV_ERROR_LIMIT),
    "acceleration above the largest limit": ((0.0, 50.0, 1.01e12, 300.0, 3000.0), layout.MV_ERROR_LIMIT),
    "position NaN": ((np.nan, *MOVE), layout.MV_ERROR_POSITION),
    "position -inf": ((-np.inf, *MOVE), layout.MV_ERROR_POSITION),
    "outside the stroke": ((1e4, *MOVE), layout.MV_ERROR_STROKE),
    "outside the soft limits": ((-5.0, *MOVE), layout.MV_ERROR_SOFT_LIMIT),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_move_is_refused_and_the_motion_goes_on(case):
    args, err = BAD[case]
    ok, bad = _ctrl(), _ctrl()
    for c in (ok, bad):
        c.set_soft_limits(-60.0, -10.0)
        _run(c, 300)
        c.move_absolute(-20.0, *MOVE)
        _run(c, 200)
    refused = bad.move_absolute(*args)
    st = bad.motion_status(refused)
    assert st.error and st.error_id == err and not st.busy
    assert bad.motion.error and bad.motion.error_id == err
    _run(ok, 800)
    _run(bad, 800)
    assert bad.state.tobytes() != ok.state.tobytes()  # the refusal is recorded ...
    for f in ("l_s", "mv_id", "mv_l0_s", "mv_dur_s", "mv_target_mm", "mv_n", "mv_done_id"):
        assert bad.state[0][f] == ok.state[0][f]  # ... and the motion is the same to the bit
    assert bad.axis_state.tobytes() == ok.axis_state.tobytes()


@pytest.mark.parametrize("command", ["move", "halt", "stop"])
def test_commands_with_a_fault_latched_are_refused(command):
    c = _ctrl()
    _run(c, 100)
    c.step(np.array([np.nan, -55.0]))  # a NaN measurement: fault, valves safe
    assert c.fault
    before = c.state.copy()
    cid = {"move": lambda: c.move_absolute(-20.0, *MOVE), "halt": lambda: c.halt(300.0, 3000.0)}.get(
        command, lambda: c.stop(300.0, 3000.0)
    )()
    assert c.motion_status(cid).error and c.motion.error_id == layout.MV_ERROR_FAULT
    assert c.state[0]["mv_mode"] == before[0]["mv_mode"] and c.state[0]["mv_stopped"] == 0


def test_a_command_waiting_when_a_fault_latches_is_refused_at_the_step():
    c = _ctrl()
    _run(c, 100)
    cid = c.move_absolute(-20.0, *MOVE)
    c.step(np.array([np.nan, -55.0]))
    assert c.motion_status(cid).error and c.motion.error_id == layout.MV_ERROR_FAULT
    assert c.state[0]["mv_mode"] == 0  # the path still has the reference


def test_a_bad_halt_is_refused():
    c = _ctrl()
    for d, j in ((np.nan, 3000.0), (300.0, -1.0), (0.0, 3000.0), (300.0, np.inf)):
        assert c.motion_status(c.halt(d, j)).error and c.motion.error_id == layout.MV_ERROR_LIMIT
        assert c.motion_status(c.stop(d, j)).error and c.motion.error_id == layout.MV_ERROR_LIMIT
    assert c.state[0]["mv_stopped"] == 0


def test_the_python_methods_refuse_what_is_not_a_number():
    c = _ctrl()
    with pytest.raises(ConfigError, match="move_absolute: velocity_mm_s must be a number"):
        c.move_absolute(0.0, "fast", 1.0, 1.0, 1.0)
    with pytest.raises(ConfigError, match="buffered must be True or False"):
        c.move_absolute(0.0, 1.0, 1.0, 1.0, 1.0, buffered="yes")
    with pytest.raises(ConfigError, match="set_soft_limits"):
        c.set_soft_limits(0.0, -1.0)


def test_commanded_step_numba_and_plain_python_bit_for_bit():
    """The step with commands (a move, an abort, a halt, a buffered move) as numba and as plain Python."""
    import drsc_rt._kernels as mod

    c1, c2 = _ctrl("drsc"), _ctrl("drsc")
    names = [n for n in dir(mod) if hasattr(getattr(mod, n), "py_func")]
    x = np.array([-55.0, -55.1])
    y = np.zeros(2)
    script = {50: ("move", -20.0), 300: ("move", -45.0), 500: ("halt", 0), 520: ("move", -30.0), 521: ("buf", -50.0)}
    recs = [c2.state.view(np.recarray), c2.axis_state.view(np.recarray)]
    saved = {n: getattr(mod, n) for n in names}
    out1, out2 = [], []
    for k in range(2500):
        if k in script:
            kind, p = script[k]
            for c in (c1, c2):
                if kind == "halt":
                    c.halt(400.0, 4000.0)
                else:
                    c.move_absolute(p, *MOVE, buffered=kind == "buf")
        out1.append(c1.kernel(*c1.arrays, x, y))
        out1.append(y.copy())
        try:
            for n in names:
                setattr(mod, n, saved[n].py_func)
            p = [a.view(np.recarray) for a in c2.arrays[:3]]
            out2.append(mod.step(*p, recs[0], recs[1], x, y))
        finally:
            for n in names:
                setattr(mod, n, saved[n])
        out2.append(y.copy())
        x = x + 0.5 * (c1.axis_state["x_ref_mm"] - x)
    assert c1.state.tobytes() == c2.state.tobytes()
    assert all(np.array_equal(a, b) for a, b in zip(out1, out2, strict=True))
    assert c1.state[0]["mv_done_id"] == 5


def test_no_command_leaves_the_step_as_it_was():
    """Without a command the motion fields stay untouched (golden traces: tests/test_controller_kernel.py)."""
    c = _ctrl("drsc")
    _run(c, 500)
    assert c.state[0]["mv_mode"] == 0 and c.state[0]["mv_last_id"] == 0 and c.motion.id == 0


# ----------------------------------------------------------------- scenarios with a command script (item 5)


def test_the_shipped_command_scenario_runs_every_command_with_a_continuous_reference():
    from drsc_rt import scenario as S
    from drsc_rt.motion import CommandScript

    resolved = S.resolve(S.load("path1_commands"))
    kinds = [c["command"] for c in resolved["commands"]]
    assert kinds == ["move_absolute", "move_absolute", "halt", "move_absolute", "move_absolute", "move_absolute"]
    assert resolved["commands"][5]["buffered"] and resolved["commands"][3]["after_done"]
    seen = {}
    real_give = CommandScript.give

    def give(self, ctrl, tick):
        real_give(self, ctrl, tick)
        seen["script"], seen["ctrl"] = self, ctrl

    CommandScript.give = give
    try:
        result = S.simulate(resolved)
    finally:
        CommandScript.give = real_give
    ctrl, ids = seen["ctrl"], seen["script"].ids
    assert len(ids) == 6
    status = [ctrl.motion_status(i) for i in ids]
    assert status[5].done and ctrl.fault == 0  # the buffered move ran to its end (older ones: see motion_status)
    x_ref = result.x_ref_mm[:, 0]
    dt = ctrl.dt_s
    vmax = max(c.get("velocity_mm_s", 0.0) for c in resolved["commands"])
    assert np.abs(np.diff(x_ref)).max() <= vmax * dt * 1.0001  # no step in the reference anywhere
    assert x_ref[-1] == -52.0 and abs(result.x_mm[-1] - (-52.0)).max() < 0.01
    assert result.sync_error_mm.max() < 0.5


def test_simulate_prints_a_command_run(tmp_path, capsys):
    from drsc_rt import cli

    assert cli.main(["simulate", "path1_commands", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "scenario path1_commands: drsc" in out
    assert "final positions    -51.99" in out and "(target -52.000 mm)" in out
    assert "fault              none" in out
    assert (tmp_path / "o" / "references.png").exists()


def test_scenario_show_documents_the_command_keys(capsys):
    from drsc_rt import cli

    assert cli.main(["scenario", "show", "path1_commands"]) == 0
    text = capsys.readouterr().out
    assert text.count("[[commands]]") == 6
    assert 'command = "halt"  # move_absolute | halt | stop | release_stop' in text
    assert "jerk_mm_s3 = 2500.0  # mm/s^3, (0, 1e10]: jerk limit; default 10/s x the larger of acc, dec" in text
    assert "after_done = true  # true: given when the command before it is done, aborted or refused" in text


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"command": "jump", "at_s": 1.0}, "commands[1].command = 'jump' is not allowed"),
        ({"command": "halt"}, "commands[1]: give either at_s (s) or after_done = true"),
        ({"command": "halt", "at_s": 1.0}, "commands[1]: halt needs deceleration_mm_s2"),
        ({"command": "halt", "at_s": 1.0, "deceleration_mm_s2": 1.0, "position_mm": 2.0}, "position_mm is not"),
        ({"command": "move_absolute", "at_s": 1.0, "position_mm": 1.0}, "move_absolute needs velocity_mm_s"),
        ({"command": "halt", "at_s": -1.0, "deceleration_mm_s2": 1.0}, "commands[1].at_s = -1.0 s is out of range"),
        ({"command": "halt", "at_s": 1.0, "deceleration_mm_s2": 0.0}, "deceleration_mm_s2 = 0.0 mm/s^2 is out"),
        ({"command": "halt", "at_s": 1.0, "deceleration_mm_s2": 1.0, "speed": 3}, "unknown key 'speed'"),
    ],
)
def test_bad_command_scripts_are_refused_in_one_line(edit, message):
    from drsc_rt.motion import resolve_commands

    with pytest.raises(ConfigError, match=re.escape(message)):
        resolve_commands([edit])


def test_load_commands_toml_and_json_lines(tmp_path):
    from drsc_rt.motion import load_commands

    (tmp_path / "c.toml").write_text('[[commands]]\ncommand = "halt"\nat_s = 1.0\ndeceleration_mm_s2 = 100.0\n')
    (tmp_path / "c.jsonl").write_text('{"command": "halt", "at_s": 1.0, "deceleration_mm_s2": 100.0}\n\n')
    a, b = load_commands(tmp_path / "c.toml"), load_commands(tmp_path / "c.jsonl")
    assert (
        a
        == b
        == [{"command": "halt", "after_done": False, "at_s": 1.0, "deceleration_mm_s2": 100.0, "jerk_mm_s3": 1000.0}]
    )
    (tmp_path / "bad.jsonl").write_text("{nope\n")
    with pytest.raises(ConfigError, match="line 1: not JSON"):
        load_commands(tmp_path / "bad.jsonl")


# ----------------------------------------------------------------- the C face (issue 20 item 6): bit for bit


def _commanded_replay(step_fn, give_fn, ctrl, x_series, plan):
    """Replay measured positions through one face, giving the scenario's commands at their ticks."""
    ys, taus = np.zeros_like(x_series), np.zeros(len(x_series))
    y = np.zeros(x_series.shape[1])
    for k in range(len(x_series)):
        for c in plan.get(k, []):
            give_fn(c)
        step_fn(np.ascontiguousarray(x_series[k]), y)
        ys[k] = y
        taus[k] = ctrl.state[0]["tau_s"]
    return ys, taus


def test_commands_through_the_c_reference_bit_for_bit():
    """path1_commands's closed-loop positions replayed through numba and through drsc_step.c (ctypes), the
    commands given at the ticks the simulation gave them: every command, tau and the state to the bit."""
    import ctypes

    from drsc_rt import scenario as S
    from drsc_rt.export import build
    from drsc_rt.motion import CommandScript

    if build.find_compiler() is None:
        pytest.skip("no C compiler")
    lib = build.load()
    resolved = S.resolve(S.load("path1_commands"))
    resolved["scenario"]["duration_s"] = 4.5
    given: dict[int, list] = {}
    real_give = CommandScript.give

    def give(self, ctrl, tick):
        before = len(self.ids)
        real_give(self, ctrl, tick)
        given.setdefault(tick, []).extend(self.commands[before : len(self.ids)])

    CommandScript.give = give
    try:
        result = S.simulate(resolved)
    finally:
        CommandScript.give = real_give
    assert sum(len(v) for v in given.values()) == 6
    x_series = np.ascontiguousarray(result.x_mm)
    x0 = np.full(2, resolved["path"]["start_mm"])
    y0 = np.ascontiguousarray(result.plant.y_rest, dtype=np.float64)
    faces = []
    for face in ("numba", "c"):
        ctrl = Controller(resolved["controller"], resolved["path"], n_axes=2, dt_s=resolved["scenario"]["dt_s"])
        ctrl.reset(x0, y0)
        if face == "numba":
            step_fn = ctrl.step

            def give_fn(c, ctrl=ctrl):
                from drsc_rt.motion import give

                give(ctrl, c)
        else:
            st_ptr = ctypes.c_void_p(ctrl.state.ctypes.data)
            p_ptr, ap_ptr = ctypes.c_void_p(ctrl.params.ctypes.data), ctypes.c_void_p(ctrl.axis_params.ctypes.data)
            d = ctypes.c_double
            lib.drsc_move_absolute.restype = ctypes.c_int64
            lib.drsc_move_absolute.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p]
            lib.drsc_move_absolute.argtypes += [d, d, d, d, d, ctypes.c_int64]
            lib.drsc_halt.restype = ctypes.c_int64
            lib.drsc_halt.argtypes = [ctypes.c_void_p, d, d]

            def step_fn(x, y, ctrl=ctrl):
                build.step_ctypes(lib, ctrl.arrays, x, y)

            def give_fn(c, p_ptr=p_ptr, ap_ptr=ap_ptr, st_ptr=st_ptr):
                if c["command"] == "move_absolute":
                    lib.drsc_move_absolute(
                        p_ptr, ap_ptr, 2, st_ptr, c["position_mm"], c["velocity_mm_s"], c["acceleration_mm_s2"],
                        c["deceleration_mm_s2"], c["jerk_mm_s3"], int(c["buffered"]),
                    )  # fmt: skip
                else:
                    lib.drsc_halt(st_ptr, c["deceleration_mm_s2"], c["jerk_mm_s3"])

        ys, taus = _commanded_replay(step_fn, give_fn, ctrl, x_series, given)
        faces.append((ys, taus, ctrl.state.tobytes(), ctrl.axis_state.tobytes()))
    (y1, t1, s1, a1), (y2, t2, s2, a2) = faces
    assert np.array_equal(y1, result.command_v)  # the replay is the simulation's controller, to the bit
    assert np.array_equal(y1, y2) and np.array_equal(t1, t2) and s1 == s2 and a1 == a2


# ----------------------------------------------------------------- the HIL faces: drsc hil run|controller


def test_hil_run_gives_the_scenarios_commands_over_the_bus():
    pytest.importorskip("canopen")
    from drsc_rt import scenario as S
    from hil.run import prepare, run_hil

    resolved = prepare(S.resolve(S.load("path1_commands")))
    resolved["scenario"]["duration_s"] = 1.75  # the first move, the aborting one back, the halt to standstill
    hil = run_hil(resolved)
    assert hil.fault is None
    plain = S.simulate(resolved)
    for r in (hil.sim, plain):  # up past the contact, reversed mid-way, halted: continuous throughout
        x_ref = r.x_ref_mm[:, 0]
        assert x_ref.max() > -30.0 and x_ref[-1] < x_ref.max() - 5.0
        assert np.abs(np.diff(x_ref)).max() <= 60.0 * 1e-3 * 1.0001
    # the bus rounds positions to 0.1 um and commands to the setpoint's LSB; in the contact at -30 mm DRSC's
    # delay then differs by ms and the later commands are planned from slightly different references
    # (measured: 0.55 mm apart at most, the turning point 0.075 mm)
    assert np.abs(plain.x_ref_mm - hil.sim.x_ref_mm).max() < 1.0


def test_cli_hil_run_with_a_command_file(tmp_path, capsys):
    pytest.importorskip("canopen")
    from drsc_rt import cli

    script = tmp_path / "cmds.jsonl"
    script.write_text(
        '{"command": "move_absolute", "at_s": 0.05, "position_mm": -45.0, "velocity_mm_s": 40.0, '
        '"acceleration_mm_s2": 200.0}\n'
    )
    assert cli.main(["hil", "run", "path1", "--duration", "1.5", "--commands", str(script), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fault"] is None
    assert out["final_positions_mm"][0] == pytest.approx(-45.0, abs=0.05)
    assert cli.main(["hil", "run", "path1", "--duration", "1.5", "--commands", str(script)]) == 0
    text = capsys.readouterr().out  # the default output: the text summary, the target the command's
    assert "final positions    -45.0" in text and "(target -45.000 mm)" in text and "fault              none" in text
    assert cli.main(["hil", "run", "path1", "--duration", "1.0", "--commands", str(tmp_path / "none.jsonl")]) == 2
    err = capsys.readouterr().err
    assert "--commands" in err and len(err.strip().splitlines()) == 1


def test_commands_through_the_st_export_bit_for_bit(tmp_path):
    """path1_commands (the buffered move two ticks after the move it follows: one FB instance gives one
    command per tick, and Execute must fall in between) exported to ST with its commanded golden, run by
    MATIEC's iec2c through the controller FB's DRSC_MoveAbsolute and DRSC_Halt: bit for bit."""
    import subprocess

    from drsc_rt import scenario as S
    from drsc_rt.export import st

    tools = st.HARNESS_DIR / "st_tools.sh"
    r = subprocess.run(["bash", str(tools), "iec2c"], capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        pytest.skip(f"iec2c cannot be built here: {r.stderr.strip().splitlines()[-1:] or r.returncode}")
    data = S.load("path1_commands")
    data["commands"][5]["at_s"] = 3.502
    data["scenario"]["duration_s"] = 4.5
    out = tmp_path / "cmds"
    summary = st.export_st(S.resolve(data), out, "cmds")
    rows = [r.split(",") for r in (out / "test" / "golden_commands.csv").read_text().splitlines()[1:]]
    cols = st.COMMAND_COLUMNS.split(",")
    halt = [r for r in rows if r[cols.index("halt_execute")] == "1"]
    assert [r[0] for r in halt] == ["1300"]  # the halt, through DRSC_Halt, Execute high one tick
    # each command's Execute high at its tick and low at the next: two rows a command
    assert len(rows) == 2 * 6 and sum(r[cols.index("move_execute")] == "1" for r in rows) == 5
    r = subprocess.run(["bash", str(tools), "golden", str(out)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "bit for bit" in r.stdout and f"{summary['golden_ticks']} ticks x 2 axes" in r.stdout
