"""Running a scenario as a soft-HIL: drives and controller together, or one side per process.

``prepare`` adapts a resolved scenario to the frames (position resolution),
``run_hil`` runs controller and drives in one process and one thread (on
``bus_config``, keyword arguments of ``can.Bus``; None: a private in-process channel, hil/inproc.py),
``run_controller`` / ``serve_drives`` are the two halves for separate
processes, ``simulate_reference`` is the simulation a lockstep run equals,
and ``hil_summary`` gives the JSON of ``drsc hil run --json``. Not RT-safe
(the cyclic loop inside ``ControllerNode.run`` is).

``run_controller`` turns SIGINT and SIGTERM (main thread only) into a stop
request: the run ends at the next cycle boundary with the safe stop (every
drive to HOLD, NMT pre-operational), the log is kept and the result's fault
is ``sigint`` / ``sigterm``; a signal during configure ends it the same way
with no cycle run.
"""

from __future__ import annotations

import copy
import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from drsc_rt import _kernels
from drsc_rt import scenario as S
from drsc_rt.errors import ConfigError
from drsc_rt.simulation import SimResult, run_closed_loop
from hil import codec as C
from hil.bus import (
    DEFAULT_INTERFACE,
    Capture,
    ControllerFaults,
    ControllerFaultTx,
    FaultyTx,
    TxFaults,
    bus_info,
    close_bus,
    open_bus,
    parse_bus_spec,
)
from hil.commissioning import StopRequested
from hil.controller import BusClock, ControllerNode, HilFault, HilLog
from hil.drive import DriveFaults, DriveNode
from hil.errors import HilError
from hil.rt import PROFILE, RealtimeScope, frame_waiting, lateness_stats
from hil.supervisor import StopRecord, SupervisionSettings
from plant.model import axis_params

__all__ = [
    "prepare",
    "run_hil",
    "local_rig",
    "LocalRig",
    "run_controller",
    "serve_drives",
    "serve",
    "simulate_reference",
    "hil_summary",
    "HilResult",
]


def prepare(resolved: dict) -> dict:
    """A copy of ``resolved`` whose sensors resolve the frame's 0.1 um (``sensor_resolution_mm`` < 1e-4 -> 1e-4).

    A coarser sensor resolution is kept. The TPDO cannot carry more than
    0.1 um, so this is what the controller sees over CAN either way.
    """
    out = copy.deepcopy(resolved)
    for table in out["plant"].values():
        if table["sensor_resolution_mm"] < C.POSITION_LSB_MM:
            table["sensor_resolution_mm"] = C.POSITION_LSB_MM
    return out


def default_node_ids(n_axes: int) -> list[int]:
    return list(range(1, n_axes + 1))


def check_node_ids(resolved: dict, node_ids) -> list[int]:
    """The drives' node ids of ``resolved``'s axes (default 1..N), or a one-line ConfigError."""
    n = len(resolved["plant"])
    ids = default_node_ids(n) if not node_ids else [int(v) for v in node_ids]
    if len(ids) != n or len(set(ids)) != n or not all(1 <= v <= 127 for v in ids):
        raise ConfigError(f"--node-ids needs {n} distinct CANopen node ids in 1..127 (one per axis), got {ids}")
    return ids


def full_scale_v(resolved: dict) -> list[float]:
    """The valve's full command (100 % = 16384 setpoint counts) per axis, V: the plant's command_max_v."""
    return [resolved["plant"][f"axis{i}"]["command_max_v"] for i in range(1, len(resolved["plant"]) + 1)]


def make_drives(
    bus,
    resolved: dict,
    node_ids: list[int],
    axes: list[int],
    heartbeat_ms: int | None = 0,
    faults: dict | None = None,
    clock=time.monotonic,
    timing: str = "period",
    identity=None,
    defaults: dict | None = None,
    filter_bus: bool = False,
) -> list[DriveNode]:
    """Drive nodes of the 0-based ``axes`` on ``bus``; ``faults`` maps axis -> DriveFaults. Not RT-safe.

    ``heartbeat_ms``, ``timing``, ``identity``, ``defaults`` and ``filter_bus`` (one drive per bus): DriveNode's.
    """
    sc = resolved["scenario"]
    fs = full_scale_v(resolved)
    drives = []
    for a in axes:
        drives.append(
            DriveNode(
                bus,
                node_ids[a],
                axis_params(f"plant.axis{a + 1}", resolved["plant"][f"axis{a + 1}"]),
                resolved["path"]["start_mm"],
                dt_s=sc["dt_s"],
                substeps=sc["substeps"],
                full_scale_v=fs[a],
                heartbeat_ms=heartbeat_ms,
                faults=(faults or {}).get(a),
                clock=clock,
                timing=timing,
                identity=identity,
                defaults=defaults,
                filter_bus=filter_bus,
            )
        )
    return drives


@dataclass
class HilResult:
    """A HIL run: the controller's logs as a SimResult (for drsc_rt's summary), the frame log, the fault."""

    sim: SimResult
    log: HilLog
    fault: HilFault | None
    mode: str
    bus: dict  # {"interface", "channel", "bitrate"} of the bus opened (bitrate None: the interface has none)
    node_ids: list[int]
    wall_time_s: float
    capture: str | None = None
    drives: dict = field(default_factory=dict)  # what configure read per node
    drive_nodes: list = field(default_factory=list)  # the DriveNode objects of a one-process run
    final_status: dict = field(default_factory=dict)  # node -> status word that confirmed the safe stop
    stop: StopRecord = field(default_factory=StopRecord)  # what the safe stop confirmed, how, when
    capture_error: str | None = None  # why the capture stopped before the end, if it did
    drive_objects: dict = field(default_factory=dict)  # node -> optional objects missing, position unit (configure)


def _sim_result(resolved: dict, ctrl, log: HilLog) -> SimResult:
    n = len(log.tau_s)
    ref_t = np.zeros(n)
    idx = 0
    for k in range(n):
        idx, ref_t[k], _, _ = _kernels.path_eval(ctrl.segments, int(ctrl.params[0]["n_segments"]), idx, k * ctrl.dt_s)
    nan = np.full_like(log.x_mm, np.nan)
    return SimResult(
        t_s=np.arange(n) * ctrl.dt_s,
        x_mm=log.x_mm,
        x_ref_mm=log.x_ref_mm,
        x_ref_undelayed_mm=ref_t,
        command_v=log.command_v,
        pa_pa=nan,  # the pressures stay inside the drives
        pb_pa=nan.copy(),
        delta_x_mm=log.delta_x_mm,
        tau_s=log.tau_s,
        l_s=log.l_s,
        sync_error_mm=log.sync_error_mm,
        fault=log.fault,
        controller=ctrl,
        plant=None,
        meta=resolved,
    )


def _n_cycles(resolved: dict) -> int:
    sc = resolved["scenario"]
    return int(round(sc["duration_s"] / sc["dt_s"]))


@contextmanager
def stop_on_signals(node: ControllerNode):
    """SIGINT / SIGTERM -> ``node.stop_request`` while the block runs (main thread only; elsewhere: nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        if node.stop_request is None:
            node.stop_request = "sigint" if signum == signal.SIGINT else "sigterm"
            node.stop_request_cycle = node.cycle

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_controller(
    bus,
    resolved: dict,
    *,
    settings: SupervisionSettings | None = None,
    node_ids=None,
    mode: str = "lockstep",
    local_drives=(),
    capture_path: str | None = None,
    rt_priority: int | None = None,
    wait_nodes_s: float = 10.0,
    bus_config: dict | None = None,
    tx_faults: TxFaults | None = None,
    controller_faults: ControllerFaults | None = None,
    node_clock=None,
    progress=None,
    backend: str = "numba",
    position_units: list[str | None] | None = None,
    drive_eds: dict | None = None,
) -> HilResult:
    """Configure the drives, run the scenario over CAN from the controller's side, safe stop. Not RT-safe.

    ``settings``: the supervision (None: SupervisionSettings()'s defaults). ``tx_faults`` and
    ``controller_faults``: test hooks on the master's sent frames (hil.bus.FaultyTx, ControllerFaultTx).
    ``backend`` (drsc_rt.export.backend): "numba" steps the kernel, "c:DIR" the C library of an export,
    "st:DIR" iec2c's C of an ST export's DRSC_STEP.
    ``position_units``: per axis the unit of 0x6601:01 (``--position-unit``, None: the drive's, else 0.1um);
    ``drive_eds``: node -> the (index, sub) its EDS/DCF lists (hil.drive_objects.eds_objects; no probing then).

    Raises NodeError when a drive cannot be configured (after NMT
    pre-operational to all); everything during the run is a fault in the
    result, never an exception.
    """
    from drsc_rt.export.backend import kernel

    settings = settings if settings is not None else SupervisionSettings()
    ids = check_node_ids(resolved, node_ids)
    ctrl, _plant = S.build(resolved)  # the plant only gives the bumpless start command y_rest
    ctrl.kernel = kernel(backend, ctrl.arrays)
    info = bus_info(bus_config)
    capture = Capture(capture_path, channel=info["channel"]) if capture_path else None
    tx = FaultyTx(bus, tx_faults) if tx_faults is not None and tx_faults.active else bus
    if controller_faults is not None and controller_faults.active:
        tx = ControllerFaultTx(
            tx, controller_faults, [C.COB_RPDO1 + v for v in ids], C.COB_HEARTBEAT + C.MASTER_NODE_ID
        )
    node = ControllerNode(
        tx,
        ctrl,
        ids,
        full_scale_v(resolved),
        settings=settings,
        mode=mode,
        capture=capture,
        local_drives=local_drives,
        bitrate_bit_s=info["bitrate"] or 1e6,
        progress=progress,
        node_clock=node_clock,
        max_velocity_mm_s=[t["max_velocity_mm_s"] for t in resolved["plant"].values()],
        start_mm=resolved["path"]["start_mm"],
        echoes_own_frames=info["interface"] == "udp_multicast",
        position_units=position_units,
        drive_eds=drive_eds,
    )
    if resolved.get("commands"):  # the scenario's (or --commands FILE's) command script, given cycle by cycle
        from drsc_rt.motion import CommandScript

        node.script = CommandScript(resolved["commands"], resolved["scenario"]["dt_s"])
    start = time.perf_counter()
    log = None
    try:
        # real-time scheduling first: where it is not permitted, nothing has been sent yet
        with stop_on_signals(node), RealtimeScope(rt_priority):
            try:
                node.configure(timeout_s=wait_nodes_s)
            except StopRequested as stop:
                log = node.stopped_before_run(str(stop))
            except Exception:
                try:
                    node.abandon()
                except Exception:  # the bus itself failed: the original error is the one to report
                    pass
                raise
            else:
                log = node.run(_n_cycles(resolved))
    finally:
        if capture is not None:
            try:
                capture.close()
            except Exception as exc:  # noqa: BLE001 - the run and its stop are over: the capture's end is reported
                if node.capture_error is None:
                    node.capture_error = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    return HilResult(
        sim=_sim_result(resolved, ctrl, log),
        log=log,
        fault=node.fault,
        mode=mode,
        bus=info,
        node_ids=ids,
        wall_time_s=time.perf_counter() - start,
        capture=capture_path,
        drives=node.drive_info,
        final_status=node.final_status,
        drive_nodes=list(local_drives),
        stop=node.stop,
        capture_error=node.capture_error,
        drive_objects=node.drive_objects,
    )


def run_hil(
    resolved: dict,
    bus_config: dict | str | None = None,
    *,
    settings: SupervisionSettings | None = None,
    node_ids=None,
    mode: str = "lockstep",
    capture_path: str | None = None,
    rt_priority: int | None = None,
    drive_faults: dict | None = None,
    drive_tx_faults: dict | None = None,
    controller_tx_faults: TxFaults | None = None,
    controller_faults: ControllerFaults | None = None,
    progress=None,
    backend: str = "numba",
) -> HilResult:
    """Controller and every drive in this process and thread, each on its own handle of the bus ``bus_config``.

    ``bus_config``: keyword arguments of ``can.Bus`` (None: a private
    in-process channel of hil/inproc.py; a str: a deprecated ``--bus`` spec). ``settings``: the
    supervision (run_controller's). ``drive_faults``
    maps a 0-based axis to DriveFaults, ``drive_tx_faults`` a 0-based axis to
    TxFaults on that drive's sent frames. In lockstep every node runs on the
    simulated bus time (``BusClock``), so watchdogs fire after exact numbers
    of cycles; in realtime on the wall clock. Not RT-safe.
    """
    with local_rig(
        resolved, bus_config, node_ids=node_ids, mode=mode, drive_faults=drive_faults, drive_tx_faults=drive_tx_faults
    ) as rig:
        return run_controller(
            rig.cbus,
            resolved,
            settings=settings,
            node_ids=rig.node_ids,
            mode=mode,
            local_drives=rig.drives,
            capture_path=capture_path,
            rt_priority=rt_priority,
            bus_config=rig.bus_config,
            tx_faults=controller_tx_faults,
            controller_faults=controller_faults,
            node_clock=rig.clock,
            progress=progress,
            backend=backend,
        )


@dataclass
class LocalRig:
    """The bus handles, drives and clock of a one-process run (``local_rig``); they outlive a run on them."""

    bus_config: dict
    node_ids: list[int]
    cbus: object  # the controller's handle
    drives: list
    clock: object  # the drives' clock: a BusClock in lockstep, else the wall clock
    buses: list = field(default_factory=list)  # every handle opened, closed by local_rig

    def open_bus(self):
        """One more handle on the rig's bus (a third node), closed with the rig. Not RT-safe."""
        bus = open_bus(self.bus_config)
        self.buses.append(bus)
        return bus


@contextmanager
def local_rig(
    resolved: dict,
    bus_config: dict | str | None = None,
    *,
    node_ids=None,
    mode: str = "lockstep",
    drive_faults: dict | None = None,
    drive_tx_faults: dict | None = None,
):
    """run_hil's buses and drives (its arguments of the same names), booted, as a LocalRig; closed at the end.

    Several runs may use one rig in turn (``run_controller(rig.cbus, ..., local_drives=rig.drives,
    node_clock=rig.clock)``): the drives keep their state between them, as powered devices do. Not RT-safe.
    """
    ids = check_node_ids(resolved, node_ids)
    if bus_config is None:
        bus_config = parse_bus_spec(DEFAULT_INTERFACE)  # one private in-process channel shared by the nodes of this run
    elif bus_config == "virtual":
        bus_config = parse_bus_spec("virtual")
    elif isinstance(bus_config, str):
        bus_config = parse_bus_spec(bus_config)
    clock = BusClock() if mode == "lockstep" else time.perf_counter
    inproc = bus_config.get("interface") == "drsc_inproc"
    rig = LocalRig(bus_config, ids, None, [], clock)
    try:
        rig.cbus = rig.open_bus()
        for a in range(len(ids)):
            dbus = rig.open_bus()
            f = (drive_tx_faults or {}).get(a)
            tx = FaultyTx(dbus, f) if f is not None and f.active else dbus
            # on drsc_inproc each drive's handle filters what it consumes on arrival (a CAN controller's acceptance
            # filters); python-can's filters in recv would end a recv(0) at the first frame they drop
            rig.drives += make_drives(tx, resolved, ids, [a], 0, drive_faults, clock=clock, filter_bus=inproc)
        for d in rig.drives:
            d.start()
        yield rig
    finally:
        for b in rig.buses:
            close_bus(b)


def serve_drives(
    bus,
    resolved: dict,
    axes: list[int],
    *,
    node_ids=None,
    idle_timeout_s: float | None = None,
    heartbeat_ms: int | None = 0,
    stop=None,
    timing: str = "period",
) -> list[DriveNode]:
    """The drives of the 0-based ``axes`` on ``bus``, served until ``stop`` is set or the bus is idle. Not RT-safe.

    ``serve(bus, drives, ...)`` of ``make_drives(...)``; ``heartbeat_ms`` is the
    drives' reset value of 0x1017 (a master writes its own).
    """
    ids = check_node_ids(resolved, node_ids)
    drives = make_drives(bus, resolved, ids, axes, heartbeat_ms, timing=timing)
    serve(bus, drives, idle_timeout_s=idle_timeout_s, stop=stop)
    return drives


def _routes(drives: list[DriveNode]) -> tuple[frozenset, dict]:
    """The COB-IDs the drives send, and for each COB-ID they consume the drives that do, as configured now
    (only NMT and SDO requests change them: ``serve`` asks again after each). Not RT-safe."""
    route: dict[int, list] = {}
    for d in drives:
        for cob in d.consumed_cob_ids():
            route.setdefault(cob, []).append(d)
    return frozenset().union(*(d.own_cob_ids() for d in drives)), route


def serve(bus, drives: list[DriveNode], *, idle_timeout_s: float | None = None, stop=None, meter=None) -> str:
    """Boot the drives and serve every frame on ``bus`` to them, through every NMT state and command.

    A powered device never leaves the bus because its master stopped it:
    this returns only when ``stop`` (a ``threading.Event``) is set ("stop")
    or, with ``idle_timeout_s``, when no other node has sent a frame for
    that long ("idle"). Frames the drives send themselves (a bus that hands
    them back, udp_multicast) do not count as activity. Signals end it by
    their exception (KeyboardInterrupt, the CLI's SIGTERM). ``meter``: its
    ``mark()`` is called at each SYNC received (hil.rt.CpuPerCycle). The
    drives' timers (``tick``) run once after the frames queued are handled,
    not after each frame. Not RT-safe.
    """
    for d in drives:
        d.start()
    own, route = _routes(drives)
    profile = PROFILE if PROFILE.path is not None else None
    readable = frame_waiting(bus)  # udp_multicast, socketcan: a poll says whether a recv(0) would find a frame
    last = time.monotonic()
    while True:
        msg = bus.recv(0.005)
        now = time.monotonic()
        while msg is not None:  # every frame queued, then the drives' timers once (not once per frame)
            cob = msg.arbitration_id
            if cob not in own:
                last = now
                if meter is not None and cob == C.COB_SYNC:
                    meter.mark()
                if profile is not None and cob == C.COB_SYNC:
                    profile.start()  # DRSC_HIL_PROFILE: from the first SYNC on
                    profile = None
                if not msg.is_extended_id:  # handle ignores 29-bit frames
                    for d in route.get(cob, ()):  # the drives that act on it (consumed_cob_ids); others ignore it
                        d.handle(msg)
                if cob == C.COB_NMT or C.COB_SDO_RX < cob <= C.COB_SDO_RX + 0x7F:  # a reset or an SDO write remaps
                    own, route = _routes(drives)
            msg = bus.recv(0.0) if readable is None or readable() else None
        if idle_timeout_s is not None and now - last > idle_timeout_s:
            return "idle"
        for d in drives:
            d.tick()
        if stop is not None and stop.is_set():
            return "stop"


def simulate_reference(resolved: dict) -> SimResult:
    """The closed loop with the frames' rounding and no bus: what a lockstep HIL run equals. Not RT-safe.

    drsc_rt.simulation.run_closed_loop (simulate_loop) with the codec's scaling: the position in TPDO
    counts (POSITION_LSB_MM), the command in RPDO setpoint counts (setpoint_lsb_v of each axis's full
    scale, +/- SETPOINT_FULL_SCALE), the scenario's command script given at the ticks the HIL's cycles
    give it (before that cycle's step), stopping after the sample a fault latches, as the HIL's safe
    stop does. The drives keep their pressures, so the result has none (NaN), as a HIL run's.
    """
    from drsc_rt.motion import CommandScript

    ctrl, plant = S.build(resolved)
    sc = resolved["scenario"]
    lsb = np.array([C.setpoint_lsb_v(v) for v in full_scale_v(resolved)])
    script = CommandScript(resolved["commands"], sc["dt_s"]) if resolved.get("commands") else None
    r = run_closed_loop(
        ctrl,
        plant,
        _n_cycles(resolved) * ctrl.dt_s,
        int(sc["substeps"]),
        script,
        frames=(C.POSITION_LSB_MM, lsb, C.SETPOINT_FULL_SCALE),
        stop_on_fault=True,
    )
    r.pa_pa = np.full_like(r.x_mm, np.nan)
    r.pb_pa = np.full_like(r.x_mm, np.nan)
    r.meta = resolved
    return r


def hil_summary(result: HilResult) -> dict:
    """drsc_rt's summary keys of the run plus the HIL keys (frames, deadlines, lateness, bus load, fault).

    The bus load counts the cyclic frames (configuration before cycle 0 not
    included) at the bitrate of the bus opened; an interface without one
    (virtual) is reckoned at a nominal 1 Mbit/s, ``bitrate_nominal`` true.
    """
    log = result.log
    bitrate_bit_s = float(result.bus.get("bitrate") or 1e6)
    n = len(log.tau_s)
    if n >= 2:
        out = S.summary(result.sim)
    else:  # a fault before two samples: the core summary needs two
        resolved = result.sim.meta
        out = {
            "scenario": resolved["scenario"]["name"],
            "controller": resolved["controller"]["mode"],
            "duration_s": resolved["scenario"]["duration_s"],
        }
    c = log.counters
    ctrl_fault = out.get("fault")
    if result.fault is not None:
        out["fault"] = result.fault.message()
        out["reaction"] = "fault"  # every fault of the HIL ends in the bus's safe stop, whatever the kernel's was
    out["hil_fault"] = result.fault.as_dict() if result.fault is not None else None
    dt_s = result.sim.controller.dt_s
    bus_time_s = max(n, 1) * dt_s
    out.update(
        {
            "mode": result.mode,
            "interface": result.bus.get("interface"),
            "channel": result.bus.get("channel"),
            "node_ids": result.node_ids,
            "cycles": n,
            "frames_tx": c["frames_tx"],
            "frames_rx": c["frames_rx"],
            "frames_lost": max(0, c["tpdo_missing"] - c["tpdo_stale"]),
            "tpdo_missing": c["tpdo_missing"],
            "tpdo_stale": c["tpdo_stale"],
            "tpdo_duplicate": c["tpdo_duplicate"],
            "tpdo_bad": c["tpdo_bad"],
            "emcy": c["emcy"],
            "deadline_misses": c["deadline_misses"],
            "lateness_us": lateness_stats(log.lateness_s, dt_s) if result.mode == "realtime" else None,
            "cycle_time_us": lateness_stats(log.cycle_time_s, dt_s),
            "cycle_cpu_us": lateness_stats(log.cycle_cpu_s, dt_s),
            "bitrate_bit_s": bitrate_bit_s,
            "bitrate_nominal": not result.bus.get("bitrate"),
            "bus_load_percent": 100.0 * c["bits"] / (bus_time_s * bitrate_bit_s),
            "bus_load_worst_percent": 100.0 * c["bits_worst"] / (bus_time_s * bitrate_bit_s),
            "controller_fault": ctrl_fault,
            "sensor_resolution_mm": [t["sensor_resolution_mm"] for t in result.sim.meta["plant"].values()],
            "wall_time_s": result.wall_time_s,
            "capture": result.capture,
            "drives": {str(k): v for k, v in result.drives.items()},
            "drives_after_stop": {str(k): C.device_state_name(v) for k, v in sorted(result.final_status.items())},
            "stop": result.stop.as_dict(),
            "capture_error": result.capture_error,
            "drive_objects": {str(k): v for k, v in sorted(result.drive_objects.items())},
        }
    )
    return out


def drive_fault_spec(text: str) -> DriveFaults:
    """``stop=N,emcy=N,bad_tpdo=N,offset=N:MM,mute=N:CYCLES`` -> DriveFaults (for the CLI)."""
    f = DriveFaults()
    for item in filter(None, (text or "").split(",")):
        key, _, value = item.partition("=")
        try:
            if key == "stop":
                f.stop_at = int(value)
            elif key == "emcy":
                f.emcy_at = int(value)
            elif key == "bad_tpdo":
                f.bad_tpdo_at = int(value)
            elif key == "offset":
                at, _, mm = value.partition(":")
                f.offset_at, f.offset_mm = int(at), float(mm)
            elif key == "mute":
                at, _, cycles = value.partition(":")
                f.mute_at, f.mute_cycles = int(at), int(cycles)
            else:
                raise ValueError
        except ValueError:
            raise HilError(
                f"--inject {item!r}: use stop=N, emcy=N, bad_tpdo=N, offset=N:MM, mute=N:CYCLES (N = cycle)"
            ) from None
    return f
