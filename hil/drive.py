"""The emulated hydraulic axis drive: one CiA 408 valve + cylinder axis of the numba plant behind a CANopen node.

What a master sees is what CiA 301 and CiA 408 specify, with the object
dictionary of hil/od.py (the EDS is generated from it):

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
TR5     ACTIVE -> HOLD              M = 0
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
The hold setpoint 0x6314:01 is refused (0x08000022) in NMT OPERATIONAL: the
hold a fault falls back on cannot be changed in operation by another node.
0x6042 device mode accepts only 1 (setpoint via bus), 0x6043 control mode
1 or 2 (spool position open / closed loop: the same spool model here); both
only in NOT_READY, INIT, DISABLED or FAULT_DISABLED (else abort 0x08000022).

**PDOs** (CiA 301): two RPDOs and two TPDOs, mapped and configured through
SDO with the CiA 301 procedure (COB-ID bit 31 = 1, sub 0 = 0, entries,
sub 0 = n, COB-ID bit 31 = 0); entries are checked when written and the
whole map when sub 0 is set; the abort codes are CiA 301's (0x08000022
while the PDO exists or sub 0 != 0, 0x06020000 no such object, 0x06040041
not mappable, 0x06040042 longer than 64 bits, 0x06090030 CAN-ID change of
an existing PDO or an unsupported transmission type). RPDO transmission
types 0..240 are synchronous (a frame received between SYNC k and k+1 is
applied at SYNC k+1), 254/255 act at once; TPDO types 1..240 send on every
n-th SYNC. An RPDO shorter than its mapping: EMCY 0x8210 and a fault.

**Watchdogs**, checked on every SYNC and every ``poll`` against the drive's
clock: the consumer heartbeat 0x1016:01 (producer node << 16 | ms; armed by
the first heartbeat from that producer; expiry: EMCY 0x8130) and the RPDO1
event timer 0x1400:05 (ms; armed by the first RPDO1 in OPERATIONAL;
expiry: EMCY 0x8250). Either is a fault (FAULT_HOLD, spool on the hold
setpoint; error register bits 0 and 4) and changes the NMT state per
0x1029:01 (0 pre-operational, the default; 1 no change; 2 stopped). A
timeout of T ms is detected at the first check more than T ms after the
last frame: with SYNC every dt, T / dt + 1 periods after it.

**The plant** advances only on SYNC in OPERATIONAL, one control period per
SYNC period since the previous SYNC (a gap in the SYNC counter means lost
SYNCs: the plant advances over them too, so its time stays right; none on
the first SYNC after NMT start: that is t = 0). At SYNC k+1 the drive first
applies the synchronous RPDO received in period k, then integrates the
plant over that period under the resulting spool demand, samples the
position (plant.measure, rounded to 0.1 um) and sends its TPDOs: the valve
sees command k over [t_k, t_k+1], the zero-latency hold of the simulation
(hil.run.simulate_reference), so a lockstep run equals it sample for sample.

SDO requests are served by canopen's LocalNode; every live object comes
from a read callback and every write goes through a write callback that
checks and applies it, so the cyclic path never touches canopen. One thread
calls ``poll`` (or ``handle`` and ``tick``); nothing here starts a thread.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError

from hil import codec as C
from hil import od as OD
from plant.model import Plant

__all__ = ["DriveNode", "DriveFaults", "eds_path", "dbc_path"]

ABORT_STATE = 0x08000022  # data cannot be transferred or stored because of the present device state
ABORT_RANGE = 0x06090030  # value range of parameter exceeded
ABORT_NO_OBJECT = 0x06020000  # object does not exist in the object dictionary
ABORT_NOT_MAPPABLE = 0x06040041  # object cannot be mapped to the PDO
ABORT_PDO_LENGTH = 0x06040042  # number and length of the objects to be mapped would exceed PDO length
ABORT_READ_ONLY = 0x06010002

_FMT = {"U8": "B", "U16": "H", "U32": "I", "I8": "b", "I16": "h", "I32": "i"}
SPOOL_DEVIATION_COUNTS = C.SETPOINT_FULL_SCALE // 10  # bit 11: more than 10 % away ...
SPOOL_DEVIATION_SYNCS = 10  # ... for more than this many SYNCs
_CONFIGURABLE_STATES = (C.NOT_READY, C.INIT, C.DISABLED, C.FAULT_DISABLED)
_FAULT_STATES = (C.FAULT_DISABLED, C.FAULT_HOLD, C.FAULT_REACTION)


def eds_path() -> str:
    """Path of the shipped EDS file (the drive's object dictionary)."""
    return str(Path(__file__).with_name("drsc_drive.eds"))


def dbc_path() -> str:
    """Path of the shipped DBC file (frame layout for cantools / SavvyCAN)."""
    return str(Path(__file__).with_name("drsc_drive.dbc"))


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
    cob_id: int  # with bit 31 (not valid)
    trans_type: int
    event_timer_ms: int = 0
    inhibit_100us: int = 0
    sync_start: int = 0
    entries: list = field(default_factory=lambda: [0] * 8)
    n_mapped: int = 0
    # compiled
    layout: struct.Struct | None = None
    objects: tuple = ()
    getters: tuple = ()  # TPDO: one callable per mapped object, giving its value
    msg: can.Message | None = None
    sync_count: int = 0
    started: bool = False  # the SYNC start value was seen
    pending: tuple | None = None  # a synchronous RPDO's values, applied at the next SYNC

    @property
    def valid(self) -> bool:
        return not self.cob_id & OD.PDO_DISABLED

    @property
    def can_id(self) -> int:
        return self.cob_id & 0x7FF


class DriveNode:
    """One emulated axis drive on ``bus`` (injected; the node never opens or closes it). Not RT-safe to construct.

    ``heartbeat_ms`` is the power-on value of 0x1017 (0: only the boot-up
    message, until a master writes 0x1017). ``clock`` (seconds) times the
    heartbeats and the watchdogs: the monotonic wall clock by default; a
    lockstep run in one process passes its simulated bus time.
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
        heartbeat_ms: int = 0,
        faults: DriveFaults | None = None,
        clock=time.monotonic,
    ):
        if not 1 <= node_id <= 127:
            raise ValueError(f"node id {node_id} must be 1..127")
        self.bus = bus
        self.node_id = node_id
        self.dt_s = float(dt_s)
        self.substeps = int(substeps)
        self.full_scale_v = float(full_scale_v)
        self.lsb_v = C.setpoint_lsb_v(self.full_scale_v)
        self.faults = faults or DriveFaults()
        self.clock = clock
        self._plant_params = plant_params
        self._x0_mm = float(x0_mm)
        self._power_on_heartbeat_ms = int(heartbeat_ms)
        self._half_stroke_mm = 0.5 * float(plant_params["stroke_m"]) * 1e3
        # canopen: the object dictionary and SDO server; fed by hand from handle(), no notifier thread
        self.network = canopen.Network(bus)
        self.local = canopen.LocalNode(node_id, OD.build_od(node_id))
        self.local._write_callbacks.remove(self.local.nmt.on_write)  # its heartbeat would start a thread
        self.local.add_read_callback(self._on_sdo_read)
        self.local.add_write_callback(self._on_sdo_write)
        self.network.add_node(self.local)
        self._hb = can.Message(arbitration_id=C.COB_HEARTBEAT + node_id, data=bytearray(1), is_extended_id=False)
        self._emcy = can.Message(arbitration_id=C.COB_EMCY + node_id, data=bytearray(C.EMCY_DLC), is_extended_id=False)
        self.exit_requested = False
        self.dead = False
        self._late: can.Message | None = None  # a TPDO held back by DriveFaults.late_at
        self._lagged: list[bytes] = []  # TPDO1 data held back by DriveFaults.lag_cycles
        self._power_on()

    # ------------------------------------------------------------ state
    def _power_on(self) -> None:
        """Power-on / NMT reset node: defaults of the object dictionary, plant at rest, NOT_READY -> INIT."""
        self.local.data_store.clear()
        self._reset_communication()
        self.plant = Plant([self._plant_params], [self._x0_mm], substeps=self.substeps, seed=0)
        self._u = np.zeros(1)  # spool demand applied over the current period, V
        self._x = np.zeros(1)
        self.nmt_state = C.STATE_PRE_OPERATIONAL
        self.state = C.NOT_READY
        self.control_word = 0
        self.setpoint = 0  # 0x6300:01, counts (limited)
        self.limit_touched = False
        self.hold_setpoint = 0  # 0x6314:01, counts
        self.device_mode = 1  # 0x6042
        self.control_mode = 2  # 0x6043
        self.error_register = 0
        self.causes: set[str] = set()  # faults whose cause persists (a reset is refused while any is set)
        self._deviation_syncs = 0
        self.cycles = 0  # SYNCs answered
        self.rpdo_rx = self.rpdo_bad = self.rpdo_dup = 0
        self.tpdo_tx = 0
        self.emcy_tx: list[int] = []  # error codes sent, in order
        self._next_hb = self.clock()
        self._update_position()
        self._spool_counts = self.spool_actual
        self._settled = None  # (control word, state) after the last evaluation of the state machine
        self.state = C.INIT  # TR1: initialisation done

    def _reset_communication(self) -> None:
        """NMT reset communication (and power-on): the communication objects 0x1000-0x1FFF to their defaults."""
        for index in list(self.local.data_store):
            if index < 0x2000:
                del self.local.data_store[index]
        self.heartbeat_ms = self._power_on_heartbeat_ms  # 0x1017
        self.comm_error_behavior = 0  # 0x1029:01
        self.cycle_period_us = 0  # 0x1006
        self.sync_cob_id = C.COB_SYNC  # 0x1005
        self.consumer_hb = 0  # 0x1016:01: node << 16 | ms
        self._hb_seen: float | None = None  # last heartbeat of the monitored producer (None: not armed)
        self._rpdo_seen: float | None = None  # last RPDO1 in OPERATIONAL (None: not armed)
        self.last_sync = 0  # SYNC counter of the previous SYNC; 0: none yet since NMT start
        self.rpdos = [_Pdo(n, OD.entry(0x1400 + n - 1, 1).default + self.node_id, 1) for n in range(1, OD.N_RPDO + 1)]
        self.tpdos = [_Pdo(n, OD.entry(0x1800 + n - 1, 1).default + self.node_id, 1) for n in range(1, OD.N_TPDO + 1)]
        for pdos, map_base in ((self.rpdos, 0x1600), (self.tpdos, 0x1A00)):
            for p in pdos:
                n = OD.entry(map_base + p.number - 1, 0).default
                p.n_mapped = n
                for i in range(n):
                    p.entries[i] = OD.entry(map_base + p.number - 1, i + 1).default
                self._compile(p, p in self.tpdos)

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
        y = float(self.plant.state[0]["y_v"])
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
        return {p.can_id for p in self.tpdos} | {C.COB_EMCY + nid, C.COB_HEARTBEAT + nid, C.COB_SDO_TX + nid}

    @property
    def faulted(self) -> bool:
        """True while the device state is FAULT_DISABLED, FAULT_HOLD or FAULT_REACTION."""
        return self.state in _FAULT_STATES

    def describe(self) -> str:
        """One line: cycles, commands, state, spool demand, NMT state and the EMCYs sent. Not RT-safe."""
        emcy = ", ".join(f"EMCY 0x{c:04X} ({C.EMCY_TEXT.get(c, 'manufacturer-specific')})" for c in self.emcy_tx)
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
        if communication and self.nmt_state == C.STATE_OPERATIONAL:
            if self.comm_error_behavior == 0:
                self._nmt_to(C.STATE_PRE_OPERATIONAL)
            elif self.comm_error_behavior == 2:
                self._nmt_to(C.STATE_STOPPED)

    def _send_emcy(self, code: int) -> None:
        C.encode_emcy(self._emcy.data, code, self.error_register)
        self.emcy_tx.append(code)
        self.bus.send(self._emcy)

    # ------------------------------------------------------------ PDO mapping
    def _compile(self, p: _Pdo, tx: bool) -> None:
        """Compile a PDO's mapping into a struct layout (checked when written: never fails here)."""
        fmt, objects = "<", []
        for raw in p.entries[: p.n_mapped]:
            index, sub, _bits = raw >> 16, (raw >> 8) & 0xFF, raw & 0xFF
            fmt += _FMT[OD.entry(index, sub).dtype]
            objects.append((index, sub))
        p.layout = struct.Struct(fmt)
        p.objects = tuple(objects)
        p.getters = tuple(self._getter(index, sub) for index, sub in objects) if tx else ()
        p.pending = None
        p.sync_count = 0
        p.started = False
        if tx:
            p.msg = can.Message(arbitration_id=p.can_id, data=bytearray(p.layout.size), is_extended_id=False)

    def _check_entry(self, raw: int, tx: bool) -> int:
        """Bits of a mapping entry, or an SDO abort (CiA 301) if it cannot be mapped."""
        index, sub, bits = raw >> 16, (raw >> 8) & 0xFF, raw & 0xFF
        e = OD.entry(index, sub)
        if e is None:
            raise SdoAbortedError(ABORT_NO_OBJECT)
        direction_ok = e.access in ("ro", "rw", "const") if tx else e.access in ("rw", "wo")
        if not e.pdo or not direction_ok or OD.BITS.get(e.dtype) != bits:
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        return bits

    def _getter(self, index: int, sub: int):
        """A callable giving the value of a TPDO-mappable object (chosen once, when the PDO is mapped).

        Every object od.py marks mappable and readable has one; ``_check_entry``
        refused any other before this is asked.
        """
        return {
            0x6041: lambda: self.status_word,
            0x6601: lambda: self.position,
            0x6301: lambda: self._spool_counts,  # sampled at this SYNC
            0x6040: lambda: self.control_word,
            0x6300: lambda: self.setpoint,
            0x1001: lambda: self.error_register,
        }[index]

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
        self._send_heartbeat(C.STATE_BOOTUP)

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
        """Watchdogs and the heartbeat producer, at the drive's clock. RT-safe."""
        if self.dead:
            return
        now = self.clock()
        self._watchdogs(now)
        self._heartbeat_due(now)

    def handle(self, msg) -> None:
        if self.dead or msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        cob = msg.arbitration_id
        nid = self.node_id
        operational = self.nmt_state == C.STATE_OPERATIONAL
        if cob == self.sync_cob_id:
            if operational:
                self._on_sync(C.decode_sync(msg.data))
            return
        if operational:
            for p in self.rpdos:
                if p.valid and cob == p.can_id:
                    self._on_rpdo(p, msg.data)
                    return
        if cob == C.COB_NMT:
            if len(msg.data) >= C.NMT_DLC:
                cmd, target = C.decode_nmt(msg.data)
                if target in (0, nid):
                    self._on_nmt(cmd)
        elif cob == C.COB_SDO_RX + nid:
            if self.nmt_state != C.STATE_STOPPED:
                self.network.notify(cob, msg.data, msg.timestamp)
        elif self.consumer_hb and cob == C.COB_HEARTBEAT + (self.consumer_hb >> 16):
            self._hb_seen = self.clock()
            self.causes.discard("heartbeat")

    def _on_sync(self, counter: int) -> None:
        f = self.faults
        if f.stop_at is not None and self.cycles >= f.stop_at:
            self.dead = True
            return
        now = self.clock()
        self._watchdogs(now)
        if self.nmt_state != C.STATE_OPERATIONAL:
            return  # a watchdog's reaction (0x1029) took the node out of OPERATIONAL: no PDOs any more
        for p in self.rpdos:  # synchronous RPDOs of the past period take effect now
            if p.pending is not None:
                values, p.pending = p.pending, None
                self._apply_rpdo(p, values)
        if self.last_sync:
            gap = C.sync_gap(self.last_sync, counter) if counter else 1
            self._u[0] = C.setpoint_v(self.valve_counts(), self.lsb_v)
            for _ in range(min(gap, 16)):
                self.plant.advance(self._u, self.dt_s, self.substeps)
        self.last_sync = counter or 1
        self._update_position()
        self._spool_counts = spool = self.spool_actual
        if abs(self.valve_counts() - spool) > SPOOL_DEVIATION_COUNTS:
            self._deviation_syncs += 1
        else:
            self._deviation_syncs = 0
        if f.emcy_at is not None and self.cycles == f.emcy_at:
            self._fault(C.EMCY_GENERIC)
        muted = f.mute_at is not None and f.mute_at <= self.cycles < f.mute_at + f.mute_cycles
        for p in self.tpdos:
            if not p.valid or not p.n_mapped:
                continue
            if p.sync_start and not p.started:
                if counter and counter != p.sync_start:
                    continue  # CiA 301 SYNC start value: the first transmission waits for this counter
                p.started = True
                p.sync_count = p.trans_type
            else:
                p.sync_count += 1
            if p.sync_count < p.trans_type:
                continue
            p.sync_count = 0
            if muted:
                continue
            if p.number == 1 and f.bad_tpdo_at is not None and self.cycles == f.bad_tpdo_at:
                self.bus.send(can.Message(arbitration_id=p.can_id, data=b"\x01\x02\x03", is_extended_id=False))
                continue
            p.layout.pack_into(p.msg.data, 0, *[g() for g in p.getters])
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
        self.cycles += 1

    def _on_rpdo(self, p: _Pdo, data) -> None:
        if len(data) < p.layout.size:
            self.rpdo_bad += 1
            self._fault(C.EMCY_PDO_LENGTH, communication=True)
            return
        self.rpdo_rx += 1
        if p.number == 1:
            self._rpdo_seen = self.clock()
            self.causes.discard("rpdo-timeout")
        values = p.layout.unpack_from(data, 0)
        if p.trans_type <= 240:
            if p.pending is not None:  # a second RPDO in one SYNC period
                if values == p.pending:
                    self.rpdo_dup += 1  # the same frame again: harmless, counted
                    return
                if self._stop_request(p, values):
                    p.pending = values  # a request to stop always wins (the master's safe stop, mid-period)
                    return
                # different motion for the same period: a second producer of this COB-ID. CAN has no
                # authentication, so the drive cannot tell which one is its master: it stops.
                p.pending = None
                self._fault(C.EMCY_CAN_ID_COLLISION, communication=True)
                return
            p.pending = values  # synchronous: applied at the next SYNC
        else:
            self._apply_rpdo(p, values)

    @staticmethod
    def _stop_request(p: _Pdo, values: tuple) -> bool:
        """The RPDO's control word asks for less than ACTIVE (no M bit: HOLD, DISABLED, a reset)."""
        for (index, _sub), v in zip(p.objects, values, strict=True):
            if index == 0x6040:
                return not v & C.CW_M
        return False

    def _watchdogs(self, now: float) -> None:
        if self.consumer_hb and self._hb_seen is not None and "heartbeat" not in self.causes:
            limit_us = (self.consumer_hb & 0xFFFF) * 1000
            if limit_us and round((now - self._hb_seen) * 1e6) > limit_us:
                self._hb_seen = None  # re-armed by the next heartbeat
                self._fault(C.EMCY_HEARTBEAT, "heartbeat", communication=True)
        timer_ms = self.rpdos[0].event_timer_ms
        if (
            timer_ms
            and self._rpdo_seen is not None
            and self.nmt_state == C.STATE_OPERATIONAL
            and round((now - self._rpdo_seen) * 1e6) > timer_ms * 1000
        ):
            self._rpdo_seen = None  # re-armed by the next RPDO1
            self._fault(C.EMCY_RPDO_TIMEOUT, "rpdo-timeout", communication=True)

    def _nmt_to(self, state: int) -> None:
        was_running = self.nmt_state == C.STATE_OPERATIONAL
        self.nmt_state = state
        if state != C.STATE_OPERATIONAL and was_running:
            self.exit_requested = True  # `drsc hil drive` ends once a run is over
        self._send_heartbeat(state)

    def _on_nmt(self, cmd: int) -> None:
        if cmd == C.NMT_START:
            if self.nmt_state != C.STATE_OPERATIONAL:
                self.last_sync = 0
                self._rpdo_seen = None
                self.nmt_state = C.STATE_OPERATIONAL
            self._send_heartbeat(C.STATE_OPERATIONAL)  # at once: the master waits for it before SYNC
        elif cmd == C.NMT_STOP:
            self._nmt_to(C.STATE_STOPPED)
        elif cmd == C.NMT_PRE_OPERATIONAL:
            self._nmt_to(C.STATE_PRE_OPERATIONAL)
        elif cmd == C.NMT_RESET_NODE:
            self._power_on()
            self._send_heartbeat(C.STATE_BOOTUP)
        elif cmd == C.NMT_RESET_COMMUNICATION:
            self._reset_communication()
            self.nmt_state = C.STATE_PRE_OPERATIONAL
            self._send_heartbeat(C.STATE_BOOTUP)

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

    # ------------------------------------------------------------ SDO (canopen LocalNode callbacks)
    def _on_sdo_read(self, index: int, subindex: int, od):
        if 0x1400 <= index < 0x1400 + OD.N_RPDO or 0x1800 <= index < 0x1800 + OD.N_TPDO:
            p = self.rpdos[index - 0x1400] if index < 0x1800 else self.tpdos[index - 0x1800]
            return {1: p.cob_id, 2: p.trans_type, 3: p.inhibit_100us, 5: p.event_timer_ms, 6: p.sync_start}.get(
                subindex
            )
        if 0x1600 <= index < 0x1600 + OD.N_RPDO or 0x1A00 <= index < 0x1A00 + OD.N_TPDO:
            p = self.rpdos[index - 0x1600] if index < 0x1A00 else self.tpdos[index - 0x1A00]
            return p.n_mapped if subindex == 0 else p.entries[subindex - 1]
        if subindex == 0 or index in (0x6300, 0x6301, 0x6314, 0x6601, 0x1016, 0x1029):
            value = {
                0x6601: self.position,
                0x6041: self.status_word,
                0x6040: self.control_word,
                0x6042: self.device_mode,
                0x6043: self.control_mode,
                0x6300: self.setpoint,
                0x6301: self.spool_actual,
                0x6314: self.hold_setpoint,
                0x1001: self.error_register,
                0x1005: self.sync_cob_id,
                0x1006: self.cycle_period_us,
                0x1016: self.consumer_hb,
                0x1017: self.heartbeat_ms,
                0x1029: self.comm_error_behavior,
            }.get(index)
            if subindex == 0 and index in (0x6300, 0x6301, 0x6314, 0x6601, 0x1016, 0x1029):
                return None  # highest sub-index: the dictionary's constant
            return value
        return None

    def _on_sdo_write(self, index: int, subindex: int, od, data: bytes):
        """Check and apply an SDO write; raise SdoAbortedError (CiA 301 codes) to refuse it."""
        if od.data_type in (canopen.objectdictionary.VISIBLE_STRING,):
            raise SdoAbortedError(ABORT_READ_ONLY)
        value = od.decode_raw(data)
        if 0x1400 <= index < 0x1400 + OD.N_RPDO or 0x1800 <= index < 0x1800 + OD.N_TPDO:
            tx = index >= 0x1800
            p = self.tpdos[index - 0x1800] if tx else self.rpdos[index - 0x1400]
            self._write_pdo_comm(p, tx, subindex, value)
        elif 0x1600 <= index < 0x1600 + OD.N_RPDO or 0x1A00 <= index < 0x1A00 + OD.N_TPDO:
            tx = index >= 0x1A00
            p = self.tpdos[index - 0x1A00] if tx else self.rpdos[index - 0x1600]
            self._write_pdo_map(p, tx, subindex, value)
        elif index == 0x6040:
            self._control(value)
        elif index == 0x6300:
            self._set_setpoint(value)
        elif index == 0x6314:
            if self.nmt_state == C.STATE_OPERATIONAL:
                raise SdoAbortedError(ABORT_STATE)  # the hold a fault falls back on cannot change in operation
            if not -C.SETPOINT_FULL_SCALE <= value <= C.SETPOINT_FULL_SCALE:
                raise SdoAbortedError(ABORT_RANGE)
            self.hold_setpoint = value
        elif index in (0x6042, 0x6043):
            if value not in ((1,) if index == 0x6042 else (1, 2)):
                raise SdoAbortedError(ABORT_RANGE)
            if self.state not in _CONFIGURABLE_STATES:
                raise SdoAbortedError(ABORT_STATE)
            if index == 0x6042:
                self.device_mode = value
            else:
                self.control_mode = value
        elif index == 0x1017:
            self.heartbeat_ms = value
            self._next_hb = self.clock()
        elif index == 0x1016:
            self.consumer_hb = value
            self._hb_seen = None  # armed by the first heartbeat of that producer
            self.causes.discard("heartbeat")
        elif index == 0x1029:
            if value > 2:
                raise SdoAbortedError(ABORT_RANGE)
            self.comm_error_behavior = value
        elif index == 0x1006:
            if value not in (0, int(round(self.dt_s * 1e6))):
                # the plant's period is the scenario's: a SYNC is one period of it
                raise SdoAbortedError(ABORT_RANGE)
            self.cycle_period_us = value
        elif index == 0x1005:
            if value & 0x40000000 or value & 0x7FF == 0 or value & 0xBFFFF800:
                raise SdoAbortedError(ABORT_RANGE)  # this device consumes SYNC, it cannot produce it
            self.sync_cob_id = value & 0x7FF

    def _write_pdo_comm(self, p: _Pdo, tx: bool, sub: int, value: int) -> None:
        if sub == 1:
            if p.valid and not value & OD.PDO_DISABLED and (value & 0x7FF) != p.can_id:
                raise SdoAbortedError(ABORT_RANGE)  # CAN-ID of an existing PDO cannot change
            if value & 0x3FFFF800 or not 1 <= value & 0x7FF <= 0x7FF:
                raise SdoAbortedError(ABORT_RANGE)  # 29-bit ids and id 0 are not supported
            p.cob_id = value & (OD.PDO_DISABLED | 0x7FF)
            p.pending = None
            p.sync_count = 0
            p.started = False
            if tx and p.msg is not None:
                p.msg.arbitration_id = p.can_id
        elif sub == 2:
            if tx and not 1 <= value <= 240:
                raise SdoAbortedError(ABORT_RANGE)  # only synchronous cyclic TPDOs here
            if not tx and 240 < value < 254:
                raise SdoAbortedError(ABORT_RANGE)
            p.trans_type = value
            p.sync_count = 0
        elif sub == 3:
            if p.valid:
                raise SdoAbortedError(ABORT_STATE)
            p.inhibit_100us = value
        elif sub == 5:
            p.event_timer_ms = value
            if not tx and p.number == 1 and value == 0:
                self._rpdo_seen = None
        elif sub == 6:
            if p.valid:
                raise SdoAbortedError(ABORT_STATE)
            p.sync_start = value

    def _write_pdo_map(self, p: _Pdo, tx: bool, sub: int, value: int) -> None:
        if p.valid:
            raise SdoAbortedError(ABORT_STATE)  # CiA 301: mapping changes only while the PDO does not exist
        if sub == 0:
            if value > 8:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
            total = sum(self._check_entry(p.entries[i], tx) for i in range(value))
            if total > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
            p.n_mapped = value
            self._compile(p, tx)
        else:
            if p.n_mapped != 0:
                raise SdoAbortedError(ABORT_STATE)  # sub 0 must be 0 while entries are written
            if value:
                self._check_entry(value, tx)
            p.entries[sub - 1] = value
