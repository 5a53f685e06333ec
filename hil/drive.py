"""The emulated hydraulic axis drive: one CiA 408 valve + cylinder axis of the numba plant behind a CANopen node.

What a master sees is what CiA 301 and CiA 408 specify, with the object
dictionary of hil/od.py (the EDS is generated from it). docs/hil.md has the
table of clauses, objects, behaviour and tests; in short:

**NMT (CiA 301 7.3.2)**: boot-up message 0x700+n [00], then pre-operational.
The node stays on the bus through every NMT state: start -> OPERATIONAL,
stop -> STOPPED (NMT and heartbeat only), enter pre-operational; reset node
restarts the node's electronics (every object to its reset value, device
state NOT_READY -> INIT, boot-up message) and keeps the physical state of
the axis (position, pressures, spool: a cylinder does not move because its
electronics restart); reset communication resets the communication objects
0x1000-0x1FFF only (boot-up message, pre-operational). Leaving OPERATIONAL
by any command (or by the 0x1029 reaction) puts an ACTIVE drive in HOLD at
once (the hold setpoint 0x6314:01): a drive that no longer receives PDOs
does not keep the last bus setpoint.

**CiA 408 device state machine** (control word 0x6040, status word 0x6041,
bits 0-3 R M H D; the Moog ACV manual's table). Every transition between
the actual and the requested state is processed in one go:

======  ==========================  =============================================
TR      from -> to                  condition (control word)
======  ==========================  =============================================
TR1     NOT_READY -> INIT           initialisation done (at boot)
TR2     INIT -> DISABLED            D = 1
TR3     DISABLED -> HOLD            H = D = 1
TR4     HOLD -> ACTIVE              M = H = D = 1
TR5     ACTIVE -> HOLD              M = 0 (also: the node leaves NMT OPERATIONAL)
TR6     HOLD -> DISABLED            M = H = 0
TR7     DISABLED -> INIT            M = H = D = 0
TR8/9   any -> FAULT_REACTION       a fault (EMCY sent on entering); the reaction is
        -> FAULT_HOLD               instantaneous here; from INIT/DISABLED/FAULT_DISABLED
                                    it ends in FAULT_DISABLED instead
TR15    FAULT_HOLD -> FAULT_DISAB.  H = 0
TR11    FAULT_HOLD -> HOLD          rising edge of R with M H D = 0 1 1, cause gone
TR10    FAULT_DISABLED -> DISABLED  rising edge of R with M H D = 0 0 1, cause gone
======  ==========================  =============================================

Any other combination leaves the state as it is, as on a real device.
Spool demand by state: ACTIVE the bus setpoint 0x6300:01; HOLD and
FAULT_HOLD the hold setpoint 0x6314:01; NOT_READY, INIT, DISABLED and
FAULT_DISABLED the hydraulic fail-safe position (spool centred: 0). A
setpoint beyond +/-16384 (100 %) is limited to it and sets status bit 10
(limit touched); status bit 11 (control deviation) is set while the spool
actual has been more than 10 % away from its demand for over 10 SYNCs.
0x6042 device mode accepts only 1 (setpoint via bus), 0x6043 control mode
1 or 2 (spool position open / closed loop: the same spool model here); both
only in NOT_READY, INIT, DISABLED or FAULT_DISABLED (else abort 0x08000022).

**Safety-related objects** are writable in NMT pre-operational only (abort
0x08000022 in OPERATIONAL; no SDO at all in STOPPED): the consumer
heartbeat 0x1016, the error behaviour 0x1029, every RPDO's communication
parameters 0x1400+n (COB-ID, transmission type, event timer) and every PDO
mapping 0x1600+n / 0x1A00+n, the hold setpoint 0x6314, device and control
mode 0x6042/0x6043. CiA 301 allows a device to refuse a mapping change in
OPERATIONAL; the rest is this emulator's choice: in operation no node can
switch a watchdog off or give another node the valve's setpoint.

**SDO** (CiA 301 7.2.4, hil/sdo_server.py): expedited and segmented
transfers; an object that does not exist aborts 0x06020000, a sub-index
outside the object's declared entries 0x06090011 (read and write, without
effect); writes to ro/const objects 0x06010002; a size indicated that is not
the object's 0x06070012 / 0x06070013; an expedited download without size
indication is taken where the object's type fits in it; every abort names
the object the request addressed.

**PDOs** (CiA 301 7.2.2): two RPDOs and two TPDOs, mapped and configured
through SDO with the CiA 301 procedure (COB-ID bit 31 = 1, sub 0 = 0,
entries, sub 0 = n, COB-ID bit 31 = 0); entries are checked when written
and the whole map when sub 0 is set (0x08000022 while the PDO exists or sub
0 != 0, 0x06020000 no such object, 0x06040041 not mappable, 0x06040042
longer than 64 bits, 0x06090030 CAN-ID change of an existing PDO, a 29-bit
identifier (bit 29) or an unsupported transmission type). COB-ID bits 31
and 30 read back as written (RTR frames are never answered, whatever bit 30
says). RPDO transmission types 0..240: the data received last before a SYNC
acts at that SYNC (one pending value per RPDO, overwritten by a newer
frame); 254/255 act on reception. TPDO types: 0 at a SYNC when the mapped
data changed since the last transmission; 1..240 every n-th SYNC (sub 6
SYNC start value); 254/255 when the mapped data changed, no sooner than the
inhibit time (sub 3, 100 us) after the previous transmission, and at the
latest when the event timer (sub 5, ms; 0 = off) expires. An RPDO shorter
than its mapping: EMCY 0x8210 and a fault.

**Watchdogs**, checked on every SYNC and every ``poll`` against the drive's
clock, on by default (reset values in hil/od.py, so a reset never leaves the
valve unwatched): the consumer heartbeat 0x1016:01 (producer node << 16 |
ms, default node 127, 300 ms; armed by the first heartbeat from that
producer; expiry: EMCY 0x8130) and the event timer of every valid RPDO
0x1400+n:05 (ms, default 100; armed by the first reception of that RPDO in
OPERATIONAL; expiry: EMCY 0x8250). Either is a fault (FAULT_HOLD, spool on
the hold setpoint; error register bits 0 and 4) and changes the NMT state
per 0x1029:01 (0 pre-operational, the default; 1 no change; 2 stopped). A
heartbeat fault's cause ends with the next heartbeat of that producer; an
RPDO timeout's with the master's return: any RPDO, the consumed heartbeat,
or an SDO request (the master that writes the reset bit is there). Then the
reset bit clears the fault (TR10/TR11), without a power cycle. A timeout of
T ms is detected at the first check more than T ms after the last frame.

**The plant** advances only on SYNC in OPERATIONAL (none on the first SYNC
after NMT start: that is t = 0). ``timing="period"`` (lockstep, the
default): by the communication cycle period 0x1006 per SYNC (the
scenario's period while 0x1006 = 0), over lost SYNCs too (a gap in the SYNC
counter); ``timing="elapsed"`` (realtime): by the drive clock's time since
the previous SYNC (at most ``MAX_ADVANCE_S``). Either way the plant
integrates in its own substeps of the scenario's dt_s / substeps, so a
2 ms or 10 ms master moves the axis at the right speed. At SYNC k+1 the
drive first applies the synchronous RPDOs received in period k, then
integrates the plant over that period under the resulting spool demand,
samples the position (plant.measure, rounded to 0.1 um) and sends its
TPDOs: with 0x1006 = dt_s a lockstep run equals the simulation's loop with the
codec's rounding (hil.run.simulate_reference) sample for sample.

One thread calls ``poll`` (or ``handle`` and ``tick``); nothing here starts
a thread, and no canopen object is involved at run time.
"""

from __future__ import annotations

import math
import operator
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from hil import codec as C
from hil import od as OD
from hil.sdo_server import ABORT, SdoAbort, SdoServer
from plant.model import Plant

__all__ = ["DriveNode", "DriveFaults", "Identity", "eds_path", "dbc_path", "PRE_OPERATIONAL_ONLY", "TIMINGS"]

_FMT = {"U8": "B", "U16": "H", "U32": "I", "I8": "b", "I16": "h", "I32": "i", "BOOLEAN": "?"}
SPOOL_DEVIATION_COUNTS = C.SETPOINT_FULL_SCALE // 10  # bit 11: more than 10 % away ...
SPOOL_DEVIATION_SYNCS = 10  # ... for more than this many SYNCs
MAX_ADVANCE_S = 1.0  # timing "elapsed": the most the plant advances at one SYNC (a master paused for longer)
MAX_LOST_SYNCS = 16  # timing "period": the most SYNC periods one SYNC stands for (a counter gap)
TIMINGS = ("period", "elapsed")
_CONFIGURABLE_STATES = (C.NOT_READY, C.INIT, C.DISABLED, C.FAULT_DISABLED)
_FAULT_STATES = (C.FAULT_DISABLED, C.FAULT_HOLD, C.FAULT_REACTION)


def _pre_operational_only(index: int) -> bool:
    """Objects writable in NMT pre-operational only (abort 0x08000022 in OPERATIONAL)."""
    return (
        index in (0x1016, 0x1029, 0x6042, 0x6043, 0x6314)
        or 0x1400 <= index < 0x1400 + OD.N_RPDO
        or 0x1600 <= index < 0x1600 + OD.N_RPDO
        or 0x1A00 <= index < 0x1A00 + OD.N_TPDO
    )


PRE_OPERATIONAL_ONLY = tuple(o.index for o in OD.OBJECTS if _pre_operational_only(o.index))


def eds_path() -> str:
    """Path of the shipped EDS file (the drive's object dictionary)."""
    return str(Path(__file__).with_name("drsc_drive.eds"))


def dbc_path() -> str:
    """Path of the shipped DBC file (frame layout for cantools / SavvyCAN)."""
    return str(Path(__file__).with_name("drsc_drive.dbc"))


@dataclass(frozen=True)
class Identity:
    """0x1018 identity object: what the user's PLC project expects of the real device (CiA 301 7.5.2.21)."""

    vendor_id: int = 0
    product_code: int = OD.PRODUCT_CODE
    revision: int = OD.REVISION_NUMBER
    serial: int = 0

    def __post_init__(self):
        for name in ("vendor_id", "product_code", "revision", "serial"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 0xFFFFFFFF:
                raise ValueError(f"identity {name} {v!r} is not an UNSIGNED32 (0..0xFFFFFFFF)")


@dataclass
class DriveFaults:
    """Misbehaviour to inject into one drive, by SYNC cycle (0-based count of SYNCs answered).

    ``stop_at``: from that cycle on the drive is dead (no TPDO, no heartbeat, no SDO).
    ``emcy_at``: at that cycle the drive reports a generic error (EMCY 0x1000) and enters FAULT_HOLD.
    ``bad_tpdo_at``: that cycle's TPDO1 is 3 bytes long.
    ``offset_at`` / ``offset_mm``: from that cycle on the reported position is off by ``offset_mm``.
    ``mute_at`` / ``mute_cycles``: no TPDO for that many cycles (the plant and heartbeats go on).
    ``freeze_at``: from that cycle on the reported position stays at its value then (a stuck sensor;
    the plant goes on moving).
    ``late_at``: that cycle's TPDO1 goes out only at the next SYNC, just before that SYNC's own (a drive
    stalled across a SYNC by its host: its frames stay in order).
    ``lag_cycles``: from the start, every TPDO1 goes out that many SYNCs late (a drive that fell behind
    at its start and never caught up; in order).
    """

    stop_at: int | None = None
    emcy_at: int | None = None
    bad_tpdo_at: int | None = None
    offset_at: int | None = None
    offset_mm: float = 0.0
    mute_at: int | None = None
    mute_cycles: int = 0
    freeze_at: int | None = None
    late_at: int | None = None
    lag_cycles: int = 0


@dataclass
class _Pdo:
    """One PDO's communication and mapping parameters, and what they compile to."""

    number: int  # 1-based
    tx: bool
    cob_id: int  # as written: bit 31 (not valid), bit 30 (no RTR), the 11-bit CAN-ID
    trans_type: int
    event_timer_ms: int = 0
    inhibit_100us: int = 0
    sync_start: int = 0
    entries: list = field(default_factory=lambda: [0] * 8)
    n_mapped: int = 0
    # compiled
    layout: struct.Struct | None = None
    objects: tuple = ()
    pack: object = None  # TPDO: packs the mapped objects' values into msg.data (no arguments; ``_packer``)
    msg: can.Message | None = None
    # run time
    sync_count: int = 0
    started: bool = False  # the SYNC start value was seen
    pending: tuple | None = None  # a synchronous RPDO's values received last, applied at the next SYNC
    seen: float | None = None  # RPDO: the last reception in OPERATIONAL (None: its watchdog is not armed)
    last_data: bytes | None = None  # TPDO: what was sent last (types 0, 254, 255: sent on a change)
    last_tx: float | None = None  # TPDO: when (the drive's clock)
    rx_id: int = -1  # RPDO: the CAN-ID it is received on while valid, else -1 (set by restart from cob_id)

    @property
    def valid(self) -> bool:
        return not self.cob_id & OD.PDO_DISABLED

    @property
    def can_id(self) -> int:
        return self.cob_id & 0x7FF

    def restart(self) -> None:
        """Run-time state back to its start (NMT start, a new mapping or COB-ID: every change of cob_id calls it)."""
        self.rx_id = -1 if self.tx or self.cob_id & OD.PDO_DISABLED else self.cob_id & 0x7FF
        self.sync_count = 0
        self.started = False
        self.pending = None
        self.seen = None
        self.last_data = None
        self.last_tx = None


#: (index, sub) of the objects kept as attributes of DriveNode (the rest is in ``_const``)
_ATTR = {
    (0x1001, 0): "error_register",
    (0x1005, 0): "sync_cob_id",
    (0x1006, 0): "cycle_period_us",
    (0x1014, 0): "emcy_cob_id",
    (0x1016, 1): "consumer_hb",
    (0x1017, 0): "heartbeat_ms",
    (0x1029, 1): "comm_error_behavior",
    (0x6040, 0): "control_word",
    (0x6041, 0): "status_word",
    (0x6042, 0): "device_mode",
    (0x6043, 0): "control_mode",
    (0x6300, 1): "setpoint",
    (0x6301, 1): "spool_actual",
    (0x6314, 1): "hold_setpoint",
    (0x6601, 1): "position",
}
#: TPDO-mappable objects -> the DriveNode attribute giving their value (0x6301:01: as sampled at this SYNC)
_TPDO_ATTR = {
    0x6041: "status_word",
    0x6601: "position",
    0x6301: "_spool_counts",
    0x6040: "control_word",
    0x6300: "setpoint",
    0x1001: "error_register",
}
#: objects whose value is the device's live state, not a parameter with a reset value
_LIVE = {(0x1001, 0), (0x6040, 0), (0x6041, 0), (0x6300, 1), (0x6301, 1), (0x6601, 1)}


def _is_pdo_comm(index: int) -> bool:
    return 0x1400 <= index < 0x1400 + OD.N_RPDO or 0x1800 <= index < 0x1800 + OD.N_TPDO


def _is_pdo_map(index: int) -> bool:
    return 0x1600 <= index < 0x1600 + OD.N_RPDO or 0x1A00 <= index < 0x1A00 + OD.N_TPDO


class DriveNode:
    """One emulated axis drive on ``bus`` (injected; the node never opens or closes it). Not RT-safe to construct.

    ``heartbeat_ms`` is the reset value of 0x1017 (None: hil/od.py's, 100 ms;
    0: only the boot-up message, until a master writes 0x1017). ``clock``
    (seconds) times the heartbeats, the watchdogs and, with ``timing =
    "elapsed"``, the plant: the monotonic wall clock by default; a lockstep
    run in one process passes its simulated bus time. ``identity`` is what
    0x1018 answers; ``defaults`` maps ``(index, sub)`` to reset values other
    than hil/od.py's (from a user's EDS), each checked as an SDO write in
    pre-operational would be (ValueError naming the object otherwise).
    ``filter_bus``: the bus is this node's alone (one handle per node, as
    run_hil opens them): its python-can filters follow the COB-IDs the node
    consumes (``consumed_cob_ids``), as a CAN controller's acceptance filters
    do, so the other nodes' PDOs never reach ``handle`` (which would ignore them).
    For a bus that filters frames on arrival (drsc_inproc, SocketCAN): where
    python-can filters in ``recv`` (virtual), ``recv(0)`` returns None at the
    first frame it drops, and ``poll`` would stop there.
    """

    def __init__(
        self,
        bus,
        node_id: int,
        plant_params: np.void,
        x0_mm: float,
        *,
        dt_s: float,
        substeps: int,
        full_scale_v: float,
        heartbeat_ms: int | None = None,
        faults: DriveFaults | None = None,
        clock=time.monotonic,
        timing: str = "period",
        identity: Identity | None = None,
        defaults: dict | None = None,
        filter_bus: bool = False,
    ):
        if not 1 <= node_id <= 127:
            raise ValueError(f"node id {node_id} must be 1..127")
        if timing not in TIMINGS:
            raise ValueError(f"timing {timing!r}: give one of {', '.join(TIMINGS)}")
        self.bus = bus
        self.filter_bus = bool(filter_bus)
        self._filtered: frozenset | None = None  # the COB-IDs the bus's filters accept now (filter_bus)
        self.node_id = node_id
        self.dt_s = float(dt_s)
        self.substeps = int(substeps)
        self.substep_s = self.dt_s / self.substeps
        self.timing = timing
        self.full_scale_v = float(full_scale_v)
        self.lsb_v = C.setpoint_lsb_v(self.full_scale_v)
        self.faults = faults or DriveFaults()
        self.clock = clock
        self._hb = can.Message(arbitration_id=C.COB_HEARTBEAT + node_id, data=bytearray(1), is_extended_id=False)
        self._emcy = can.Message(arbitration_id=C.COB_EMCY + node_id, data=bytearray(C.EMCY_DLC), is_extended_id=False)
        self._sdo_tx = can.Message(arbitration_id=C.COB_SDO_TX + node_id, data=bytearray(8), is_extended_id=False)
        self._sdo = SdoServer(self._sdo_read, self._sdo_write, self._size_of)
        self.dead = False
        self._late: can.Message | None = None  # a TPDO held back by DriveFaults.late_at
        self._lagged: list[bytes] = []  # TPDO1 data held back by DriveFaults.lag_cycles
        self.cycles = 0  # SYNCs answered (the emulator's count: kept through NMT resets)
        self.rpdo_rx = self.rpdo_bad = self.rpdo_dup = 0
        self.tpdo_tx = 0
        self.emcy_tx: list[int] = []  # error codes sent, in order
        self.boots = 0  # boot-up messages sent (power-on and every NMT reset)
        self._reset = self._reset_values(identity or Identity(), heartbeat_ms)
        # power-on: the axis at rest at x0, the electronics starting
        self.plant = Plant([plant_params], [float(x0_mm)], substeps=self.substeps, seed=0)
        self._u = np.zeros(1)  # spool demand applied over the current period, V
        self._x = np.zeros(1)
        self._y_v = self.plant.state["y_v"]  # a view of the spool position (the plant's state array, V)
        self.nmt_state = C.STATE_PRE_OPERATIONAL
        self._reset_communication()
        self._reset_application()
        if defaults:
            self._apply_defaults(defaults)
        self._follow_filters()

    # ------------------------------------------------------------ reset values
    def _reset_values(self, identity: Identity, heartbeat_ms: int | None) -> dict:
        values = {}
        for obj in OD.OBJECTS:
            for e in obj.entries:
                if (obj.index, e.sub) in _LIVE:
                    continue
                values[(obj.index, e.sub)] = e.default + self.node_id if e.node_offset else e.default
        values[(0x1018, 1)], values[(0x1018, 2)] = identity.vendor_id, identity.product_code
        values[(0x1018, 3)], values[(0x1018, 4)] = identity.revision, identity.serial
        if heartbeat_ms is not None:
            values[(0x1017, 0)] = int(heartbeat_ms)
        return values

    def _apply_defaults(self, defaults: dict) -> None:
        """Reset values from outside (a user's EDS): written as a master would in pre-operational, then kept.

        A PDO's are written the CiA 301 way (COB-ID not valid, mapping, the
        other parameters, the COB-ID); ``"$NODEID+n"`` is node-relative. A
        ValueError names the first object refused.
        """
        d = {}
        for (index, sub), value in defaults.items():
            if isinstance(value, str) and value.upper().startswith("$NODEID+"):
                value = int(value[8:], 0) + self.node_id
            if OD.entry(index, sub) is None:
                raise ValueError(f"0x{index:04X}:{sub:02X} is not an object of this drive")
            d[(index, sub)] = value

        def put(index: int, sub: int, value) -> None:
            try:
                self._write(index, sub, int(value))
            except SdoAbort as exc:
                raise ValueError(
                    f"0x{index:04X}:{sub:02X} = 0x{int(value):X}: this drive refuses it (SDO abort 0x{exc.code:08X})"
                ) from None

        touched = set()
        for p in (*self.rpdos, *self.tpdos):
            comm, mapping = (0x1800 if p.tx else 0x1400) + p.number - 1, (0x1A00 if p.tx else 0x1600) + p.number - 1
            keys = [k for k in d if k[0] in (comm, mapping)]
            if not keys:
                continue
            cob = d.get((comm, 1), p.cob_id)
            put(comm, 1, p.cob_id | OD.PDO_DISABLED)
            if any(k[0] == mapping for k in keys):
                n = d.get((mapping, 0), p.n_mapped)
                put(mapping, 0, 0)
                for i in range(1, 9):
                    put(mapping, i, d.get((mapping, i), p.entries[i - 1]))
                put(mapping, 0, n)
            for sub in (2, 3, 5, 6):
                if (comm, sub) in d:
                    put(comm, sub, d[(comm, sub)])
            put(comm, 1, cob)
            touched |= {(comm, e.sub) for e in OD.find(comm).entries if e.sub}
            touched |= {(mapping, e.sub) for e in OD.find(mapping).entries}
        for (index, sub), value in d.items():
            if not (_is_pdo_comm(index) or _is_pdo_map(index)):
                put(index, sub, value)
                touched.add((index, sub))
        for key in touched:
            self._reset[key] = self._value(*key)
        self._reset_communication()
        self._reset_application()

    def _reset_communication(self) -> None:
        """NMT reset communication (and power-on): the communication objects 0x1000-0x1FFF to their reset values."""
        r = self._reset
        self._const = {
            k: v for k, v in r.items() if k not in _ATTR and not ((_is_pdo_comm(k[0]) and k[1]) or _is_pdo_map(k[0]))
        }
        for key, name in _ATTR.items():
            if key[0] < 0x2000 and key in r:
                setattr(self, name, r[key])
        self._emcy.arbitration_id = self.emcy_cob_id & 0x7FF
        self._hb_seen: float | None = None  # last heartbeat of the consumed producer (None: not armed)
        self.last_sync = 0  # SYNC counter of the previous SYNC; 0: none yet since NMT start
        self._last_sync_t = 0.0
        self.rpdos = [self._pdo_from_reset(n, False) for n in range(1, OD.N_RPDO + 1)]
        self.tpdos = [self._pdo_from_reset(n, True) for n in range(1, OD.N_TPDO + 1)]
        self._sdo.reset()
        self._next_hb = self.clock()

    def _pdo_from_reset(self, n: int, tx: bool) -> _Pdo:
        r, comm, mapping = self._reset, (0x1800 if tx else 0x1400) + n - 1, (0x1A00 if tx else 0x1600) + n - 1
        p = _Pdo(n, tx, r[(comm, 1)], r[(comm, 2)], event_timer_ms=r[(comm, 5)])
        if tx:
            p.inhibit_100us, p.sync_start = r[(comm, 3)], r[(comm, 6)]
        p.n_mapped = r[(mapping, 0)]
        for i in range(8):
            p.entries[i] = r[(mapping, i + 1)]
        self._compile(p)
        return p

    def _reset_application(self) -> None:
        """Power-on / NMT reset node, after the communication objects: the device's electronics restart.

        The device objects to their reset values, device state NOT_READY ->
        INIT (spool demand at the fail-safe position), faults and their
        causes cleared. The plant (position, pressures, spool) is physics, not
        electronics: it is kept as it is.
        """
        r = self._reset
        for key, name in _ATTR.items():
            if key[0] >= 0x6000 and key in r:
                setattr(self, name, r[key])
        self.state = C.NOT_READY
        self.control_word = 0
        self.setpoint = 0  # 0x6300:01, counts (limited)
        self.limit_touched = False
        self.error_register = 0
        self.causes: set[str] = set()  # faults whose cause persists (a reset is refused while any is set)
        self._deviation_syncs = 0
        self._update_position()
        self._spool_counts = self.spool_actual
        self._settled = None  # (control word, state) after the last evaluation of the state machine
        self.state = C.INIT  # TR1: initialisation done

    # ------------------------------------------------------------ state
    def _update_position(self) -> None:
        self.plant.measure(self._x)
        x = self._x[0]
        f = self.faults
        if f.offset_at is not None and self.cycles >= f.offset_at:
            x += f.offset_mm
        if f.freeze_at is not None and self.cycles > f.freeze_at:
            return  # a stuck sensor: the position of cycle freeze_at, whatever the plant does
        self.position = C.position_counts(x)

    @property
    def spool_actual(self) -> int:
        """0x6301:01, counts (16384 = 100 %)."""
        y = float(self._y_v[0])
        c = math.floor(y / self.lsb_v + 0.5) if math.isfinite(y) else 0
        return -32768 if c < -32768 else (32767 if c > 32767 else c)

    @property
    def status_word(self) -> int:
        sw = self.state
        if self.limit_touched:
            sw |= C.SW_LIMIT_TOUCHED
        if self._deviation_syncs > SPOOL_DEVIATION_SYNCS:
            sw |= C.SW_CONTROL_DEVIATION
        return sw

    def own_cob_ids(self) -> set[int]:
        """COB-IDs this node sends (TPDOs as mapped now, EMCY, heartbeat, SDO answers). Not RT-safe."""
        nid = self.node_id
        return {p.can_id for p in self.tpdos} | {self._emcy.arbitration_id, C.COB_HEARTBEAT + nid, C.COB_SDO_TX + nid}

    def consumed_cob_ids(self) -> frozenset:
        """11-bit COB-IDs ``handle`` acts on, as configured now: NMT, SYNC, the valid RPDOs, SDO requests to this
        node, the consumed heartbeat. Not RT-safe (``_follow_filters`` calls it after NMT and SDO requests)."""
        ids = {C.COB_NMT, self.sync_cob_id & 0x7FF, C.COB_SDO_RX + self.node_id}
        ids.update(p.rx_id for p in self.rpdos if p.rx_id >= 0)
        if self.consumer_hb & 0xFFFF:
            ids.add(C.COB_HEARTBEAT + ((self.consumer_hb >> 16) & 0x7F))
        return frozenset(ids)

    def _follow_filters(self) -> None:
        """``filter_bus``: the bus's filters to ``consumed_cob_ids`` when they changed (11-bit frames only)."""
        if not self.filter_bus:
            return
        ids = self.consumed_cob_ids()
        if ids != self._filtered:
            self.bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(ids)])
            self._filtered = ids

    @property
    def faulted(self) -> bool:
        """True while the device state is FAULT_DISABLED, FAULT_HOLD or FAULT_REACTION."""
        return self.state in _FAULT_STATES

    def describe(self) -> str:
        """One line: cycles, commands, state, spool demand, NMT state and the EMCYs sent. Not RT-safe."""
        emcy = ", ".join(f"EMCY 0x{c:04X} ({C.emcy_text(c)})" for c in self.emcy_tx)
        return (
            f"drive node {self.node_id}: {self.cycles} SYNC cycles, {self.rpdo_rx} commands, {self.rpdo_bad} refused; "
            f"{C.DEVICE_STATE_NAMES.get(self.state, hex(self.state))}, spool demand {self.valve_counts()} counts, "
            f"NMT {C.NMT_STATE_NAMES.get(self.nmt_state, hex(self.nmt_state))}" + (f"; {emcy}" if emcy else "")
        )

    def valve_counts(self) -> int:
        """The spool demand (counts) of the present state."""
        s = self.state
        if s == C.ACTIVE:
            return self.setpoint
        if s in (C.HOLD, C.FAULT_HOLD, C.FAULT_REACTION):
            return self.hold_setpoint
        return 0  # fail-safe position

    # ------------------------------------------------------------ CiA 408 device state machine
    def _control(self, cw: int) -> None:
        """Take a new control word: reset on a rising R edge, then every transition it requests."""
        if (cw, self.state) == self._settled:
            return  # the same word in the same state: nothing to do (the cyclic case)
        rising_r = (cw & C.CW_R) and not (self.control_word & C.CW_R)
        self.control_word = cw
        d, h, m = cw & C.CW_D, cw & C.CW_H, cw & C.CW_M
        if rising_r and not self.causes:
            if self.state == C.FAULT_HOLD and d and h and not m:
                self._reset_fault(C.HOLD)  # TR11
            elif self.state == C.FAULT_DISABLED and d and not h and not m:
                self._reset_fault(C.DISABLED)  # TR10
        for _ in range(4):
            s = self.state
            if s == C.INIT and d:
                self.state = C.DISABLED  # TR2
            elif s == C.DISABLED and d and h:
                self.state = C.HOLD  # TR3
            elif s == C.HOLD and d and h and m:
                self.state = C.ACTIVE  # TR4
            elif s == C.ACTIVE and not m:
                self.state = C.HOLD  # TR5
            elif s == C.HOLD and not m and not h:
                self.state = C.DISABLED  # TR6
            elif s == C.DISABLED and not (d or h or m):
                self.state = C.INIT  # TR7
            elif s == C.FAULT_HOLD and not h:
                self.state = C.FAULT_DISABLED  # TR15
            else:
                break
        self._settled = (cw, self.state)

    def _reset_fault(self, to_state: int) -> None:
        self.state = to_state
        self.error_register = 0
        self._send_emcy(C.EMCY_NO_ERROR)

    def _fault(self, code: int, cause: str | None = None, communication: bool = False) -> None:
        """TR8 + TR9: FAULT_REACTION (EMCY) then FAULT_HOLD, or FAULT_DISABLED from a disabled state."""
        if cause:
            self.causes.add(cause)
        if self.state not in _FAULT_STATES:
            disabled = self.state in (C.NOT_READY, C.INIT, C.DISABLED)
            self.state = C.FAULT_REACTION
            self.error_register |= C.ERROR_REGISTER_GENERIC | (C.ERROR_REGISTER_COMMUNICATION if communication else 0)
            self._send_emcy(code)
            self.state = C.FAULT_DISABLED if disabled else C.FAULT_HOLD
        else:
            self.error_register |= C.ERROR_REGISTER_GENERIC | (C.ERROR_REGISTER_COMMUNICATION if communication else 0)
            self._send_emcy(code)
        if communication:  # CiA 301 0x1029: 0 pre-operational (from OPERATIONAL only), 1 no change, 2 stopped
            if self.comm_error_behavior == 0 and self.nmt_state == C.STATE_OPERATIONAL:
                self._leave_operational(C.STATE_PRE_OPERATIONAL)
            elif self.comm_error_behavior == 2 and self.nmt_state != C.STATE_STOPPED:
                self._leave_operational(C.STATE_STOPPED)

    def _send_emcy(self, code: int) -> None:
        self.emcy_tx.append(code)
        if self.emcy_cob_id & OD.PDO_DISABLED:
            return  # 0x1014 bit 31: the EMCY object does not exist (CiA 301 7.5.2.17)
        C.encode_emcy(self._emcy.data, code, self.error_register)
        self.bus.send(self._emcy)

    # ------------------------------------------------------------ PDO mapping
    def _compile(self, p: _Pdo) -> None:
        """Compile a PDO's mapping into a struct layout (checked when written: never fails here)."""
        fmt, objects = "<", []
        for raw in p.entries[: p.n_mapped]:
            index, sub = raw >> 16, (raw >> 8) & 0xFF
            fmt += _FMT[OD.entry(index, sub).dtype]
            objects.append((index, sub))
        p.layout = struct.Struct(fmt)
        p.objects = tuple(objects)
        p.restart()
        if p.tx:
            p.msg = can.Message(arbitration_id=p.can_id, data=bytearray(p.layout.size), is_extended_id=False)
            p.pack = self._packer(p.layout, p.msg.data, p.objects)

    def _check_entry(self, raw: int, tx: bool) -> int:
        """Bits of a mapping entry, or an SDO abort (CiA 301) if it cannot be mapped."""
        index, sub, bits = raw >> 16, (raw >> 8) & 0xFF, raw & 0xFF
        e = OD.entry(index, sub)
        if e is None:
            raise SdoAbort(ABORT["no-object"])
        direction_ok = e.access in ("ro", "rw", "const") if tx else e.access in ("rw", "wo")
        if not e.pdo or not direction_ok or OD.BITS.get(e.dtype) != bits:
            raise SdoAbort(ABORT["not-mappable"])
        return bits

    def _packer(self, layout: struct.Struct, buf: bytearray, objects: tuple):
        """A call packing the TPDO-mappable ``objects``' values into ``buf`` (chosen once, when the PDO is mapped):
        one attrgetter call and one pack_into, no list per frame. RT-safe to call.

        Every object od.py marks mappable and readable has an attribute in
        ``_TPDO_ATTR``; ``_check_entry`` refused any other before this is asked.
        """
        pack_into = layout.pack_into
        names = [_TPDO_ATTR[index] for index, _sub in objects]
        if not names:
            return lambda: pack_into(buf, 0)
        get = operator.attrgetter(*names)
        if len(names) == 1:
            return lambda: pack_into(buf, 0, get(self))
        return lambda: pack_into(buf, 0, *get(self))

    def _set_setpoint(self, counts: int) -> None:
        lim = C.SETPOINT_FULL_SCALE
        self.limit_touched = not -lim <= counts <= lim
        self.setpoint = -lim if counts < -lim else (lim if counts > lim else counts)

    def _apply_rpdo(self, p: _Pdo, values: tuple) -> None:
        cw = None
        for (index, _sub), v in zip(p.objects, values, strict=True):
            if index == 0x6040:
                cw = v
            elif index == 0x6300:
                self._set_setpoint(v)
        if cw is not None:
            self._control(cw)

    # ------------------------------------------------------------ bus
    def start(self) -> None:
        """Announce the node (boot-up message, NMT state 0x00). Not RT-safe."""
        self._boot_up()

    def _boot_up(self) -> None:
        self.boots += 1
        self._send_heartbeat(C.STATE_BOOTUP)
        self._next_hb = self.clock() + self.heartbeat_ms * 1e-3

    def poll(self, timeout: float = 0.0) -> int:
        """Handle every frame waiting (the first with ``timeout`` s), then the timers; return frames handled.

        RT-safe in the cyclic path (SYNC, PDOs); SDO and NMT are not.
        """
        n = 0
        msg = self.bus.recv(timeout)
        while msg is not None:
            n += 1
            self.handle(msg)
            msg = self.bus.recv(0.0)
        self.tick()
        return n

    def tick(self) -> None:
        """Watchdogs, event-driven TPDOs and the heartbeat producer, at the drive's clock. RT-safe."""
        if self.dead:
            return
        now = self.clock()
        self._watchdogs(now)
        self._event_tpdos(now)
        self._heartbeat_due(now)

    def handle(self, msg) -> None:
        if self.dead or msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        cob = msg.arbitration_id
        nid = self.node_id
        operational = self.nmt_state == C.STATE_OPERATIONAL
        if cob == self.sync_cob_id & 0x7FF:
            if operational:
                self._on_sync(C.decode_sync(msg.data))
            return
        if operational:
            for p in self.rpdos:
                if cob == p.rx_id:
                    self._on_rpdo(p, msg.data)
                    return
        if cob == C.COB_NMT:
            if len(msg.data) >= C.NMT_DLC:
                cmd, target = C.decode_nmt(msg.data)
                if target in (0, nid):
                    self._on_nmt(cmd)
                    self._follow_filters()  # a reset restores the COB-IDs
        elif cob == C.COB_SDO_RX + nid:
            if self.nmt_state != C.STATE_STOPPED and len(msg.data) == 8:  # CiA 301: an SDO frame has DLC 8
                self._master_back()
                answer = self._sdo.on_request(msg.data)
                self._follow_filters()  # before the answer: the master's next frame may use what it wrote
                if answer is not None:
                    self._sdo_tx.data[:] = answer
                    self.bus.send(self._sdo_tx)
                if operational:
                    self._event_tpdos(self.clock())  # an SDO write may have changed what they carry
        elif self.consumer_hb & 0xFFFF and cob == C.COB_HEARTBEAT + ((self.consumer_hb >> 16) & 0x7F):
            self._hb_seen = self.clock()
            self.causes.discard("heartbeat")
            self._master_back()

    def _master_back(self) -> None:
        """A frame of the master: an RPDO timeout's cause is gone (the reset bit may clear the fault)."""
        self.causes.discard("rpdo-timeout")

    def _on_sync(self, counter: int) -> None:
        f = self.faults
        if f.stop_at is not None and self.cycles >= f.stop_at:
            self.dead = True
            return
        now = self.clock()
        self._watchdogs(now)
        if self.nmt_state != C.STATE_OPERATIONAL:
            return  # a watchdog's reaction (0x1029) took the node out of OPERATIONAL: no PDOs any more
        for p in self.rpdos:  # synchronous RPDOs of the past period: the data received last acts now
            if p.pending is not None:
                values, p.pending = p.pending, None
                self._apply_rpdo(p, values)
        demand = self.valve_counts()  # the plant and the sampling below do not change the device state
        if self.last_sync:
            self._u[0] = C.setpoint_v(demand, self.lsb_v)
            self._advance(counter, now)
        self.last_sync = counter or 1
        self._last_sync_t = now
        self._update_position()
        self._spool_counts = spool = self.spool_actual
        if abs(demand - spool) > SPOOL_DEVIATION_COUNTS:
            self._deviation_syncs += 1
        else:
            self._deviation_syncs = 0
        if f.emcy_at is not None and self.cycles == f.emcy_at:
            self._fault(C.EMCY_GENERIC)
        muted = f.mute_at is not None and f.mute_at <= self.cycles < f.mute_at + f.mute_cycles
        for p in self.tpdos:
            if not p.valid or not p.n_mapped or p.trans_type > 240:
                continue
            if p.trans_type == 0:  # synchronous acyclic: at this SYNC if the data changed (CiA 301 7.2.2.2)
                p.pack()
                if p.last_data == bytes(p.msg.data):
                    continue
            elif p.sync_start and not p.started:
                if counter and counter != p.sync_start:
                    continue  # CiA 301 SYNC start value: the first transmission waits for this counter
                p.started = True
                p.sync_count = p.trans_type
            else:
                p.sync_count += 1
            if p.trans_type and p.sync_count < p.trans_type:
                continue
            p.sync_count = 0
            if muted:
                continue
            if p.number == 1 and f.bad_tpdo_at is not None and self.cycles == f.bad_tpdo_at:
                self.bus.send(can.Message(arbitration_id=p.can_id, data=b"\x01\x02\x03", is_extended_id=False))
                continue
            p.pack()
            p.last_data, p.last_tx = bytes(p.msg.data), now
            if p.number == 1 and f.lag_cycles > 0:
                self._lagged.append(bytes(p.msg.data))
                if len(self._lagged) <= f.lag_cycles:
                    continue
                self.bus.send(can.Message(arbitration_id=p.can_id, data=self._lagged.pop(0), is_extended_id=False))
                self.tpdo_tx += 1
                continue
            if p.number == 1 and f.late_at is not None:
                if self.cycles == f.late_at:
                    self._late = can.Message(arbitration_id=p.can_id, data=bytes(p.msg.data), is_extended_id=False)
                    continue
                if self._late is not None:
                    late, self._late = self._late, None
                    self.bus.send(late)
            self.bus.send(p.msg)
            self.tpdo_tx += 1
        self._event_tpdos(now)
        self.cycles += 1

    def _advance(self, counter: int, now: float) -> None:
        """Integrate the plant from the previous SYNC to this one under ``self._u``. RT-safe."""
        if self.timing == "elapsed":
            span = now - self._last_sync_t
            span = MAX_ADVANCE_S if span > MAX_ADVANCE_S else span
            if span > 0.0:
                self.plant.advance(self._u, span, max(1, math.ceil(span / self.substep_s - 1e-6)))
            return
        gap = C.sync_gap(self.last_sync, counter) if counter else 1
        period = self.cycle_period_us * 1e-6 if self.cycle_period_us else self.dt_s
        if period == self.dt_s:
            n = self.substeps
        else:
            n = max(1, math.ceil(period / self.substep_s - 1e-6))
        for _ in range(min(gap, MAX_LOST_SYNCS)):
            self.plant.advance(self._u, period, n)

    def _event_tpdos(self, now: float) -> None:
        """TPDOs of type 254/255: on a change of their data after the inhibit time, or when the event timer expires."""
        if self.nmt_state != C.STATE_OPERATIONAL:
            return
        for p in self.tpdos:
            if p.trans_type < 254 or not p.valid or not p.n_mapped:
                continue
            if p.last_tx is not None:
                since = now - p.last_tx
                if since < p.inhibit_100us * 1e-4:
                    continue  # CiA 301 inhibit time: not again before it has passed
            p.pack()
            changed = p.last_data != bytes(p.msg.data)
            timer = p.event_timer_ms and p.last_tx is not None and since >= p.event_timer_ms * 1e-3
            if changed or timer:
                p.last_data, p.last_tx = bytes(p.msg.data), now
                self.bus.send(p.msg)
                self.tpdo_tx += 1

    def _on_rpdo(self, p: _Pdo, data) -> None:
        if len(data) < p.layout.size:
            self.rpdo_bad += 1
            self._fault(C.EMCY_PDO_LENGTH, communication=True)
            return
        self.rpdo_rx += 1
        p.seen = self.clock()
        self._master_back()
        values = p.layout.unpack_from(data, 0)
        if p.trans_type <= 240:
            if values == p.pending:
                self.rpdo_dup += 1  # the same frame again in one period (a repeating bridge): counted
            p.pending = values  # CiA 301: the data received last before the SYNC acts at the SYNC
        else:
            self._apply_rpdo(p, values)

    def _watchdogs(self, now: float) -> None:
        if self.consumer_hb & 0xFFFF and self._hb_seen is not None and "heartbeat" not in self.causes:
            limit_us = (self.consumer_hb & 0xFFFF) * 1000
            if round((now - self._hb_seen) * 1e6) > limit_us:
                self._hb_seen = None  # re-armed by the next heartbeat
                self._fault(C.EMCY_HEARTBEAT, "heartbeat", communication=True)
        if self.nmt_state != C.STATE_OPERATIONAL:
            return
        for p in self.rpdos:
            if (
                p.event_timer_ms
                and p.seen is not None
                and p.valid
                and round((now - p.seen) * 1e6) > p.event_timer_ms * 1000
            ):
                p.seen = None  # re-armed by the next reception
                self._fault(C.EMCY_RPDO_TIMEOUT, "rpdo-timeout", communication=True)
                if self.nmt_state != C.STATE_OPERATIONAL:
                    return

    # ------------------------------------------------------------ NMT (CiA 301 7.3.2)
    def _leave_operational(self, state: int) -> None:
        """Any way out of OPERATIONAL: no PDOs any more, so an ACTIVE drive holds (TR5) at once."""
        if self.nmt_state == C.STATE_OPERATIONAL:
            for p in self.rpdos:
                p.pending = None
                p.seen = None
            if self.state == C.ACTIVE:
                self.state = C.HOLD
                self._settled = None
        self.nmt_state = state
        self._send_heartbeat(state)  # at once, also when the state does not change (the master sees it)

    def _on_nmt(self, cmd: int) -> None:
        if cmd == C.NMT_START:
            if self.nmt_state != C.STATE_OPERATIONAL:
                self.last_sync = 0
                for p in (*self.rpdos, *self.tpdos):
                    p.restart()
                self.nmt_state = C.STATE_OPERATIONAL
            self._send_heartbeat(C.STATE_OPERATIONAL)  # at once: the master waits for it before SYNC
        elif cmd == C.NMT_STOP:
            self._leave_operational(C.STATE_STOPPED)
        elif cmd == C.NMT_PRE_OPERATIONAL:
            self._leave_operational(C.STATE_PRE_OPERATIONAL)
        elif cmd == C.NMT_RESET_NODE:
            self.nmt_state = C.STATE_PRE_OPERATIONAL
            self._reset_communication()
            self._reset_application()
            self._boot_up()
        elif cmd == C.NMT_RESET_COMMUNICATION:
            if self.nmt_state == C.STATE_OPERATIONAL and self.state == C.ACTIVE:
                self.state = C.HOLD
                self._settled = None
            self.nmt_state = C.STATE_PRE_OPERATIONAL
            self._reset_communication()
            self._boot_up()

    def _send_heartbeat(self, state: int) -> None:
        C.encode_heartbeat(self._hb.data, state)
        self.bus.send(self._hb)

    def _heartbeat_due(self, now: float) -> None:
        if self.heartbeat_ms <= 0:
            return
        if now >= self._next_hb:
            self._send_heartbeat(self.nmt_state)
            period = self.heartbeat_ms * 1e-3
            self._next_hb += period
            if self._next_hb < now:  # far behind (a slow machine): do not send a burst
                self._next_hb = now + period

    # ------------------------------------------------------------ SDO: object access (hil/sdo_server.py)
    def _entry(self, index: int, sub: int) -> OD.Entry:
        obj = OD.find(index)
        if obj is None:
            raise SdoAbort(ABORT["no-object"])
        for e in obj.entries:
            if e.sub == sub:
                return e
        raise SdoAbort(ABORT["no-sub-index"])  # also for sub 0 of none, and the sub of a VAR other than 0

    def _size_of(self, index: int, sub: int) -> int | None:
        e = self._entry(index, sub)
        return None if e.dtype == "VSTR" else OD.BITS[e.dtype] // 8

    def _value(self, index: int, sub: int):
        """The present value of an object (the entry exists)."""
        if _is_pdo_comm(index) and sub:
            p = self.rpdos[index - 0x1400] if index < 0x1800 else self.tpdos[index - 0x1800]
            return {1: p.cob_id, 2: p.trans_type, 3: p.inhibit_100us, 5: p.event_timer_ms, 6: p.sync_start}[sub]
        if _is_pdo_map(index):
            p = self.rpdos[index - 0x1600] if index < 0x1A00 else self.tpdos[index - 0x1A00]
            return p.n_mapped if sub == 0 else p.entries[sub - 1]
        name = _ATTR.get((index, sub))
        return getattr(self, name) if name is not None else self._const[(index, sub)]

    def _sdo_read(self, index: int, sub: int) -> bytes:
        e = self._entry(index, sub)
        if e.access == "wo":
            raise SdoAbort(ABORT["write-only"])
        value = self._value(index, sub)
        if e.dtype == "VSTR":
            return str(value).encode("ascii")
        return struct.pack("<" + _FMT[e.dtype], value)

    def _sdo_write(self, index: int, sub: int, data: bytes, size_indicated: bool) -> None:
        e = self._entry(index, sub)
        if e.access in ("ro", "const"):
            raise SdoAbort(ABORT["read-only"])
        size = OD.BITS[e.dtype] // 8
        if len(data) != size and (size_indicated or len(data) < size):
            raise SdoAbort(ABORT["too-long"] if len(data) > size else ABORT["too-short"])
        if self.nmt_state == C.STATE_OPERATIONAL and _pre_operational_only(index):
            raise SdoAbort(ABORT["device-state"])
        self._write(index, sub, struct.unpack_from("<" + _FMT[e.dtype], data)[0])

    def _write(self, index: int, sub: int, value: int) -> None:
        """Check and apply a value for a writable object; raise SdoAbort (CiA 301 codes) to refuse it."""
        if _is_pdo_comm(index):
            tx = index >= 0x1800
            self._write_pdo_comm(self.tpdos[index - 0x1800] if tx else self.rpdos[index - 0x1400], sub, value)
        elif _is_pdo_map(index):
            tx = index >= 0x1A00
            self._write_pdo_map(self.tpdos[index - 0x1A00] if tx else self.rpdos[index - 0x1600], sub, value)
        elif index == 0x6040:
            self._control(value)
        elif index == 0x6300:
            self._set_setpoint(value)
        elif index == 0x6314:
            if not -C.SETPOINT_FULL_SCALE <= value <= C.SETPOINT_FULL_SCALE:
                raise SdoAbort(ABORT["value-range"])
            self.hold_setpoint = value
        elif index in (0x6042, 0x6043):
            if value not in ((1,) if index == 0x6042 else (1, 2)):
                raise SdoAbort(ABORT["value-range"])
            if self.state not in _CONFIGURABLE_STATES:
                raise SdoAbort(ABORT["device-state"])
            if index == 0x6042:
                self.device_mode = value
            else:
                self.control_mode = value
        elif index == 0x1017:
            self.heartbeat_ms = value
            self._next_hb = self.clock()
        elif index == 0x1016:
            node = (value >> 16) & 0xFF
            if value >> 24 or (value & 0xFFFF and not 1 <= node <= 127):
                raise SdoAbort(ABORT["value-range"])  # bits 24-31 reserved; node id 1..127
            self.consumer_hb = value
            self._hb_seen = None  # armed by the first heartbeat of that producer
            self.causes.discard("heartbeat")
        elif index == 0x1029:
            if value > 2:
                raise SdoAbort(ABORT["value-range"])
            self.comm_error_behavior = value
        elif index == 0x1006:
            if value and not OD.CYCLE_PERIOD_MIN_US <= value <= OD.CYCLE_PERIOD_MAX_US:
                raise SdoAbort(ABORT["value-range"])
            self.cycle_period_us = value
        elif index == 0x1005:
            if value & 0x40000000 or value & 0x7FF == 0 or value & 0xBFFFF800:
                raise SdoAbort(ABORT["value-range"])  # this device consumes SYNC, it cannot produce it
            self.sync_cob_id = value
        elif index == 0x1014:
            if value & 0x7FFFF800 or value & 0x7FF == 0:
                raise SdoAbort(ABORT["value-range"])  # bits 29/30 (29-bit id, reserved) not supported; id 0
            if not self.emcy_cob_id & OD.PDO_DISABLED and (value & 0x7FF) != (self.emcy_cob_id & 0x7FF):
                raise SdoAbort(ABORT["value-range"])  # CiA 301: the CAN-ID cannot change while EMCY exists
            self.emcy_cob_id = value
            self._emcy.arbitration_id = value & 0x7FF
        else:  # pragma: no cover - every rw object of od.py has its branch above
            raise SdoAbort(ABORT["general"])

    def _write_pdo_comm(self, p: _Pdo, sub: int, value: int) -> None:
        if sub == 1:
            if p.valid and not value & OD.PDO_DISABLED and (value & 0x7FF) != p.can_id:
                raise SdoAbort(ABORT["value-range"])  # CAN-ID of an existing PDO cannot change
            if value & OD.PDO_EXTENDED or value & 0x1FFFF800 or not 1 <= value & 0x7FF <= 0x7FF:
                raise SdoAbort(ABORT["value-range"])  # 29-bit ids (bit 29) and id 0 are not supported
            p.cob_id = value
            p.restart()
            if p.tx and p.msg is not None:
                p.msg.arbitration_id = p.can_id
        elif sub == 2:
            if value not in (OD.TPDO_TRANSMISSION_TYPES if p.tx else OD.RPDO_TRANSMISSION_TYPES):
                raise SdoAbort(ABORT["value-range"])  # RTR-only (252/253) and reserved types
            p.trans_type = value
            p.restart()
        elif sub == 3:
            if p.valid:
                raise SdoAbort(ABORT["device-state"])  # CiA 301: not while the PDO exists
            p.inhibit_100us = value
        elif sub == 5:
            p.event_timer_ms = value
            if not p.tx and value == 0:
                p.seen = None
        elif sub == 6:
            if p.valid:
                raise SdoAbort(ABORT["device-state"])
            p.sync_start = value

    def _write_pdo_map(self, p: _Pdo, sub: int, value: int) -> None:
        if p.valid:
            raise SdoAbort(ABORT["device-state"])  # CiA 301: mapping changes only while the PDO does not exist
        if sub == 0:
            if value > 8:
                raise SdoAbort(ABORT["pdo-length"])
            total = sum(self._check_entry(p.entries[i], p.tx) for i in range(value))
            if total > 64:
                raise SdoAbort(ABORT["pdo-length"])
            p.n_mapped = value
            self._compile(p)
        else:
            if p.n_mapped != 0:
                raise SdoAbort(ABORT["device-state"])  # sub 0 must be 0 while entries are written
            if value:
                self._check_entry(value, p.tx)
            p.entries[sub - 1] = value
