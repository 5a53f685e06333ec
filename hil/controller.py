"""The controller node: CANopen master of the CiA 408 drives, SYNC producer, drsc_rt's step.

Before the run, ``configure`` sets every drive up through SDO with CiA 301 /
CiA 408 objects only, as it would a real valve, and starts the nodes (NMT
start); hil/commissioning.py does it (its docstring says which objects, in
which order), with the SDO client and the NMT commands this node uses.

Per control period k (one thread does all of it: CAN I/O and the tick):

1. realtime mode: wait for the absolute deadline t_k = t_0 + k dt (sleep,
   then a short spin); lockstep: go at once. A pending stop request
   (SIGINT/SIGTERM) ends the run here, at a cycle boundary;
2. frames left from the previous period are taken in (a TPDO among them
   arrived after its deadline: stale);
3. SYNC with counter c_k (1..240), first on the bus at t_k; the master's
   heartbeat follows it when due;
4. collect TPDO1 of every drive until all are in or the TPDO deadline
   passes: ``tpdo_timeout_s`` of wall time after the SYNC went out (1 s by
   default in lockstep, dt/2 in realtime; frames already received by then
   count, even when the thread was late to look). A TPDO belongs to the cycle of
   the SYNC it follows (CiA 301 synchronous PDOs carry no counter); a
   second, identical one in the same cycle is a duplicate and a wrong
   length a bad frame: both are ignored. A second, different one is the
   current answer when the drive owes the answer to a SYNC it missed (a
   host stall: its late TPDO came first; one producer's frames stay in
   order on CAN), else a fault (``tpdo-conflict``);
5. supervision: a drive whose TPDO is missing keeps its last position
   (held estimate) for up to ``max_misses`` (3) consecutive cycles; one more
   miss latches a fault. A status word not in ACTIVE (HOLD accepted until
   the drive first shows ACTIVE, in the first START_HOLD_CYCLES = 10 cycles:
   a drive answering late shows its pre-start HOLD late), a heartbeat older than
   ``heartbeat_timeout_s``, a heartbeat reporting a state other than
   OPERATIONAL, an EMCY with an error code, a second, different TPDO for
   one SYNC, a SYNC this node did not send, a 29-bit frame on one of its
   COB-IDs, a position moving faster than ``jump_margin`` x the axis's
   no-load velocity, or (realtime) a SYNC later than ``max_lateness_s``
   latch a fault at once;
6. ``drsc_rt`` step (the core kernel, unchanged) on the decoded positions;
   a fault it latches (out of stroke, sync error, ...) is a fault here too;
7. RPDO1 per drive: control word 0x7 (ACTIVE) and the command rounded to
   the frame's integer setpoint (hil.codec.setpoint_counts, 16384 = 100 %).

Safe stop, on a fault, a stop request, an internal error and at the end of
a healthy run alike: ``_safe_stop``, hil/safe_stop.py (HOLD to every drive,
confirmed by TPDO or SDO, retries, NMT pre-operational; its docstring has
the sequence).

``stop`` (a StopRecord) says which drive confirmed, how (TPDO or SDO) and
when, which drives nothing confirmed (``stop.unconfirmed``, then
``stop-unconfirmed`` latches) and the errors the stop met. A capture that cannot be written
(ENOSPC, EFBIG, ...) is closed off (``capture_error``) and latches
``internal-error``: the run stops, the stop sequence runs without it.
``fault`` says which node, when (cycle, t) and why.

Clocks: ``clock`` (wall, perf_counter) times deadlines, lateness and the
TPDO wait; ``node_clock`` times heartbeats (the master's and the drives')
and is the drives' clock too in a one-process lockstep run, where it is the
simulated bus time (``BusClock``: k dt in cycle k), so every watchdog
detection there is an exact number of cycles. Captures carry one channel
name and monotonic timestamps in bus order; in lockstep the timestamp is
the simulated bus time (SYNC k at k dt after the capture's origin, the
frames of a cycle after it by their bit times at ``bitrate_bit_s``).
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field

import can
import numpy as np

from drsc_rt import _kernels
from drsc_rt.controller import Controller
from hil import codec as C
from hil import commissioning as CM
from hil import safe_stop as SS
from hil.errors import NodeError
from hil.rt import PROFILE, frame_waiting, wait_until
from hil.supervisor import HilFault, StopRecord, SupervisionSettings, Supervisor

__all__ = ["ControllerNode", "HilFault", "HilLog", "BusClock", "SupervisionSettings"]

_BITS = tuple(C.frame_bits(d) for d in range(9))  # classic 11-bit frames by DLC, nominal ...
_BITS_WORST = tuple(C.frame_bits(d, True) for d in range(9))  # ... and with worst-case bit stuffing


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
    status_word: np.ndarray  # (n, N) the drives' status words as received (0 where missing)
    lateness_s: np.ndarray  # realtime: SYNC sent after its deadline by this much; lockstep: empty
    cycle_time_s: np.ndarray  # wall time of each cycle's work
    # this process's CPU time in the same span (the waits for other processes' frames are not in it)
    cycle_cpu_s: np.ndarray
    counters: dict = field(default_factory=dict)


class BusClock:
    """Simulated bus time of a lockstep run, s: ``origin + k * dt`` during cycle k (``t``, set by the master). RT-safe.

    ``origin`` is 0 for the first run on the clock; ``pause`` moves it on for the next run on the same nodes,
    so their clock never runs backwards (a watchdog that compares with an earlier instant stays right).
    """

    def __init__(self):
        self.t = 0.0
        self.origin = 0.0

    def __call__(self) -> float:
        return self.origin + self.t

    def pause(self, gap_s: float) -> None:
        """``gap_s`` of bus time pass with no master (between two runs): the next run's cycle 0 is then."""
        self.origin += self.t + gap_s
        self.t = 0.0


class ControllerNode:
    """The DRSC controller as CANopen master on ``bus`` (injected, never opened or closed here). Not RT-safe."""

    def __init__(
        self,
        bus,
        ctrl: Controller,
        node_ids: list[int],
        full_scale_v: list[float],
        *,
        settings: SupervisionSettings | None = None,
        mode: str = "lockstep",
        master_node_id: int = C.MASTER_NODE_ID,
        capture=None,
        local_drives=(),
        spin_s: float = 100e-6,
        bitrate_bit_s: float = 1e6,
        progress=None,
        progress_every_s: float = 1.0,
        clock=time.perf_counter,
        node_clock=None,
        max_velocity_mm_s: list[float] | None = None,
        start_mm: float | None = None,
        echoes_own_frames: bool = False,
        position_units: list[str | None] | None = None,
        drive_eds: dict | None = None,
    ):
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode {mode!r}: lockstep or realtime")
        if len(node_ids) != ctrl.n_axes or len(set(node_ids)) != len(node_ids):
            raise NodeError(f"need {ctrl.n_axes} distinct node ids (one per axis), got {node_ids}")
        if master_node_id in node_ids or not 1 <= master_node_id <= 127:
            raise NodeError(f"the master's node id {master_node_id} must be 1..127 and not a drive's")
        settings = settings if settings is not None else SupervisionSettings()
        self.settings = settings
        self.bus = bus
        self.ctrl = ctrl
        self.script = None  # a drsc_rt.motion.CommandScript whose commands the cyclic loop gives (run_controller)
        self.node_ids = list(node_ids)
        self.n = len(node_ids)
        self.dt_s = ctrl.dt_s
        self.mode = mode
        self.lsb_v = [C.setpoint_lsb_v(v) for v in full_scale_v]
        self.full_scale_v = list(full_scale_v)
        self.tpdo_timeout_s = settings.tpdo_deadline_s(mode, ctrl.dt_s)
        self.heartbeat_ms = int(settings.heartbeat_ms)
        self.consumer_heartbeat_ms = settings.consumer_ms()
        self.rpdo_timeout_ms = int(settings.rpdo_timeout_ms)
        self.state_timeout_s = float(settings.state_timeout_s)  # configure: how long a transition may take
        self.master_node_id = int(master_node_id)
        self.capture = capture
        self.local_drives = list(local_drives)
        self.spin_s = spin_s
        self.bitrate_bit_s = float(bitrate_bit_s)
        self.progress = progress
        self.progress_every_s = progress_every_s
        self.clock = clock
        self.node_clock = node_clock or clock
        self.start_tolerance_mm = settings.start_tolerance_mm  # configure refuses drives further from start_mm
        self.start_mm = start_mm
        # True: the path starts at the mean of the positions read at configure, the controller's reset takes
        # each axis's own; start_tolerance_mm then bounds the axes' spread instead of their distance to start_mm
        self.start_from_measured = bool(settings.start_from_measured)
        self.echoes_own_frames = echoes_own_frames  # the bus hands our own frames back (udp_multicast)
        # udp_multicast: a poll of its socket tells whether a recv(0) would find a frame (the drain at each
        # cycle's start then costs no python-can recv when nothing is queued); None: ask the bus
        self._readable = frame_waiting(bus) if echoes_own_frames and not local_drives else None
        # per axis: the --position-unit given (None: the drive's 0x6601:02/03, else the default 0.1um)
        self.position_units = list(position_units) if position_units is not None else [None] * len(node_ids)
        if len(self.position_units) != len(node_ids):
            raise NodeError(f"need one position unit per axis ({len(node_ids)}), got {len(self.position_units)}")
        self.drive_eds = dict(drive_eds or {})  # node -> the (index, sub) its EDS/DCF lists (no probing then)
        # node -> {"missing": optional objects it lacks, "position_unit", "position_unit_from"} (configure)
        self.drive_objects: dict[int, dict] = {}
        self.no_hold_setpoint: set[int] = set()  # drives without 0x6314: the safe stop disables them
        self._sync_echoes = 0  # own SYNCs whose echo is still due
        self.stop_request: str | None = None  # "sigint" | "sigterm": set from a signal handler
        self.stop_request_cycle: int | None = None  # the cycle running when it was set
        self.drive_info: dict = {}
        self._axis_of_tpdo = {C.COB_TPDO1 + nid: i for i, nid in enumerate(node_ids)}
        self._axis_of_emcy = {C.COB_EMCY + nid: i for i, nid in enumerate(node_ids)}
        self._axis_of_hb = {C.COB_HEARTBEAT + nid: i for i, nid in enumerate(node_ids)}
        self._sdo_reply = {C.COB_SDO_TX + nid: nid for nid in node_ids}
        # frames this node sends: on a bus that echoes them (udp_multicast) they are not news
        self._own = {C.COB_HEARTBEAT + master_node_id}  # NMT frames are told apart by _nmt_sent
        self._own |= {C.COB_RPDO1 + nid for nid in node_ids} | {C.COB_SDO_RX + nid for nid in node_ids}
        # the run's background read-back (check_configuration's objects, one SDO read every few cycles):
        # entries (axis, node, index, sub, value, size); the request out (node, mux, entry, cycle sent) or None
        self._readback: list[tuple] = []
        self._rb_next = 0
        self._rb_pending: tuple | None = None
        period_s = settings.readback_period_s
        self._rb_every = max(1, round(period_s / ctrl.dt_s)) if period_s > 0 else 0
        self._rb_timeout = max(1, round(CM.READBACK_TIMEOUT_S / ctrl.dt_s))
        self._rb_msg = can.Message(arbitration_id=C.COB_SDO_RX, data=bytearray(8), is_extended_id=False)
        self.hold_changed: set[int] = set()  # drives whose hold setpoint changed in the run: the stop disables them
        self._nmt_sent: list[bytes] = []  # own NMT frames whose echo is still due (udp_multicast)
        self.left_operational: set[int] = set()  # drives a foreign NMT command took out of OPERATIONAL
        self._sdo_waiting: int | None = None
        self._sdo_data = None
        self._sdo_mux = b""  # index and sub-index of the request waiting for its answer
        # node -> {(index, sub): (value, size)}: every object configure wrote (not the control word), the
        # values the read-back after NMT start expects (check_configuration)
        self.configured: dict[int, dict] = {nid: {} for nid in self.node_ids}
        # preallocated frames and buffers
        self._sync = can.Message(arbitration_id=C.COB_SYNC, data=bytearray(C.SYNC_DLC), is_extended_id=False)
        self._rpdo = [
            can.Message(arbitration_id=C.COB_RPDO1 + nid, data=bytearray(C.RPDO1_DLC), is_extended_id=False)
            for nid in node_ids
        ]
        self._hb = can.Message(
            arbitration_id=C.COB_HEARTBEAT + self.master_node_id, data=bytearray(1), is_extended_id=False
        )
        C.encode_heartbeat(self._hb.data, C.STATE_OPERATIONAL)
        self._nmt = can.Message(arbitration_id=C.COB_NMT, data=bytearray(C.NMT_DLC), is_extended_id=False)
        self._x = np.array(ctrl.axis_state["x_mm"], dtype=np.float64)
        self._y = np.zeros(self.n)
        # the numba kernel bound to them without numba's dispatch (drsc_rt._bound); here, before configure: the
        # first call in a process compiles the @cfunc, which must not delay the cyclic loop. Another backend
        # (ctrl.kernel set to an exported C library's step, drsc_rt.export.backend) is called as the kernel is.
        if ctrl.kernel is _kernels.step:
            self._bound = ctrl.bind(self._x, self._y)
        else:
            kernel, arrays, x, y = ctrl.kernel, ctrl.arrays, self._x, self._y
            self._bound = lambda: kernel(*arrays, x, y)
        # COB-IDs this node listens to: a 29-bit frame with one of these ids is a frame-format fault
        self._watched = {C.COB_SYNC, *self._axis_of_tpdo, *self._axis_of_emcy, *self._axis_of_hb, *self._sdo_reply}
        self._next_master_hb: float | None = None  # None: the master's heartbeat is not produced yet
        self._dirty = True  # frames sent since the local drives last ran
        self.final_status: dict[int, int] = {}  # node -> status word that confirmed the safe stop
        self.stop = StopRecord()  # what the safe stop confirmed
        self.capture_error: str | None = None  # why the capture stopped, if it did
        self._stop_t0 = 0.0  # clock when the safe stop's first HOLD went out
        self._stop_confirming = False  # in the safe stop, after its first HOLD: a TPDO's status word may confirm it
        self.counter = 0
        # capture timestamps: origin (epoch s), lockstep cycle start (bus s) and bits sent in the cycle so far
        self._t_origin = float(int(time.time()))
        self._wall0 = (time.time(), clock())
        self._cycle_t = 0.0
        self._cycle_bits = 0
        self._last_stamp = 0.0
        self._pre_run: list | None = [] if mode == "lockstep" else None  # configure's frames, stamped at run start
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
        # plausibility: a measured move faster than jump_margin x the axis's no-load velocity is not physics
        max_step = None  # the jump check off: no velocities given, or jump_margin 0
        if max_velocity_mm_s and settings.jump_margin > 0:
            max_step = [settings.jump_margin * v * ctrl.dt_s for v in max_velocity_mm_s]
        self.supervisor = Supervisor(self.node_ids, self.dt_s, self._x, self.counters, settings, max_step)

    @property
    def fault(self) -> HilFault | None:
        """The first latched fault (the supervisor's), None while healthy."""
        return self.supervisor.fault

    @property
    def cycle(self) -> int:
        """The cycle running (0 before the run)."""
        return self.supervisor.cycle

    # ------------------------------------------------------------ frames
    def _account(self, msg, is_rx: bool) -> None:
        c = self.counters
        dlc = len(msg.data)
        if msg.is_extended_id or dlc > 8:
            bits, worst = C.frame_bits(min(dlc, 8), False, True), C.frame_bits(min(dlc, 8), True, True)
        else:
            bits, worst = _BITS[dlc], _BITS_WORST[dlc]
        c["bits"] += bits
        c["bits_worst"] += worst
        cap = self.capture
        if cap is None:
            return
        if self._pre_run is not None:  # lockstep, before cycle 0: stamped when the run starts
            self._pre_run.append((can.Message(**_fields(msg)), is_rx, bits))
            return
        if self.mode == "lockstep":
            t = self._t_origin + self._cycle_t + self._cycle_bits / self.bitrate_bit_s
            self._cycle_bits += bits
        else:
            t = self._wall0[0] + (self.clock() - self._wall0[1])
        if t < self._last_stamp:
            t = self._last_stamp
        self._last_stamp = t
        self._capture_write(msg, t, is_rx)

    def _capture_write(self, msg, t: float, is_rx: bool) -> None:
        """One frame into the capture. A capture that cannot be written (ENOSPC, EFBIG, ...) is dropped: the
        run does not go on without its record (an ``internal-error`` fault), the safe stop runs without it."""
        try:
            self.capture.write(msg, t, is_rx)
        except Exception as exc:  # noqa: BLE001 - whatever the writer raises, the stop must not meet it again
            self.capture = None
            self.capture_error = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            self.supervisor.latch("internal-error", None, f"the capture cannot be written: {self.capture_error}")

    def _flush_pre_run(self) -> None:
        """Lockstep: configure's frames go before SYNC 0, spaced by their bit times, ending at t = 0."""
        pending, self._pre_run = self._pre_run, None
        if pending is None or self.capture is None:
            return
        total = sum(b for _, _, b in pending)
        t = self._t_origin - total / self.bitrate_bit_s
        for msg, is_rx, bits in pending:
            if self.capture is None:
                break
            self._capture_write(msg, t, is_rx)
            t += bits / self.bitrate_bit_s
        self._last_stamp = self._t_origin

    def _send(self, msg) -> None:
        self.bus.send(msg)
        self._dirty = True
        if self.echoes_own_frames and msg.arbitration_id == C.COB_SYNC:
            self._sync_echoes += 1
        elif self.echoes_own_frames and msg.arbitration_id == C.COB_NMT:
            self._nmt_sent.append(bytes(msg.data))
        self.counters["frames_tx"] += 1
        self._account(msg, False)

    def _step(self) -> int:
        """The controller's step on ``self._x`` into ``self._y`` (Controller.bind's, bound at construction). RT-safe."""
        return self._bound()

    def _service_local(self) -> None:
        for d in self.local_drives:
            d.poll(0.0)

    def _master_heartbeat(self) -> None:
        nxt = self._next_master_hb
        if nxt is None or self.heartbeat_ms <= 0:
            return
        now = self.node_clock()
        if now >= nxt:
            self._send(self._hb)
            period = self.heartbeat_ms * 1e-3
            nxt += period
            self._next_master_hb = nxt if nxt > now else now + period

    def _recv(self, timeout: float, heartbeat: bool = True):
        """One frame (or None). Local drives run first when something was sent since they last ran (they answer
        at once, so their frames are then in the queue); with local drives the wait is cut into short slices.
        ``heartbeat``: the master's heartbeat first, when due (the cyclic loop sends it once a cycle instead)."""
        if heartbeat:
            self._master_heartbeat()
        if self.local_drives:
            if self._dirty:
                self._dirty = False
                self._service_local()
            msg = self.bus.recv(0.0)
            if msg is None and timeout > 0.0:
                msg = self.bus.recv(min(timeout, 2e-4))
        elif timeout <= 0.0 and self._readable is not None and not self._readable():
            return None  # nothing queued: not worth python-can's recv
        else:
            msg = self.bus.recv(max(timeout, 0.0))
        if msg is not None:
            self._on_frame(msg)
        return msg

    def _on_frame(self, msg) -> None:
        """Frame intake: decode, and hand what it says to the supervisor. RT-safe."""
        cob = msg.arbitration_id
        if cob in self._own and not msg.is_extended_id:
            return
        if cob == C.COB_SYNC and self._sync_echoes and not msg.is_extended_id:
            self._sync_echoes -= 1  # our own SYNC, handed back by the bus
            return
        if cob == C.COB_NMT and self._nmt_sent and not msg.is_extended_id and self._own_nmt_echo(msg):
            return
        c = self.counters
        c["frames_rx"] += 1
        self._account(msg, True)
        if msg.is_error_frame or msg.is_remote_frame:
            return
        sup = self.supervisor
        if msg.is_extended_id:
            if cob in self._watched:
                sup.on_extended_id(cob)
            return
        dlc = len(msg.data)
        i = self._axis_of_tpdo.get(cob)
        if i is not None:
            if sup.stopping:
                if dlc == C.TPDO1_DLC and self._stop_confirming:
                    status = C.decode_tpdo1(msg.data)[0]
                    self.stop.confirm(self.node_ids[i], status, "TPDO", self.clock() - self._stop_t0)
            elif dlc != C.TPDO1_DLC:
                c["tpdo_bad"] += 1
            else:
                status, pos, _spool = C.decode_tpdo1(msg.data)
                sup.on_tpdo(i, status, pos)
            return
        if cob == C.COB_SYNC:
            sup.on_foreign_sync()
            return
        if cob == C.COB_NMT:
            data = bytes(msg.data)
            if dlc == C.NMT_DLC:
                command, target = data[0], data[1]
                if command != C.NMT_START:
                    self.left_operational |= {target} if target else set(self.node_ids)
                sup.on_foreign_nmt(command, target)
            return
        i = self._axis_of_hb.get(cob)
        if i is not None:
            if dlc >= 1:
                sup.on_heartbeat(i, C.decode_heartbeat(msg.data), self.node_clock(), self.clock())
            return
        i = self._axis_of_emcy.get(cob)
        if i is not None:
            if dlc >= 3:
                code, register = C.decode_emcy(msg.data)
            else:
                code, register = C.EMCY_GENERIC, 0
            sup.on_emcy(i, code, register)
            return
        nid = self._sdo_reply.get(cob)
        if nid is not None:
            mux = bytes(msg.data[1:4])
            p = self._rb_pending
            if nid == self._sdo_waiting and mux == self._sdo_mux:
                self._sdo_data = bytes(msg.data)  # the answer to this request: index and sub-index match
            elif p is not None and nid == p[0] and mux == p[1]:
                self._rb_pending = None
                CM.readback_answer(self, p[2], bytes(msg.data))
        # (another one is the late answer to a request given up on: ignored)

    def _own_nmt_echo(self, msg) -> bool:
        """True for one of this master's NMT frames handed back by the bus (udp_multicast), taken off the list:
        not news, and in the capture once (as sent), as its own SYNCs are. RT-safe."""
        data = bytes(msg.data)
        if data in self._nmt_sent:
            self._nmt_sent.remove(data)
            return True
        return False

    # ------------------------------------------------------------ configuration (hil/commissioning.py; not RT-safe)
    def configure(self, timeout_s: float = 10.0) -> dict:
        """Set every drive up over SDO with standard objects (hil/commissioning.py), NMT start. Not RT-safe.

        Returns what was read per node (device type, status word, axis position).
        """
        return CM.configure(self, timeout_s)

    def check_configuration(self) -> bool:
        """Read back every object configure wrote; True when each reads as written (else ``config-changed``
        latches: hil.commissioning.check_configuration). Not RT-safe."""
        return CM.check_configuration(self)

    def sdo_read(self, node_id: int, index: int, sub: int = 0, timeout_s: float = 2.0, signed: bool = False) -> int:
        """Expedited SDO upload of an integer object (little endian, size from the reply). Not RT-safe."""
        return CM.sdo_read(self, node_id, index, sub, timeout_s, signed)

    def sdo_write(self, node_id: int, index: int, sub: int, value: int, size: int, timeout_s: float = 2.0) -> None:
        """Expedited SDO download of ``size`` bytes. Not RT-safe."""
        CM.sdo_write(self, node_id, index, sub, value, size, timeout_s)

    def abandon(self) -> None:
        """After a failed or interrupted configure: NMT pre-operational to every drive (PDOs off). Not RT-safe."""
        self._flush_pre_run()
        CM.nmt_all(self, C.NMT_PRE_OPERATIONAL)
        self._service_local()
        while self._recv(0.0) is not None:
            pass

    def stopped_before_run(self, request: str) -> HilLog:
        """A stop request (``sigint`` / ``sigterm``) during configure: abandon, the fault latched, no cycle run.

        Returns the empty log of ``run(0)`` (with its safe stop). Not RT-safe.
        """
        self.abandon()
        self.supervisor.cycle = 0
        self.supervisor.stop_requested(request, None)
        return self.run(0)

    # ------------------------------------------------------------ the cyclic run
    def run(self, n_cycles: int) -> HilLog:
        """Run ``n_cycles`` control periods (fewer if a fault latches or a stop is requested). RT-safe inside the loop.

        Always ends with the safe stop (hil/safe_stop.py); an exception inside
        the loop becomes an ``internal-error`` fault, never an escape.
        """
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
            status_word=np.zeros((n_cycles, N), dtype=np.int64),
            lateness_s=np.zeros(n_cycles if self.mode == "realtime" else 0),
            cycle_time_s=np.zeros(n_cycles),
            cycle_cpu_s=np.zeros(n_cycles),
        )
        self._flush_pre_run()
        if self.capture_error is not None:  # a capture that failed during configure (whose faults it clears)
            self.supervisor.latch("internal-error", None, f"the capture cannot be written: {self.capture_error}")
        self.counters["bits"] = self.counters["bits_worst"] = 0  # the bus load is the cyclic traffic's
        k = 0
        gc_enabled = gc.isenabled()
        if self.mode == "realtime":  # no collector pauses inside the loop (its garbage is small ints and frames;
            gc.disable()  # configure collected before the drives' watchdogs were armed)
        try:
            PROFILE.start()  # DRSC_HIL_PROFILE: the cyclic loop only
            try:
                k = self._loop(log, n_cycles)
            finally:
                PROFILE.stop()
        except Exception as exc:  # never escape the loop with the valves moving: latch, then the safe stop
            reason = f"internal error in the cyclic loop: {type(exc).__name__}: {exc}"
            self.supervisor.latch("internal-error", None, reason)
            k = self.cycle
        finally:
            if gc_enabled:
                gc.enable()
            self._safe_stop()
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
            "status_word",
            "cycle_time_s",
            "cycle_cpu_s",
        ):
            setattr(log, name, getattr(log, name)[:k])
        if self.mode == "realtime":
            log.lateness_s = log.lateness_s[:k]
        log.counters = dict(self.counters)
        return log

    def _loop(self, log: HilLog, n_cycles: int) -> int:
        """The cyclic part; returns the number of cycles whose samples were logged. RT-safe."""
        N = self.n
        ctrl = self.ctrl
        script = self.script
        sup = self.supervisor
        x, y = self._x, self._y
        step = self._step
        # the logged fields as views (no record object per access) and the log's rows as arrays
        ax, cs = ctrl.axis_state, ctrl.state
        x_ref, delta_x = ax["x_ref_mm"], ax["delta_x_mm"]
        tau, l_s, sync_error = cs["tau_s"], cs["l_s"], cs["sync_error_mm"]
        log_x, log_y, log_x_ref, log_delta = log.x_mm, log.command_v, log.x_ref_mm, log.delta_x_mm
        log_tau, log_l, log_sync = log.tau_s, log.l_s, log.sync_error_mm
        clock = self.clock
        cpu_ns = time.process_time_ns
        node_clock = self.node_clock
        bus_clock = node_clock if isinstance(node_clock, BusClock) else None
        c = self.counters
        realtime = self.mode == "realtime"
        dt = self.dt_s
        sync = self._sync
        rpdos = self._rpdo
        lsb = self.lsb_v
        progress = self.progress
        t_wall0 = clock()
        next_progress = t_wall0 + self.progress_every_s
        worst_late = 0.0
        t0 = t_wall0 + dt
        k = 0
        for k in range(n_cycles):
            sup.cycle = k
            if self.stop_request is not None:
                sup.stop_requested(self.stop_request, self.stop_request_cycle)
                return k
            t_start = clock()
            if realtime:
                t_k = t0 + k * dt
                now = wait_until(t_k, self.spin_s, clock)
                late = now - t_k
                log.lateness_s[k] = late
                if late > worst_late:
                    worst_late = late
                if sup.check_lateness(late):
                    return k
                t_start = now  # cycle time: the work after the deadline, not the wait
            cpu_start = cpu_ns()
            # frames of the previous period that came after its deadline
            sup.collecting = False
            while self._recv(0.0, False) is not None:
                pass
            if sup.fault is not None:
                return k
            if bus_clock is not None:
                bus_clock.t = k * dt
            self._cycle_t = k * dt
            self._cycle_bits = 0
            self.counter = C.next_sync_counter(self.counter)
            C.encode_sync(sync.data, self.counter)
            sup.begin_collection()
            self._send(sync)
            deadline = clock() + self.tpdo_timeout_s  # from the SYNC as sent (its lateness is logged above)
            self._master_heartbeat()  # when due: once a cycle, right after the SYNC
            while sup.n_fresh < N and sup.fault is None:
                remaining = deadline - clock()
                if remaining <= 0.0:  # at the deadline: what is in the receive queue still counts
                    while sup.n_fresh < N and self._recv(0.0, False) is not None:
                        pass
                    break
                self._recv(min(remaining, 0.05), False)
                # a long deadline never outlives a silent drive: its heartbeat's age in wall time (in lockstep
                # the bus time stands still while the master waits)
                sup.check_silent_drives(clock())
            sup.collecting = False
            sup.end_of_collection(k, log.held, log.status_word)
            sup.check_heartbeats(node_clock())
            if sup.fault is not None:
                return k
            if script is not None:  # a command script (drsc_rt.motion): its commands due now, before the step
                script.give(ctrl, k)
            code = step()
            log_x[k] = x
            log_y[k] = y
            log_x_ref[k] = x_ref
            log_delta[k] = delta_x
            log_tau[k] = tau[0]
            log_l[k] = l_s[0]
            log_sync[k] = sync_error[0]
            log.fault[k] = code
            if code:
                axis = int(cs[0]["fault_axis"])
                sup.latch("controller-fault", axis if axis >= 0 else None, ctrl.fault_message or "controller fault")
                return k + 1
            for i in range(N):
                m = rpdos[i]
                C.encode_rpdo1(m.data, C.CW_ACTIVE, C.setpoint_counts(y[i], lsb[i]))
                self._send(m)
            if self._rb_every and self._readback and k % self._rb_every == 0:
                CM.readback_step(self, k)
            t_end = clock()
            log.cycle_time_s[k] = t_end - t_start
            log.cycle_cpu_s[k] = (cpu_ns() - cpu_start) * 1e-9
            if progress is not None and t_end >= next_progress:
                next_progress = t_end + self.progress_every_s
                progress(
                    {
                        "elapsed_s": t_end - t_wall0,
                        "cycles": k + 1,
                        "n_cycles": n_cycles,
                        "deadline_misses": c["deadline_misses"],
                        "worst_lateness_us": worst_late * 1e6,
                    }
                )
        return n_cycles

    def _safe_stop(self) -> None:
        """The confirmed safe stop (hil.safe_stop.safe_stop): HOLD, confirmation by TPDO or SDO, retries, NMT.
        Never raises. Not RT-safe."""
        SS.safe_stop(self)


def _fields(msg) -> dict:
    return {
        "arbitration_id": msg.arbitration_id,
        "data": bytes(msg.data),
        "is_extended_id": msg.is_extended_id,
        "is_remote_frame": msg.is_remote_frame,
        "is_error_frame": msg.is_error_frame,
        "dlc": msg.dlc,
    }
