"""CiA 301 / CiA 408 conformance of the emulated valve (hil.drive.DriveNode), tested as a CANopen master meets a valve.

The master side is python ``canopen`` (``Network`` + ``RemoteNode``: SDO
client, NMT, ``node.tpdo``/``node.rpdo`` with ``read()``/``save()``, SYNC) with
an object dictionary written here from the standards, not from hil/: the test
configures only standard objects and expects only what the standards (or,
where they leave a choice, the emulator's documented choices) say.

Sources of every expectation:

* CiA 301 (CANopen application layer): NMT states and services, boot-up
  0x700+n [0x00], heartbeat producer 0x1017 / consumer 0x1016, PDO
  communication 0x1400/0x1800 (COB-ID bit 31 = PDO not valid, transmission
  type 1..240 = every n-th SYNC, sub 5 event timer) and mapping 0x1600/0x1A00
  (entry = index << 16 | sub << 8 | bits; the 5-step mapping procedure:
  invalidate, sub0 = 0, entries, sub0 = n, validate), error behaviour 0x1029,
  EMCY 0x80+n (u16 code, u8 error register 0x1001, 5 bytes), SDO abort codes.
* CiA 408 (fluid power) as documented in full by the Moog ACV CANopen manual
  B99224-DV018-D-211 (Rev. A, 2018), chapter 5.2 "Device state machine":
  figure 19 (states and status words RMHD), 5.2.1 (what each state does with
  the spool), 5.2.2.1 (transitions caused by the control word; "every
  transition between the actual state and the requested state will be
  processed"), 5.2.2.3 (TR8: a fault in INIT/DISABLED is redirected to
  FAULT_DISABLED; TR9 FAULT_REACTION -> FAULT_HOLD; TR10/TR11 on a rising edge
  of R), 5.2.3 (status bit 10 limit touched), 6.2.3.3 (0x6314 hold setpoint
  acts in HOLD and FAULT_HOLD), 7.2.2 (16384 = 100 %).

The emulator's documented choices where the standards leave one: FAULT_REACTION
is instantaneous; the fail-safe spool position is 0; only device mode 1 and
control modes 1/2 exist; 0x1029:01 = 0 by default; the TPDO transmission
types 241..253 are refused (0x06090030; 0, 1..240, 254, 255 are CiA 301's
and supported); the plant advances the communication cycle period 0x1006
(the scenario's period while it is 0) per SYNC in NMT OPERATIONAL only; the
watchdogs and the mapping are written in pre-operational (refused in
OPERATIONAL, tests/test_cia301_device.py).

The drive runs on python-can's in-process virtual bus, polled by one
background thread (the drive is single-threaded); the master's SDO round trip
after a burst of frames is the barrier that says the drive has handled them
(one bus, one queue, handled in order). Waits are generous and a timeout of T
may be detected late, never early: no assert is tighter than that.

The master-side helpers (``Master``, the ``check_*`` functions) import no
numba; tests/test_hil_vcan.py reuses them against a drive in another process.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import os
import struct
import threading
import time
from typing import NamedTuple

import can
import canopen
import pytest
from canopen import objectdictionary as cod
from canopen.sdo import SdoAbortedError

from hil.testing import no_bus_leak  # noqa: F401  (autouse)

NODE = 3  # not 1: a node id hard-wired anywhere shows up in the COB-IDs
PRODUCER = 0x20  # node id of the heartbeat producer the drive is told to consume (the "master")

# ------------------------------------------------------------------ CiA 301 numbers

NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION = 0x01, 0x02, 0x80, 0x81, 0x82
HB_BOOTUP, HB_STOPPED, HB_OPERATIONAL, HB_PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
COB_SYNC = 0x080
COB_EMCY = 0x080  # + node id
COB_TPDO1, COB_TPDO2 = 0x180, 0x280  # + node id (predefined connection set)
COB_RPDO1, COB_RPDO2 = 0x200, 0x300
COB_HEARTBEAT = 0x700  # + node id
PDO_NOT_VALID = 0x80000000  # COB-ID bit 31
SYNC_COUNTER_MAX = 240  # CiA 301 0x1019: the counter runs 1..overflow value

ABORT_READ_ONLY = 0x06010002
ABORT_NO_OBJECT = 0x06020000
ABORT_NO_SUB_INDEX = 0x06090011
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_VALUE_RANGE = 0x06090030
ABORT_DEVICE_STATE = 0x08000022

EMCY_HEARTBEAT = 0x8130  # life guard / heartbeat error
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_PDO_LENGTH = 0x8210  # PDO not processed due to length error
EMCY_RESET = 0x0000
ERR_REG_GENERIC, ERR_REG_COMMUNICATION = 0x01, 0x10  # 0x1001 bits 0 and 4

U8, U16, U32, I8, I16, I32 = "<B", "<H", "<I", "<b", "<h", "<i"

# ------------------------------------------------------------------ CiA 408 numbers (Moog B99224-DV018-D-211 5.2)

# status word 0x6041 bits 3..0 = R M H D (figure 19)
STATES = {
    0b0000: "NOT_READY",
    0b1000: "INIT",
    0b1001: "DISABLED",
    0b1011: "HOLD",
    0b1111: "ACTIVE",
    0b0111: "FAULT_REACTION",
    0b0011: "FAULT_HOLD",
    0b0001: "FAULT_DISABLED",
}
STATUS_LIMIT_TOUCHED = 1 << 10  # 5.2.3, 7.2.3
FULL_SCALE = 16384  # INT16 counts = 100 % (7.2.2)
POSITION_INCREMENT_MM = 1e-4  # 0x6601 axis position actual: 0.1 um per increment (emulator's fixed scaling)

# control words that walk from INIT to each state one transition at a time
PATH_TO = {"INIT": (), "DISABLED": (0x1,), "HOLD": (0x1, 0x3), "ACTIVE": (0x1, 0x3, 0x7)}

WAIT_S = 5.0  # for something that must happen: generous, the machine is shared
QUIET_S = 0.3  # a window in which something must not happen
SETTLE_SYNCS = 80  # 80 ms of plant time: the 2nd-order spool (185 Hz) settles in well under that


def map_entry(index: int, subindex: int, bits: int) -> int:
    """A CiA 301 PDO mapping entry: index << 16 | sub-index << 8 | length in bits."""
    return index << 16 | subindex << 8 | bits


def state_of(status_word: int) -> str:
    return STATES.get(status_word & 0xF, f"unknown RMHD={status_word & 0xF:04b}")


# ------------------------------------------------------------------ the master's object dictionary


def _var(name, index, subindex, data_type, access="rw", default=0) -> cod.ODVariable:
    var = cod.ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.default = default
    return var


def _record(name, index, *members: tuple) -> cod.ODRecord:
    rec = cod.ODRecord(name, index)
    rec.add_member(_var(f"{name} highest sub-index", index, 0, cod.UNSIGNED8, "ro", max(m[1] for m in members)))
    for sub_name, sub, data_type, access in members:
        rec.add_member(_var(sub_name, index, sub, data_type, access))
    return rec


def master_od(node_id: int) -> cod.ObjectDictionary:
    """The objects this master uses, typed as CiA 301 / CiA 408 define them (what a master's EDS for any CiA 408
    valve with two RPDOs and two TPDOs would hold)."""
    od = cod.ObjectDictionary()
    od.node_id = node_id
    od.add_object(_var("Device type", 0x1000, 0, cod.UNSIGNED32, "ro"))
    od.add_object(_var("Error register", 0x1001, 0, cod.UNSIGNED8, "ro"))
    od.add_object(_record("Consumer heartbeat time", 0x1016, ("Consumer heartbeat time 1", 1, cod.UNSIGNED32, "rw")))
    od.add_object(_var("Producer heartbeat time", 0x1017, 0, cod.UNSIGNED16))
    od.add_object(_record("Error behaviour", 0x1029, ("Communication error", 1, cod.UNSIGNED8, "rw")))
    for n in range(2):
        rx_com = (("COB-ID", 1, cod.UNSIGNED32, "rw"), ("Transmission type", 2, cod.UNSIGNED8, "rw"))
        rx_com += (("Event timer", 5, cod.UNSIGNED16, "rw"),)
        od.add_object(_record(f"RPDO{n + 1} communication parameter", 0x1400 + n, *rx_com))
        tx_com = rx_com[:2] + (("Inhibit time", 3, cod.UNSIGNED16, "rw"), ("Event timer", 5, cod.UNSIGNED16, "rw"))
        od.add_object(_record(f"TPDO{n + 1} communication parameter", 0x1800 + n, *tx_com))
        entries = tuple((f"Mapping entry {i}", i, cod.UNSIGNED32, "rw") for i in range(1, 9))
        for base, kind in ((0x1600, "RPDO"), (0x1A00, "TPDO")):
            rec = _record(f"{kind}{n + 1} mapping parameter", base + n, *entries)
            rec[0].access_type = "rw"
            od.add_object(rec)
    od.add_object(_var("Control word", 0x6040, 0, cod.UNSIGNED16))
    od.add_object(_var("Status word", 0x6041, 0, cod.UNSIGNED16, "ro"))
    od.add_object(_var("Device mode", 0x6042, 0, cod.INTEGER8))
    od.add_object(_var("Control mode", 0x6043, 0, cod.INTEGER8))
    od.add_object(_record("Spool position setpoint", 0x6300, ("Spool setpoint", 1, cod.INTEGER16, "rw")))
    od.add_object(_record("Spool position actual", 0x6301, ("Spool actual", 1, cod.INTEGER16, "ro")))
    od.add_object(_record("Spool hold setpoint", 0x6314, ("Spool hold setpoint", 1, cod.INTEGER16, "rw")))
    od.add_object(_record("Axis position actual", 0x6601, ("Axis position actual", 1, cod.INTEGER32, "ro")))
    return od


# ------------------------------------------------------------------ the master


class Frame(NamedTuple):
    t: float  # time.monotonic() at reception, s
    cob_id: int
    data: bytes


class FrameLog(can.Listener):
    """Every frame the master receives, with the reception time (monotonic, s)."""

    def __init__(self) -> None:
        self._frames: list[Frame] = []
        self._cond = threading.Condition()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame:
            return
        with self._cond:
            self._frames.append(Frame(time.monotonic(), msg.arbitration_id, bytes(msg.data)))
            self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return len(self._frames)

    def since(self, mark: int = 0, cob_id: int | None = None) -> list[Frame]:
        with self._cond:
            return [f for f in self._frames[mark:] if cob_id is None or f.cob_id == cob_id]

    def wait_for(self, cob_id: int, match=None, since: int = 0, timeout: float = WAIT_S) -> Frame | None:
        """The first frame on ``cob_id`` (for which ``match(frame)`` is true) from index ``since``, or None."""
        deadline = time.monotonic() + timeout
        i = since
        with self._cond:
            while True:
                for f in self._frames[i:]:
                    if f.cob_id == cob_id and (match is None or match(f)):
                        return f
                i = len(self._frames)
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)


class Master:
    """A CANopen master for one valve: canopen ``Network`` and ``RemoteNode`` on ``bus``, a log of received frames.

    Owns ``bus`` (closed by ``close``). Only CiA 301 / CiA 408 objects are used.
    """

    def __init__(self, bus: can.BusABC, node_id: int = NODE, sdo_timeout_s: float = 2.0) -> None:
        self.node_id = node_id
        self.frames = FrameLog()
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05  # its thread stops within this at disconnect (default 1 s)
        self.network.listeners.append(self.frames)
        self.node = canopen.RemoteNode(node_id, master_od(node_id))
        self.node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
        self.network.add_node(self.node)
        self.network.connect()
        self._sync_counter = 0
        self._rpdo_read = False

    def close(self) -> None:
        self.network.disconnect()

    # -- SDO, typed by struct format (U16, I32, ...)
    def read(self, index: int, subindex: int, fmt: str) -> int:
        return struct.unpack_from(fmt, self.node.sdo.upload(index, subindex))[0]

    def write(self, index: int, subindex: int, fmt: str, value: int) -> None:
        self.node.sdo.download(index, subindex, struct.pack(fmt, value))

    def barrier(self) -> None:
        """One SDO round trip: the drive has handled every frame sent before this."""
        self.node.sdo.upload(0x1000, 0)

    # -- CiA 408 device control
    def status(self) -> int:
        return self.read(0x6041, 0, U16)

    def state(self) -> str:
        return state_of(self.status())

    def control(self, *words: int) -> str:
        """Write each control word 0x6040 in turn (SDO); the state read back from the status word 0x6041."""
        for cw in words:
            self.write(0x6040, 0, U16, cw)
        return self.state()

    def spool(self) -> int:
        return self.read(0x6301, 1, I16)

    def position(self) -> int:
        return self.read(0x6601, 1, I32)

    # -- NMT, SYNC, PDO, heartbeat
    def nmt(self, command: int, barrier: bool = True) -> None:
        self.node.nmt.send_command(command)
        if barrier:
            self.barrier()

    def sync(self, n: int = 1, barrier: bool = True) -> None:
        """``n`` SYNCs with the CiA 301 counter (1..240, wrapping), then (by default) the SDO barrier."""
        for _ in range(n):
            self._sync_counter = self._sync_counter % SYNC_COUNTER_MAX + 1
            self.network.sync.transmit(self._sync_counter)
        if barrier:
            self.barrier()

    def read_rpdo1(self) -> canopen.pdo.PdoMap:
        """canopen's RPDO1 object, its configuration read from the device (by SDO) the first time."""
        rpdo = self.node.rpdo[1]
        if not self._rpdo_read:
            rpdo.read()
            self._rpdo_read = True
        return rpdo

    def rpdo1(self, control_word: int, setpoint: int) -> None:
        """RPDO1 through canopen's RPDO object, mapped as the device reports."""
        rpdo = self.read_rpdo1()
        rpdo[0x6040].raw = control_word
        rpdo[0x6300].raw = setpoint
        rpdo.transmit()

    def heartbeat(self, state: int = HB_OPERATIONAL) -> float:
        """One heartbeat of the producer PRODUCER; the monotonic time just before it was sent."""
        t = time.monotonic()
        self.network.send_message(COB_HEARTBEAT + PRODUCER, bytes([state]))
        return t

    @contextlib.contextmanager
    def heartbeats(self, period_s: float = 0.02):
        """PRODUCER's heartbeats every ``period_s`` while inside (one sent and handled before)."""
        self.heartbeat()
        self.barrier()
        task = self.network.send_periodic(COB_HEARTBEAT + PRODUCER, bytes([HB_OPERATIONAL]), period_s)
        try:
            yield
        finally:
            task.stop()

    def emcy(self, code: int, since: int = 0, timeout: float = WAIT_S) -> Frame | None:
        return self.frames.wait_for(
            COB_EMCY + self.node_id, lambda f: struct.unpack_from(U16, f.data)[0] == code, since, timeout
        )

    def heartbeat_states(self, since: int = 0) -> list[int]:
        return [f.data[0] for f in self.frames.since(since, COB_HEARTBEAT + self.node_id)]

    def wait_heartbeat(self, state: int, since: int = 0, timeout: float = WAIT_S) -> Frame | None:
        return self.frames.wait_for(COB_HEARTBEAT + self.node_id, lambda f: f.data == bytes([state]), since, timeout)


def expect_abort(codes: int | set[int], fn, *args) -> int:
    """Call ``fn(*args)``; it must raise an SDO abort with one of ``codes``. The code."""
    codes = {codes} if isinstance(codes, int) else codes
    with pytest.raises(SdoAbortedError) as info:
        fn(*args)
    assert info.value.code in codes, f"abort 0x{info.value.code:08X}, expected {', '.join(f'0x{c:08X}' for c in codes)}"
    return info.value.code


# ------------------------------------------------------------------ checks shared with tests/test_hil_vcan.py


def check_boot_up(master: Master, timeout_s: float = WAIT_S) -> None:
    """CiA 301: the boot-up message 0x700+n [0x00] is the node's first word; it is then pre-operational."""
    boot = master.frames.wait_for(COB_HEARTBEAT + master.node_id, timeout=timeout_s)
    assert boot is not None, "no boot-up message"
    assert boot.data == bytes([HB_BOOTUP])
    first = master.frames.since(0)[0]
    assert first.cob_id == COB_HEARTBEAT + master.node_id, f"first frame 0x{first.cob_id:03X} before the boot-up"


def check_state_walk(master: Master) -> None:
    """CiA 408 TR2, TR3, TR4 by SDO: INIT -> DISABLED -> HOLD -> ACTIVE."""
    assert master.state() == "INIT"
    assert master.control(0x1) == "DISABLED"
    assert master.control(0x3) == "HOLD"
    assert master.control(0x7) == "ACTIVE"


def remap_tpdo1_to_position(master: Master) -> None:
    """CiA 301 remapping with canopen's own procedure: read, edit, save."""
    tpdo = master.node.tpdo[1]
    tpdo.read()
    assert tpdo.enabled and tpdo.cob_id == COB_TPDO1 + master.node_id
    tpdo.clear()
    tpdo.add_variable(0x6601, 1)
    tpdo.trans_type = 1
    tpdo.save()


def check_tpdo1_carries_position_only(master: Master, timeout_s: float = WAIT_S) -> None:
    """After remap_tpdo1_to_position and NMT start: each SYNC gives a 4-byte TPDO1 holding 0x6601:01."""
    assert master.read(0x1A00, 0, U8) == 1 and master.read(0x1A00, 1, U32) == map_entry(0x6601, 1, 32)
    mark = master.frames.mark()
    master.sync(1, barrier=False)
    frame = master.frames.wait_for(COB_TPDO1 + master.node_id, since=mark, timeout=timeout_s)
    assert frame is not None, "no TPDO1 after SYNC"
    assert len(frame.data) == 4
    assert struct.unpack(I32, frame.data)[0] == master.position()  # pre-SYNC: nothing moves between the two


def check_rpdo_timeout(
    master: Master, event_timer_ms: int, rpdo_period_s: float, timeout_s: float = WAIT_S, read_state: bool = True
) -> None:
    """CiA 301 RPDO event timer as a receive deadline: RPDOs every ``rpdo_period_s`` keep the drive ACTIVE; none
    for longer than ``event_timer_ms`` -> EMCY 0x8250 (error register bits 0 and 4), FAULT_HOLD (read back by SDO
    if ``read_state``), and with 0x1029:01 at its default 0 NMT pre-operational (seen in the heartbeats, so 0x1017
    must be set)."""
    master.nmt(NMT_PRE_OPERATIONAL)  # the event timer is a safety object: writable in pre-operational only
    master.write(0x1400, 5, U16, event_timer_ms)
    master.nmt(NMT_START)
    for _ in range(5):
        master.rpdo1(0x7, 0)
        master.sync(1, barrier=False)
        time.sleep(rpdo_period_s)
    assert master.state() == "ACTIVE"
    mark = master.frames.mark()
    last_rpdo = time.monotonic()
    master.rpdo1(0x7, 0)
    master.sync(1, barrier=False)
    emcy = master.emcy(EMCY_RPDO_TIMEOUT, since=mark, timeout=timeout_s + event_timer_ms / 1e3)
    assert emcy is not None, "no EMCY 0x8250 after the RPDOs stopped"
    assert emcy.t - last_rpdo >= event_timer_ms / 1e3, "RPDO timeout detected early"
    assert emcy.data[2] & (ERR_REG_GENERIC | ERR_REG_COMMUNICATION) == ERR_REG_GENERIC | ERR_REG_COMMUNICATION
    assert master.wait_heartbeat(HB_PRE_OPERATIONAL, since=mark, timeout=timeout_s) is not None
    if read_state:
        assert master.state() == "FAULT_HOLD"


# ------------------------------------------------------------------ the drive under test, in this process

_CHANNELS = itertools.count(1)


@functools.lru_cache(maxsize=1)
def _drive_args() -> dict:
    """DriveNode's arguments for axis 1 of path1, as hil.run.make_drives builds them (imports numba)."""
    import hil.run
    from drsc_rt import scenario as S
    from plant.model import axis_params

    resolved = hil.run.prepare(S.resolve(S.load("path1")))
    sc = resolved["scenario"]
    return {
        "plant_params": axis_params("plant.axis1", resolved["plant"]["axis1"]),
        "x0_mm": resolved["path"]["start_mm"],
        "dt_s": sc["dt_s"],
        "substeps": sc["substeps"],
        "full_scale_v": resolved["plant"]["axis1"]["command_max_v"],
    }


class DriveThread:
    """One DriveNode on ``bus``, started and polled by its own thread (the only one that touches it)."""

    def __init__(self, bus: can.BusABC, node_id: int) -> None:
        from hil.drive import DriveNode

        a = _drive_args()
        self.drive = DriveNode(
            bus,
            node_id,
            a["plant_params"],
            a["x0_mm"],
            dt_s=a["dt_s"],
            substeps=a["substeps"],
            full_scale_v=a["full_scale_v"],
        )
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"drive-node-{node_id}", daemon=True)

    def _run(self) -> None:
        try:
            self.drive.start()
            while not self._stop.is_set():
                self.drive.poll(0.005)
        except BaseException as exc:  # reported by stop(): a test must not pass over a crashed drive
            self.error = exc

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


@pytest.fixture
def valve():
    """A booted drive (node NODE) on a private virtual channel and the master talking to it."""
    channel = f"cia408-{os.getpid()}-{next(_CHANNELS)}"
    drive_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    master = drive = None
    try:
        master = Master(can.Bus(interface="virtual", channel=channel, receive_own_messages=False))
        drive = DriveThread(drive_bus, NODE)
        drive.start()
        if master.frames.wait_for(COB_HEARTBEAT + NODE, timeout=WAIT_S) is None:
            pytest.fail(f"drive node {NODE} sent no boot-up message within {WAIT_S} s", pytrace=False)
        yield master
    finally:
        if drive is not None:
            drive.stop()
        if master is not None:
            master.close()
        drive_bus.shutdown()
    if drive is not None and drive.error is not None:
        raise drive.error


def heartbeat_fault(v: Master, time_ms: int = 200, configured: bool = False) -> Frame:
    """Consumer heartbeat 0x1016:01 = PRODUCER << 16 | time_ms (written here unless ``configured``: it is writable
    in pre-operational only), one heartbeat to start the monitoring, then none: the EMCY 0x8130 frame."""
    if configured:
        assert v.read(0x1016, 1, U32) == PRODUCER << 16 | time_ms
    else:
        v.write(0x1016, 1, U32, PRODUCER << 16 | time_ms)
    mark = v.frames.mark()
    v.heartbeat()
    emcy = v.emcy(EMCY_HEARTBEAT, since=mark, timeout=WAIT_S + time_ms / 1e3)
    assert emcy is not None, "no EMCY 0x8130 after the heartbeats stopped"
    return emcy


# ================================================================== 1. boot


def test_boot_up_message_is_the_first_frame(valve):
    check_boot_up(valve)


def test_boots_pre_operational(valve):
    valve.write(0x1017, 0, U16, 20)
    mark = valve.frames.mark()
    assert valve.wait_heartbeat(HB_PRE_OPERATIONAL, since=mark) is not None
    assert set(valve.heartbeat_states(mark)) == {HB_PRE_OPERATIONAL}


def test_device_type_is_cia408(valve):
    assert valve.read(0x1000, 0, U32) & 0xFFFF == 408


def test_sdo_aborts_for_a_missing_object_or_sub_index(valve):
    expect_abort(ABORT_NO_OBJECT, valve.read, 0x6123, 0, U16)
    expect_abort(ABORT_NO_SUB_INDEX, valve.read, 0x6300, 5, I16)


def test_boots_in_device_state_init(valve):
    assert valve.status() & 0xF == 0b1000


# ================================================================== 2. device state machine


TRANSITIONS = [
    # start state, control word written, state expected (Moog 5.2.2.1: every transition that applies, in one go)
    ("INIT", 0x1, "DISABLED"),  # TR2
    ("INIT", 0x3, "HOLD"),  # TR2 TR3
    ("INIT", 0x7, "ACTIVE"),  # TR2 TR3 TR4
    ("INIT", 0x9, "DISABLED"),  # TR2: R means nothing outside the fault states
    ("INIT", 0x2, "INIT"),  # no TR: TR2 needs D
    ("INIT", 0x6, "INIT"),  # no TR
    ("DISABLED", 0x3, "HOLD"),  # TR3
    ("DISABLED", 0x7, "ACTIVE"),  # TR3 TR4
    ("DISABLED", 0x0, "INIT"),  # TR7
    ("DISABLED", 0x5, "DISABLED"),  # no TR: TR3 needs H, TR7 needs M=H=D=0
    ("DISABLED", 0x2, "DISABLED"),  # no TR
    ("HOLD", 0x7, "ACTIVE"),  # TR4
    ("HOLD", 0x1, "DISABLED"),  # TR6
    ("HOLD", 0x0, "INIT"),  # TR6 TR7
    ("HOLD", 0x5, "HOLD"),  # no TR: TR4 needs H, TR6 needs M=0
    ("HOLD", 0x6, "HOLD"),  # no TR
    ("HOLD", 0xB, "HOLD"),  # R outside the fault states
    ("ACTIVE", 0x3, "HOLD"),  # TR5
    ("ACTIVE", 0x1, "DISABLED"),  # TR5 TR6
    ("ACTIVE", 0x0, "INIT"),  # TR5 TR6 TR7
    ("ACTIVE", 0x2, "HOLD"),  # TR5 only: TR6 needs H=0
    ("ACTIVE", 0xF, "ACTIVE"),  # R outside the fault states
]


@pytest.mark.parametrize(
    ("start", "cw", "expected"), TRANSITIONS, ids=[f"{s}-cw{cw:X}-{e}" for s, cw, e in TRANSITIONS]
)
def test_control_word_transitions(valve, start, cw, expected):
    assert valve.control(*PATH_TO[start]) == start
    assert valve.control(cw) == expected
    assert valve.read(0x6040, 0, U16) == cw


def test_state_walk_by_sdo_in_operational(valve):
    valve.nmt(NMT_START)
    check_state_walk(valve)
    assert valve.control(0x3, 0x1, 0x0) == "INIT"  # TR5, TR6, TR7 back down


def test_rpdo1_control_word_acts_from_the_next_sync(valve):
    """CiA 301 transmission type 1: an RPDO received between SYNC k and k+1 is applied at SYNC k+1."""
    assert valve.read(0x1400, 2, U8) == 1
    valve.nmt(NMT_START)
    valve.rpdo1(0x1, 0)
    valve.barrier()
    assert valve.state() == "INIT"
    valve.sync()
    assert valve.state() == "DISABLED"
    valve.rpdo1(0x7, 0)
    valve.sync()
    assert valve.state() == "ACTIVE"


def test_rpdo_is_ignored_in_pre_operational(valve):
    valve.rpdo1(0x7, 0)
    valve.sync()
    assert valve.state() == "INIT"


FAULTS = [
    # state at the fault, state after it (TR8 + TR9, redirected to FAULT_DISABLED from INIT/DISABLED: Moog 5.2.2.3)
    ("INIT", "FAULT_DISABLED"),
    ("DISABLED", "FAULT_DISABLED"),
    ("HOLD", "FAULT_HOLD"),
    ("ACTIVE", "FAULT_HOLD"),
]


@pytest.mark.parametrize(("start", "expected"), FAULTS, ids=[s for s, _ in FAULTS])
def test_fault_reaction_target_depends_on_the_state(valve, start, expected):
    valve.control(*PATH_TO[start])
    heartbeat_fault(valve)
    assert valve.status() & 0xF == {"FAULT_HOLD": 0b0011, "FAULT_DISABLED": 0b0001}[expected]


FAULT_EXITS = [
    # state at the fault, control words written once the cause is gone, state expected
    ("ACTIVE", (0x1,), "FAULT_DISABLED"),  # TR15
    ("HOLD", (0x7,), "FAULT_HOLD"),  # the control word does not raise a fault state (Moog 5.2.1 FAULT_REACTION)
    ("ACTIVE", (0x3, 0xB), "HOLD"),  # TR11: rising edge of R with 1011
    ("HOLD", (0x3, 0xB), "HOLD"),  # TR11
    ("ACTIVE", (0x1, 0x9), "DISABLED"),  # TR15, then TR10
    ("DISABLED", (0x1, 0x9), "DISABLED"),  # TR10: rising edge of R with 1001
    ("INIT", (0x1, 0x9), "DISABLED"),  # TR10
    ("DISABLED", (0x7,), "FAULT_DISABLED"),  # no TR without R
    ("DISABLED", (0x3,), "FAULT_DISABLED"),  # no TR without R
]


@pytest.mark.parametrize(
    ("start", "words", "expected"),
    FAULT_EXITS,
    ids=[f"{s}-{'-'.join(f'{w:X}' for w in ws)}-{e}" for s, ws, e in FAULT_EXITS],
)
def test_fault_state_transitions(valve, start, words, expected):
    valve.control(*PATH_TO[start])
    heartbeat_fault(valve)
    with valve.heartbeats():
        assert valve.control(*words) == expected


def test_fault_reset_sends_emcy_error_reset_and_clears_the_error_register(valve):
    valve.control(*PATH_TO["ACTIVE"])
    heartbeat_fault(valve)
    err = ERR_REG_GENERIC | ERR_REG_COMMUNICATION
    assert valve.read(0x1001, 0, U8) & err == err
    with valve.heartbeats():
        mark = valve.frames.mark()
        assert valve.control(0x3, 0xB) == "HOLD"
        reset = valve.emcy(EMCY_RESET, since=mark)
        assert valve.read(0x1001, 0, U8) == 0
    assert reset is not None, "no EMCY 0x0000 (error reset) when the fault was reset"


def test_reset_while_the_cause_persists_does_nothing_and_r_held_high_is_no_edge(valve):
    valve.control(*PATH_TO["ACTIVE"])
    heartbeat_fault(valve)
    assert valve.control(0x3, 0xB) == "FAULT_HOLD"  # no heartbeat yet: the cause persists
    with valve.heartbeats():
        time.sleep(0.1)
        assert valve.state() == "FAULT_HOLD"  # the heartbeat coming back clears nothing by itself
        assert valve.control(0xB) == "FAULT_HOLD"  # R still 1: no rising edge
        assert valve.control(0x3, 0xB) == "HOLD"  # TR11


def test_r_held_through_the_fault_is_no_edge(valve):
    assert valve.control(0x1, 0x3, 0x7, 0xF) == "ACTIVE"
    heartbeat_fault(valve)
    with valve.heartbeats():
        assert valve.control(0xB) == "FAULT_HOLD"
        assert valve.control(0x3, 0xB) == "HOLD"


# ================================================================== 3. spool, modes, axis


def test_hold_setpoint_defaults_to_zero(valve):
    assert valve.read(0x6314, 1, I16) == 0


def _near(actual: int, expected: int, tol: int = FULL_SCALE // 50) -> bool:
    return abs(actual - expected) <= tol  # 2 % of the valve's opening


@pytest.mark.parametrize("setpoint", [4096, -8192])
def test_spool_follows_the_setpoint_in_active(valve, setpoint):
    valve.nmt(NMT_START)
    assert valve.control(*PATH_TO["ACTIVE"]) == "ACTIVE"
    valve.write(0x6300, 1, I16, setpoint)
    valve.sync(SETTLE_SYNCS)
    assert _near(valve.spool(), setpoint), valve.spool()


@pytest.mark.parametrize("cw", [0x1, 0x0], ids=["DISABLED", "INIT"])
def test_spool_fail_safe_in_disabled_and_init(valve, cw):
    valve.write(0x6314, 1, I16, 3000)
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["ACTIVE"])
    valve.write(0x6300, 1, I16, -4096)
    valve.sync(SETTLE_SYNCS)
    assert _near(valve.spool(), -4096)
    assert valve.control(cw) == ("DISABLED" if cw else "INIT")  # TR5 TR6 (TR7)
    valve.sync(SETTLE_SYNCS)
    assert _near(valve.spool(), 0), valve.spool()


def test_spool_follows_the_hold_setpoint_in_hold_not_the_bus_setpoint(valve):
    valve.nmt(NMT_START)
    valve.write(0x6300, 1, I16, 4096)
    assert valve.control(*PATH_TO["HOLD"]) == "HOLD"
    valve.sync(SETTLE_SYNCS)
    assert _near(valve.spool(), 0), valve.spool()  # hold setpoint 0 by default
    valve.nmt(NMT_PRE_OPERATIONAL)  # the hold setpoint is a parameter: not writable in OPERATIONAL
    valve.write(0x6314, 1, I16, -3000)
    valve.nmt(NMT_START)
    valve.sync(SETTLE_SYNCS)
    assert _near(valve.spool(), -3000), valve.spool()


def test_hold_setpoint_is_refused_in_operational(valve):
    valve.nmt(NMT_START)
    with pytest.raises(canopen.SdoAbortedError) as info:
        valve.write(0x6314, 1, I16, 16384)
    assert info.value.code == 0x08000022
    assert valve.read(0x6314, 1, I16) == 0


def test_spool_in_fault_hold_follows_the_hold_setpoint_and_fault_disabled_is_fail_safe(valve):
    valve.write(0x1029, 1, U8, 1)  # no NMT change on the fault: the plant goes on with the SYNCs
    valve.write(0x6314, 1, I16, 3000)
    valve.write(0x1016, 1, U32, PRODUCER << 16 | 200)  # safety objects: configured in pre-operational
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["ACTIVE"])
    valve.write(0x6300, 1, I16, -3000)
    valve.sync(SETTLE_SYNCS)
    assert _near(valve.spool(), -3000)
    heartbeat_fault(valve, configured=True)
    assert valve.state() == "FAULT_HOLD"
    valve.sync(SETTLE_SYNCS)
    assert _near(valve.spool(), 3000), valve.spool()
    assert valve.control(0x1) == "FAULT_DISABLED"  # TR15
    valve.sync(SETTLE_SYNCS)
    assert _near(valve.spool(), 0), valve.spool()


@pytest.mark.parametrize("setpoint", [20000, -20000])
def test_setpoint_beyond_full_scale_is_limited_with_status_bit_10(valve, setpoint):
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["ACTIVE"])
    valve.write(0x6300, 1, I16, setpoint // 4)
    valve.sync(SETTLE_SYNCS // 2)
    assert not valve.status() & STATUS_LIMIT_TOUCHED
    valve.write(0x6300, 1, I16, setpoint)
    valve.sync(SETTLE_SYNCS // 2)
    assert _near(valve.spool(), FULL_SCALE if setpoint > 0 else -FULL_SCALE), valve.spool()
    assert valve.status() & STATUS_LIMIT_TOUCHED


def test_setpoint_beyond_full_scale_by_rpdo1_is_limited_too(valve):
    valve.nmt(NMT_START)
    for _ in range(SETTLE_SYNCS // 2):
        valve.rpdo1(0x7, -30000)
        valve.sync(1, barrier=False)
    valve.barrier()
    assert valve.state() == "ACTIVE" and _near(valve.spool(), -FULL_SCALE), valve.spool()
    assert valve.status() & STATUS_LIMIT_TOUCHED


def test_sync_without_counter_works_too(valve):
    """CiA 301: with the counter off (0x1019 = 0 or absent) the SYNC has no data, as canopen's SyncProducer sends."""
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["ACTIVE"])
    valve.write(0x6300, 1, I16, 4096)
    mark = valve.frames.mark()
    for _ in range(SETTLE_SYNCS):
        valve.network.sync.transmit()
    valve.barrier()
    assert len(valve.frames.since(mark, COB_TPDO1 + NODE)) == SETTLE_SYNCS
    assert _near(valve.spool(), 4096), valve.spool()


def test_setpoint_by_rpdo1_moves_the_spool(valve):
    valve.nmt(NMT_START)
    for _ in range(SETTLE_SYNCS):
        valve.rpdo1(0x7, 2048)
        valve.sync(1, barrier=False)
    valve.barrier()
    assert valve.state() == "ACTIVE"
    assert _near(valve.spool(), 2048), valve.spool()
    assert valve.read(0x6300, 1, I16) == 2048


READ_ONLY = [(0x6301, 1, I16), (0x6601, 1, I32), (0x6041, 0, U16), (0x1000, 0, U32)]


@pytest.mark.parametrize(("index", "sub", "fmt"), READ_ONLY, ids=[f"{i:04X}sub{s}" for i, s, _ in READ_ONLY])
def test_read_only_objects_refuse_writes(valve, index, sub, fmt):
    before = valve.read(index, sub, fmt)
    expect_abort(ABORT_READ_ONLY, valve.write, index, sub, fmt, 1)
    assert valve.read(index, sub, fmt) == before


def test_device_mode_only_setpoint_via_bus(valve):
    valve.write(0x6042, 0, I8, 1)
    assert valve.read(0x6042, 0, I8) == 1
    for value in (0, 2, -1):
        expect_abort(ABORT_VALUE_RANGE, valve.write, 0x6042, 0, I8, value)
    assert valve.read(0x6042, 0, I8) == 1


def test_control_mode_spool_open_and_closed_loop_only(valve):
    for value in (1, 2):
        valve.write(0x6043, 0, I8, value)
        assert valve.read(0x6043, 0, I8) == value
    for value in (0, 3, 9, -1):
        expect_abort(ABORT_VALUE_RANGE, valve.write, 0x6043, 0, I8, value)


@pytest.mark.parametrize("state", ["INIT", "DISABLED", "HOLD", "ACTIVE"])
def test_mode_writes_only_while_the_device_function_is_off(valve, state):
    valve.control(*PATH_TO[state])
    for index, value in ((0x6042, 1), (0x6043, 2)):
        if state in ("INIT", "DISABLED"):
            valve.write(index, 0, I8, value)
        else:
            expect_abort(ABORT_DEVICE_STATE, valve.write, index, 0, I8, value)


@pytest.mark.parametrize(
    ("start", "allowed"), [("DISABLED", True), ("ACTIVE", False)], ids=["FAULT_DISABLED", "FAULT_HOLD"]
)
def test_mode_writes_in_the_fault_states(valve, start, allowed):
    valve.control(*PATH_TO[start])
    heartbeat_fault(valve)
    if allowed:
        valve.write(0x6043, 0, I8, 1)
    else:
        expect_abort(ABORT_DEVICE_STATE, valve.write, 0x6043, 0, I8, 1)


def test_axis_starts_at_x0_and_barely_moves_with_the_spool_fail_safe(valve):
    x0 = round(_drive_args()["x0_mm"] / POSITION_INCREMENT_MM)
    assert abs(valve.position() - x0) <= 10
    valve.nmt(NMT_START)
    valve.sync(100)  # INIT: spool at the fail-safe position; leakage may let it creep, no more
    assert abs(valve.position() - x0) * POSITION_INCREMENT_MM < 0.1


def test_axis_moves_in_the_commanded_direction_in_active(valve):
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["ACTIVE"])
    start = valve.position()
    valve.write(0x6300, 1, I16, FULL_SCALE // 10)
    valve.sync(100)  # 0.1 s of plant time
    moved_mm = (valve.position() - start) * POSITION_INCREMENT_MM
    # 10 % opening: some tenths of a mm at least; far less than the rated 250 mm/s of a fully open valve would give
    assert 0.5 < moved_mm < 3 * 0.1 * 250 * 0.1, moved_mm


def test_axis_stays_put_in_hold_with_hold_setpoint_zero(valve):
    valve.nmt(NMT_START)
    valve.write(0x6300, 1, I16, FULL_SCALE // 10)  # not effective in HOLD
    valve.control(*PATH_TO["HOLD"])
    start = valve.position()
    valve.sync(100)
    assert abs(valve.position() - start) * POSITION_INCREMENT_MM < 0.1


# ================================================================== 4. PDOs


def test_default_rpdo1(valve):
    cob = valve.read(0x1400, 1, U32)
    assert cob & PDO_NOT_VALID == 0 and cob & 0x7FF == COB_RPDO1 + NODE
    assert valve.read(0x1400, 2, U8) == 1
    assert valve.read(0x1600, 0, U8) == 2
    assert [valve.read(0x1600, i, U32) for i in (1, 2)] == [map_entry(0x6040, 0, 16), map_entry(0x6300, 1, 16)]
    rpdo = valve.node.rpdo[1]
    rpdo.read()
    assert [(v.index, v.subindex, v.length) for v in rpdo.map] == [(0x6040, 0, 16), (0x6300, 1, 16)]


def test_default_tpdo1(valve):
    tpdo = valve.node.tpdo[1]
    tpdo.read()
    assert tpdo.enabled and tpdo.cob_id == COB_TPDO1 + NODE and tpdo.trans_type == 1
    assert [(v.index, v.subindex, v.length) for v in tpdo.map] == [(0x6041, 0, 16), (0x6601, 1, 32), (0x6301, 1, 16)]


@pytest.mark.parametrize("index", [0x1401, 0x1801], ids=["RPDO2", "TPDO2"])
def test_second_pdos_exist_disabled(valve, index):
    assert valve.read(index, 1, U32) & PDO_NOT_VALID


def test_tpdo1_after_every_sync_in_operational_only(valve):
    tpdo = valve.node.tpdo[1]
    tpdo.read()
    mark = valve.frames.mark()
    valve.sync(5)
    assert valve.frames.since(mark, COB_TPDO1 + NODE) == []  # pre-operational: no PDOs
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["HOLD"])
    mark = valve.frames.mark()
    valve.sync(10)
    frames = valve.frames.since(mark, COB_TPDO1 + NODE)
    assert len(frames) == 10 and all(len(f.data) == 8 for f in frames)
    status, position, spool = struct.unpack("<Hih", frames[-1].data)
    assert (status, position, spool) == (valve.status(), valve.position(), valve.spool())
    assert (tpdo[0x6041].raw, tpdo[0x6601].raw, tpdo[0x6301].raw) == (status, position, spool)


@pytest.mark.parametrize(("n", "frames"), [(2, 5), (5, 2)])
def test_tpdo_every_nth_sync(valve, n, frames):
    tpdo = valve.node.tpdo[1]
    tpdo.read()
    tpdo.trans_type = n
    tpdo.save()
    assert valve.read(0x1800, 2, U8) == n
    valve.nmt(NMT_START)
    mark = valve.frames.mark()
    valve.sync(10)
    assert len(valve.frames.since(mark, COB_TPDO1 + NODE)) == frames


def test_remap_tpdo1_to_position_only_with_canopen(valve):
    remap_tpdo1_to_position(valve)
    valve.nmt(NMT_START)
    check_tpdo1_carries_position_only(valve)


def test_remap_tpdo1_step_by_step_per_cia301(valve):
    cob = valve.read(0x1800, 1, U32)
    valve.write(0x1800, 1, U32, cob | PDO_NOT_VALID)  # 1. destroy the PDO
    valve.write(0x1A00, 0, U8, 0)  # 2. disable the mapping
    valve.write(0x1A00, 1, U32, map_entry(0x6301, 1, 16))  # 3. the new entries
    valve.write(0x1A00, 2, U32, map_entry(0x6041, 0, 16))
    valve.write(0x1A00, 0, U8, 2)  # 4. enable the mapping
    valve.write(0x1800, 1, U32, cob & ~PDO_NOT_VALID)  # 5. create the PDO
    valve.nmt(NMT_START)
    mark = valve.frames.mark()
    valve.sync(1)
    (frame,) = valve.frames.since(mark, COB_TPDO1 + NODE)
    assert struct.unpack("<hH", frame.data) == (valve.spool(), valve.status())


def test_tpdo2_enabled_with_the_status_word(valve):
    tpdo = valve.node.tpdo[2]
    tpdo.read()
    assert not tpdo.enabled
    tpdo.cob_id = COB_TPDO2 + NODE
    tpdo.clear()
    tpdo.add_variable(0x6041)
    tpdo.trans_type = 1
    tpdo.inhibit_time = tpdo.event_timer = None  # synchronous: neither applies
    tpdo.enabled = True
    tpdo.save()
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["HOLD"])
    mark = valve.frames.mark()
    valve.sync(3)
    frames = valve.frames.since(mark, COB_TPDO2 + NODE)
    assert len(frames) == 3 and all(f.data == struct.pack(U16, valve.status()) for f in frames)
    assert len(valve.frames.since(mark, COB_TPDO1 + NODE)) == 3  # TPDO1 unchanged


def test_remap_rpdo1_to_the_control_word_only(valve):
    rpdo = valve.node.rpdo[1]
    rpdo.read()
    rpdo.clear()
    rpdo.add_variable(0x6040)
    rpdo.save()
    assert valve.read(0x1600, 0, U8) == 1
    valve.nmt(NMT_START)
    valve.network.send_message(COB_RPDO1 + NODE, struct.pack(U16, 0x7))
    valve.sync()
    assert valve.state() == "ACTIVE"


def test_rpdo_with_transmission_type_255_acts_at_once(valve):
    """CiA 301: an event-driven RPDO (254/255) is applied on reception, no SYNC needed."""
    cob = valve.read(0x1400, 1, U32)
    valve.write(0x1400, 1, U32, cob | PDO_NOT_VALID)
    valve.write(0x1400, 2, U8, 255)
    valve.write(0x1400, 1, U32, cob)
    valve.nmt(NMT_START)
    valve.network.send_message(COB_RPDO1 + NODE, struct.pack("<Hh", 0x1, 0))
    valve.barrier()
    assert valve.state() == "DISABLED"


def test_rpdo_not_valid_is_ignored(valve):
    cob = valve.read(0x1400, 1, U32)
    valve.write(0x1400, 1, U32, cob | PDO_NOT_VALID)
    valve.nmt(NMT_START)
    valve.network.send_message(COB_RPDO1 + NODE, struct.pack("<Hh", 0x7, 0))
    valve.sync()
    assert valve.state() == "INIT"


def test_tpdo_not_valid_is_not_sent(valve):
    cob = valve.read(0x1800, 1, U32)
    valve.write(0x1800, 1, U32, cob | PDO_NOT_VALID)
    valve.nmt(NMT_START)
    mark = valve.frames.mark()
    valve.sync(3)
    assert valve.frames.since(mark, COB_TPDO1 + NODE) == []


def test_rpdo_shorter_than_its_mapping_is_not_processed(valve):
    """CiA 301: a PDO with fewer bytes than mapped is not processed; EMCY 0x8210 (the fault is the emulator's
    choice)."""
    valve.nmt(NMT_START)
    assert valve.control(*PATH_TO["HOLD"]) == "HOLD"
    mark = valve.frames.mark()
    valve.network.send_message(COB_RPDO1 + NODE, bytes([0x07]))
    valve.sync()
    assert valve.emcy(EMCY_PDO_LENGTH, since=mark) is not None
    assert valve.read(0x6040, 0, U16) == 0x3 and valve.state() != "ACTIVE"


def test_tpdo1_moved_to_another_can_id_while_not_valid(valve):
    cob = valve.read(0x1800, 1, U32)
    new = 0x190 + NODE  # outside every CiA 301 restricted range
    valve.write(0x1800, 1, U32, cob | PDO_NOT_VALID)
    valve.write(0x1800, 1, U32, (cob & ~0x7FF) | new | PDO_NOT_VALID)
    valve.write(0x1800, 1, U32, (cob & ~0x7FF & ~PDO_NOT_VALID) | new)
    valve.nmt(NMT_START)
    mark = valve.frames.mark()
    valve.sync(2)
    assert len(valve.frames.since(mark, new)) == 2 and valve.frames.since(mark, COB_TPDO1 + NODE) == []


def _open_tpdo1_mapping(v: Master) -> int:
    """Steps 1 and 2 of the CiA 301 procedure on TPDO1; its COB-ID."""
    cob = v.read(0x1800, 1, U32)
    v.write(0x1800, 1, U32, cob | PDO_NOT_VALID)
    v.write(0x1A00, 0, U8, 0)
    return cob


def test_mapping_entry_refused_while_the_pdo_is_valid(valve):
    expect_abort(ABORT_DEVICE_STATE, valve.write, 0x1A00, 1, U32, map_entry(0x6601, 1, 32))
    assert valve.read(0x1A00, 1, U32) == map_entry(0x6041, 0, 16)


def test_mapping_entry_refused_while_sub0_is_not_zero(valve):
    cob = valve.read(0x1800, 1, U32)
    valve.write(0x1800, 1, U32, cob | PDO_NOT_VALID)
    expect_abort(ABORT_DEVICE_STATE, valve.write, 0x1A00, 1, U32, map_entry(0x6601, 1, 32))
    assert valve.read(0x1A00, 1, U32) == map_entry(0x6041, 0, 16)


def test_mapping_sub0_refused_while_the_pdo_is_valid(valve):
    """CiA 301: the mapping changes only while the PDO does not exist (step 1 of the procedure)."""
    with pytest.raises(SdoAbortedError):
        valve.write(0x1A00, 0, U8, 0)
    assert valve.read(0x1A00, 0, U8) == 3


def test_mapping_a_missing_object_is_refused(valve):
    _open_tpdo1_mapping(valve)
    expect_abort({ABORT_NO_OBJECT, ABORT_NOT_MAPPABLE}, valve.write, 0x1A00, 1, U32, map_entry(0x6123, 0, 16))


def test_mapping_a_non_mappable_object_is_refused(valve):
    _open_tpdo1_mapping(valve)
    expect_abort(ABORT_NOT_MAPPABLE, valve.write, 0x1A00, 1, U32, map_entry(0x1017, 0, 16))


def test_mapping_longer_than_64_bits_is_refused_at_sub0(valve):
    _open_tpdo1_mapping(valve)
    for sub, entry in enumerate((map_entry(0x6601, 1, 32), map_entry(0x6601, 1, 32), map_entry(0x6301, 1, 16)), 1):
        valve.write(0x1A00, sub, U32, entry)
    expect_abort(ABORT_PDO_LENGTH, valve.write, 0x1A00, 0, U8, 3)  # 80 bits
    valve.write(0x1A00, 0, U8, 2)  # 64 bits fit


def test_can_id_of_a_valid_pdo_cannot_change(valve):
    cob = valve.read(0x1800, 1, U32)
    expect_abort(ABORT_VALUE_RANGE, valve.write, 0x1800, 1, U32, (cob & ~0x7FF) | (0x190 + NODE))
    assert valve.read(0x1800, 1, U32) == cob


@pytest.mark.parametrize("trans_type", [241, 251, 252, 253])
def test_unsupported_tpdo_transmission_types_are_refused(valve, trans_type):
    # CiA 301: 241-251 reserved, 252/253 RTR only (the emulator answers no RTR)
    cob = valve.read(0x1800, 1, U32)
    valve.write(0x1800, 1, U32, cob | PDO_NOT_VALID)
    expect_abort(ABORT_VALUE_RANGE, valve.write, 0x1800, 2, U8, trans_type)
    assert valve.read(0x1800, 2, U8) == 1


@pytest.mark.parametrize("trans_type", [0, 1, 2, 240, 254, 255])
def test_tpdo_transmission_types_of_cia301_are_accepted(valve, trans_type):
    cob = valve.read(0x1800, 1, U32)
    valve.write(0x1800, 1, U32, cob | PDO_NOT_VALID)
    valve.write(0x1800, 2, U8, trans_type)
    valve.write(0x1800, 1, U32, cob)
    assert valve.read(0x1800, 2, U8) == trans_type


# ================================================================== 5. watchdogs


def test_heartbeat_consumer_timeout_faults(valve):
    time_ms = 100
    valve.write(0x1017, 0, U16, 20)
    valve.write(0x1016, 1, U32, PRODUCER << 16 | time_ms)
    valve.nmt(NMT_START)
    valve.control(*PATH_TO["ACTIVE"])
    mark = valve.frames.mark()
    for _ in range(10):  # 0.2 s of heartbeats every 20 ms: no fault
        last = valve.heartbeat()
        time.sleep(0.02)
    assert valve.emcy(EMCY_HEARTBEAT, since=mark, timeout=0) is None
    emcy = valve.emcy(EMCY_HEARTBEAT, since=mark)
    assert emcy is not None, "no EMCY 0x8130"
    assert emcy.t - last >= time_ms / 1e3, "heartbeat loss detected early"
    assert emcy.data[2] & (ERR_REG_GENERIC | ERR_REG_COMMUNICATION) == ERR_REG_GENERIC | ERR_REG_COMMUNICATION
    assert valve.state() == "FAULT_HOLD"
    assert valve.wait_heartbeat(HB_PRE_OPERATIONAL, since=mark) is not None  # 0x1029:01 = 0 by default


def test_heartbeat_consumer_waits_for_the_first_heartbeat(valve):
    valve.write(0x1016, 1, U32, PRODUCER << 16 | 50)
    valve.control(*PATH_TO["HOLD"])
    mark = valve.frames.mark()
    time.sleep(QUIET_S)
    assert valve.frames.since(mark, COB_EMCY + NODE) == []
    assert valve.state() == "HOLD"


ERROR_BEHAVIOUR = [(0, HB_PRE_OPERATIONAL), (1, HB_OPERATIONAL), (2, HB_STOPPED)]


@pytest.mark.parametrize("cause", ["heartbeat", "rpdo"])
@pytest.mark.parametrize(("behaviour", "nmt_state"), ERROR_BEHAVIOUR, ids=["pre-op", "no-change", "stopped"])
def test_communication_error_nmt_reaction(valve, cause, behaviour, nmt_state):
    valve.write(0x1017, 0, U16, 20)
    valve.write(0x1029, 1, U8, behaviour)
    # the watchdogs are safety objects: configured in pre-operational
    valve.write(0x1016, 1, U32, PRODUCER << 16 | 50)
    valve.write(0x1400, 5, U16, 50)
    valve.nmt(NMT_START)
    if cause == "heartbeat":
        valve.control(*PATH_TO["ACTIVE"])
        emcy = heartbeat_fault(valve, time_ms=50, configured=True)
    else:
        mark = valve.frames.mark()
        valve.rpdo1(0x7, 0)
        valve.sync(1, barrier=False)
        emcy = valve.emcy(EMCY_RPDO_TIMEOUT, since=mark)
        assert emcy is not None, "no EMCY 0x8250"
    after = valve.frames.mark()
    assert valve.wait_heartbeat(nmt_state, since=after) is not None
    time.sleep(0.1)
    assert set(valve.heartbeat_states(after)) == {nmt_state}
    if nmt_state != HB_STOPPED:  # no SDO in STOPPED
        assert valve.state() == "FAULT_HOLD"


def test_heartbeat_coming_back_does_not_clear_the_fault_a_reset_does(valve):
    valve.control(*PATH_TO["ACTIVE"])
    heartbeat_fault(valve)
    with valve.heartbeats():
        time.sleep(QUIET_S)
        assert valve.state() == "FAULT_HOLD"
        mark = valve.frames.mark()
        assert valve.control(0x3, 0xB) == "HOLD"
        assert valve.emcy(EMCY_RESET, since=mark) is not None


def test_rpdo_timeout_faults(valve):
    valve.write(0x1017, 0, U16, 20)
    check_rpdo_timeout(valve, event_timer_ms=100, rpdo_period_s=0.02)


def test_rpdo_timeout_waits_for_the_first_rpdo_in_operational(valve):
    valve.write(0x1400, 5, U16, 50)
    mark = valve.frames.mark()
    valve.rpdo1(0x3, 0)  # pre-operational: neither processed nor arming the deadline
    valve.barrier()
    valve.nmt(NMT_START)
    for _ in range(10):
        valve.sync(1, barrier=False)
        time.sleep(0.03)
    assert valve.frames.since(mark, COB_EMCY + NODE) == []
    assert valve.state() == "INIT"


def test_producer_heartbeat_period(valve):
    period_ms, window_s = 50, 1.0
    valve.write(0x1017, 0, U16, period_ms)
    mark = valve.frames.mark()
    time.sleep(window_s)
    n = len(valve.frames.since(mark, COB_HEARTBEAT + NODE))
    assert 5 <= n <= window_s / (period_ms / 1e3) + 2, n  # never more often than the period; late is allowed


# ================================================================== 6. NMT


def test_nmt_start_sends_an_operational_heartbeat_at_once(valve):
    valve.write(0x1017, 0, U16, 5000)  # the next regular one is 5 s away
    mark = valve.frames.mark()
    valve.nmt(NMT_START, barrier=False)
    assert valve.wait_heartbeat(HB_OPERATIONAL, since=mark, timeout=2.0) is not None


def test_nmt_stop_sends_no_pdos_and_ignores_rpdos(valve):
    valve.write(0x1017, 0, U16, 20)
    valve.read_rpdo1()  # by SDO, so before STOPPED
    valve.nmt(NMT_START)
    valve.nmt(NMT_STOP, barrier=False)
    mark = valve.frames.mark()
    assert valve.wait_heartbeat(HB_STOPPED, since=mark) is not None
    valve.rpdo1(0x7, 0)
    valve.sync(5, barrier=False)
    time.sleep(QUIET_S)
    assert valve.frames.since(mark, COB_TPDO1 + NODE) == []
    valve.nmt(NMT_PRE_OPERATIONAL)
    assert valve.state() == "INIT"


def test_stopped_node_serves_no_sdo(valve):
    """CiA 301: in STOPPED only NMT and error control (heartbeat) are active."""
    valve.nmt(NMT_STOP, barrier=False)
    time.sleep(0.1)
    valve.node.sdo.RESPONSE_TIMEOUT = QUIET_S
    with pytest.raises(canopen.SdoCommunicationError):
        valve.read(0x1000, 0, U32)


def test_reset_node_boots_again_with_the_defaults(valve):
    keys = ((0x1017, 0, U16), (0x1A00, 0, U8), (0x1A00, 1, U32), (0x6314, 1, I16))
    defaults = {key: valve.read(*key) for key in keys}
    valve.write(0x1017, 0, U16, 20)
    valve.write(0x6314, 1, I16, 1234)
    remap_tpdo1_to_position(valve)
    valve.control(*PATH_TO["HOLD"])
    valve.nmt(NMT_START)
    mark = valve.frames.mark()
    valve.nmt(NMT_RESET_NODE, barrier=False)
    assert valve.wait_heartbeat(HB_BOOTUP, since=mark) is not None
    assert {key: valve.read(*key) for key in defaults} == defaults
    assert valve.state() == "INIT"
    mark = valve.frames.mark()
    valve.sync(2)
    assert valve.frames.since(mark, COB_TPDO1 + NODE) == []  # pre-operational again


def test_reset_communication_restores_the_communication_objects_only(valve):
    """CiA 301: reset communication sets 0x1000-0x1FFF to the power-on values; the application area stays."""
    defaults = {key: valve.read(*key) for key in ((0x1A00, 0, U8), (0x1A00, 1, U32), (0x1800, 2, U8))}
    remap_tpdo1_to_position(valve)
    valve.write(0x6314, 1, I16, 1234)
    mark = valve.frames.mark()
    valve.nmt(NMT_RESET_COMMUNICATION, barrier=False)
    assert valve.wait_heartbeat(HB_BOOTUP, since=mark) is not None
    assert {key: valve.read(*key) for key in defaults} == defaults
    assert valve.read(0x6314, 1, I16) == 1234
