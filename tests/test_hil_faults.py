"""Faults and bad input on the bus, each one a test: detection, its time in cycles, ride-through, latch, safe stop.

Policy under test (hil.controller, hil.drive): a missing, late, duplicated or
malformed TPDO is ignored and the last position is held for up to 3
consecutive cycles; the 4th consecutive miss, a lost heartbeat, a status
word not in ACTIVE, an EMCY or a controller fault latch a fault: HOLD to
every drive (RPDO + SYNC), NMT pre-operational, and the result names node,
cycle and reason. The drives watch the master (consumer heartbeat 0x1016,
RPDO1 event timer 0x1400:05) and go to FAULT_HOLD with an EMCY on expiry.
In a one-process lockstep run every node runs on the simulated bus time,
so each detection time below is an exact number of cycles.
"""

from __future__ import annotations

import json

import can
import numpy as np
import pytest

from drsc_rt import cli
from hil import cli as hil_cli
from hil import codec as C
from hil.bus import ControllerFaults, TxFaults
from hil.drive import DriveFaults
from hil.run import hil_summary, prepare, run_hil, simulate_reference
from hil.supervisor import STOP_ATTEMPTS, SupervisionSettings
from hil.testing import Forger, no_bus_leak  # noqa: F401  (autouse)

FAST = {"settings": SupervisionSettings(tpdo_timeout_s=0.02)}  # a missing TPDO costs 20 ms of wall time, not 1 s


def fast(**supervision) -> dict:
    """FAST with more supervision settings."""
    return {"settings": SupervisionSettings(**{"tpdo_timeout_s": 0.02, **supervision})}


@pytest.fixture(scope="module")
def short(scenarios):
    return prepare(scenarios.resolved("path1", duration_s=0.4))


@pytest.fixture(scope="module")
def reference(short):
    return simulate_reference(short)


def _tpdo_faults(node: int, **kw) -> TxFaults:
    return TxFaults(cob_ids=frozenset({C.COB_TPDO1 + node}), **kw)


def _held_after_stop(res) -> None:
    """The safe stop's hold reached every drive: HOLD (or FAULT_HOLD), spool demand = hold setpoint 0."""
    for d in res.drive_nodes:
        assert d.state in (C.HOLD, C.FAULT_HOLD), C.DEVICE_STATE_NAMES.get(d.state)
        assert d.valve_counts() == d.hold_setpoint == 0
        assert d.nmt_state == C.STATE_PRE_OPERATIONAL


def test_frame_loss_is_detected_and_ridden_through(short, reference):
    res = run_hil(short, drive_tx_faults={0: _tpdo_faults(1, loss_rate=0.05, seed=3)}, **FAST)
    c = res.log.counters
    assert res.fault is None and len(res.sim.x_mm) == 400
    assert c["tpdo_missing"] > 5 and c["tpdo_missing"] == res.log.held[:, 0].sum() and not res.log.held[:, 1].any()
    assert hil_summary(res)["frames_lost"] == c["tpdo_missing"]
    # held positions: the run departs from the reference, but stays close (0.1 um steps of a slow axis)
    dev = np.abs(res.sim.x_mm - reference.x_mm).max()
    assert 0 < dev < 0.5


def test_duplicated_frames_change_nothing(short, reference):
    res = run_hil(short, drive_tx_faults={1: _tpdo_faults(2, duplicate_rate=0.2, seed=4)}, **FAST)
    c = res.log.counters
    # the copy follows the original: a duplicate if it comes before the deadline, else (the master had every
    # TPDO and moved on) a late frame taken in before the next SYNC; ignored either way
    assert res.fault is None and c["tpdo_duplicate"] + c["tpdo_stale"] > 30 and c["tpdo_missing"] == 0
    np.testing.assert_allclose(res.sim.x_mm, reference.x_mm, rtol=0, atol=1e-9)


def test_a_late_answer_is_a_miss_then_stale_not_a_conflict(short):
    # drive 2 answers SYNC 200 only at SYNC 201, just before its answer to 201 (a host stall across a SYNC, as
    # seen in realtime runs with the drives in another process): cycle 200 holds the position; in cycle 201
    # the first TPDO is the owed late one, the second the current one, which is taken; no fault
    res = run_hil(short, drive_faults={1: DriveFaults(late_at=200)}, **FAST)
    assert res.fault is None
    c = res.log.counters
    assert res.log.held[200, 1] and res.log.held[:, 1].sum() == 1 and c["tpdo_missing"] == 1
    assert c["tpdo_stale"] == 1


def test_a_drive_behind_from_the_start_is_not_a_drive_state_fault(short):
    # drive 1 answers every SYNC 2 cycles late from the start (a slow start on a loaded host): cycles 0 and 1
    # miss, cycle 2 takes the answer to SYNC 0, status HOLD (before the first RPDO acted), which is what a drive
    # reports before it has been seen ACTIVE; then ACTIVE; no fault, the positions 2 cycles old
    res = run_hil(short, drive_faults={0: DriveFaults(lag_cycles=2)}, **FAST)
    assert res.fault is None, res.fault
    assert res.log.held[:2, 0].all() and res.log.held[:, 0].sum() == 2
    assert res.log.status_word[2, 0] & C.SW_STATE_MASK == C.HOLD
    assert res.log.status_word[3, 0] & C.SW_STATE_MASK == C.ACTIVE


def test_a_drive_that_stays_in_hold_is_a_fault_after_the_start_window(short):
    from hil.supervisor import START_HOLD_CYCLES

    # the master's RPDOs to drive 1 never arrive: it stays in HOLD; accepted for START_HOLD_CYCLES cycles only
    lost = TxFaults(loss_rate=1.0, cob_ids=frozenset({C.COB_RPDO1 + 1}))
    res = run_hil(short, controller_tx_faults=lost, **FAST)
    f = res.fault
    assert f is not None and f.kind == "drive-state" and f.node == 1 and f.cycle == START_HOLD_CYCLES, f


def test_a_second_answer_without_a_miss_is_still_a_conflict(short):
    # two different answers in one cycle with no SYNC owed (no miss before it): a second producer, a fault
    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.run import make_drives, run_controller

    spec = parse_bus_spec("virtual")
    buses = [open_bus(spec) for _ in range(4)]
    try:
        drives = make_drives(buses[1], short, [1, 2], [0]) + make_drives(buses[2], short, [1, 2], [1])
        for d in drives:
            d.start()
        res = run_controller(buses[0], short, local_drives=[*drives, Forger(buses[3], 2, 150, "tpdo")], **FAST)
    finally:
        for b in buses:
            close_bus(b)
    assert res.fault is not None and res.fault.kind == "tpdo-conflict"


def test_a_reordered_frame_is_ridden_through(short):
    # a frame held back until after the drive's next frame (reordered, which one producer's frames on CAN
    # are not): a miss in its own cycle, then two answers in the next with one SYNC owed: the last one is
    # taken (one cycle old here), no fault
    res = run_hil(short, drive_tx_faults={0: _tpdo_faults(1, delay_rate=0.05, delay_frames=1, seed=5)}, **FAST)
    assert res.fault is None
    c = res.log.counters
    assert res.log.held[:, 0].any() and c["tpdo_missing"] >= 1 and c["tpdo_stale"] >= 1


@pytest.mark.parametrize("muted, faulted", [(3, False), (4, True)])
def test_consecutive_misses_ride_through_up_to_three(short, muted, faulted):
    res = run_hil(short, drive_faults={1: DriveFaults(mute_at=100, mute_cycles=muted)}, **FAST)
    assert (res.fault is not None) == faulted
    if faulted:
        # detection: the 4th consecutive missing TPDO, 4 cycles after the last good one (cycle 99)
        assert res.fault.kind == "tpdo-timeout" and res.fault.node == 2 and res.fault.cycle == 103
        _held_after_stop(res)
    else:
        assert res.log.held[100:103, 1].all() and res.log.held[:, 1].sum() == 3


def test_a_drive_that_stops(short, tmp_path):
    log = tmp_path / "cap.log"
    res = run_hil(
        short,
        drive_faults={1: DriveFaults(stop_at=120)},
        capture_path=str(log),
        **fast(heartbeat_ms=20, heartbeat_timeout_s=0.05),
    )
    f = res.fault
    assert f is not None and f.node == 2 and f.axis == 2
    # the 4th miss (cycle 123), or before it the heartbeat's 50 ms of wall time while the master waits for the TPDO
    assert f.kind in ("tpdo-timeout", "heartbeat-lost") and 120 <= f.cycle <= 123, f
    assert len(res.sim.x_mm) == f.cycle  # the faulted cycle did not step
    frames = list(can.LogReader(str(log)))
    syncs = [i for i, m in enumerate(frames) if m.arbitration_id == C.COB_SYNC]
    # every frame up to the fault, then the safe stop: HOLD + SYNC to both, then to the dead drive twice more
    assert len(syncs) == f.cycle + 1 + STOP_ATTEMPTS
    stop = frames[syncs[f.cycle + 1] - 2 :]
    holds = [(m.arbitration_id, C.decode_rpdo1(m.data)) for m in stop if m.arbitration_id in (0x201, 0x202)]
    assert holds == [(0x201, (C.CW_HOLD, 0)), (0x202, (C.CW_HOLD, 0))] + [(0x202, (C.CW_HOLD, 0))] * 2
    sdo = [m for m in stop if m.arbitration_id == C.COB_SDO_RX + 2]  # its status word asked after each attempt
    assert len(sdo) == STOP_ATTEMPTS and all(bytes(m.data[:4]) == b"\x40\x41\x60\x00" for m in sdo)
    nmt = [bytes(m.data) for m in stop if m.arbitration_id == C.COB_NMT]
    assert nmt == [bytes([C.NMT_PRE_OPERATIONAL, 1]), bytes([C.NMT_PRE_OPERATIONAL, 2])]  # per node
    alive = res.drive_nodes[0]
    assert alive.state == C.HOLD and alive.valve_counts() == 0 and alive.nmt_state == C.STATE_PRE_OPERATIONAL
    # the live drive confirmed by its TPDO at the first attempt; the dead one named, the first fault kept
    assert res.stop.unconfirmed == [2] and res.stop.attempts == STOP_ATTEMPTS
    assert res.stop.confirmed[1]["state"] == "HOLD" and res.stop.confirmed[1]["via"] == "TPDO"
    s = hil_summary(res)
    assert s["drives_after_stop"] == {"1": "HOLD"} and s["stop"]["unconfirmed"] == [2]
    assert s["hil_fault"]["kind"] == f.kind


def test_a_stop_never_confirmed_is_a_fault_naming_the_drive(short, capsys):
    # every HOLD to drive 1 lost: no attempt confirms it; the run does not end as a success
    res = run_hil(short, controller_faults=ControllerFaults(lose_holds=STOP_ATTEMPTS), **FAST)
    f = res.fault
    assert f is not None and f.kind == "stop-unconfirmed" and f.node == 1 and f.cycle == 399, f  # the last cycle run
    assert res.stop.unconfirmed == [1] and set(res.stop.confirmed) == {2} and res.stop.attempts == STOP_ATTEMPTS
    s = hil_summary(res)
    assert s["drives_after_stop"] == {"2": "HOLD"} and s["fault"].startswith("node 1 (axis 1): the safe stop")
    assert s["stop"]["last_unsafe"]["1"]["state"] == "ACTIVE"  # what is known of it: its last answer
    assert hil_cli._exit_status(res, s) == 1
    assert capsys.readouterr().err.startswith("drsc: fault latched: node 1 (axis 1): the safe stop was not confirmed")
    # drive 1 left ACTIVE until the final NMT pre-operational, where our drive holds by itself (CiA 408 TR5)
    d1 = res.drive_nodes[0]
    assert d1.state == C.HOLD and d1.valve_counts() == 0 and d1.nmt_state == C.STATE_PRE_OPERATIONAL


def test_an_unconfirmed_stop_outranks_a_signal_in_the_exit_status(short, capsys):
    import dataclasses

    from hil.supervisor import HilFault, StopRecord

    res = run_hil(short, **FAST)
    fault = HilFault(kind="sigint", node=None, axis=None, cycle=5, t_s=0.005, reason="stopped by SIGINT")
    res = dataclasses.replace(res, fault=fault, stop=StopRecord(unconfirmed=[2]))
    assert hil_cli._exit_status(res, hil_summary(res)) == 1
    assert "the safe stop not confirmed by node(s) 2" in capsys.readouterr().err


class _Babbling:
    """A bus that always has a frame to give (a foreign heartbeat) and takes every frame sent: a busy bus."""

    LIMIT = 200_000

    def __init__(self):
        self.sent, self.recvs = [], 0

    def send(self, msg, timeout=None):
        self.sent.append((msg.arbitration_id, bytes(msg.data)))

    def recv(self, timeout=None):
        self.recvs += 1
        if self.recvs > self.LIMIT:
            raise AssertionError("the stop did not end by its own bound")
        return can.Message(arbitration_id=C.COB_HEARTBEAT + 5, data=b"\x05", is_extended_id=False)


def test_a_busy_bus_cannot_hold_up_the_stop(short):
    # drives in another process that never answer, on a bus that is never quiet: each wait of the stop ends
    # at its window (the node's clock is simulated, 0.1 ms per look at it: no wall time in the test)
    import itertools

    from drsc_rt import scenario as S
    from hil.controller import ControllerNode
    from hil.run import full_scale_v

    ticks = itertools.count()
    bus = _Babbling()
    node = ControllerNode(bus, S.build(short)[0], [1, 2], full_scale_v(short), clock=lambda: next(ticks) * 1e-4)
    node._safe_stop()
    stop = node.stop
    assert stop.unconfirmed == [1, 2] and stop.attempts == STOP_ATTEMPTS and bus.recvs < _Babbling.LIMIT
    assert not any("own bound" in e for e in stop.errors) and len(stop.errors) == 2  # one SDO timeout per drive
    assert node.fault.kind == "stop-unconfirmed" and node.fault.node is None  # two drives: the bus named
    nmt = [data for cob, data in bus.sent if cob == C.COB_NMT]
    assert nmt == [bytes([C.NMT_PRE_OPERATIONAL, 1]), bytes([C.NMT_PRE_OPERATIONAL, 2])]
    assert sum(cob == C.COB_SYNC for cob, _ in bus.sent) == STOP_ATTEMPTS


def test_emcy_from_a_drive(short):
    res = run_hil(short, drive_faults={0: DriveFaults(emcy_at=50)}, **FAST)
    assert res.fault.kind == "emcy" and res.fault.node == 1 and res.fault.cycle == 50
    assert "0x1000" in res.fault.reason
    assert res.drive_nodes[0].state == C.FAULT_HOLD
    _held_after_stop(res)


def test_malformed_tpdo_is_ignored(short):
    res = run_hil(short, drive_faults={0: DriveFaults(bad_tpdo_at=30)}, **FAST)
    assert res.fault is None
    assert res.log.counters["tpdo_bad"] == 1 and res.log.held[30, 0] and res.log.held.sum() == 1


def test_a_position_jump_is_not_physics(short):
    # 500 mm in one cycle: far beyond twice the axis's no-load velocity (250 mm/s -> 0.5 mm per 1 ms cycle)
    res = run_hil(short, drive_faults={0: DriveFaults(offset_at=40, offset_mm=500.0)}, **FAST)
    f = res.fault
    assert f.kind == "position-jump" and f.node == 1 and f.cycle == 40 and "+500.0000 mm in 1 cycle" in f.reason
    assert len(res.sim.x_mm) == 40  # the jumped sample never reached the step
    _held_after_stop(res)


def test_jump_margin_0_turns_the_jump_check_off(short):
    # 2 mm at once: a jump at the default margin (0.5 mm a cycle), plausible with the check off (--jump-margin 0,
    # for a realtime drive on a loaded host that integrates a stalled period at once)
    jump = {0: DriveFaults(offset_at=40, offset_mm=2.0)}
    assert run_hil(short, drive_faults=jump, **FAST).fault.kind == "position-jump"
    off = SupervisionSettings(tpdo_timeout_s=0.02, jump_margin=0.0)
    res = run_hil(short, drive_faults=jump, settings=off)
    assert res.fault is None and len(res.sim.x_mm) == 400


def test_a_step_within_one_cycle_of_motion_is_not_refused(short):
    # 0.4 mm at once is within the 0.5 mm one cycle allows: the jump check must not refuse plausible motion
    res = run_hil(short, drive_faults={0: DriveFaults(offset_at=40, offset_mm=0.4)}, **FAST)
    assert res.fault is None and len(res.sim.x_mm) == 400


def test_a_command_the_drive_cannot_accept(short):
    # RPDO1 one byte short of its mapping: EMCY 0x8210 (CiA 301), FAULT_HOLD, seen by the master one cycle on
    res = run_hil(short, controller_faults=ControllerFaults(bad_rpdo_at=20), **FAST)
    f = res.fault
    assert f.kind == "emcy" and f.node == 1 and "0x8210" in f.reason and f.cycle == 21
    assert res.drive_nodes[0].state == C.FAULT_HOLD


@pytest.mark.parametrize(
    "what, first, kind",
    [
        ("tpdo", False, "tpdo-conflict"),  # the forger answers after the drive
        # ... and before it: its position is taken first, 3 mm off, which the plausibility check refuses at once
        # (a forged position within one cycle's motion would be refused by the drive's own, second, frame)
        ("tpdo", True, "position-jump"),
        ("sync", False, "sync-producer"),
        ("extended", False, "frame-format"),
    ],
)
def test_a_third_node_is_not_believed(short, what, first, kind):
    """A forged TPDO, a second SYNC producer, a 29-bit frame on a CANopen id: a fault within one cycle."""
    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.run import make_drives, run_controller

    spec = parse_bus_spec("virtual")
    buses = [open_bus(spec) for _ in range(4)]
    try:
        drives = make_drives(buses[1], short, [1, 2], [0]) + make_drives(buses[2], short, [1, 2], [1])
        for d in drives:
            d.start()
        forger = Forger(buses[3], 2, start=150, what=what)
        local = [forger, *drives] if first else [*drives, forger]  # polled in this order: their frames too
        res = run_controller(buses[0], short, local_drives=local, **FAST)
    finally:
        for b in buses:
            close_bus(b)
    f = res.fault
    # SYNC 150 is cycle 149; the forged frame (or the drive's second one) is taken in at the latest with the
    # frames before SYNC 151, at the top of cycle 150, before any step on it
    assert f is not None and f.kind == kind and f.cycle in (149, 150), f
    assert all(d.state == C.HOLD and d.valve_counts() == 0 for d in drives)


class _StopsOnItsOwn:
    """Polls ``drive``; at its SYNC ``at`` the drive takes NMT stop that never was on the bus (a frame lost to
    the master, or the drive's own doing): only its heartbeat says it left OPERATIONAL."""

    def __init__(self, drive, at: int):
        self.drive, self.at, self.done = drive, at, False

    def poll(self, timeout=0.0):
        self.drive.poll(timeout)
        if not self.done and self.drive.cycles >= self.at:
            self.done = True
            nmt = bytes([C.NMT_STOP, self.drive.node_id])
            self.drive.handle(can.Message(arbitration_id=C.COB_NMT, data=nmt, is_extended_id=False))


def test_a_drive_whose_heartbeat_left_operational_gets_nmt_start_before_its_hold(short):
    """issue 22 item 4: drive 2 in NMT STOPPED (no PDO, no SDO there) by a command the master never saw: its
    heartbeat latches nmt-state, and the safe stop starts it again first so the HOLD reaches it and its TPDO
    confirms (before: no SDO answer in STOPPED, drive 2 unconfirmed after 3 attempts)."""
    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.run import make_drives, run_controller

    spec = parse_bus_spec("virtual")
    buses = [open_bus(spec) for _ in range(3)]
    try:
        drives = make_drives(buses[1], short, [1, 2], [0]) + make_drives(buses[2], short, [1, 2], [1])
        for d in drives:
            d.start()
        res = run_controller(buses[0], short, local_drives=[drives[0], _StopsOnItsOwn(drives[1], 150)], **FAST)
    finally:
        for b in buses:
            close_bus(b)
    f = res.fault
    assert f is not None and f.kind == "nmt-state" and f.node == 2 and 149 <= f.cycle <= 151, f
    assert set(res.stop.confirmed) == {1, 2} and not res.stop.unconfirmed, res.stop
    assert res.stop.confirmed[2]["via"] == "TPDO" and res.stop.attempts == 1
    for d in drives:
        assert d.state == C.HOLD and d.valve_counts() == d.hold_setpoint == 0
        assert d.nmt_state == C.STATE_PRE_OPERATIONAL


class _ChangesItself:
    """Polls ``drive``; at its SYNC ``at`` ``change(drive)`` runs: a drive that lets another node change an object
    in OPERATIONAL (ours refuses the SDO write there)."""

    def __init__(self, drive, at: int, change):
        self.drive, self.at, self.change, self.done = drive, at, change, False

    def poll(self, timeout=0.0):
        self.drive.poll(timeout)
        if not self.done and self.drive.cycles >= self.at:
            self.done = True
            self.change(self.drive)


@pytest.mark.parametrize(
    "what, change, reason, reaction",
    [
        (
            "watchdog",
            lambda d: setattr(d.rpdos[0], "event_timer_ms", 0),
            "0x1400:05 (RPDO1 event timer) reads 0x0000, configured 0x0064",
            C.HOLD,
        ),
        (
            "hold",
            lambda d: setattr(d, "hold_setpoint", 16384),
            "0x6314:01 (hold setpoint) reads 16384, configured 0",
            C.DISABLED,
        ),
    ],
)
def test_the_background_read_back_finds_a_change_in_the_run(short, what, change, reason, reaction):
    """issue 22 item 4: during the run one configured object is read back every readback_period_s (SDO, never
    waited for in the cycle): drive 2's RPDO watchdog switched off, or its hold setpoint set to +100 %, at
    cycle 200 latches config-changed within one sweep (every configured object of both drives, 2
    cycles each: under 100 cycles; measured 37 and 49); the stop holds drive 1
    and, when the hold setpoint is the changed object, disables drive 2 (spool 0) instead of holding it there."""
    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.run import make_drives, run_controller

    spec = parse_bus_spec("virtual")
    buses = [open_bus(spec) for _ in range(3)]
    settings = SupervisionSettings(tpdo_timeout_s=0.02, readback_period_s=0.002)
    try:
        drives = make_drives(buses[1], short, [1, 2], [0]) + make_drives(buses[2], short, [1, 2], [1])
        for d in drives:
            d.start()
        local = [drives[0], _ChangesItself(drives[1], 200, change)]
        res = run_controller(buses[0], short, local_drives=local, settings=settings)
    finally:
        for b in buses:
            close_bus(b)
    f = res.fault
    assert f is not None and f.kind == "config-changed" and f.node == 2 and 200 <= f.cycle <= 310, f
    assert reason in f.reason, f
    assert set(res.stop.confirmed) == {1, 2}, res.stop
    assert drives[0].state == C.HOLD and drives[1].state == reaction
    for d in drives:
        assert d.valve_counts() == 0 and d.nmt_state == C.STATE_PRE_OPERATIONAL


def test_a_second_rpdo_in_one_period_the_one_received_last_acts(short, reference):
    """A forged RPDO for drive 2 before the master's, in one SYNC period: the master's, received last, acts.

    CiA 301 (synchronous RPDO): the data received last before the SYNC is what acts at that SYNC. A master
    whose PDO task runs faster than its SYNC sends several; the drive does not fault on it (it did, EMCY 0x8150,
    before issue 21). The forged full opening never acts: the run equals the simulation sample for sample.
    """
    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.run import make_drives, run_controller

    spec = parse_bus_spec("virtual")
    buses = [open_bus(spec) for _ in range(4)]
    try:
        drives = make_drives(buses[1], short, [1, 2], [0]) + make_drives(buses[2], short, [1, 2], [1])
        for d in drives:
            d.start()
        forger = Forger(buses[3], 2, start=150, what="rpdo")
        res = run_controller(buses[0], short, local_drives=[*drives, forger], **FAST)
    finally:
        for b in buses:
            close_bus(b)
    assert forger.syncs >= 150  # the forged frame went out
    assert res.fault is None, res.fault
    assert drives[1].rpdo_rx == drives[0].rpdo_rx + 1  # drive 2 received it, next to the master's
    assert not any(d.emcy_tx for d in drives)
    np.testing.assert_array_equal(res.sim.x_mm, reference.x_mm)
    assert all(d.state == C.HOLD for d in drives)


def test_the_same_rpdo_twice_changes_nothing(short, reference):
    # every RPDO of the master sent twice (a bridge repeating frames): the drive counts and ignores the copy
    rpdo_ids = frozenset({C.COB_RPDO1 + 1, C.COB_RPDO1 + 2})
    res = run_hil(short, controller_tx_faults=TxFaults(duplicate_rate=1.0, cob_ids=rpdo_ids), **FAST)
    assert res.fault is None
    assert all(d.rpdo_dup >= 390 for d in res.drive_nodes)
    np.testing.assert_array_equal(res.sim.x_mm, reference.x_mm)


def test_a_stuck_sensor_is_found_by_the_controllers_standstill_check(scenarios):
    # drive 2's position freezes at cycle 150 while its axis goes on moving; DRSC waits for it (the reference
    # stops, so the sync error stays small) and the integral opens its valve: the kernel's standstill check
    # (here 0.2 s of >= 1 V within 1 um) trips, the master stops every drive
    resolved = scenarios.resolved("path1", duration_s=1.5)
    resolved["controller"]["standstill_time_s"] = 0.2
    res = run_hil(prepare(resolved), drive_faults={1: DriveFaults(freeze_at=150)}, **FAST)
    f = res.fault
    assert f is not None and f.kind == "controller-fault" and f.axis == 2 and "standstill" in f.reason, f
    y2 = res.sim.command_v[:, 1]
    last_below = max(k for k in range(f.cycle) if abs(y2[k]) < 1.0)
    assert f.cycle == last_below + 200  # 200 samples in a row at >= 1 V (the trip is the 200th)
    _held_after_stop(res)


def test_a_late_sync_is_an_overrun(short):
    # any lateness at all: the first cycle faults
    res = run_hil(short, mode="realtime", settings=SupervisionSettings(max_lateness_s=0.0))
    assert res.fault.kind == "overrun" and res.fault.cycle == 0 and "after its deadline" in res.fault.reason


def test_configure_refuses_axes_away_from_the_start(short):
    """0x6601 read at configure: an axis 35 mm from the path's start is refused before NMT start (exit 2)."""
    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.errors import NodeError
    from hil.run import run_controller
    from plant.model import axis_params

    spec = parse_bus_spec("virtual")
    cbus, dbuses = open_bus(spec), [open_bus(spec), open_bus(spec)]
    try:
        from hil.drive import DriveNode

        sc = short["scenario"]
        drives = [
            DriveNode(
                dbuses[a],
                a + 1,
                axis_params(f"plant.axis{a + 1}", short["plant"][f"axis{a + 1}"]),
                short["path"]["start_mm"] + (35.0 if a == 1 else 0.0),
                dt_s=sc["dt_s"],
                substeps=sc["substeps"],
                full_scale_v=short["plant"][f"axis{a + 1}"]["command_max_v"],
            )
            for a in range(2)
        ]
        with pytest.raises(NodeError, match=r"node 2: the axis is at -20\.000 mm, \+35\.000 mm from the path's start"):
            run_controller(cbus, short, local_drives=drives, **FAST)
        assert all(d.nmt_state == C.STATE_PRE_OPERATIONAL for d in drives)  # never started
    finally:
        close_bus(cbus)
        for b in dbuses:
            close_bus(b)


def _drives_at(short, buses, positions):
    from hil.drive import DriveNode
    from plant.model import axis_params

    sc = short["scenario"]
    return [
        DriveNode(
            buses[a],
            a + 1,
            axis_params(f"plant.axis{a + 1}", short["plant"][f"axis{a + 1}"]),
            positions[a],
            dt_s=sc["dt_s"],
            substeps=sc["substeps"],
            full_scale_v=short["plant"][f"axis{a + 1}"]["command_max_v"],
        )
        for a in range(2)
    ]


def test_start_from_measured_starts_the_path_where_the_axes_are(short):
    """--start-from-measured: axes 15 mm from the path's start, 0.6 mm apart: the path starts at their mean."""
    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.run import run_controller

    spec = parse_bus_spec("virtual")
    cbus, dbuses = open_bus(spec), [open_bus(spec), open_bus(spec)]
    try:
        start = short["path"]["start_mm"] + 15.0
        drives = _drives_at(short, dbuses, [start - 0.3, start + 0.3])
        res = run_controller(cbus, short, local_drives=drives, **fast(start_from_measured=True))
    finally:
        close_bus(cbus)
        for b in dbuses:
            close_bus(b)
    assert res.fault is None, res.fault
    x0 = res.sim.x_mm[0]
    assert res.sim.x_ref_mm[0] == pytest.approx([x0.mean(), x0.mean()], abs=1e-3)  # the path's start: the mean
    # bumpless: the first commands are the holding ones, not a jump towards the scenario's start 15 mm away
    assert np.abs(res.sim.command_v[:20]).max() < 0.5
    # the moves are the scenario's, from the new start: x_ref(l) of that path at the last sample
    from drsc_rt._kernels import path_eval
    from drsc_rt.planner import build_segments

    p = short["path"]
    seg = build_segments(x0.mean(), p["start_delay_s"], p["move"])
    _, xr, _, _ = path_eval(seg, len(seg), 0, res.sim.l_s[-1])
    assert res.sim.x_ref_mm[-1] == pytest.approx([xr, xr], abs=1e-9)
    assert xr > x0.mean() + 1.0  # it has moved towards the scenario's target


def test_start_from_measured_refuses_axes_that_are_apart(short):
    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.errors import NodeError
    from hil.run import run_controller

    spec = parse_bus_spec("virtual")
    cbus, dbuses = open_bus(spec), [open_bus(spec), open_bus(spec)]
    try:
        drives = _drives_at(short, dbuses, [-40.0, -37.0])  # 3 mm apart, tolerance 1 mm
        with pytest.raises(NodeError, match=r"the axes are 3\.000 mm apart .* more than --start-tolerance-mm 1"):
            run_controller(cbus, short, local_drives=drives, **fast(start_from_measured=True))
        assert all(d.nmt_state == C.STATE_PRE_OPERATIONAL for d in drives)
    finally:
        close_bus(cbus)
        for b in dbuses:
            close_bus(b)


def test_drive_detects_the_master_heartbeat_lost(short):
    """Consumer heartbeat 0x1016 = 30 ms on a 10 ms master heartbeat: EMCY 0x8130, FAULT_HOLD, 31 cycles on."""
    res = run_hil(
        short,
        controller_faults=ControllerFaults(mute_heartbeat_at=100),
        **fast(heartbeat_ms=10, consumer_heartbeat_ms=30),
    )
    f = res.fault
    # the master's last heartbeat went out in cycle 90 (every 10 ms: 90, then 100 was muted); the drives find
    # it older than 30 ms at the SYNC of cycle 121 = 90 + 30 / dt + 1
    assert f.kind == "emcy" and "0x8130" in f.reason and f.cycle == 121, f
    for d in res.drive_nodes:
        assert d.state == C.FAULT_HOLD and C.EMCY_HEARTBEAT in d.emcy_tx and d.valve_counts() == 0
        assert d.error_register & C.ERROR_REGISTER_COMMUNICATION
        assert d.nmt_state == C.STATE_PRE_OPERATIONAL  # 0x1029:01 = 0


def test_drive_detects_rpdos_stopping(short):
    """RPDO1 event timer 0x1400:05 = 10 ms: no RPDO from cycle 200 on -> EMCY 0x8250 and FAULT_HOLD at 210."""
    res = run_hil(short, controller_faults=ControllerFaults(mute_rpdo_at=200), **fast(rpdo_timeout_ms=10))
    f = res.fault
    # the last RPDO (cycle 199) reached the drives at bus time 199 ms; at the SYNC of cycle 210 it is 11 ms old
    assert f.kind == "emcy" and "0x8250" in f.reason and f.cycle == 210, f
    for d in res.drive_nodes:
        assert d.state == C.FAULT_HOLD and C.EMCY_RPDO_TIMEOUT in d.emcy_tx and d.valve_counts() == 0


def test_no_watchdog_fires_in_a_healthy_run(short, reference):
    res = run_hil(short, **fast(heartbeat_ms=10, consumer_heartbeat_ms=15, rpdo_timeout_ms=2))
    assert res.fault is None and all(not d.emcy_tx for d in res.drive_nodes)
    np.testing.assert_allclose(res.sim.x_mm, reference.x_mm, rtol=0, atol=1e-9)
    assert hil_summary(res)["drives_after_stop"] == {"1": "HOLD", "2": "HOLD"}


def test_a_drive_left_in_fault_is_reset_by_configure(short):
    """configure resets a latched fault the CiA 408 way (0x3 then 0xB on 0x6040) before it starts the node."""
    import threading

    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.run import make_drives, run_controller

    spec = parse_bus_spec("virtual")
    cbus, dbus = open_bus(spec), open_bus(spec)
    drives = make_drives(dbus, short, [1, 2], [0, 1])
    for d in drives:
        d._control(C.CW_HOLD)
        d._fault(C.EMCY_GENERIC)
        assert d.state == C.FAULT_HOLD
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            msg = dbus.recv(0.005)
            for d in drives:
                if msg is not None:
                    d.handle(msg)
                d.tick()

    t = threading.Thread(target=serve, name="drives")
    t.start()
    try:
        res = run_controller(cbus, short, wait_nodes_s=10.0, settings=SupervisionSettings(tpdo_timeout_s=1.0))
    finally:
        stop.set()
        t.join(timeout=10.0)
        close_bus(cbus)
        close_bus(dbus)
    assert res.fault is None and len(res.sim.x_mm) == 400
    assert all(d.emcy_tx[-1] == C.EMCY_NO_ERROR for d in drives)


def _configure_against_slow_drives(short, drives, dbus, cbus, sdo_delay_s: float, **options):
    """run_controller against ``drives`` served in a thread that answers each SDO request ``sdo_delay_s`` late (a
    slow machine, e.g. CI's emulated VM: configuration takes seconds). The buses are closed at the end."""
    import threading
    import time

    from hil.bus import close_bus
    from hil.run import run_controller

    stop = threading.Event()

    def serve():
        for d in drives:
            d.start()
        while not stop.is_set():
            msg = dbus.recv(0.005)
            if msg is not None and C.COB_SDO_RX < msg.arbitration_id <= C.COB_SDO_RX + 127:
                time.sleep(sdo_delay_s)
            for d in drives:
                if msg is not None:
                    d.handle(msg)
                d.tick()

    t = threading.Thread(target=serve, name="drives")
    t.start()
    try:
        settings = SupervisionSettings(tpdo_timeout_s=1.0, **options)
        return run_controller(cbus, short, wait_nodes_s=30.0, settings=settings)
    finally:
        stop.set()
        t.join(timeout=10.0)
        close_bus(cbus)
        close_bus(dbus)


def test_a_slow_configuration_does_not_trip_the_drives_default_heartbeat_watchdog(short):
    """CI's VM: a master whose heartbeat (500 ms) is slower than the drives' default consumer time (node 127,
    300 ms) and a configuration of seconds. The drive arms its consumer heartbeat at the master's first heartbeat
    (CiA 301), so the master sets 0x1016 first and starts its heartbeat when every drive watches it at its own
    period: no EMCY, and the run completes (the master heartbeating from the start faulted node 1 in the middle
    of its configuration: "control word 0x3 left the drive in FAULT_DISABLED")."""
    from hil.bus import open_bus, parse_bus_spec
    from hil.run import make_drives

    spec = parse_bus_spec("virtual")
    cbus, dbus = open_bus(spec), open_bus(spec)
    drives = make_drives(dbus, short, [1, 2], [0, 1], heartbeat_ms=None)  # the reset values: 0x1016 = 127, 300 ms
    assert all(d.consumer_hb == (C.MASTER_NODE_ID << 16) | 300 for d in drives)
    res = _configure_against_slow_drives(short, drives, dbus, cbus, 0.02, heartbeat_ms=500)  # >= 1 s per drive
    assert res.fault is None and len(res.sim.x_mm) == 400
    assert all(not d.emcy_tx for d in drives), [d.emcy_tx for d in drives]
    assert all(d.consumer_hb == (C.MASTER_NODE_ID << 16) | 1500 for d in drives)  # 3 master periods


def _slow_valve(drive, lag_s: float) -> None:
    """Make ``drive``'s status word 0x6041 (read by SDO) show a new device state only ``lag_s`` after the control
    word asked for it, as a real valve whose enable and hold take time."""
    import time

    shown, since = [drive.state], [None]
    sdo_read = drive._sdo._read  # the SDO server's object reader (hil/sdo_server.py)

    def read(index: int, sub: int) -> bytes:
        if (index, sub) != (0x6041, 0):
            return sdo_read(index, sub)
        if drive.state == shown[0]:
            since[0] = None
        elif since[0] is None:
            since[0] = time.monotonic()
        elif time.monotonic() - since[0] >= lag_s:
            shown[0], since[0] = drive.state, None
        return (shown[0] | (drive.status_word & ~C.SW_STATE_MASK)).to_bytes(2, "little")

    drive._sdo._read = read


def test_configure_waits_for_the_status_word_of_each_transition(short):
    """issue 22 item 1: after each control word the master reads 0x6041 until it shows the state asked for, up
    to --state-timeout-ms (default 1000): a valve 50 ms slow per transition is configured; with 20 ms allowed the
    refusal is one line naming the state reached, the one wanted and the timeout."""
    from hil.bus import open_bus, parse_bus_spec
    from hil.errors import NodeError
    from hil.run import make_drives

    for timeout_s, ok in ((1.0, True), (0.02, False)):
        spec = parse_bus_spec("virtual")
        cbus, dbus = open_bus(spec), open_bus(spec)
        drives = make_drives(dbus, short, [1, 2], [0, 1])
        for d in drives:
            _slow_valve(d, 0.05)
        if ok:
            res = _configure_against_slow_drives(short, drives, dbus, cbus, 0.0, state_timeout_s=timeout_s)
            assert res.fault is None and len(res.sim.x_mm) == 400
        else:
            with pytest.raises(NodeError) as err:
                _configure_against_slow_drives(short, drives, dbus, cbus, 0.0, state_timeout_s=timeout_s)
            assert str(err.value) == (
                "node 1: control word 0x1 left the drive in INIT (status word 0x0008), not DISABLED within "
                "--state-timeout-ms 20"
            )


def test_cli_reports_the_fault_in_json_and_exit_code(capsys):
    code = cli.main(
        ["hil", "run", "path1", "--duration", "0.3", "--json", "--inject", "2:stop=50", "--tpdo-timeout-ms", "20"]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 1
    assert out["hil_fault"]["node"] == 2 and out["hil_fault"]["cycle"] == 53
    assert out["fault"].startswith("node 2 (axis 2)")


@pytest.mark.parametrize(
    "option, value",
    [
        ("--tpdo-timeout-ms", "nan"),
        ("--tpdo-timeout-ms", "inf"),
        ("--tpdo-timeout-ms", "0"),
        ("--heartbeat-ms", "0"),
        ("--heartbeat-ms", "-5"),
        ("--heartbeat-ms", "100000"),
        ("--rpdo-timeout-ms", "70000"),
        ("--max-misses", "-1"),
    ],
)
def test_hostile_timeouts_are_one_line_errors(capsys, option, value):
    code = cli.main(["hil", "run", "path1", "--duration", "0.05", "--json", option, value])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("drsc: error:") and err.count("\n") == 1, err
    assert "Traceback" not in err


def test_a_dead_drive_cannot_hang_an_endless_deadline(short):
    # with no TPDO deadline to speak of, the drive's silent heartbeat still ends the wait
    res = run_hil(
        short,
        drive_faults={1: DriveFaults(stop_at=30)},
        settings=SupervisionSettings(tpdo_timeout_s=3600.0, heartbeat_ms=10, heartbeat_timeout_s=0.05),
    )
    assert res.fault.kind == "heartbeat-lost" and res.fault.node == 2 and res.fault.cycle == 30
