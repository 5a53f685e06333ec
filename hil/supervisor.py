"""The master's supervision of its drives, apart from the bus: settings, decisions, the latched fault.

``SupervisionSettings`` is the one record of the supervision keywords (TPDO deadline, misses,
heartbeats, watchdogs written to the drives, lateness, start checks): built once from the CLI or the
caller, checked when it is built (one-line NodeError), carried unchanged to ``ControllerNode``.

``Supervisor`` holds every supervision decision of hil/controller.py's cycle: it is given decoded
frames (a TPDO's status word and position counts, a heartbeat's NMT state, an EMCY's code) and times,
and it answers with its state: the positions the step is given, which TPDO is fresh, stale, a
duplicate or a conflict, and ``fault`` (the first latched ``HilFault``). It never touches a bus, so
it is tested alone (tests/test_supervisor.py). RT-safe: no allocation per frame beyond Python's ints,
no exception; the constructor and ``SupervisionSettings`` are not RT-safe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hil import codec as C
from hil.errors import NodeError

__all__ = [
    "SupervisionSettings",
    "Supervisor",
    "StopRecord",
    "HilFault",
    "FAULT_KINDS",
    "START_HOLD_CYCLES",
    "STOP_ATTEMPTS",
    "SAFE_STATES",
]

FAULT_KINDS = (
    "tpdo-timeout",
    "tpdo-conflict",
    "sync-producer",
    "frame-format",
    "position-jump",
    "overrun",
    "heartbeat-lost",
    "nmt-state",
    "nmt-forged",
    "drive-state",
    "emcy",
    "controller-fault",
    "config-changed",
    "stop-unconfirmed",
    "sigint",
    "sigterm",
    "internal-error",
)

#: cycles at the start in which a drive may still report HOLD (until its status word first shows ACTIVE)
START_HOLD_CYCLES = 10

#: the safe stop's attempts: HOLD and SYNC again to every drive not yet confirmed
STOP_ATTEMPTS = 3

#: device states (CiA 408 status word) that confirm the safe stop: the spool on the hold setpoint (HOLD,
#: FAULT_HOLD) or in the valve's hydraulic fail-safe position (DISABLED, FAULT_DISABLED, and INIT and
#: NOT_READY: a drive the master never enabled, or one whose electronics restarted); not ACTIVE (the bus
#: setpoint acts) nor FAULT_REACTION (on its way to a fault state, not there yet)
SAFE_STATES = frozenset({C.HOLD, C.FAULT_HOLD, C.DISABLED, C.FAULT_DISABLED, C.INIT, C.NOT_READY})


_NMT_COMMAND_NAMES = {
    C.NMT_START: "start",
    C.NMT_STOP: "stop",
    C.NMT_PRE_OPERATIONAL: "enter pre-operational",
    C.NMT_RESET_NODE: "reset node",
    C.NMT_RESET_COMMUNICATION: "reset communication",
}


@dataclass
class HilFault:
    """A latched HIL fault: which node (and axis, 1-based), when, why. ``kind`` is one of FAULT_KINDS."""

    kind: str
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
        return f"{who}: {self.reason} at cycle {self.cycle} (t = {self.t_s:.3f} s); drives commanded to hold"


@dataclass
class StopRecord:
    """What the safe stop confirmed: per node the status word, how (TPDO or SDO) and when; what it could not.

    ``confirmed``: node -> {"state", "status_word", "via", "after_ms"} (ms of wall time after the first HOLD
    went out), the first answer in a safe state (SAFE_STATES); ``unconfirmed``: the nodes no answer
    confirmed; ``last_unsafe``: node -> the last answer not in a safe state (same fields; in ``as_dict``
    for the unconfirmed nodes only: what is known of them); ``attempts``: HOLD + SYNC rounds sent;
    ``errors``: the first send, receive and SDO errors met during the stop (the stop went on past them).
    """

    confirmed: dict = field(default_factory=dict)
    unconfirmed: list = field(default_factory=list)
    last_unsafe: dict = field(default_factory=dict)
    attempts: int = 0
    errors: list = field(default_factory=list)

    def confirm(self, node: int, status: int, via: str, after_s: float) -> bool:
        """Record ``status`` from ``node``; True when it is a safe state (SAFE_STATES) and now confirmed."""
        if node in self.confirmed:
            return False
        answer = {
            "state": C.device_state_name(status),
            "status_word": status,
            "via": via,
            "after_ms": round(after_s * 1e3, 3),
        }
        if status & C.SW_STATE_MASK not in SAFE_STATES:
            self.last_unsafe[node] = answer
            return False
        self.confirmed[node] = answer
        return True

    def as_dict(self) -> dict:
        return {
            "confirmed": {str(k): v for k, v in sorted(self.confirmed.items())},
            "unconfirmed": list(self.unconfirmed),
            "last_unsafe": {str(k): self.last_unsafe[k] for k in sorted(self.unconfirmed) if k in self.last_unsafe},
            "attempts": self.attempts,
            "errors": list(self.errors),
        }


@dataclass(frozen=True)
class SupervisionSettings:
    """The master's supervision settings, checked once when built (a one-line NodeError). Not RT-safe.

    ``tpdo_timeout_s``: TPDO deadline after the SYNC (None: 1 s in lockstep, dt/2 in realtime);
    ``max_misses``: consecutive missing TPDOs bridged by the held estimate; ``state_timeout_s``: configure,
    how long a drive may take for a device state transition (0x6041 read until it shows it); ``heartbeat_ms``: the
    drives' producer heartbeat 0x1017 and the master's own; ``heartbeat_timeout_s``: a drive's
    heartbeat older than this is lost (None: max(0.5 s, 5 x heartbeat)); ``consumer_heartbeat_ms``:
    the drives' consumer heartbeat 0x1016 for this master (None: 3 x heartbeat); ``rpdo_timeout_ms``:
    the drives' RPDO1 event timer 0x1400:05 (0: off); ``max_lateness_s``: realtime, a SYNC later than
    this is an overrun (None: off); ``start_tolerance_mm``: configure refuses axes further from the
    path's start (None: off); ``start_from_measured``: the path starts at the mean of the measured
    positions (the tolerance then bounds their spread); ``jump_margin``: a position moving faster
    than this x the axis's no-load velocity is a position jump (0: off); ``stop_timeout_s``: the safe stop's
    confirmation, STOP_ATTEMPTS attempts of HOLD + SYNC, each waiting for the TPDOs and then asking the
    unconfirmed drives' status word over SDO, within about this time per drive; ``nmt_broadcast``: NMT
    commands to all nodes (node id 0) instead of one per drive; ``readback_period_s``: during the run one
    SDO read of a configured object every this long, in the background of the cycle (0: off);
    ``start_hold_s``: at the run's start a drive may still show HOLD (not yet ACTIVE) for START_HOLD_CYCLES
    cycles or this long (cycles x dt), whichever is longer: a valve slow to switch HOLD -> ACTIVE (0: the
    cycles only).
    """

    tpdo_timeout_s: float | None = None
    max_misses: int = 3
    state_timeout_s: float = 1.0
    heartbeat_ms: int = 100
    heartbeat_timeout_s: float | None = None
    consumer_heartbeat_ms: int | None = None
    rpdo_timeout_ms: int = 100
    max_lateness_s: float | None = 0.1
    start_tolerance_mm: float | None = 1.0
    start_from_measured: bool = False
    jump_margin: float = 2.0
    stop_timeout_s: float = 0.3
    nmt_broadcast: bool = False
    readback_period_s: float = 0.02
    start_hold_s: float = 0.0

    def __post_init__(self):
        for name, value, lo, hi in (
            ("tpdo_timeout_s", self.tpdo_timeout_s, 1e-6, 3600.0),
            ("heartbeat_timeout_s", self.heartbeat_timeout_s, 1e-3, 3600.0),
            ("state_timeout_s", self.state_timeout_s, 1e-3, 3600.0),
            ("max_lateness_s", self.max_lateness_s, 0.0, 3600.0),
            ("stop_timeout_s", self.stop_timeout_s, 0.02, 60.0),
            ("readback_period_s", self.readback_period_s, 0.0, 60.0),
            ("start_hold_s", self.start_hold_s, 0.0, 3600.0),
        ):
            if value is not None and not (math.isfinite(value) and lo <= value <= hi):
                raise NodeError(f"{name} = {value!r}: must be a finite number in [{lo:g}, {hi:g}] s")
        for name, value, lo, hi in (
            ("heartbeat_ms", self.heartbeat_ms, 1, 65535),
            ("rpdo_timeout_ms", self.rpdo_timeout_ms, 0, 65535),
            ("max_misses", self.max_misses, 0, 10**9),
        ):
            if isinstance(value, bool) or int(value) != value or not lo <= value <= hi:
                raise NodeError(f"{name} = {value!r}: must be an integer in [{lo}, {hi}] (0x1017/0x1400:05 are U16 ms)")
        if self.consumer_heartbeat_ms is not None and not 1 <= int(self.consumer_heartbeat_ms) <= 65535:
            raise NodeError(f"consumer_heartbeat_ms = {self.consumer_heartbeat_ms!r}: must be in [1, 65535] ms")
        if not (isinstance(self.jump_margin, (int, float)) and math.isfinite(self.jump_margin)) or not (
            0.0 <= self.jump_margin <= 1000.0
        ):
            raise NodeError(f"jump_margin = {self.jump_margin!r}: must be a finite number in [0, 1000] (0: off)")

    def tpdo_deadline_s(self, mode: str, dt_s: float) -> float:
        """The TPDO deadline after the SYNC, s: the setting, or 1 s in lockstep and dt/2 in realtime."""
        if self.tpdo_timeout_s is not None:
            return self.tpdo_timeout_s
        return 1.0 if mode == "lockstep" else 0.5 * dt_s

    def heartbeat_lost_s(self) -> float:
        """A drive's heartbeat older than this is lost, s."""
        if self.heartbeat_timeout_s is not None:
            return self.heartbeat_timeout_s
        return max(0.5, 5e-3 * self.heartbeat_ms)

    def stop_window_s(self) -> float:
        """One attempt's wait of the safe stop, s: for the TPDOs after its SYNC, and for each SDO answer."""
        return max(0.01, self.stop_timeout_s / (2 * STOP_ATTEMPTS))

    def consumer_ms(self) -> int:
        """The drives' consumer heartbeat time 0x1016 for this master, ms."""
        return int(self.consumer_heartbeat_ms if self.consumer_heartbeat_ms is not None else 3 * self.heartbeat_ms)


class Supervisor:
    """Every supervision decision of the master's cycle, from decoded frames and times; no bus. RT-safe methods.

    State per axis i: ``x[i]`` the position the step is given (mm; a held estimate while its TPDO is
    missing), ``fresh[i]`` its TPDO of this cycle came, ``status[i]`` the status word last received,
    ``misses[i]`` consecutive cycles without a TPDO. ``fault``: the first latched HilFault (None:
    healthy). ``counters``: the frame counters it keeps (a dict shared with the node).
    """

    def __init__(self, node_ids, dt_s: float, x_mm, counters: dict, settings: SupervisionSettings, max_step_mm=None):
        n = len(node_ids)
        self.node_ids = list(node_ids)
        self.n = n
        self.dt_s = dt_s
        self.settings = settings
        self.max_misses = int(settings.max_misses)
        self.heartbeat_timeout_s = settings.heartbeat_lost_s()
        self.max_lateness_s = settings.max_lateness_s
        self.max_step_mm = max_step_mm  # per axis, mm per cycle (None: the jump check is off)
        self.counters = counters
        self.x = x_mm  # float64 array, the step's measured positions (written in place)
        self.lsb_mm = [C.POSITION_LSB_MM] * len(node_ids)  # mm per count of 0x6601:01, per axis (configure sets it)
        self.fresh = [False] * n
        self.n_fresh = 0  # TPDOs fresh in this cycle
        self.collecting = False  # between SYNC and the TPDO deadline
        self.stopping = False  # in the safe stop: TPDOs only tell the drives' final state
        self.status = [0] * n
        self.pos = [0] * n  # position counts of this cycle's TPDO per axis (to tell a duplicate from a conflict)
        self.misses = [0] * n
        self.seen_active = [False] * n  # the drive's status word has shown ACTIVE in this run
        # cycles at the start in which HOLD is still accepted (a drive not yet seen ACTIVE)
        self.start_hold_cycles = max(START_HOLD_CYCLES, math.ceil(settings.start_hold_s / dt_s - 1e-9))
        self.owed = [0] * n  # SYNCs a drive missed whose late TPDO has not come yet ...
        self.owed_until = [0] * n  # ... up to this cycle (a drive later than max_misses has faulted)
        self.x_prev = [None] * n  # the last measured position, mm, and ...
        self.x_prev_cycle = [0] * n  # ... its cycle
        self.last_hb = [None] * n  # node clock of each drive's last heartbeat ...
        self.last_hb_wall = [None] * n  # ... and the same on the wall clock
        self.hb_state = [None] * n  # the NMT state of each drive's last heartbeat
        self.cycle = 0
        self.fault: HilFault | None = None

    # ------------------------------------------------------------ the latch
    def latch(self, kind: str, axis: int | None, reason: str) -> None:
        """Latch ``kind`` (FAULT_KINDS) for 0-based ``axis`` (None: the bus / the controller); the first one stays."""
        if self.fault is None:
            self.fault = HilFault(
                kind=kind,
                node=self.node_ids[axis] if axis is not None else None,
                axis=axis + 1 if axis is not None else None,
                cycle=self.cycle,
                t_s=self.cycle * self.dt_s,
                reason=reason,
            )

    def stop_requested(self, request: str, received_cycle) -> None:
        """A stop request (``sigint`` / ``sigterm``) received in ``received_cycle`` (None: before the run)."""
        name = "SIGINT" if request == "sigint" else "SIGTERM"
        where = f" (received in cycle {received_cycle})" if received_cycle is not None else ""
        self.latch(request, None, f"stopped by {name}{where}")

    # ------------------------------------------------------------ a cycle
    def begin_collection(self) -> None:
        """The cycle's SYNC goes out: no TPDO of it yet, collecting until the deadline (``collecting = False``)."""
        fresh = self.fresh
        for i in range(self.n):
            fresh[i] = False
        self.n_fresh = 0
        self.collecting = True

    def check_lateness(self, late_s: float) -> bool:
        """Realtime: a SYNC ``late_s`` after its deadline; True (and latched) past ``max_lateness_s``."""
        if self.max_lateness_s is not None and late_s > self.max_lateness_s:
            limit_ms = self.max_lateness_s * 1e3
            self.latch("overrun", None, f"SYNC {late_s * 1e3:.1f} ms after its deadline (limit {limit_ms:g} ms)")
            return True
        return False

    def on_tpdo(self, i: int, status: int, pos: int) -> None:
        """A TPDO1 of axis ``i`` with the right length: fresh, stale, a duplicate, an owed answer or a conflict."""
        c = self.counters
        if not self.collecting and not self.fresh[i]:
            c["tpdo_stale"] += 1  # after its deadline (or before any SYNC)
            if self.owed[i] > 0:
                self.owed[i] -= 1
        elif self.fresh[i]:  # a second answer to this SYNC, before the deadline or after it
            if status == self.status[i] and pos == self.pos[i]:
                c["tpdo_duplicate"] += 1  # the same frame twice: harmless
            elif self.owed[i] > 0 and self.cycle <= self.owed_until[i]:
                # the drive missed an earlier SYNC's deadline (a host stall) and its late answer came first:
                # one producer's frames stay in order on CAN, so this one answers the current SYNC
                self.owed[i] -= 1
                c["tpdo_stale"] += 1
                self.status[i] = status
                self.pos[i] = pos
                self.x[i] = pos * self.lsb_mm[i]
            else:  # two different answers to one SYNC, none owed: one of them is not the drive's
                self.latch(
                    "tpdo-conflict",
                    i,
                    f"a second, different TPDO in one cycle (position {self.pos[i] * self.lsb_mm[i]:.4f} then "
                    f"{pos * self.lsb_mm[i]:.4f} mm, status 0x{self.status[i]:04X} then 0x{status:04X})",
                )
        else:
            self.fresh[i] = True
            self.n_fresh += 1
            self.status[i] = status
            self.pos[i] = pos
            self.x[i] = pos * self.lsb_mm[i]
            c["tpdo_fresh"] += 1

    def on_heartbeat(self, i: int, state: int, t_node: float, t_wall: float) -> None:
        self.counters["heartbeats"] += 1
        self.last_hb[i] = t_node
        self.last_hb_wall[i] = t_wall
        self.hb_state[i] = state

    def on_emcy(self, i: int, code: int, register: int) -> None:
        self.counters["emcy"] += 1
        if code != C.EMCY_NO_ERROR:
            text = C.emcy_text(code)
            self.latch("emcy", i, f"EMCY 0x{code:04X} ({text}), error register 0x{register:02X}")

    def on_foreign_sync(self) -> None:
        if self.fault is None and not self.stopping:
            self.latch("sync-producer", None, "a SYNC this node did not send: a second SYNC producer on the bus")

    def on_foreign_nmt(self, command: int, target: int) -> None:
        """An NMT command (``target`` 0: every node) this node did not send: a second NMT master on the bus."""
        if self.fault is None and not self.stopping:
            name = _NMT_COMMAND_NAMES.get(command, "unknown command")
            axis = self.node_ids.index(target) if target in self.node_ids else None
            to = f"node {target}" if target else "every node"
            self.latch("nmt-forged", axis, f"NMT 0x{command:02X} ({name}) to {to} that this master did not send")

    def on_extended_id(self, cob: int) -> None:
        """A 29-bit frame whose identifier is one of the COB-IDs this node listens to."""
        if self.fault is None and not self.stopping:
            self.latch("frame-format", None, f"a 29-bit frame with id 0x{cob:X}, a CANopen 11-bit COB-ID here")

    def check_silent_drives(self, now_wall: float) -> None:
        """While waiting for TPDOs: a drive with no TPDO yet whose heartbeat is too old on the wall clock."""
        for i in range(self.n):
            if not self.fresh[i] and now_wall - self.last_hb_wall[i] > self.heartbeat_timeout_s:
                self.latch("heartbeat-lost", i, f"no heartbeat for {now_wall - self.last_hb_wall[i]:.3f} s")

    def end_of_collection(self, k: int, held, status_log) -> None:
        """After the TPDO deadline of cycle ``k``: misses, position plausibility, drive states.

        ``held`` and ``status_log``: the log's (cycles, axes) arrays, row k written (the position was a held
        estimate; the status word as received).
        """
        n = self.n
        fresh, misses, status = self.fresh, self.misses, self.status
        c = self.counters
        if self.n_fresh < n and self.fault is None:
            c["deadline_misses"] += 1
            for i in range(n):
                if not fresh[i]:
                    c["tpdo_missing"] += 1
                    misses[i] += 1
                    self.owed[i] += 1  # its answer may still come, late: then it is not a second producer
                    self.owed_until[i] = k + self.max_misses + 1
                    held[k, i] = True
                    if misses[i] > self.max_misses:
                        self.latch("tpdo-timeout", i, f"no valid TPDO for {misses[i]} consecutive cycles")
        # HOLD is what a drive reports until the first RPDO (cycle 0's) takes effect at the next SYNC; a drive
        # that answers late answers those SYNCs late too, so HOLD is accepted until it has been seen ACTIVE,
        # in the first START_HOLD_CYCLES cycles only (a drive that does not leave HOLD is a fault)
        start_window = k < self.start_hold_cycles
        max_step = self.max_step_mm
        x = self.x
        for i in range(n):
            if fresh[i]:
                misses[i] = 0
                if max_step is not None:
                    prev = self.x_prev[i]
                    if prev is not None and abs(x[i] - prev) > max_step[i] * (k - self.x_prev_cycle[i]):
                        self.latch(
                            "position-jump",
                            i,
                            f"position moved {x[i] - prev:+.4f} mm in {k - self.x_prev_cycle[i]} cycle(s), more "
                            f"than {max_step[i]:.4f} mm per cycle (twice the axis's no-load velocity)",
                        )
                    self.x_prev[i] = x[i]
                    self.x_prev_cycle[i] = k
                status_log[k, i] = status[i]
                state = status[i] & C.SW_STATE_MASK
                if state == C.ACTIVE:
                    self.seen_active[i] = True
                elif not (state == C.HOLD and start_window and not self.seen_active[i]):
                    self.latch(
                        "drive-state",
                        i,
                        f"status word 0x{status[i]:04X}: the drive is in {C.device_state_name(status[i])}, not ACTIVE",
                    )

    def check_heartbeats(self, now: float) -> None:
        """Latch a drive whose heartbeat (node clock ``now``) is too old or not OPERATIONAL."""
        for i in range(self.n):
            if now - self.last_hb[i] > self.heartbeat_timeout_s:
                self.latch("heartbeat-lost", i, f"no heartbeat for {now - self.last_hb[i]:.3f} s")
            elif self.hb_state[i] is not None and self.hb_state[i] != C.STATE_OPERATIONAL:
                self.latch("nmt-state", i, f"heartbeat reports NMT state 0x{self.hb_state[i]:02X}, not operational")
