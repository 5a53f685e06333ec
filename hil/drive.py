"""The emulated hydraulic axis drive: one CANopen node owning one axis of the numba plant.

Per SYNC (only in NMT OPERATIONAL), in this order:

1. the plant advances by one control period per SYNC period that has passed
   since the previous SYNC (1 normally; a gap in the SYNC counter means lost
   SYNCs, and the plant advances over them too, so its time stays right;
   no advance on the first SYNC after NMT start: that is t = 0), with the
   valve command held: the last accepted RPDO setpoint in ACTIVE, the hold
   setpoint 0x6314 (spool centred by default) in HOLD / FAULT_HOLD, 0 in
   DISABLED. RPDOs are synchronous (CiA 301 transmission type 1): one that
   arrives between SYNC k and SYNC k+1 acts from SYNC k+1 on;
2. the sensor (plant.measure: quantised to sensor_resolution_mm) gives x_k,
   rounded to the frame's 0.1 um (hil.codec.position_counts);
3. TPDO1 goes out with x_k, the status word and the SYNC's counter.

An RPDO of the wrong length, or with a setpoint outside +/-10000 counts, is
refused: EMCY (0x8210 / 0x6320), FAULT_HOLD, status bit COMMAND_REJECTED.
SDO requests are served by canopen's LocalNode from hil/drsc_drive.eds;
live objects (0x6601, 0x6041, 0x6300, 0x6301, 0x6040, 0x2102) come from a
read callback, so the cyclic path never touches canopen. Heartbeats
(0x700+n) go out every 0x1017 ms of wall-clock time from ``poll``.

One thread calls ``poll``; nothing here starts a thread.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import can
import canopen
import numpy as np

from hil import codec as C
from plant.model import Plant

__all__ = ["DriveNode", "DriveFaults", "eds_path", "dbc_path"]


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
    ``bad_tpdo_at`` with ``bad_tpdo_kind`` "short" (3 bytes) or "garbage" (7 bytes of 0xFF:
    an invalid SYNC counter 255): that cycle's TPDO is malformed.
    ``offset_at`` / ``offset_mm``: from that cycle on the reported position is off by ``offset_mm``.
    ``mute_at`` / ``mute_cycles``: no TPDO for that many cycles (the plant and heartbeats go on).
    """

    stop_at: int | None = None
    emcy_at: int | None = None
    bad_tpdo_at: int | None = None
    bad_tpdo_kind: str = "short"
    offset_at: int | None = None
    offset_mm: float = 0.0
    mute_at: int | None = None
    mute_cycles: int = 0


class DriveNode:
    """One emulated axis drive on ``bus`` (injected; the node never opens or closes it). Not RT-safe to construct."""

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
        heartbeat_ms: int = 100,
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
        self.heartbeat_ms = int(heartbeat_ms)
        # canopen: the object dictionary and SDO server; fed by hand from poll(), no notifier thread
        self.network = canopen.Network(bus)
        self.local = canopen.LocalNode(node_id, canopen.import_od(eds_path(), node_id))
        self.local._write_callbacks.remove(self.local.nmt.on_write)  # its heartbeat would start a thread
        self.local.add_read_callback(self._on_sdo_read)
        self.local.add_write_callback(self._on_sdo_write)
        self.network.add_node(self.local)
        # preallocated frames (python-can copies on send where it queues; the buffers are reused)
        self._tpdo = can.Message(
            arbitration_id=C.COB_TPDO1 + node_id, data=bytearray(C.TPDO1_DLC), is_extended_id=False
        )
        self._hb = can.Message(arbitration_id=C.COB_HEARTBEAT + node_id, data=bytearray(1), is_extended_id=False)
        self._emcy = can.Message(arbitration_id=C.COB_EMCY + node_id, data=bytearray(C.EMCY_DLC), is_extended_id=False)
        self.exit_requested = False
        self._reset()

    # ------------------------------------------------------------ state
    def _reset(self) -> None:
        self.plant = Plant([self._plant_params], [self._x0_mm], substeps=self.substeps, seed=0)
        self._u = np.zeros(1)  # command applied over the current period, V
        self._x = np.zeros(1)
        self.nmt_state = C.STATE_PRE_OPERATIONAL
        self.state = C.DRIVE_DISABLED
        self.control_word = 0
        self.setpoint = 0  # last accepted RPDO setpoint, counts
        self.hold_setpoint = 0  # 0x6314, counts
        self.rejected = False
        self.error_register = 0
        self.last_sync = 0  # 0: no SYNC yet since NMT start
        self.cycles = 0  # SYNCs answered
        self.rpdo_rx = self.rpdo_stale = self.rpdo_bad = 0
        self.tpdo_tx = 0
        self.dead = False
        self._next_hb = self.clock()
        self._update_position()

    def _update_position(self) -> None:
        self.plant.measure(self._x)
        x = self._x[0]
        f = self.faults
        if f.offset_at is not None and self.cycles >= f.offset_at:
            x += f.offset_mm
        self.position = C.position_counts(x)

    @property
    def status_word(self) -> int:
        sw = 0
        if self.state in (C.DRIVE_HOLD, C.DRIVE_ACTIVE, C.DRIVE_FAULT_HOLD):
            sw |= C.SW_ENABLED
        if self.state == C.DRIVE_ACTIVE:
            sw |= C.SW_ACTIVE
        if self.state == C.DRIVE_FAULT_HOLD:
            sw |= C.SW_FAULT
        if self.rejected:
            sw |= C.SW_COMMAND_REJECTED
        half = 0.5 * float(self._plant_params["stroke_m"]) * 1e3
        if abs(C.position_mm(self.position)) > half:
            sw |= C.SW_CONTROL_DEVIATION
        return sw

    def valve_counts(self) -> int:
        """The setpoint (counts) the valve follows in the present state."""
        if self.state == C.DRIVE_ACTIVE:
            return self.setpoint
        if self.state in (C.DRIVE_HOLD, C.DRIVE_FAULT_HOLD):
            return self.hold_setpoint
        return 0

    # ------------------------------------------------------------ bus
    def start(self) -> None:
        """Announce the node (boot-up heartbeat, state 0x00). Not RT-safe."""
        self._send_heartbeat(C.STATE_BOOTUP)

    def poll(self, timeout: float = 0.0) -> int:
        """Handle every frame waiting (the first with ``timeout`` s), produce a due heartbeat; return frames handled.

        RT-safe in the cyclic path (SYNC, RPDO); SDO and NMT are not.
        """
        n = 0
        msg = self.bus.recv(timeout)
        while msg is not None:
            n += 1
            self.handle(msg)
            msg = self.bus.recv(0.0)
        self._heartbeat_due()
        return n

    def handle(self, msg) -> None:
        if self.dead or msg.is_error_frame or msg.is_remote_frame:
            return
        cob = msg.arbitration_id
        nid = self.node_id
        if cob == C.COB_SYNC:
            if self.nmt_state == C.STATE_OPERATIONAL:
                self._on_sync(C.decode_sync(msg.data))
        elif cob == C.COB_RPDO1 + nid:
            if self.nmt_state == C.STATE_OPERATIONAL:
                self._on_rpdo(msg.data)
        elif cob == C.COB_NMT:
            if len(msg.data) >= C.NMT_DLC:
                cmd, target = C.decode_nmt(msg.data)
                if target in (0, nid):
                    self._on_nmt(cmd)
        elif cob == C.COB_SDO_RX + nid:
            self.network.notify(cob, msg.data, msg.timestamp)

    def _on_sync(self, counter: int) -> None:
        f = self.faults
        if f.stop_at is not None and self.cycles >= f.stop_at:
            self.dead = True
            return
        if self.last_sync:
            gap = C.sync_gap(self.last_sync, counter) if counter else 1
            self._u[0] = C.setpoint_v(self.valve_counts(), self.lsb_v)
            for _ in range(min(gap, 16)):
                self.plant.advance(self._u, self.dt_s, self.substeps)
        self.last_sync = counter or 1
        self._update_position()
        if f.emcy_at is not None and self.cycles == f.emcy_at:
            self._fault(C.EMCY_GENERIC)
        tp = self._tpdo
        if f.mute_at is not None and f.mute_at <= self.cycles < f.mute_at + f.mute_cycles:
            pass
        elif f.bad_tpdo_at is not None and self.cycles == f.bad_tpdo_at:
            bad = can.Message(
                arbitration_id=tp.arbitration_id,
                data=b"\x01\x02\x03" if f.bad_tpdo_kind == "short" else b"\xff" * C.TPDO1_DLC,
                is_extended_id=False,
            )
            self.bus.send(bad)
        else:
            C.encode_tpdo1(tp.data, self.position, self.status_word, counter)
            self.bus.send(tp)
        self.tpdo_tx += 1
        self.cycles += 1

    def _on_rpdo(self, data) -> None:
        if len(data) != C.RPDO1_DLC:
            self.rpdo_bad += 1
            self._reject(C.EMCY_PDO_LENGTH)
            return
        cw, sp, counter = C.decode_rpdo1(data)
        if not -C.SETPOINT_FULL_SCALE <= sp <= C.SETPOINT_FULL_SCALE:
            self.rpdo_bad += 1
            self._reject(C.EMCY_SETPOINT_RANGE)
            return
        if counter != self.last_sync:
            self.rpdo_stale += 1  # a command for an earlier SYNC: keep the one in force
            return
        self.rpdo_rx += 1
        self.rejected = False
        reset_edge = (cw & C.CW_FAULT_RESET) and not (self.control_word & C.CW_FAULT_RESET)
        self.control_word = cw
        if self.state == C.DRIVE_FAULT_HOLD:
            if not reset_edge:
                return
            self.state = C.DRIVE_HOLD
            self.error_register = 0
            self._send_emcy(C.EMCY_NO_ERROR)
        if not cw & C.CW_ENABLE:
            self.state = C.DRIVE_DISABLED
        elif cw & C.CW_ACTIVE:
            self.state = C.DRIVE_ACTIVE
            self.setpoint = sp
        else:
            self.state = C.DRIVE_HOLD

    def _reject(self, code: int) -> None:
        self.rejected = True
        self._fault(code)

    def _fault(self, code: int) -> None:
        self.state = C.DRIVE_FAULT_HOLD
        self.error_register |= C.ERROR_REGISTER_GENERIC
        self._send_emcy(code)

    def _send_emcy(self, code: int) -> None:
        C.encode_emcy(self._emcy.data, code, self.error_register, self.last_sync)
        self.bus.send(self._emcy)

    def _on_nmt(self, cmd: int) -> None:
        if cmd == C.NMT_START:
            if self.nmt_state != C.STATE_OPERATIONAL:
                self.last_sync = 0
            self.nmt_state = C.STATE_OPERATIONAL
            self._send_heartbeat(C.STATE_OPERATIONAL)  # at once: the controller waits for it before SYNC
        elif cmd == C.NMT_STOP:
            was_running = self.nmt_state == C.STATE_OPERATIONAL
            self.nmt_state = C.STATE_STOPPED
            if self.state == C.DRIVE_ACTIVE:
                self.state = C.DRIVE_HOLD  # stopped: the valve goes to its hold setpoint
            self._send_heartbeat(C.STATE_STOPPED)
            if was_running:
                self.exit_requested = True
        elif cmd == C.NMT_PRE_OPERATIONAL:
            self.nmt_state = C.STATE_PRE_OPERATIONAL
        elif cmd in (C.NMT_RESET_NODE, C.NMT_RESET_COMMUNICATION):
            if cmd == C.NMT_RESET_NODE:
                self._reset()
            self.nmt_state = C.STATE_PRE_OPERATIONAL
            self._send_heartbeat(C.STATE_BOOTUP)

    def _send_heartbeat(self, state: int) -> None:
        C.encode_heartbeat(self._hb.data, state)
        self.bus.send(self._hb)

    def _heartbeat_due(self) -> None:
        if self.dead or self.heartbeat_ms <= 0:
            return
        now = self.clock()
        if now >= self._next_hb:
            self._send_heartbeat(self.nmt_state)
            period = self.heartbeat_ms * 1e-3
            self._next_hb += period
            if self._next_hb < now:  # far behind (a slow machine): do not send a burst
                self._next_hb = now + period

    # ------------------------------------------------------------ SDO (canopen LocalNode callbacks)
    def _on_sdo_read(self, index: int, subindex: int, od):
        if index == 0x6601:
            return self.position
        if index == 0x6041:
            return self.status_word
        if index == 0x6040:
            return self.control_word
        if index == 0x6300:
            return self.setpoint
        if index == 0x6301:
            y = float(self.plant.state[0]["y_v"])
            return max(-32768, min(32767, math.floor(y / self.lsb_v + 0.5)))
        if index == 0x6314:
            return self.hold_setpoint
        if index == 0x2100:
            return int(round(self.full_scale_v * 1000.0))
        if index == 0x2102:
            return self.state
        if index == 0x1001:
            return self.error_register
        if index == 0x1017:
            return self.heartbeat_ms
        if index == 0x1006:
            return int(round(self.dt_s * 1e6))
        return None

    def _on_sdo_write(self, index: int, subindex: int, od, data: bytes):
        if index == 0x1017:
            (self.heartbeat_ms,) = struct.unpack_from("<H", data)
            self._next_hb = self.clock()
        elif index == 0x6314:
            (hold,) = struct.unpack_from("<h", data)
            if not -C.SETPOINT_FULL_SCALE <= hold <= C.SETPOINT_FULL_SCALE:
                raise canopen.sdo.SdoAbortedError(0x06090030)  # value range exceeded
            self.hold_setpoint = hold
        elif index == 0x1006:
            (period_us,) = struct.unpack_from("<I", data)
            if period_us != int(round(self.dt_s * 1e6)):
                # the plant's period is fixed by the scenario; refuse another one
                raise canopen.sdo.SdoAbortedError(0x06090030)
