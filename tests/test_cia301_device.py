"""A device a PLC master can commission (issue 21): NMT life cycle, safety objects, SDO answers, PDO semantics, cycle.

Tested as tests/test_cia408_conformance.py does (its ``Master`` on python
``canopen``, its ``valve`` fixture: a DriveNode on a private virtual
channel), with every expectation taken from the standard or from the
emulator's documented choices where the standard leaves one (docs/hil.md,
"CiA 301/408 clauses"):

* CiA 301 7.3.2.2 NMT: reset node = application and communication objects
  to their reset values, then the boot-up message; reset communication =
  the communication objects only. The physical axis does not move because
  its electronics restart (the emulator keeps the plant's state).
* CiA 301 7.2.4.3 SDO: 0x06090011 for a sub-index that does not exist (no
  effect), 0x06070012/13 for a size indicated that is not the object's; an
  expedited download without size indication carries 4 bytes of which the
  object's type takes its own; 0x05040001 for an unknown command
  specifier, naming the object the request addressed.
* CiA 301 7.2.2 PDO: RPDO types 0-240 act at the next SYNC with the data
  received last; TPDO type 0 at a SYNC after a change, 254/255 on a change
  (inhibit time, event timer); COB-ID bits 31/30 read back as written, bit
  29 (29-bit id) refused (not supported) with 0x06090030.
* Emulator's choices (CiA 301 leaves them to the device): leaving
  OPERATIONAL holds an ACTIVE drive; safety objects writable in
  pre-operational only (0x08000022); watchdogs on by default; an RPDO
  timeout's fault is reset by the reset bit once the master is back.
"""

from __future__ import annotations

import struct
import time

import pytest
import test_cia408_conformance as K
from test_cia408_conformance import (
    ABORT_DEVICE_STATE,
    ABORT_NO_SUB_INDEX,
    ABORT_VALUE_RANGE,
    COB_EMCY,
    COB_HEARTBEAT,
    COB_RPDO2,
    COB_TPDO2,
    EMCY_RPDO_TIMEOUT,
    HB_BOOTUP,
    HB_PRE_OPERATIONAL,
    I16,
    NMT_PRE_OPERATIONAL,
    NMT_RESET_COMMUNICATION,
    NMT_RESET_NODE,
    NMT_START,
    NMT_STOP,
    NODE,
    PATH_TO,
    PDO_NOT_VALID,
    PRODUCER,
    QUIET_S,
    U8,
    U16,
    U32,
    WAIT_S,
    expect_abort,
    map_entry,
)

from hil.testing import no_bus_leak  # noqa: F401  (autouse)

valve = K.valve  # the fixture: a booted drive on a private virtual channel and a python-canopen master

COB_SDO_RX, COB_SDO_TX = 0x600, 0x580  # + node id
ABORT_COMMAND = 0x05040001  # client/server command specifier not valid or unknown
ABORT_TOO_LONG, ABORT_TOO_SHORT = 0x06070012, 0x06070013
SAFETY_OBJECTS = [  # (index, sub, struct format, a value this drive accepts in pre-operational)
    (0x1016, 1, U32, PRODUCER << 16 | 500),
    (0x1029, 1, U8, 1),
    (0x1400, 1, U32, PDO_NOT_VALID | 0x200 + NODE),
    (0x1400, 2, U8, 255),
    (0x1400, 5, U16, 250),
    (0x1401, 5, U16, 250),
    (0x1600, 0, U8, 0),
    (0x1A00, 0, U8, 0),
    (0x6314, 1, I16, 1000),
    (0x6042, 0, "<b", 1),
    (0x6043, 0, "<b", 1),
]


def raw_sdo(v, request: bytes) -> bytes:
    """Send one SDO request frame as given (8 bytes) and return the server's answer."""
    mark = v.frames.mark()
    v.network.send_message(COB_SDO_RX + NODE, request)
    answer = v.frames.wait_for(COB_SDO_TX + NODE, since=mark)
    assert answer is not None, "no SDO answer"
    return answer.data


def abort_of(answer: bytes) -> tuple[int, int, int]:
    """(index, sub-index, abort code) of an SDO abort frame."""
    assert answer[0] == 0x80, f"not an abort: {answer.hex()}"
    index, sub, code = struct.unpack_from("<HBI", answer, 1)
    return index, sub, code


def sync_until(v, n: int = 1) -> None:
    v.sync(n)


# ================================================================== 1. NMT: the device lives through every state


def _move_axis(v) -> int:
    """ACTIVE with a small opening for 100 SYNCs (0.1 s): the position reached (0x6601:01, counts)."""
    v.write(0x1400, 5, U16, 0)  # no RPDO watchdog: the setpoint comes by SDO here
    v.nmt(NMT_START)
    v.control(*PATH_TO["ACTIVE"])
    v.write(0x6300, 1, I16, 4000)
    v.sync(100)
    v.control(0x3)  # HOLD on the hold setpoint 0: the axis stops
    v.sync(40)
    return v.position()


def test_reset_node_keeps_the_axis_where_it_is(valve):
    start = valve.position()
    before = _move_axis(valve)
    assert abs(before - start) > 10_000  # > 1 mm moved: the check below can fail
    valve.write(0x1017, 0, U16, 250)
    mark = valve.frames.mark()
    valve.nmt(NMT_RESET_NODE)
    boot = valve.frames.wait_for(COB_HEARTBEAT + NODE, lambda f: f.data == bytes([HB_BOOTUP]), since=mark)
    assert boot is not None, "no boot-up message after NMT reset node"
    assert valve.state() == "INIT"  # the electronics restarted: CiA 408 NOT_READY -> INIT
    assert valve.read(0x1017, 0, U16) == 100 and valve.read(0x1400, 5, U16) == 100  # reset values
    assert valve.position() == before  # the cylinder did not teleport to its start


def test_reset_communication_resets_only_the_communication_objects(valve):
    valve.write(0x6314, 1, I16, 1200)
    valve.write(0x1017, 0, U16, 250)
    valve.write(0x1400, 5, U16, 40)
    valve.control(*PATH_TO["HOLD"])
    mark = valve.frames.mark()
    valve.nmt(NMT_RESET_COMMUNICATION)
    assert valve.frames.wait_for(COB_HEARTBEAT + NODE, lambda f: f.data == bytes([HB_BOOTUP]), since=mark)
    assert valve.read(0x1017, 0, U16) == 100 and valve.read(0x1400, 5, U16) == 100
    assert valve.read(0x6314, 1, I16) == 1200 and valve.state() == "HOLD"  # the application kept


@pytest.mark.parametrize("command", [NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_COMMUNICATION])
def test_leaving_operational_holds_an_active_drive(valve, command):
    valve.write(0x6314, 1, I16, 0)
    valve.write(0x1400, 5, U16, 0)
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["ACTIVE"])
    valve.write(0x6300, 1, I16, 8000)
    valve.sync(5)
    valve.nmt(command, barrier=command != NMT_STOP)  # no SDO in STOPPED
    if command == NMT_STOP:
        valve.nmt(NMT_PRE_OPERATIONAL)
    assert valve.state() == "HOLD"  # the spool on the hold setpoint, not the last bus setpoint
    valve.nmt(NMT_START)
    valve.sync(40)
    assert abs(valve.spool()) < 16384 // 50  # at the hold setpoint 0, though 0x6300:01 is still 8000


def test_a_stopped_node_answers_nmt_and_keeps_its_heartbeat(valve):
    valve.write(0x1017, 0, U16, 20)
    valve.nmt(NMT_STOP, barrier=False)
    time.sleep(0.2)
    mark = valve.frames.mark()
    time.sleep(0.1)
    assert set(valve.heartbeat_states(mark)) == {0x04}  # stopped, still producing its heartbeat
    valve.nmt(NMT_PRE_OPERATIONAL)  # the barrier is an SDO: answered again
    assert valve.state() == "INIT"


# ================================================================== 5. safe by design


@pytest.mark.parametrize(("index", "sub", "fmt", "value"), SAFETY_OBJECTS, ids=lambda x: None)
def test_safety_objects_are_refused_in_operational(valve, index, sub, fmt, value):
    if index in (0x1600, 0x1A00):  # a mapping changes only while its PDO is not valid (CiA 301): make it so
        comm = 0x1400 if index == 0x1600 else 0x1800
        valve.write(comm, 1, U32, valve.read(comm, 1, U32) | PDO_NOT_VALID)
    before = valve.read(index, sub, fmt)
    valve.nmt(NMT_START)
    expect_abort(ABORT_DEVICE_STATE, valve.write, index, sub, fmt, value)
    assert valve.read(index, sub, fmt) == before
    valve.nmt(NMT_PRE_OPERATIONAL)
    valve.write(index, sub, fmt, value)
    assert valve.read(index, sub, fmt) == value


def test_watchdogs_are_on_after_a_reset(valve):
    for command in (NMT_RESET_COMMUNICATION, NMT_RESET_NODE):
        valve.write(0x1400, 5, U16, 0)
        valve.write(0x1016, 1, U32, 0)
        valve.nmt(command)
        assert valve.read(0x1400, 5, U16) > 0 and valve.read(0x1401, 5, U16) > 0
        consumer = valve.read(0x1016, 1, U32)
        assert consumer & 0xFFFF > 0 and consumer >> 16 == 127  # the hil controller's node id by default


@pytest.mark.parametrize("behaviour", [0, 1])
def test_an_rpdo_timeout_fault_is_reset_once_the_master_is_back(valve, behaviour):
    valve.write(0x1029, 1, U8, behaviour)  # 0: to pre-operational, 1: no NMT change
    valve.write(0x1400, 5, U16, 50)
    valve.nmt(NMT_START)
    mark = valve.frames.mark()
    valve.rpdo1(0x7, 0)
    valve.sync(1, barrier=False)
    assert valve.emcy(EMCY_RPDO_TIMEOUT, since=mark) is not None
    assert valve.state() == "FAULT_HOLD"
    if behaviour == 0:  # pre-operational: no PDO, the master resets over SDO
        assert valve.control(0x3, 0xB) == "HOLD"
    else:  # still OPERATIONAL: the master's RPDOs are back, the reset bit rises in one of them
        for cw in (0x3, 0xB):
            valve.rpdo1(cw, 0)
            valve.sync(1)
        assert valve.state() == "HOLD"
    assert valve.read(0x1001, 0, U8) == 0


def test_the_event_timer_of_rpdo2_is_a_watchdog(valve):
    cob = COB_RPDO2 + NODE
    valve.write(0x1401, 1, U32, PDO_NOT_VALID | cob)
    valve.write(0x1601, 0, U8, 0)
    valve.write(0x1601, 1, U32, map_entry(0x6300, 1, 16))
    valve.write(0x1601, 0, U8, 1)
    valve.write(0x1401, 5, U16, 50)
    valve.write(0x1401, 1, U32, cob)
    valve.write(0x1400, 1, U32, PDO_NOT_VALID | 0x200 + NODE)  # RPDO1 off: RPDO2 is the only command
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["ACTIVE"])
    mark = valve.frames.mark()
    valve.network.send_message(cob, struct.pack(I16, 100))
    valve.sync(1, barrier=False)
    emcy = valve.emcy(EMCY_RPDO_TIMEOUT, since=mark)
    assert emcy is not None, "no EMCY 0x8250: RPDO2's event timer was not checked"
    assert valve.frames.wait_for(COB_HEARTBEAT + NODE, lambda f: f.data == bytes([HB_PRE_OPERATIONAL]), since=mark)


def test_a_consumer_heartbeat_entry_that_does_not_exist_changes_nothing(valve):
    valve.write(0x1016, 1, U32, PRODUCER << 16 | 200)
    expect_abort(ABORT_NO_SUB_INDEX, valve.write, 0x1016, 2, U32, 5 << 16 | 200)
    assert valve.read(0x1016, 1, U32) == PRODUCER << 16 | 200  # still watching the master


# ================================================================== 4. standard SDO answers


@pytest.mark.parametrize(("index", "sub"), [(0x1016, 5), (0x1029, 7), (0x6040, 3), (0x1017, 1), (0x1018, 5)])
def test_a_sub_index_that_does_not_exist_aborts_on_read(valve, index, sub):
    index_, sub_, code = abort_of(raw_sdo(valve, struct.pack("<BHB4x", 0x40, index, sub)))
    assert (index_, sub_, code) == (index, sub, ABORT_NO_SUB_INDEX)


def test_a_sub_index_that_does_not_exist_aborts_on_write_without_effect(valve):
    expect_abort(ABORT_NO_SUB_INDEX, valve.write, 0x6040, 3, U16, 1)
    assert valve.state() == "INIT"  # the write to 0x6040:03 did not act as a control word


def test_expedited_download_without_size_indication(valve):
    # 0x22: expedited, size not indicated: 4 data bytes, the U16 object takes its 2
    answer = raw_sdo(valve, struct.pack("<BHBI", 0x22, 0x1017, 0, 321))
    assert answer[0] == 0x60 and struct.unpack_from("<HB", answer, 1) == (0x1017, 0)
    assert valve.read(0x1017, 0, U16) == 321


@pytest.mark.parametrize(
    ("command", "index", "code"), [(0x2B, 0x1016, ABORT_TOO_SHORT), (0x23, 0x1017, ABORT_TOO_LONG)]
)
def test_a_size_indicated_that_is_not_the_objects_aborts(valve, command, index, code):
    sub = 1 if index == 0x1016 else 0
    before = valve.read(index, sub, U32 if index == 0x1016 else U16)
    assert abort_of(raw_sdo(valve, struct.pack("<BHBI", command, index, sub, 7))) == (index, sub, code)
    assert valve.read(index, sub, U32 if index == 0x1016 else U16) == before


@pytest.mark.parametrize("command", [0xE0, 0xA0, 0xC0])  # no service; block upload; block download
def test_an_unsupported_command_specifier_names_the_object_addressed(valve, command):
    valve.write(0x6040, 0, U16, 0x1)  # the previous transfer named 0x6040
    assert abort_of(raw_sdo(valve, struct.pack("<BHB4x", command, 0x1017, 0))) == (0x1017, 0, ABORT_COMMAND)


def test_segmented_upload_of_a_string(valve):
    name = valve.node.sdo.upload(0x1008, 0)
    assert len(name) > 4 and name.decode("ascii").startswith("drsc_rt")


def test_the_emcy_cob_id_is_rw(valve):
    assert valve.read(0x1014, 0, U32) == 0x80 + NODE
    valve.write(0x1014, 0, U32, PDO_NOT_VALID | 0x80 + NODE)  # EMCY not valid: none is sent
    valve.nmt(NMT_START)
    mark = valve.frames.mark()
    valve.rpdo1(0x7, 0)
    valve.network.send_message(0x200 + NODE, b"\x07")  # too short: a fault, its EMCY suppressed
    valve.sync(1)
    assert valve.state().startswith("FAULT")
    assert valve.frames.since(mark, COB_EMCY + NODE) == []


# ================================================================== 3. PDO semantics


def test_the_rpdo_received_last_acts_at_the_sync(valve):
    valve.write(0x1400, 5, U16, 0)
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["HOLD"])
    valve.rpdo1(0x7, 1000)
    valve.rpdo1(0x7, 5000)  # a PDO task faster than the SYNC: two in one period
    valve.barrier()
    assert valve.read(0x6300, 1, I16) == 0 and valve.state() == "HOLD"  # nothing acts before the SYNC
    valve.sync(1)
    assert valve.read(0x6300, 1, I16) == 5000 and valve.state() == "ACTIVE"
    assert valve.frames.since(0, COB_EMCY + NODE) == []  # and no fault


def _tpdo2_status_word(v, trans_type: int, inhibit_100us: int = 0, event_timer_ms: int = 0) -> int:
    cob = COB_TPDO2 + NODE
    v.write(0x1801, 1, U32, PDO_NOT_VALID | cob)
    v.write(0x1A01, 0, U8, 0)
    v.write(0x1A01, 1, U32, map_entry(0x6041, 0, 16))
    v.write(0x1A01, 0, U8, 1)
    v.write(0x1801, 2, U8, trans_type)
    v.write(0x1801, 3, U16, inhibit_100us)
    v.write(0x1801, 5, U16, event_timer_ms)
    v.write(0x1801, 1, U32, cob)
    return cob


def test_tpdo_type_0_is_sent_at_a_sync_after_a_change(valve):
    cob = _tpdo2_status_word(valve, 0)
    valve.nmt(NMT_START)
    mark = valve.frames.mark()
    valve.sync(5)
    assert len(valve.frames.since(mark, cob)) == 1  # the first (nothing sent before), then no change
    valve.control(0x1)  # INIT -> DISABLED: the status word changes
    mark = valve.frames.mark()
    time.sleep(QUIET_S)
    assert valve.frames.since(mark, cob) == []  # not before the SYNC
    valve.sync(3)
    frames = valve.frames.since(mark, cob)
    assert len(frames) == 1 and struct.unpack(U16, frames[0].data)[0] & 0xF == 0b1001


def test_tpdo_type_255_is_sent_on_a_change(valve):
    cob = _tpdo2_status_word(valve, 255)
    mark = valve.frames.mark()
    valve.nmt(NMT_START)
    assert valve.frames.wait_for(cob, since=mark) is not None  # at once in OPERATIONAL, without a SYNC
    time.sleep(QUIET_S)
    assert len(valve.frames.since(mark, cob)) == 1  # no change, no event timer: nothing more
    mark = valve.frames.mark()
    valve.control(0x1)  # INIT -> DISABLED, no SYNC
    changed = valve.frames.wait_for(cob, since=mark)
    assert changed is not None and struct.unpack(U16, changed.data)[0] & 0xF == 0b1001


def test_tpdo_type_255_event_timer(valve):
    cob = _tpdo2_status_word(valve, 255, event_timer_ms=100)
    mark = valve.frames.mark()
    valve.nmt(NMT_START)
    time.sleep(0.65)
    periodic = valve.frames.since(mark, cob)
    gaps = [b.t - a.t for a, b in zip(periodic, periodic[1:], strict=False)]
    assert len(periodic) >= 4 and min(gaps) >= 0.09, gaps  # every 100 ms with no change, never sooner


def test_tpdo_type_254_waits_for_its_inhibit_time(valve):
    cob = _tpdo2_status_word(valve, 254, inhibit_100us=4000)  # 400 ms
    valve.nmt(NMT_START)
    first = valve.frames.wait_for(cob)
    assert first is not None
    after_first = valve.frames.mark()
    valve.control(0x1, 0x3)  # two changes at once
    second = valve.frames.wait_for(cob, since=after_first, timeout=WAIT_S)
    assert second is not None and second.t - first.t >= 0.4  # not within the inhibit time
    assert struct.unpack(U16, second.data)[0] & 0xF == 0b1011  # the data at the time it was sent: HOLD


def test_cob_id_bits_31_and_30_read_back_29_is_refused(valve):
    value = PDO_NOT_VALID | 0x40000000 | (COB_TPDO2 + NODE)
    valve.write(0x1801, 1, U32, value)
    assert valve.read(0x1801, 1, U32) == value
    expect_abort(ABORT_VALUE_RANGE, valve.write, 0x1801, 1, U32, value | 0x20000000)
    assert valve.read(0x1801, 1, U32) == value


# ================================================================== 2. the master's cycle


@pytest.mark.parametrize(("period_us", "accepted"), [(100, True), (2000, True), (10000, True), (100000, True),
                                                     (99, False), (100001, False)])  # fmt: skip
def test_communication_cycle_period_range(valve, period_us, accepted):
    if accepted:
        valve.write(0x1006, 0, U32, period_us)
        assert valve.read(0x1006, 0, U32) == period_us
    else:
        expect_abort(ABORT_VALUE_RANGE, valve.write, 0x1006, 0, U32, period_us)


def _position_after(period_us: int, syncs: int) -> int:
    """A fresh valve, ACTIVE at 25 % for ``syncs`` SYNCs of 0x1006 = ``period_us``: the position, counts."""
    import can

    channel = f"cia301-cycle-{period_us}-{time.monotonic_ns()}"
    drive_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    master = K.Master(can.Bus(interface="virtual", channel=channel, receive_own_messages=False))
    drive = K.DriveThread(drive_bus, NODE)
    try:
        drive.start()
        assert master.frames.wait_for(COB_HEARTBEAT + NODE) is not None
        master.write(0x1006, 0, U32, period_us)
        master.write(0x1400, 5, U16, 0)
        start = master.position()
        master.nmt(NMT_START)
        master.control(*PATH_TO["ACTIVE"])
        master.write(0x6300, 1, I16, 4096)
        master.sync(syncs)
        return master.position() - start
    finally:
        drive.stop()
        master.close()
        drive_bus.shutdown()


def test_the_plant_advances_the_configured_period_per_sync():
    """Lockstep: 20 SYNCs of 10 ms move the axis as 200 SYNCs of 1 ms do (the same 0.2 s of plant time)."""
    slow = _position_after(10_000, 21)
    fast = _position_after(1_000, 201)
    assert abs(fast) > 50_000  # > 5 mm: the comparison can fail
    assert abs(slow - fast) <= 0.01 * abs(fast), (slow, fast)
    two_ms = _position_after(2_000, 101)
    assert abs(two_ms - fast) <= 0.01 * abs(fast), (two_ms, fast)


class _Bus:
    """Frames a DriveNode sends, kept (the drive is driven by hand: ``handle``)."""

    def __init__(self):
        self.sent = []

    def send(self, msg):
        self.sent.append(msg)


def _drive_by_hand(timing: str, clock):
    from hil.drive import DriveNode

    a = K._drive_args()
    return DriveNode(
        _Bus(),
        NODE,
        a["plant_params"],
        a["x0_mm"],
        dt_s=a["dt_s"],
        substeps=a["substeps"],
        full_scale_v=a["full_scale_v"],
        clock=clock,
        timing=timing,
    )


def _frame(cob: int, data: bytes):
    import can

    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


def _sdo_write(drive, index: int, sub: int, fmt: str, value: int) -> None:
    size = struct.calcsize(fmt)
    request = struct.pack("<BHB", 0x23 | (4 - size) << 2, index, sub) + struct.pack(fmt, value).ljust(4, b"\0")
    drive.handle(_frame(COB_SDO_RX + NODE, request))
    assert drive.bus.sent[-1].data[0] == 0x60, bytes(drive.bus.sent[-1].data).hex()


def test_realtime_timing_advances_the_plant_by_the_time_between_syncs():
    """timing="elapsed" (`hil drive --mode realtime`): SYNCs at irregular times over 0.2 s move the axis as 200
    lockstep SYNCs of 1 ms do; a drive clock that is only read, so the test is deterministic."""
    now = [0.0]
    ends = {}
    for timing in ("elapsed", "period"):
        now[0] = 0.0
        d = _drive_by_hand(timing, lambda: now[0])
        _sdo_write(d, 0x1400, 5, U16, 0)
        start = d.position
        d.handle(_frame(0, bytes([NMT_START, NODE])))
        for cw in PATH_TO["ACTIVE"]:
            _sdo_write(d, 0x6040, 0, U16, cw)
        _sdo_write(d, 0x6300, 1, I16, 4096)
        steps = [0.001] * 201 if timing == "period" else [0.0005, 0.004, 0.0025, 0.003] * 20 + [0.0]  # 0.2 s
        for k, step in enumerate(steps):
            d.handle(_frame(0x80, bytes([k % 240 + 1])))
            now[0] += step
        ends[timing] = d.position - start
    print(f"0.2 s at 25 %: lockstep {ends['period'] * 1e-4:.4f} mm, realtime {ends['elapsed'] * 1e-4:.4f} mm")
    assert abs(ends["period"]) > 50_000  # > 5 mm moved
    assert abs(ends["elapsed"] - ends["period"]) <= 0.01 * abs(ends["period"]), ends


@pytest.mark.parametrize(("behaviour", "state"), [(0, HB_PRE_OPERATIONAL), (2, 0x04)])
def test_error_behaviour_stopped_applies_from_pre_operational_too(valve, behaviour, state):
    """CiA 301 0x1029: 0 = to pre-operational only if OPERATIONAL; 2 = to stopped from any state."""
    valve.write(0x1017, 0, U16, 20)
    valve.write(0x1029, 1, U8, behaviour)
    valve.write(0x1016, 1, U32, PRODUCER << 16 | 50)
    valve.control(*PATH_TO["HOLD"])
    mark = valve.frames.mark()
    valve.heartbeat()
    assert valve.emcy(0x8130, since=mark) is not None  # the master's heartbeat lost, in pre-operational
    after = valve.frames.mark()
    time.sleep(0.1)
    assert set(valve.heartbeat_states(after)) == {state}
