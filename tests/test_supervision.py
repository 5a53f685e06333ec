"""Supervision in the step kernel (issue 9, items 1 and 4): following error, standstill, tau and its rate,
the graded reactions (status / hold / fault), and the resume after a fault.

Each check is driven to its limit and the test asserts the tick it trips at (from the configured time and
dt, not from a run), the reaction, and what the outputs do afterwards. The numba kernel, the C reference
and the plain-Python step must agree on every one of these paths (the last test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drsc_rt import _kernels as K
from drsc_rt import scenario as S
from drsc_rt.config import CONTROLLER_FIELDS
from drsc_rt.controller import Controller
from drsc_rt.errors import ConfigError
from drsc_rt.faults import (
    FAULT_FOLLOWING_ERROR,
    FAULT_NONFINITE_MEASUREMENT,
    FAULT_OUT_OF_STROKE,
    FAULT_STANDSTILL,
    FAULT_TAU_LIMIT,
    FAULT_TAU_RATE,
)

DT = 1e-3
PATH = {"start_mm": -55.0, "start_delay_s": 0.0, "move": [{"to_mm": -5.0, "duration_s": 0.5}]}


def controller(mode="independent", **overrides) -> Controller:
    cfg = {"mode": mode, "sync_error_limit_mm": 1000.0}
    cfg.update(overrides)
    c = Controller(cfg, PATH, n_axes=2, dt_s=DT)
    c.reset([-55.0, -55.0])
    return c


def drive(ctrl, positions, n):
    """Step n times with positions(k, ctrl) -> [x1, x2]; return the statuses and commands per tick."""
    y = np.zeros(2)
    status = np.zeros(n, dtype=np.int64)
    cmds = np.zeros((n, 2))
    for k in range(n):
        status[k] = ctrl.step(np.array(positions(k, ctrl), dtype=np.float64), y)
        cmds[k] = y
    return status, cmds


def follow_and_block(k, ctrl):
    """Axis 1 on its reference of the last tick, axis 2 blocked at the start."""
    return [ctrl.axis_state[0]["x_ref_mm"], -55.0]


# ------------------------------------------------------------ following error


@pytest.mark.parametrize("time_s", [0.001, 0.05, 0.2])
def test_following_error_trips_after_its_time_and_holds(time_s):
    limit = 5.0
    ctrl = controller(following_error_limit_mm=limit, following_error_time_s=time_s, standstill_time_s=0.0)
    status, cmds = drive(ctrl, follow_and_block, 600)
    # the first tick whose |e| exceeds the limit, from the state the kernel wrote
    c2 = controller(following_error_limit_mm=limit, following_error_time_s=0.0, standstill_time_s=0.0)
    errs = []
    for k in range(600):
        c2.step(np.array(follow_and_block(k, c2)))
        errs.append(abs(c2.axis_state[1]["e_mm"]))
    first = int(np.argmax(np.array(errs) > limit))
    expected = first + round(time_s / DT) - 1
    trip = int(np.argmax(status != 0))
    assert trip == expected
    assert status[trip] == FAULT_FOLLOWING_ERROR
    assert ctrl.state[0]["fault_axis"] == 1 and ctrl.reaction == "hold"
    # hold: the reference stops where it was at the trip, commands stay finite and bounded
    l_hold = ctrl.state[0]["l_s"]
    assert np.all(np.isfinite(cmds)) and np.all(np.abs(cmds) <= 5.0)
    c3 = controller(following_error_limit_mm=limit, following_error_time_s=time_s, standstill_time_s=0.0)
    drive(c3, follow_and_block, trip + 1)
    assert c3.state[0]["l_s"] == pytest.approx(l_hold, abs=1e-12)
    assert ctrl.axis_state[0]["v_ref_mm_s"] == 0.0 and ctrl.axis_state[0]["a_ref_mm_s2"] == 0.0
    msg = ctrl.fault_message
    assert msg.startswith("axis 2:") and "following error" in msg and "held in closed loop" in msg


def test_following_error_reactions_are_graded():
    runs = {}
    for reaction in ("status", "hold", "fault"):
        ctrl = controller(following_error_limit_mm=5.0, following_error_reaction=reaction, standstill_time_s=0.0)
        runs[reaction] = (ctrl, *drive(ctrl, follow_and_block, 400))
    ctrl, status, cmds = runs["status"]
    assert np.all(status == 0) and ctrl.fault == 0 and ctrl.reaction == "status"
    assert ctrl.warning == FAULT_FOLLOWING_ERROR and "status only" in ctrl.warning_message
    assert ctrl.state[0]["l_s"] == pytest.approx(399 * DT)  # the reference never stopped
    ctrl, status, cmds = runs["fault"]
    trip = int(np.argmax(status != 0))
    assert ctrl.reaction == "fault" and np.all(cmds[trip:] == 0.0)  # valves centred from the trip on
    ctrl_h, status_h, cmds_h = runs["hold"]
    assert int(np.argmax(status_h != 0)) == trip and ctrl_h.reaction == "hold"
    assert np.any(cmds_h[trip:] != 0.0)  # closed loop keeps running in the hold


def test_a_fault_in_a_hold_escalates_to_the_safe_state():
    ctrl = controller(following_error_limit_mm=5.0, standstill_time_s=0.0)
    status, _ = drive(ctrl, follow_and_block, 300)
    assert ctrl.reaction == "hold"
    y = np.zeros(2)
    assert ctrl.step(np.array([math.nan, -55.0]), y) == FAULT_FOLLOWING_ERROR | FAULT_NONFINITE_MEASUREMENT
    assert ctrl.reaction == "fault" and np.all(y == 0.0)
    assert ctrl.state[0]["fault_axis"] == 1  # the first fault keeps its axis


# ------------------------------------------------------------ standstill


def test_standstill_of_a_frozen_sensor_is_a_fault_after_its_time():
    # both sensors frozen at the start while the path moves: commands rise, nothing moves
    ctrl = controller(following_error_time_s=0.0, standstill_time_s=0.2)
    status, cmds = drive(ctrl, lambda k, c: [-55.0, -55.0], 600)
    c2 = controller(following_error_time_s=0.0, standstill_time_s=0.0)
    _, cmds2 = drive(c2, lambda k, c: [-55.0, -55.0], 600)
    first = int(np.argmax(np.abs(cmds2[:, 0]) >= 1.0))  # first command of at least 1 V
    trip = int(np.argmax(status != 0))
    assert trip == first + 200 - 1
    assert status[trip] == FAULT_STANDSTILL and ctrl.reaction == "fault"  # the default: no hold on a dead sensor
    assert np.all(cmds[trip:] == 0.0)


def test_standstill_is_not_a_moving_axis():
    # the same commands, but the sensor moves 2 um per tick: no standstill however long
    ctrl = controller(following_error_time_s=0.0, standstill_time_s=0.05)
    status, _ = drive(ctrl, lambda k, c: [-55.0 + 0.002 * k, -55.0 + 0.002 * k], 600)
    assert np.all(status == 0)


def test_standstill_in_closed_loop_finds_the_stalled_axis_of_path2():
    # path2, independent axes: axis 2 stalls against the stiff environment at full command (the paper's case)
    res = S.simulate(_path2_independent(standstill_time_s=0.3, standstill_motion_mm=0.01))
    trip = int(np.argmax(res.fault != 0))
    assert res.fault[trip] == FAULT_STANDSTILL
    assert res.controller.state[0]["fault_axis"] == 1
    assert np.all(res.command_v[trip:] == 0.0)
    # with the defaults (2 s, 1 um) the same run passes: the stall creeps by more than 1 um in 0.76 s
    assert S.simulate(_path2_independent()).fault.max() == 0


def _path2_independent(**ctrl):
    data = S.apply_overrides(S.load("path2"), controller="independent")
    data["controller"].update(ctrl)
    return S.resolve(data)


# ------------------------------------------------------------ tau and its rate


def test_tau_limit_holds_the_reference():
    data = S.apply_overrides(S.load("path1"), controller="drsc")
    data["controller"]["tau_limit_s"] = 0.5
    res = S.simulate(S.resolve(data))
    trip = int(np.argmax(res.fault != 0))
    assert res.fault[trip] == FAULT_TAU_LIMIT
    assert res.tau_s[trip] > 0.5 >= res.tau_s[trip - 1]  # the first sample above the limit
    assert res.controller.reaction == "hold"
    np.testing.assert_array_equal(res.l_s[trip + 1 :], res.l_s[trip])  # the reference stands still
    np.testing.assert_array_equal(res.tau_s[trip:], res.tau_s[trip])  # and tau no longer grows
    assert np.all(np.isfinite(res.command_v)) and np.abs(res.command_v).max() <= 5.0
    # in the hold the axes settle on the frozen reference: the sync error ends small
    assert res.sync_error_mm[-1] < 0.1


def test_tau_rate_trips_when_the_reference_stalls():
    # path2 with k = 0.25: chi >= 0.99 for up to 0.97 s in the paper's run; 0.3 s must trip
    data = S.apply_overrides(S.load("path2"), controller="drsc")
    data["controller"].update(k=0.25, tau_rate_time_s=0.3)
    res = S.simulate(S.resolve(data))
    trip = int(np.argmax(res.fault != 0))
    assert res.fault[trip] == FAULT_TAU_RATE
    chi = np.diff(res.tau_s[: trip + 1]) / DT  # chi of samples 1..trip
    assert np.all(chi[-300:] >= 0.99 - 1e-9)  # it stayed at the stop for the last 300 samples
    assert res.controller.reaction == "hold"


def test_defaults_pass_every_paper_run():
    # the defaults must not trip on the paper's runs (margins: docs/supervision.md)
    for path in ("path1", "path2"):
        for mode in ("drsc", "independent", "master-slave"):
            for k in (0.25, 1.0, 4.0) if mode == "drsc" else (None,):
                data = S.apply_overrides(S.load(path), controller=mode)
                if k is not None:
                    data["controller"]["k"] = k
                res = S.simulate(S.resolve(data))
                assert res.fault.max() == 0, (path, mode, k, res.controller.fault_message)
                assert res.controller.warning == 0, (path, mode, k)


# ------------------------------------------------------------ configuration


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("following_error_reaction", "stop"),
        ("standstill_reaction", 1),
        ("tau_rate_limit", 1.5),
        ("following_error_limit_mm", 0.0),
        ("standstill_time_s", -1.0),
    ],
)
def test_bad_supervision_settings_are_one_line_errors(key, value):
    with pytest.raises(ConfigError) as err:
        Controller({key: value}, PATH, n_axes=2)
    assert key in str(err.value) and "\n" not in str(err.value)


def test_every_supervision_field_is_documented():
    for key in (
        "following_error_limit_mm",
        "following_error_time_s",
        "following_error_reaction",
        "standstill_command_v",
        "standstill_motion_mm",
        "standstill_time_s",
        "standstill_reaction",
        "tau_limit_s",
        "tau_limit_reaction",
        "tau_rate_limit",
        "tau_rate_time_s",
        "tau_rate_reaction",
    ):
        assert CONTROLLER_FIELDS[key].doc


# ------------------------------------------------------------ safe resume (item 4)


def _resume_run(mode, bad, fault_tick=400, reset_tick=410, n=700):
    """Closed loop on path1: one bad sample of axis 1 at fault_tick, reset_fault() after reset_tick."""
    resolved = S.resolve(S.apply_overrides(S.load("path1"), controller=mode))
    ctrl, plant = S.build(resolved)
    x = np.zeros(2)
    y = ctrl.command
    status = np.zeros(n, dtype=np.int64)
    xs = np.zeros((n, 2))
    ys = np.zeros((n, 2))
    ls = np.zeros(n)
    for k in range(n):
        plant.measure(x)
        xs[k] = x
        if k == fault_tick:
            x[0] = bad
        status[k] = ctrl.step(x, y)
        ys[k] = y
        ls[k] = ctrl.state[0]["l_s"]
        if k == reset_tick:
            ctrl.reset_fault()
        plant.advance(y, ctrl.dt_s)
    return status, xs, ys, ls, ctrl


@pytest.mark.parametrize("mode", ["drsc", "independent", "master-slave"])
def test_resume_after_an_out_of_stroke_sample_is_the_resume_after_a_nan(mode):
    # the bad sample never entered the estimators: after reset_fault() both runs are the same to the bit
    s_oos, x_oos, y_oos, l_oos, c_oos = _resume_run(mode, 120.0)
    s_nan, x_nan, y_nan, l_nan, _ = _resume_run(mode, math.nan)
    assert s_oos[400] == FAULT_OUT_OF_STROKE and s_nan[400] == FAULT_NONFINITE_MEASUREMENT
    assert np.all(s_oos[400:411] != 0) and np.all(s_oos[411:] == 0)
    np.testing.assert_array_equal(y_oos[411:], y_nan[411:])
    np.testing.assert_array_equal(x_oos[411:], x_nan[411:])
    # the first 50 cycles after the resume: healthy, bounded, the path continues from where it stopped
    after = slice(411, 461)
    assert np.all(s_oos[after] == 0)
    assert np.all(np.isfinite(y_oos[after])) and np.abs(y_oos[after]).max() <= 5.0
    assert l_oos[411] == pytest.approx(l_oos[399] + DT, abs=1e-12)  # l stood still from 400 to 410
    np.testing.assert_allclose(l_oos[400:411], l_oos[399], atol=1e-12)
    # no jump: no sample moves faster than the valve's no-load velocity at 5 V (250 mm/s) allows
    assert np.abs(np.diff(x_oos[410:461], axis=0)).max() <= 0.25 * 1.05


def test_reset_fault_with_the_cause_still_there_latches_again():
    ctrl = controller()
    y = np.zeros(2)
    assert ctrl.step(np.array([120.0, -55.0]), y) == FAULT_OUT_OF_STROKE
    ctrl.reset_fault()
    assert ctrl.step(np.array([120.0, -55.0]), y) == FAULT_OUT_OF_STROKE
    assert np.all(y == 0.0)
    ctrl.reset_fault()
    assert ctrl.step(np.array([-55.0, -55.0]), y) == 0


@pytest.mark.parametrize(
    ("overrides", "stuck", "freed", "bit"),
    [
        # axis 2 blocked at the start while the path moves on; freed: on its reference again
        (
            {"following_error_limit_mm": 5.0, "standstill_time_s": 0.0},
            follow_and_block,
            lambda k, c: [c.axis_state[0]["x_ref_mm"], c.axis_state[1]["x_ref_mm"]],
            FAULT_FOLLOWING_ERROR,
        ),
        # both sensors frozen while the commands rise; freed: the sensors move 2 um per tick
        (
            {"following_error_time_s": 0.0, "standstill_time_s": 0.2},
            lambda k, c: [-55.0, -55.0],
            lambda k, c: [-55.0 + 0.002 * (k + 1), -55.0 + 0.002 * (k + 1)],
            FAULT_STANDSTILL,
        ),
    ],
    ids=["following-error", "standstill"],
)
def test_reset_fault_with_an_outcome_cause_still_there_latches_at_once(overrides, stuck, freed, bit):
    """The checks that count over a time (following error, standstill) latch again at the first step
    after reset_fault while their cause is there (their counts were frozen while faulted, not restarted),
    and not when it is gone (issue 22 item 6: the documented 'latches again at once')."""
    for after, expect in ((stuck, bit), (freed, 0)):
        ctrl = controller(**overrides)
        status, _ = drive(ctrl, stuck, 600)
        assert status[-1] & bit, status[-1]
        ctrl.reset_fault()
        assert ctrl.fault == 0
        again, _ = drive(ctrl, after, 1)
        assert again[0] & bit == expect, (after, again[0])


def test_reset_fault_of_a_tau_limit_hold_trips_again_while_tau_is_above():
    data = S.apply_overrides(S.load("path1"), controller="drsc")
    data["controller"]["tau_limit_s"] = 0.5
    resolved = S.resolve(data)
    ctrl, plant = S.build(resolved)
    x = np.zeros(2)
    for _ in range(1500):
        plant.measure(x)
        ctrl.step(x)
        plant.advance(ctrl.command, ctrl.dt_s)
    assert ctrl.fault == FAULT_TAU_LIMIT
    ctrl.reset_fault()
    plant.measure(x)
    assert ctrl.step(x) == FAULT_TAU_LIMIT  # tau is still above: only reset() starts afresh


# ------------------------------------------------------------ the three implementations agree


def _supervision_cases():
    return {
        "ferr-hold": ({"following_error_limit_mm": 5.0, "standstill_time_s": 0.0}, "block", 500),
        "ferr-status": ({"following_error_limit_mm": 5.0, "following_error_reaction": "status"}, "block", 500),
        "standstill": ({"following_error_time_s": 0.0, "standstill_time_s": 0.1}, "frozen", 400),
        "hold-then-nan": ({"following_error_limit_mm": 5.0, "standstill_time_s": 0.0}, "block-nan", 500),
        "oos-resume": ({}, "oos-resume", 300),
    }


@pytest.mark.parametrize("case", list(_supervision_cases()))
def test_supervision_paths_agree_in_c_cfunc_and_plain_python(case, tmp_path):
    from drsc_rt.export import build

    if build.find_compiler() is None:
        pytest.skip("no C compiler: the C reference cannot be built")
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "plain_python", Path(__file__).resolve().parents[1] / "benchmarks" / "plain_python.py"
    )
    plain = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(plain)
    lib = build.load(tmp_path)
    overrides, kind, n = _supervision_cases()[case]

    def positions(k, c):
        if kind == "frozen":
            return [-55.0, -55.0]
        if kind == "block-nan" and k == n - 50:
            return [math.nan, -55.0]
        if kind == "oos-resume":  # both on the reference, one sample of axis 1 out of stroke at 150
            ref = c.axis_state[0]["x_ref_mm"]
            return [120.0 if k == 150 else ref, ref]
        return [c.axis_state[0]["x_ref_mm"], -55.0]

    results = {}
    for who in ("numba", "C", "plain"):
        ctrl = controller(**overrides)
        pc = plain.PlainController.from_arrays(*ctrl.arrays) if who == "plain" else None
        y = np.zeros(2)
        trace = []
        for k in range(n):
            if k == n - 100:  # resume: every case goes on after reset_fault()
                if who == "numba":
                    K.reset_fault(*ctrl.arrays)
                elif who == "C":
                    build.reset_fault_ctypes(lib, ctrl.arrays)
                else:
                    pc.reset_fault()
            x = np.array(positions(k, ctrl), dtype=np.float64)
            if who == "numba":
                st = K.step(*ctrl.arrays, x, y)
            elif who == "C":
                st = build.step_ctypes(lib, ctrl.arrays, x, y)
            else:
                ylist = [0.0, 0.0]
                st = pc.step(x.tolist(), ylist)
                y[:] = ylist
                for name in ctrl.state.dtype.names:
                    ctrl.state[0][name] = pc.state[name]
                for i, a in enumerate(pc.axes):
                    for name in ctrl.axis_state.dtype.names:
                        ctrl.axis_state[i][name] = a[name]
            trace.append((st, *y, ctrl.state[0]["l_s"], ctrl.state[0]["reaction"], ctrl.state[0]["warning"]))
        results[who] = (np.array(trace), ctrl.state.copy(), ctrl.axis_state.copy())
    ref = results["numba"]
    assert ref[0][:, 0].max() != 0 or ref[0][:, 5].max() != 0  # the case does trip (a fault or a warning)
    for who in ("C", "plain"):
        np.testing.assert_array_equal(results[who][0], ref[0], err_msg=who)
        np.testing.assert_array_equal(results[who][1], ref[1], err_msg=who)
        np.testing.assert_array_equal(results[who][2], ref[2], err_msg=who)
