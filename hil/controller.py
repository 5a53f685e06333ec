"""The controller node: SYNC producer, TPDO collector, drsc_rt's step, RPDO sender.

Per control period k (one thread does all of it: CAN I/O and the tick):

1. realtime mode: wait for the absolute deadline t_k = t_0 + k dt (sleep,
   then a short spin); lockstep: go at once;
2. SYNC with counter c_k (1..240);
3. collect TPDO1 of every drive until all are in or the TPDO deadline
   passes: ``tpdo_timeout_s`` of wall time after the SYNC went out (1 s by
   default in lockstep, dt/2 in realtime). A TPDO counts for cycle k only if its counter is
   c_k; another valid counter is a stale (late) frame, a second c_k a
   duplicate, a wrong length or a counter outside 1..240 a bad frame; all
   three are ignored;
4. ride-through policy: a drive whose TPDO is missing keeps its last
   position (held estimate) for up to ``max_misses`` (3) consecutive
   cycles; one more miss latches a fault. A heartbeat older than
   ``heartbeat_timeout_s``, a heartbeat reporting a state other than
   OPERATIONAL, or an EMCY with an error code latch a fault at once;
5. ``drsc_rt`` step (the core kernel, unchanged) on the decoded positions;
   a fault it latches (out of stroke, sync error, ...) is a fault here too;
6. RPDO1 per drive: the command rounded to the frame's integer setpoint
   (hil.codec.setpoint_counts), control word ENABLE|ACTIVE, counter c_k.

On a fault: every drive gets an RPDO with control word ENABLE only (HOLD:
valve on its hold setpoint, centred) and setpoint 0, then NMT stop (all
nodes); the run ends and ``fault`` says which node, when (cycle, t) and why.
At the end of a healthy run the same hold + NMT stop is sent.

Before the run, ``configure`` waits for every drive's heartbeat, checks
and sets objects over SDO (expedited transfers, our own few lines so the
single thread keeps control: 0x1000 device type, 0x2100 full command,
0x1017 heartbeat time, 0x1006 period, 0x6601 position) and starts the
nodes (NMT start).
"""

from __future__ import annotations

import gc
import struct
import time
from dataclasses import dataclass, field

import can
import numpy as np

from drsc_rt.controller import Controller
from hil import codec as C
from hil.errors import NodeError
from hil.rt import wait_until

__all__ = ["ControllerNode", "HilFault", "HilLog"]

SDO_ABORT_TEXT = {
    0x05040000: "SDO protocol timed out",
    0x06010002: "attempt to write a read-only object",
    0x06020000: "object does not exist",
    0x06090030: "value range exceeded",
    0x060A0023: "resource not available",
}


@dataclass
class HilFault:
    """A latched HIL fault: which node (and axis, 1-based), when, why."""

    kind: str  # tpdo-timeout | heartbeat-lost | nmt-state | emcy | controller-fault
    node: int | None
    axis: int | None
    cycle: int
    t_s: float
    reason: str

    def as_dict(self) -> dict:
        return {
            "kind": self.kind,
            "node": self.node,
            "axis": self.axis,
            "cycle": self.cycle,
            "t_s": self.t_s,
            "reason": self.reason,
        }

    def message(self) -> str:
        who = f"node {self.node} (axis {self.axis})" if self.node is not None else "controller"
        return (
            f"{who}: {self.reason} at cycle {self.cycle} (t = {self.t_s:.3f} s); drives commanded to hold and stopped"
        )


@dataclass
class HilLog:
    """Per-sample logs of a HIL run (rows = cycles run) and the frame counters."""

    x_mm: np.ndarray
    command_v: np.ndarray
    x_ref_mm: np.ndarray
    delta_x_mm: np.ndarray
    tau_s: np.ndarray
    l_s: np.ndarray
    sync_error_mm: np.ndarray
    fault: np.ndarray
    held: np.ndarray  # (n, N) bool: the position was a held estimate (TPDO missing)
    lateness_s: np.ndarray  # realtime: SYNC sent after its deadline by this much; lockstep: empty
    cycle_time_s: np.ndarray  # wall time of each cycle
    counters: dict = field(default_factory=dict)


class ControllerNode:
    """The DRSC controller as CANopen master on ``bus`` (injected, never opened or closed here). Not RT-safe."""

    def __init__(
        self,
        bus,
        ctrl: Controller,
        node_ids: list[int],
        full_scale_v: list[float],
        *,
        mode: str = "lockstep",
        tpdo_timeout_s: float | None = None,
        max_misses: int = 3,
        heartbeat_ms: int = 100,
        heartbeat_timeout_s: float | None = None,
        capture=None,
        local_drives=(),
        spin_s: float = 100e-6,
        bad_rpdo_at: tuple[int, str] | None = None,
        clock=time.perf_counter,
    ):
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode {mode!r}: lockstep or realtime")
        if len(node_ids) != ctrl.n_axes or len(set(node_ids)) != len(node_ids):
            raise NodeError(f"need {ctrl.n_axes} distinct node ids (one per axis), got {node_ids}")
        self.bus = bus
        self.ctrl = ctrl
        self.node_ids = list(node_ids)
        self.n = len(node_ids)
        self.dt_s = ctrl.dt_s
        self.mode = mode
        self.lsb_v = [C.setpoint_lsb_v(v) for v in full_scale_v]
        self.full_scale_v = list(full_scale_v)
        self.tpdo_timeout_s = (
            tpdo_timeout_s if tpdo_timeout_s is not None else (1.0 if mode == "lockstep" else 0.5 * ctrl.dt_s)
        )
        self.max_misses = int(max_misses)
        self.heartbeat_ms = int(heartbeat_ms)
        self.heartbeat_timeout_s = (
            heartbeat_timeout_s if heartbeat_timeout_s is not None else max(0.5, 5e-3 * heartbeat_ms)
        )
        self.capture = capture
        self.local_drives = list(local_drives)
        self.spin_s = spin_s
        self.bad_rpdo_at = bad_rpdo_at
        self.clock = clock
        self.fault: HilFault | None = None
        self._axis_of_tpdo = {C.COB_TPDO1 + nid: i for i, nid in enumerate(node_ids)}
        self._axis_of_emcy = {C.COB_EMCY + nid: i for i, nid in enumerate(node_ids)}
        self._axis_of_hb = {C.COB_HEARTBEAT + nid: i for i, nid in enumerate(node_ids)}
        self._sdo_reply = {C.COB_SDO_TX + nid: nid for nid in node_ids}
        self._sdo_waiting: int | None = None
        self._sdo_data = None
        # preallocated frames and buffers
        self._sync = can.Message(arbitration_id=C.COB_SYNC, data=bytearray(C.SYNC_DLC), is_extended_id=False)
        self._rpdo = [
            can.Message(arbitration_id=C.COB_RPDO1 + nid, data=bytearray(C.RPDO1_DLC), is_extended_id=False)
            for nid in node_ids
        ]
        self._x = np.array(ctrl.axis_state["x_mm"], dtype=np.float64)
        self._y = np.zeros(self.n)
        self._fresh = [False] * self.n
        self._misses = [0] * self.n
        self._last_hb = [None] * self.n
        self._hb_state = [None] * self.n
        self.counter = 0
        self.cycle = 0
        self.counters = dict.fromkeys(
            (
                "frames_tx",
                "frames_rx",
                "bits",
                "bits_worst",
                "tpdo_fresh",
                "tpdo_stale",
                "tpdo_duplicate",
                "tpdo_bad",
                "tpdo_missing",
                "deadline_misses",
                "emcy",
                "heartbeats",
            ),
            0,
        )

    # ------------------------------------------------------------ frames
    def _send(self, msg) -> None:
        self.bus.send(msg)
        c = self.counters
        c["frames_tx"] += 1
        dlc = len(msg.data)
        c["bits"] += 47 + 8 * dlc
        c["bits_worst"] += 47 + 8 * dlc + (33 + 8 * dlc) // 4
        if self.capture is not None:
            self.capture.tx(msg, time.time())

    def _service_local(self) -> None:
        for d in self.local_drives:
            d.poll(0.0)

    def _recv(self, timeout: float):
        """One frame (or None): local drives run first; with local drives the wait is cut into short slices."""
        if self.local_drives:
            self._service_local()
            msg = self.bus.recv(0.0)
            if msg is None and timeout > 0.0:
                msg = self.bus.recv(min(timeout, 2e-4))
        else:
            msg = self.bus.recv(max(timeout, 0.0))
        if msg is not None:
            self._on_frame(msg)
        return msg

    def _on_frame(self, msg) -> None:
        c = self.counters
        c["frames_rx"] += 1
        dlc = len(msg.data)
        c["bits"] += 47 + 8 * dlc
        c["bits_worst"] += 47 + 8 * dlc + (33 + 8 * dlc) // 4
        if self.capture is not None:
            self.capture.rx(msg)
        if msg.is_error_frame or msg.is_remote_frame:
            return
        cob = msg.arbitration_id
        i = self._axis_of_tpdo.get(cob)
        if i is not None:
            if dlc != C.TPDO1_DLC:
                c["tpdo_bad"] += 1
                return
            pos, _status, counter = C.decode_tpdo1(msg.data)
            if not 1 <= counter <= C.SYNC_COUNTER_MAX:
                c["tpdo_bad"] += 1
            elif counter != self.counter:
                c["tpdo_stale"] += 1
            elif self._fresh[i]:
                c["tpdo_duplicate"] += 1
            else:
                self._fresh[i] = True
                self._x[i] = C.position_mm(pos)
                c["tpdo_fresh"] += 1
            return
        i = self._axis_of_hb.get(cob)
        if i is not None:
            if dlc >= 1:
                c["heartbeats"] += 1
                self._last_hb[i] = self.clock()
                self._hb_state[i] = C.decode_heartbeat(msg.data)
            return
        i = self._axis_of_emcy.get(cob)
        if i is not None:
            c["emcy"] += 1
            if dlc >= 3:
                code, register, _ = C.decode_emcy(msg.data)
            else:
                code, register = C.EMCY_GENERIC, 0
            if code != C.EMCY_NO_ERROR:
                text = C.EMCY_TEXT.get(code, "manufacturer-specific error")
                self._latch("emcy", i, f"EMCY 0x{code:04X} ({text}), error register 0x{register:02X}")
            return
        nid = self._sdo_reply.get(cob)
        if nid is not None and nid == self._sdo_waiting:
            self._sdo_data = bytes(msg.data)

    def _latch(self, kind: str, axis: int | None, reason: str) -> None:
        if self.fault is None:
            self.fault = HilFault(
                kind=kind,
                node=self.node_ids[axis] if axis is not None else None,
                axis=axis + 1 if axis is not None else None,
                cycle=self.cycle,
                t_s=self.cycle * self.dt_s,
                reason=reason,
            )

    # ------------------------------------------------------------ configuration (not RT-safe)
    def _sdo(self, node_id: int, request: bytes, what: str, timeout_s: float) -> bytes:
        msg = can.Message(arbitration_id=C.COB_SDO_RX + node_id, data=request, is_extended_id=False)
        self._sdo_waiting, self._sdo_data = node_id, None
        self._send(msg)
        end = self.clock() + timeout_s
        while self._sdo_data is None:
            remaining = end - self.clock()
            if remaining <= 0:
                self._sdo_waiting = None
                raise NodeError(f"node {node_id}: no SDO answer to {what} within {timeout_s:g} s")
            self._recv(min(remaining, 0.05))
        self._sdo_waiting = None
        reply = self._sdo_data
        if reply[0] == 0x80:
            (abort,) = struct.unpack_from("<I", reply, 4)
            text = SDO_ABORT_TEXT.get(abort, "aborted")
            raise NodeError(f"node {node_id}: SDO {what} aborted with 0x{abort:08X} ({text})")
        return reply

    def sdo_read(self, node_id: int, index: int, sub: int = 0, timeout_s: float = 2.0) -> int:
        """Expedited SDO upload of an integer object (little endian, size from the reply). Not RT-safe."""
        reply = self._sdo(node_id, struct.pack("<BHB4x", 0x40, index, sub), f"read 0x{index:04X}:{sub}", timeout_s)
        if reply[0] & 0xE0 != 0x40 or not reply[0] & 0x02:
            raise NodeError(f"node {node_id}: SDO read 0x{index:04X}: not an expedited answer")
        size = 4 - ((reply[0] >> 2) & 0x3) if reply[0] & 0x01 else 4
        return int.from_bytes(reply[4 : 4 + size], "little", signed=False)

    def sdo_write(self, node_id: int, index: int, sub: int, value: int, size: int, timeout_s: float = 2.0) -> None:
        """Expedited SDO download of ``size`` bytes. Not RT-safe."""
        cmd = 0x23 | ((4 - size) << 2)
        data = struct.pack("<BHB", cmd, index, sub) + value.to_bytes(size, "little", signed=value < 0).ljust(4, b"\0")
        reply = self._sdo(node_id, data, f"write 0x{index:04X}:{sub}", timeout_s)
        if reply[0] != 0x60:
            raise NodeError(f"node {node_id}: SDO write 0x{index:04X}: unexpected answer 0x{reply[0]:02X}")

    def configure(self, timeout_s: float = 10.0) -> dict:
        """Wait for every drive, check and set its objects over SDO, NMT start. Returns what was read. Not RT-safe."""
        end = self.clock() + timeout_s
        while any(t is None for t in self._last_hb):
            remaining = end - self.clock()
            if remaining <= 0:
                missing = [self.node_ids[i] for i, t in enumerate(self._last_hb) if t is None]
                raise NodeError(
                    f"no heartbeat from node(s) {', '.join(map(str, missing))} within {timeout_s:g} s: "
                    "is `drsc hil drive` running on the same bus with those --node ids?"
                )
            self._recv(min(remaining, 0.05))
        info = {}
        for i, nid in enumerate(self.node_ids):
            device_type = self.sdo_read(nid, 0x1000)
            if device_type & 0xFFFF != 408:
                raise NodeError(f"node {nid}: device type 0x{device_type:08X} is not a CiA 408 drive")
            full_mv = self.sdo_read(nid, 0x2100)
            if full_mv != int(round(self.full_scale_v[i] * 1000.0)):
                raise NodeError(
                    f"node {nid}: the valve's full command is {full_mv} mV, the scenario says "
                    f"{self.full_scale_v[i] * 1000.0:g} mV (axis {i + 1}): same scenario on both sides?"
                )
            self.sdo_write(nid, 0x1017, 0, self.heartbeat_ms, 2)
            self.sdo_write(nid, 0x1006, 0, int(round(self.dt_s * 1e6)), 4)
            pos = self.sdo_read(nid, 0x6601)
            pos = pos - (1 << 32) if pos >= 1 << 31 else pos
            info[nid] = {"device_type": device_type, "full_command_mv": full_mv, "position_mm": C.position_mm(pos)}
        nmt = can.Message(arbitration_id=C.COB_NMT, data=bytearray(C.NMT_DLC), is_extended_id=False)
        C.encode_nmt(nmt.data, C.NMT_START, 0)
        self._hb_state = [None] * self.n
        self._send(nmt)
        while any(st != C.STATE_OPERATIONAL for st in self._hb_state):
            remaining = end - self.clock()
            if remaining <= 0:
                late = [self.node_ids[i] for i, st in enumerate(self._hb_state) if st != C.STATE_OPERATIONAL]
                raise NodeError(f"node(s) {', '.join(map(str, late))} did not report OPERATIONAL after NMT start")
            self._recv(min(remaining, 0.05))
        now = self.clock()
        self._last_hb = [now] * self.n  # monitoring starts now
        return info

    # ------------------------------------------------------------ the cyclic run
    def run(self, n_cycles: int) -> HilLog:
        """Run ``n_cycles`` control periods (fewer if a fault latches). RT-safe inside the loop."""
        N = self.n
        log = HilLog(
            x_mm=np.zeros((n_cycles, N)),
            command_v=np.zeros((n_cycles, N)),
            x_ref_mm=np.zeros((n_cycles, N)),
            delta_x_mm=np.zeros((n_cycles, N)),
            tau_s=np.zeros(n_cycles),
            l_s=np.zeros(n_cycles),
            sync_error_mm=np.zeros(n_cycles),
            fault=np.zeros(n_cycles, dtype=np.int64),
            held=np.zeros((n_cycles, N), dtype=bool),
            lateness_s=np.zeros(n_cycles if self.mode == "realtime" else 0),
            cycle_time_s=np.zeros(n_cycles),
        )
        ctrl = self.ctrl
        kernel = ctrl.kernel
        arrays = ctrl.arrays
        ax = ctrl.axis_state
        cs = ctrl.state
        x, y = self._x, self._y
        fresh, misses = self._fresh, self._misses
        clock = self.clock
        c = self.counters
        realtime = self.mode == "realtime"
        dt = self.dt_s
        sync = self._sync
        rpdos = self._rpdo
        lsb = self.lsb_v
        cw_run = C.CW_ENABLE | C.CW_ACTIVE
        gc_enabled = gc.isenabled()
        if realtime:  # no collector pauses inside the loop (its garbage is small ints and received frames)
            gc.collect()
            gc.disable()
        try:  # the cyclic part: RT-safe
            t0 = clock() + dt
            k = 0
            for k in range(n_cycles):
                self.cycle = k
                t_start = clock()
                if realtime:
                    t_k = t0 + k * dt
                    now = wait_until(t_k, self.spin_s, clock)
                    log.lateness_s[k] = now - t_k
                    t_start = now  # cycle time: the work after the deadline, not the wait
                self.counter = C.next_sync_counter(self.counter)
                C.encode_sync(sync.data, self.counter)
                for i in range(N):
                    fresh[i] = False
                self._send(sync)
                deadline = clock() + self.tpdo_timeout_s  # from the SYNC as sent (its lateness is logged above)
                # collect the TPDOs
                got = 0
                while got < N and self.fault is None:
                    remaining = deadline - clock()
                    if remaining <= 0.0:
                        break
                    if self._recv(remaining) is not None:
                        got = sum(fresh)
                # ride-through policy and node monitoring
                if got < N and self.fault is None:
                    c["deadline_misses"] += 1
                    for i in range(N):
                        if not fresh[i]:
                            c["tpdo_missing"] += 1
                            misses[i] += 1
                            log.held[k, i] = True
                            if misses[i] > self.max_misses:
                                self._latch("tpdo-timeout", i, f"no valid TPDO for {misses[i]} consecutive cycles")
                for i in range(N):
                    if fresh[i]:
                        misses[i] = 0
                now = clock()
                for i in range(N):
                    if now - self._last_hb[i] > self.heartbeat_timeout_s:
                        self._latch("heartbeat-lost", i, f"no heartbeat for {now - self._last_hb[i]:.3f} s")
                    elif self._hb_state[i] is not None and self._hb_state[i] != C.STATE_OPERATIONAL:
                        self._latch(
                            "nmt-state", i, f"heartbeat reports NMT state 0x{self._hb_state[i]:02X}, not operational"
                        )
                if self.fault is not None:
                    break
                status = kernel(*arrays, x, y)
                for i in range(N):
                    log.x_mm[k, i] = x[i]
                    log.command_v[k, i] = y[i]
                    log.x_ref_mm[k, i] = ax[i]["x_ref_mm"]
                    log.delta_x_mm[k, i] = ax[i]["delta_x_mm"]
                log.tau_s[k] = cs[0]["tau_s"]
                log.l_s[k] = cs[0]["l_s"]
                log.sync_error_mm[k] = cs[0]["sync_error_mm"]
                log.fault[k] = status
                if status:
                    axis = int(cs[0]["fault_axis"])
                    message = ctrl.fault_message or "controller fault"
                    self._latch("controller-fault", axis if axis >= 0 else None, message)
                    k += 1
                    break
                for i in range(N):
                    m = rpdos[i]
                    C.encode_rpdo1(m.data, cw_run, C.setpoint_counts(y[i], lsb[i]), self.counter)
                    if self.bad_rpdo_at is not None and self.bad_rpdo_at[0] == k and i == 0:
                        self._send_bad_rpdo(m, self.bad_rpdo_at[1])
                        continue
                    self._send(m)
                log.cycle_time_s[k] = clock() - t_start
                k += 1
            else:
                k = n_cycles
        finally:
            if gc_enabled:
                gc.enable()
        self._stop_drives()
        for name in (
            "x_mm",
            "command_v",
            "x_ref_mm",
            "delta_x_mm",
            "tau_s",
            "l_s",
            "sync_error_mm",
            "fault",
            "held",
            "cycle_time_s",
        ):
            setattr(log, name, getattr(log, name)[:k])
        if realtime:
            log.lateness_s = log.lateness_s[:k]
        log.counters = dict(self.counters)
        return log

    def _send_bad_rpdo(self, template, kind: str) -> None:
        if kind == "range":  # a setpoint beyond +/-100 %
            data = bytearray(template.data)
            struct.pack_into("<h", data, 2, 20000)
        else:  # "length": one byte short
            data = bytearray(template.data[:-1])
        self._send(can.Message(arbitration_id=template.arbitration_id, data=data, is_extended_id=False))

    def _stop_drives(self) -> None:
        """Hold (valve centred) to every drive, then NMT stop to all nodes. Not RT-safe."""
        for m in self._rpdo:
            C.encode_rpdo1(m.data, C.CW_ENABLE, 0, self.counter)
            self._send(m)
        nmt = can.Message(arbitration_id=C.COB_NMT, data=bytearray(C.NMT_DLC), is_extended_id=False)
        C.encode_nmt(nmt.data, C.NMT_STOP, 0)
        self._send(nmt)
        self._service_local()
        # take in what the drives still had to say (EMCY, last heartbeats): it goes to the capture
        while self._recv(0.0) is not None:
            pass
