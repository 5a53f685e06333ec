"""The fault matrix (issue 9): every way a HIL run can go wrong, one row each, with the same checks.

Each row injects one fault into an in-process lockstep run of path1 (controller and two drives on a
virtual bus, every node on the simulated bus time, so detection times are exact cycle counts) and the
test asserts, for every row alike:

* detection: the fault's kind, the node where it applies, and the cycle: no earlier than the injection
  and at most ``within`` cycles after it;
* the reaction: every live drive held (HOLD or FAULT_HOLD, spool demand = the hold setpoint 0) and
  NMT pre-operational, so no valve is left open; the faulted cycle never stepped;
* the records: the summary (``hil_summary``, and summary.json written by ``write_hil_run``) names the
  fault and the drives that confirmed the stop (a dead drive: unconfirmed); the capture (``--log``)
  holds every SYNC up to the fault, then the safe stop: HOLD RPDOs and a SYNC (again for a drive not
  confirmed), NMT pre-operational to each drive;
* nothing is left behind: no bus, no virtual channel, no thread (fixtures in hil.testing and conftest).

The rows that need separate processes (a killed drive process, SIGTERM and SIGKILL of the controller,
udp_multicast between processes) are in tests/test_hil_process.py and tests/test_nothing_lost.py; the
kernel's own checks with the plant alone in tests/test_supervision.py; bad input in
tests/test_hostile_args.py.

    python tests/test_fault_matrix.py        # prints the matrix as measured (markdown)
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from unittest import mock

import can
import pytest

import hil.drive
from drsc_rt import scenario as S
from hil import cli as hil_cli
from hil import codec as C
from hil.bus import ControllerFaults, TxFaults, close_bus
from hil.controller import BusClock
from hil.drive import DriveFaults
from hil.errors import NodeError
from hil.output import write_hil_run
from hil.run import LocalRig, hil_summary, local_rig, prepare, run_controller
from hil.supervisor import STOP_ATTEMPTS, SupervisionSettings
from hil.testing import Forger, SdoPoisoner, SendFails, failing_capture, no_bus_leak  # noqa: F401  (autouse)


def _stop_frames(frames: list, run_syncs: int) -> list:
    """The capture's frames from the safe stop's first HOLD RPDOs (two frames before its first SYNC) on."""
    syncs = [i for i, m in enumerate(frames) if m.arbitration_id == C.COB_SYNC]
    return frames[syncs[run_syncs] - 2 :]


def _hold_sent_again(res, summary, frames, bus) -> None:
    """hold-lost, hold-lost-in-fault-stop: drive 1 stayed ACTIVE at the stop's first SYNC (its TPDO, then its
    status word over SDO, say so); the second attempt's HOLD confirms it. Before issue 22 the run exited 0 with
    drives_after_stop ACTIVE."""
    stop = res.stop
    assert stop.attempts == 2 and stop.errors == []
    assert {n: (v["state"], v["via"]) for n, v in stop.confirmed.items()} == {1: ("HOLD", "TPDO"), 2: ("HOLD", "TPDO")}
    assert stop.last_unsafe[1]["state"] == "ACTIVE" and stop.last_unsafe[1]["via"] == "SDO"
    tail = _stop_frames(frames, res.fault.cycle + 1 if res.fault else len(res.sim.x_mm))  # the run's SYNCs
    sent = [(m.arbitration_id, C.decode_rpdo1(m.data)) for m in tail if m.arbitration_id in (0x201, 0x202)]
    assert sent == [(0x201, (C.CW_HOLD, 0)), (0x202, (C.CW_HOLD, 0)), (0x201, (C.CW_HOLD, 0))]  # as sent (1 lost)
    sdo = [m for m in tail if m.arbitration_id in (C.COB_SDO_RX + 1, C.COB_SDO_RX + 2)]
    assert [m.arbitration_id for m in sdo] == [C.COB_SDO_RX + 1]  # only drive 1's status word was asked
    assert sum(m.arbitration_id == C.COB_SYNC for m in tail) == 2
    assert summary["stop"]["attempts"] == 2 and summary["stop"]["last_unsafe"] == {}


def _stop_after_one_send_error(res, summary, frames, bus) -> None:
    """send-error: the bus works again after the one refused SYNC: the stop reaches both drives at once."""
    assert res.stop.attempts == 1 and res.stop.errors == []


def _stop_on_every_path_left(res, summary, frames, bus) -> None:
    """bus-off: every attempt tried and the failure noted; nothing confirmed, so nothing is claimed."""
    assert res.stop.attempts == STOP_ATTEMPTS and any("bus-off" in e for e in summary["stop"]["errors"])
    assert bus.failures > 2 * STOP_ATTEMPTS  # HOLDs, SYNCs, SDO requests and the NMT commands each tried
    assert summary["drives_after_stop"] == {}


def _capture_closed_off(res, summary, frames, bus) -> None:
    """capture-efbig: the capture stopped, not the stop: both drives confirmed at the first attempt."""
    assert res.capture_error == summary["capture_error"] == "OSError: [Errno 27] File too large"
    assert res.stop.attempts == 1 and summary["drives_after_stop"] == {"1": "HOLD", "2": "HOLD"}


@dataclass(frozen=True)
class Row:
    id: str
    fault: str  # what is injected, for the table
    at: int  # the cycle it is injected at (0-based)
    kind: str | None  # the HilFault kind expected (None: no fault, the trigger is the stop at the run's end)
    within: int  # detected at most this many cycles after ``at``
    node: int | None = None  # the node the fault names (None: the whole bus / the controller)
    reason: str = ""  # a text the fault's reason contains
    run: dict = field(default_factory=dict)  # keyword arguments of run_hil
    settings: dict = field(default_factory=dict)  # SupervisionSettings changes (the test's TPDO deadline: 20 ms)
    controller: dict = field(default_factory=dict)  # [controller] changes of the scenario
    mode: str = "drsc"
    forger: str | None = None  # a third node forging frames (hil.testing.Forger) at SYNC at + 1
    poison: tuple | None = None  # (index, sub, value): a third node's SDO write to drive 2 (hil.testing.SdoPoisoner)
    duration_s: float = 0.5
    # a second run after the fault (issue 22 item 5): "" it recovers; else what its one-line refusal says
    second_run: str = ""
    # objects the drives take in OPERATIONAL too (a drive that does not refuse them, as CiA 301 lets a device do)
    writable_in_operation: tuple = ()
    send_fails: tuple | None = None  # (cycle, forever): the master's sends raise from that SYNC on (SendFails)
    capture_fails_at: int | None = None  # the capture's writer raises EFBIG after this many SYNCs (failing_capture)
    # the capture ends at an error: this many SYNCs, no frame of the safe stop in it (None: the stop is in it)
    capture_ends: int | None = None
    stop_reaches: bool = True  # False: no frame of the stop reaches the bus; the drives' own watchdogs stop them
    exit_status: int = 1  # drsc hil's exit status of the run (hil.cli._exit_status)
    check: Callable | None = None  # the row's own checks: check(res, summary, capture frames, the master's bus)


# fmt: off
ROWS = (
    Row("tpdo-lost", "drive 2 sends no TPDO for 4 cycles", 100, "tpdo-timeout", 3, 2,
        run={"drive_faults": {1: DriveFaults(mute_at=100, mute_cycles=4)}}),
    Row("drive-dead", "drive 2 stops answering (no TPDO, no heartbeat)", 120, "tpdo-timeout", 3, 2,
        run={"drive_faults": {1: DriveFaults(stop_at=120)}}),
    Row("emcy", "drive 1 reports an error (EMCY 0x1000, FAULT_HOLD)", 50, "emcy", 0, 1, "0x1000",
        run={"drive_faults": {0: DriveFaults(emcy_at=50)}}),
    Row("emcy-lost", "drive 1 faults and its EMCY is lost: only its status word says so", 50, "drive-state", 1, 1,
        "FAULT_HOLD", run={"drive_faults": {0: DriveFaults(emcy_at=50)},
                           "drive_tx_faults": {0: TxFaults(loss_rate=1.0, cob_ids=frozenset({C.COB_EMCY + 1}))}}),
    Row("bad-rpdo", "an RPDO one byte short at drive 1", 20, "emcy", 1, 1, "0x8210",
        run={"controller_faults": ControllerFaults(bad_rpdo_at=20)}),
    Row("master-heartbeat", "the master's heartbeat stops (drive watchdog 0x1016, 30 ms)", 100, "emcy", 25, None,
        "0x8130", run={"controller_faults": ControllerFaults(mute_heartbeat_at=100)},
        settings={"heartbeat_ms": 10, "consumer_heartbeat_ms": 30}),
    Row("rpdo-stop", "the master's RPDOs stop (drive watchdog 0x1400:05, 10 ms)", 100, "emcy", 15, None, "0x8250",
        run={"controller_faults": ControllerFaults(mute_rpdo_at=100)}, settings={"rpdo_timeout_ms": 10}),
    Row("position-jump", "drive 1's position jumps by 500 mm", 40, "position-jump", 1, 1,
        run={"drive_faults": {0: DriveFaults(offset_at=40, offset_mm=500.0)}}),
    Row("forged-tpdo", "a third node sends a second, different TPDO of drive 2", 149, "tpdo-conflict", 1, 2,
        forger="tpdo"),
    Row("forged-sync", "a third node sends a SYNC", 149, "sync-producer", 1, forger="sync"),
    Row("extended-id", "a 29-bit frame on drive 2's TPDO identifier", 149, "frame-format", 1, forger="extended"),
    Row("forged-nmt-stop", "a third node sends NMT stop to drive 2 (no SDO, no PDO in STOPPED)", 149, "nmt-forged",
        1, 2, "NMT 0x02 (stop) to node 2", forger="nmt-stop"),
    Row("forged-nmt-pre-op", "a third node sends NMT enter pre-operational to drive 2", 149, "nmt-forged", 1, 2,
        "NMT 0x80", forger="nmt-pre-op"),
    Row("forged-nmt-reset-comm", "a third node sends NMT reset communication to drive 2", 149, "nmt-forged", 1, 2,
        "NMT 0x82", forger="nmt-reset-comm"),
    Row("overrun", "a SYNC later than --max-lateness-ms (0 ms: any lateness)", 0, "overrun", 0,
        run={"mode": "realtime"}, settings={"max_lateness_s": 0.0}, duration_s=0.05),
    Row("stuck-sensor", "drive 2's position freezes, its axis moves on (DRSC waits for it)", 150,
        "controller-fault", 450, 2, "standstill", run={"drive_faults": {1: DriveFaults(freeze_at=150)}},
        controller={"standstill_time_s": 0.2}, duration_s=1.0, second_run="22.165 mm apart"),
    Row("following-error", "drive 2's position freezes; independent axes, limit 5 mm for 50 ms", 150,
        "controller-fault", 200, 2, "following error", run={"drive_faults": {1: DriveFaults(freeze_at=150)}},
        mode="independent", controller={"following_error_limit_mm": 5.0}, second_run="8.694 mm apart"),
    Row("sync-error", "drive 2's position freezes; independent axes, sync limit 2 mm", 150, "controller-fault", 200,
        None, "synchronisation error", run={"drive_faults": {1: DriveFaults(freeze_at=150)}}, mode="independent",
        controller={"sync_error_limit_mm": 2.0}),
    Row("poisoned-hold", "a third node writes drive 2's hold setpoint 0x6314:01 = 16384 (+100 %) right after the "
        "master's read-back in configure", 0, "config-changed", 0, 2, "0x6314:01 (hold setpoint) reads 16384, "
        "configured 0", poison=(0x6314, 1, 16384)),
    Row("watchdogs-off", "a third node writes drive 2's RPDO1 event timer 0x1400:05 = 0 and consumer heartbeat "
        "0x1016:01 = 0 in OPERATIONAL (a drive that takes them there)", 149, "config-changed", 940, 2,
        "another node changed it after configure (in the run)", forger="watchdogs-off", duration_s=1.5,
        writable_in_operation=(0x1016, 0x1400)),
    Row("emcy-off", "a third node writes drive 2's EMCY COB-ID 0x1014 = 0x80000082 (EMCY off) in OPERATIONAL",
        149, "config-changed", 960, 2, "0x1014:00 (EMCY COB-ID) reads 0x80000082, configured 0x00000082",
        forger="emcy-off", duration_s=1.5),
    Row("tau-limit", "the delay tau passes tau_limit_s = 0.05 s", 0, "controller-fault", 450, None, "tau",
        controller={"tau_limit_s": 0.05}),
    Row("hold-lost", "the safe stop's first HOLD RPDO to drive 1 is lost (the stop at the end of a healthy run)",
        500, None, 0, run={"controller_faults": ControllerFaults(lose_holds=1)}, exit_status=0,
        check=_hold_sent_again),
    Row("hold-lost-in-fault-stop", "drive 2 sends no TPDO for 4 cycles, and the safe stop's first HOLD RPDO to "
        "drive 1 is lost", 100, "tpdo-timeout", 3, 2, run={"drive_faults": {1: DriveFaults(mute_at=100, mute_cycles=4)},
        "controller_faults": ControllerFaults(lose_holds=1)}, check=_hold_sent_again),
    Row("send-error", "one send of the master fails (transmit buffer full) at the SYNC of cycle 200", 200,
        "internal-error", 0, None, "CanOperationError: transmit buffer full", send_fails=(200, False), exit_status=3,
        check=_stop_after_one_send_error),
    Row("bus-off", "the master's bus goes bus-off at the SYNC of cycle 200 (every send fails from then on)", 200,
        "internal-error", 0, None, "CanOperationError: Failed to transmit: bus-off", send_fails=(200, True),
        capture_ends=200, stop_reaches=False, exit_status=3, check=_stop_on_every_path_left),
    Row("capture-efbig", "the capture's writer raises EFBIG at the 151st SYNC (a file past the size limit)", 150,
        "internal-error", 1, None, "the capture cannot be written: OSError: [Errno 27] File too large",
        capture_fails_at=150, capture_ends=150, exit_status=3, check=_capture_closed_off),
)
# fmt: on


def resolved_for(row: Row, duration_s: float | None = None, faults: bool = True) -> dict:
    """The row's scenario; ``faults`` False: without the row's [controller] changes (its fault limits)."""
    data = S.apply_overrides(S.load("path1"), controller=row.mode, duration_s=duration_s or row.duration_s)
    if faults:
        data["controller"].update(row.controller)
    return prepare(S.resolve(data))


@contextmanager
def row_rig(row: Row):
    """The row's drives (its drive faults in them) on one in-process bus, open across runs: (resolved, LocalRig)."""
    resolved = resolved_for(row)
    faults = {k: row.run.get(k) for k in ("drive_faults", "drive_tx_faults")}
    with ExitStack() as stack:
        if row.writable_in_operation:  # hil.drive's check of what OPERATIONAL refuses, less these objects
            refused = hil.drive._pre_operational_only
            lenient = lambda index: index not in row.writable_in_operation and refused(index)  # noqa: E731
            stack.enter_context(mock.patch.object(hil.drive, "_pre_operational_only", lenient))
        rig = stack.enter_context(local_rig(resolved, mode=row.run.get("mode", "lockstep"), **faults))
        yield resolved, rig


#: bus time after a run whose stop reached no drive: their watchdogs (RPDO timer, consumer heartbeat) expire
WATCHDOG_S = 0.5


def first_run(row: Row, resolved: dict, rig: LocalRig, capture: Path, sent: list | None = None):
    """The row's run on ``rig``: its settings, the master's faults, a third node if it has one; after a stop
    that reached no drive, ``WATCHDOG_S`` of bus time for the drives' own timers. ``sent``: the master's
    bus (a SendFails where the row has one) is appended to it."""
    third = []
    if row.poison is not None:
        third = [SdoPoisoner(rig.open_bus(), 2, *row.poison)]
    elif row.forger is not None:
        third = [Forger(rig.open_bus(), 2, start=row.at + 1, what=row.forger)]
    bus = SendFails(rig.cbus, *row.send_fails) if row.send_fails else rig.cbus
    if sent is not None:
        sent.append(bus)
    try:
        with ExitStack() as stack:
            if row.capture_fails_at is not None:
                stack.enter_context(mock.patch("hil.run.Capture", failing_capture(row.capture_fails_at)))
            res = run_controller(
                bus,
                resolved,
                settings=SupervisionSettings(**{"tpdo_timeout_s": 0.02, **row.settings}),
                node_ids=rig.node_ids,
                mode=row.run.get("mode", "lockstep"),
                local_drives=[*rig.drives, *third],
                capture_path=str(capture),
                bus_config=rig.bus_config,
                controller_faults=row.run.get("controller_faults"),
                node_clock=rig.clock,
            )
    finally:
        for node in third:  # the third node leaves the bus with the run
            close_bus(node.bus)
    if not row.stop_reaches:
        rig.clock.pause(WATCHDOG_S)
        for d in rig.drives:
            d.poll(0.0)
    return res


def run_row(row: Row, capture: Path):
    """Run one row; return the HilResult, the drives that were on the bus and the master's bus."""
    sent = []
    with row_rig(row) as (resolved, rig):
        return first_run(row, resolved, rig, capture, sent), rig.drives, sent[0]


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_fault_matrix(row, tmp_path):
    capture = tmp_path / "capture.log"
    res, drives, bus = run_row(row, capture)
    f = res.fault
    # detection (a row without a fault: every cycle ran, the trigger is the stop at the end)
    if row.kind is None:
        assert f is None, f
        stepped = row.at
    else:
        assert f is not None, "not detected"
        assert f.kind == row.kind, f
        assert row.at <= f.cycle <= row.at + row.within, f
        if row.node is not None:
            assert f.node == row.node, f
        assert row.reason in f.reason, f
        # the faulted cycle did not step (a controller fault is found by the step itself: that cycle stepped,
        # its command never went out)
        stepped = f.cycle + 1 if f.kind == "controller-fault" else f.cycle
    assert len(res.sim.x_mm) == stepped
    # reaction, from each live drive's own side: held, spool at the hold setpoint, NMT pre-operational (by the
    # stop, or where it reached no drive by the drive's own watchdogs)
    for d in drives:
        if d.dead:
            continue
        assert d.state in (C.HOLD, C.FAULT_HOLD), (d.node_id, C.DEVICE_STATE_NAMES.get(d.state))
        assert d.valve_counts() == d.hold_setpoint == 0
        assert d.nmt_state == C.STATE_PRE_OPERATIONAL
    # records: the summary, summary.json, the capture up to the safe stop
    summary = hil_summary(res)
    if row.kind is None:
        assert summary["hil_fault"] is None and summary["fault"] is None
    else:
        assert summary["hil_fault"]["kind"] == row.kind and summary["fault"]
    assert hil_cli._exit_status(res, summary) == row.exit_status
    (tmp_path / "out").mkdir()
    write_hil_run(res, summary, tmp_path / "out")
    written = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert written["hil_fault"] == summary["hil_fault"] and written["stop"] == summary["stop"]
    frames = list(can.LogReader(str(capture)))
    syncs = [m for m in frames if m.arbitration_id == C.COB_SYNC and not m.is_extended_id]
    if row.capture_ends is not None:  # the capture ends at the error: every SYNC before it, nothing of the stop
        assert len(syncs) == row.capture_ends
        rpdos = [m for m in frames if m.arbitration_id in (C.COB_RPDO1 + 1, C.COB_RPDO1 + 2)]
        assert rpdos and all(C.decode_rpdo1(m.data)[0] == C.CW_ACTIVE for m in rpdos)
        first_sync = frames.index(syncs[0])
        assert not [m for m in frames[first_sync:] if m.arbitration_id == C.COB_NMT]
    else:
        assert len(syncs) >= stepped + 1  # every cycle's SYNC up to the fault is in the capture
        # the safe stop: each drive's last RPDO before the last SYNC commands HOLD, and NMT pre-operational follows
        last_sync = max(i for i, m in enumerate(frames) if m.arbitration_id == C.COB_SYNC)
        for node in (1, 2):
            rpdos = [m for m in frames[:last_sync] if m.arbitration_id == C.COB_RPDO1 + node]
            assert rpdos and C.decode_rpdo1(rpdos[-1].data) == (C.CW_HOLD, 0), node
        nmt = [bytes(m.data) for m in frames[last_sync:] if m.arbitration_id == C.COB_NMT]
        assert nmt == [bytes([C.NMT_PRE_OPERATIONAL, node]) for node in (1, 2)]  # one per drive, after the HOLD
    # the stop confirmed from each live drive's own status word (TPDO or SDO), a dead one named; a stop that
    # reached no drive confirms none, and claims none
    live = {d.node_id for d in drives if not d.dead} if row.stop_reaches else set()
    assert set(res.stop.confirmed) == live and set(res.stop.unconfirmed) == {1, 2} - live, res.stop
    assert summary["drives_after_stop"] == {str(n): res.stop.confirmed[n]["state"] for n in sorted(live)}
    if row.check is not None:
        row.check(res, summary, frames, bus)


#: bus time between the two runs with no master on the bus: every drive's consumer heartbeat (300 ms) expires
GAP_S = 1.0
SECOND_RUN_S = 0.2


def second_run(row: Row, rig: LocalRig):
    """After the row's fault: the cause gone (the third node left with its run, the drive's injected fault
    repaired, a dead drive's link back), ``GAP_S`` with no master, then a short healthy run of a new master on
    the same drives and bus, from where the axes are (--start-from-measured: within 1 mm of each other)."""
    for d in rig.drives:
        d.faults = DriveFaults()
        d.dead = False
        d._update_position()  # the repaired sensor's reading (0x6601 is sampled at SYNC: none came since)
    if isinstance(rig.clock, BusClock):
        rig.clock.pause(GAP_S)
    else:  # a realtime row: its drives are on the wall clock
        time.sleep(GAP_S)
    for d in rig.drives:  # the gap: the drives' watchdogs see it
        d.poll(0.0)
    return run_controller(
        rig.cbus,
        resolved_for(row, SECOND_RUN_S, faults=False),
        settings=SupervisionSettings(tpdo_timeout_s=0.02, start_from_measured=True),
        node_ids=rig.node_ids,
        local_drives=rig.drives,
        bus_config=rig.bus_config,
        node_clock=rig.clock,
    )


@pytest.mark.parametrize("row", ROWS, ids=[r.id + ("-revived" if r.id == "drive-dead" else "") for r in ROWS])
def test_a_second_run_after_the_fault_recovers(row, tmp_path):
    """Issue 22 item 5: after any row's fault a second run re-configures the same drives (no power cycle)."""
    with row_rig(row) as (resolved, rig):
        first = first_run(row, resolved, rig, tmp_path / "capture.log")
        assert (first.fault.kind if first.fault else None) == row.kind, first.fault
        try:
            res = second_run(row, rig)
        except NodeError as exc:
            # the axes the fault left apart cannot start one path: one line, and the drives were reset
            assert row.second_run and row.second_run in str(exc) and "\n" not in str(exc), exc
            assert all(d.state == C.HOLD and d.valve_counts() == 0 for d in rig.drives)
            return
        drives = rig.drives
    assert not row.second_run, "the second run started"
    assert res.fault is None, res.fault
    assert len(res.sim.x_mm) == round(SECOND_RUN_S / res.sim.controller.dt_s)
    assert res.stop.unconfirmed == [] and set(res.stop.confirmed) == {1, 2}, res.stop
    for d in drives:
        assert d.state == C.HOLD and d.valve_counts() == d.hold_setpoint == 0, d.describe()
        assert d.nmt_state == C.STATE_PRE_OPERATIONAL, d.describe()


def test_the_bus_clock_goes_on_across_runs():
    """A second run's cycle k is ``gap`` after the first run's last instant, never back at 0 (a drive's watchdog
    compares with instants of the first run)."""
    clock = BusClock()
    clock.t = 0.5  # the first run's last cycle
    clock.pause(GAP_S)
    assert clock() == 0.5 + GAP_S
    clock.t = 0.25  # the second run's cycle 250 (dt 1 ms)
    assert clock() == 0.5 + GAP_S + 0.25


def test_a_drive_left_in_nmt_stopped_between_runs_is_configured_again(tmp_path):
    """After a run, a third node sends drive 2 NMT stop: in STOPPED a drive answers no SDO (CiA 301), so the next
    master's first request (0x1000) goes unanswered. NMT is still heard there: enter pre-operational to that node
    brings it back, and the second run configures both drives and runs."""
    row = ROWS[0]
    with row_rig(row) as (resolved, rig):
        first_run(row, resolved, rig, tmp_path / "capture.log")
        third = rig.open_bus()
        third.send(can.Message(arbitration_id=C.COB_NMT, data=bytes([C.NMT_STOP, 2]), is_extended_id=False))
        for d in rig.drives:
            d.poll(0.0)
        assert [d.nmt_state for d in rig.drives] == [C.STATE_PRE_OPERATIONAL, C.STATE_STOPPED]
        close_bus(third)
        try:
            res = second_run(row, rig)
        except NodeError as exc:
            pytest.fail(f"the second run cannot configure the drives: {exc}", pytrace=False)
        drives = rig.drives
    assert res.fault is None and res.stop.unconfirmed == [], (res.fault, res.stop)
    assert all(d.state == C.HOLD and d.nmt_state == C.STATE_PRE_OPERATIONAL for d in drives)


def main() -> int:  # pragma: no cover - prints the matrix for the notes
    import tempfile

    def state(d) -> str:
        return "dead" if d.dead else C.DEVICE_STATE_NAMES.get(d.state)

    print("| row | fault injected | at cycle | detected as | after cycles | node | stop | drives after | second run |")
    print("|-----|----------------|---------:|-------------|-------------:|-----:|------|--------------|------------|")
    for row in ROWS:
        with row_rig(row) as (resolved, rig), tempfile.TemporaryDirectory() as tmp:
            res = first_run(row, resolved, rig, Path(tmp) / "capture.log")
            states = ", ".join(state(d) for d in rig.drives)
            try:
                again = second_run(row, rig)
            except NodeError as exc:
                second = f"refused: {exc}"
            else:
                cycles, f2 = len(again.sim.x_mm), again.fault
                second = f"{cycles} cycles, " + (f"fault {f2.kind}" if f2 else "fault none, stop confirmed")
                second += " (" + ", ".join(state(d) for d in rig.drives) + ")"
        f, stop = res.fault, res.stop
        stopped = f"{stop.attempts} attempt(s), confirmed {','.join(map(str, sorted(stop.confirmed))) or 'none'}"
        if stop.unconfirmed:
            stopped += f", unconfirmed {','.join(map(str, stop.unconfirmed))}"
        detected = f.kind if f else ("none (the run's end)" if row.kind is None else "NOT DETECTED")
        print(
            f"| {row.id} | {row.fault} | {row.at} | {detected} | "
            f"{f.cycle - row.at if f else '-'} | {f.node if f and f.node else '-'} | {stopped} | {states} | {second} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
