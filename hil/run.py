"""Running a scenario as a soft-HIL: drives and controller together, or one side per process.

``prepare`` adapts a resolved scenario to the frames (position resolution),
``run_hil`` runs controller and drives in one process and one thread,
``run_controller`` / ``serve_drives`` are the two halves for separate
processes, ``simulate_reference`` is the simulation a lockstep run equals,
and ``hil_summary`` gives the JSON of ``drsc hil run --json``. Not RT-safe
(the cyclic loop inside ``ControllerNode.run`` is).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import numpy as np

from drsc_rt import _kernels
from drsc_rt import scenario as S
from drsc_rt.errors import ConfigError
from drsc_rt.simulation import SimResult
from hil import codec as C
from hil._reference import reference_loop
from hil.bus import Capture, FaultyTx, TxFaults, close_bus, open_bus
from hil.controller import ControllerNode, HilFault, HilLog
from hil.drive import DriveFaults, DriveNode
from hil.errors import HilError
from hil.rt import RealtimeScope, lateness_stats
from plant.model import axis_params

__all__ = ["prepare", "run_hil", "run_controller", "serve_drives", "simulate_reference", "hil_summary", "HilResult"]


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


def _check_node_ids(resolved: dict, node_ids) -> list[int]:
    n = len(resolved["plant"])
    ids = default_node_ids(n) if not node_ids else [int(v) for v in node_ids]
    if len(ids) != n or len(set(ids)) != n or not all(1 <= v <= 127 for v in ids):
        raise ConfigError(f"--node-ids needs {n} distinct CANopen node ids in 1..127 (one per axis), got {ids}")
    return ids


def full_scale_v(resolved: dict) -> list[float]:
    """The valve's full command (100 % = 10000 setpoint counts) per axis, V: the plant's command_max_v."""
    return [resolved["plant"][f"axis{i}"]["command_max_v"] for i in range(1, len(resolved["plant"]) + 1)]


def make_drives(
    bus, resolved: dict, node_ids: list[int], axes: list[int], heartbeat_ms: int = 100, faults: dict | None = None
) -> list[DriveNode]:
    """Drive nodes of the 0-based ``axes`` on ``bus``; ``faults`` maps axis -> DriveFaults. Not RT-safe."""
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
    bus: str
    node_ids: list[int]
    wall_time_s: float
    capture: str | None = None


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


def run_controller(
    bus,
    resolved: dict,
    *,
    node_ids=None,
    mode: str = "lockstep",
    local_drives=(),
    capture_path: str | None = None,
    rt_priority: int | None = None,
    tpdo_timeout_s: float | None = None,
    max_misses: int = 3,
    heartbeat_ms: int = 100,
    heartbeat_timeout_s: float | None = None,
    wait_nodes_s: float = 10.0,
    bus_name: str = "",
    tx_faults: TxFaults | None = None,
    bad_rpdo_at=None,
) -> HilResult:
    """Configure the drives, run the scenario over CAN from the controller's side, stop the drives. Not RT-safe."""
    ids = _check_node_ids(resolved, node_ids)
    ctrl, _plant = S.build(resolved)  # the plant only gives the bumpless start command y_rest
    capture = Capture(capture_path) if capture_path else None
    tx = FaultyTx(bus, tx_faults) if tx_faults is not None and tx_faults.active else bus
    node = ControllerNode(
        tx,
        ctrl,
        ids,
        full_scale_v(resolved),
        mode=mode,
        tpdo_timeout_s=tpdo_timeout_s,
        max_misses=max_misses,
        heartbeat_ms=heartbeat_ms,
        heartbeat_timeout_s=heartbeat_timeout_s,
        capture=capture,
        local_drives=local_drives,
        bad_rpdo_at=bad_rpdo_at,
    )
    start = time.perf_counter()
    try:
        node.configure(timeout_s=wait_nodes_s)
        with RealtimeScope(rt_priority):
            log = node.run(_n_cycles(resolved))
    finally:
        if capture is not None:
            capture.close()
    return HilResult(
        sim=_sim_result(resolved, ctrl, log),
        log=log,
        fault=node.fault,
        mode=mode,
        bus=bus_name,
        node_ids=ids,
        wall_time_s=time.perf_counter() - start,
        capture=capture_path,
    )


def run_hil(
    resolved: dict,
    bus_spec: str = "virtual",
    *,
    node_ids=None,
    mode: str = "lockstep",
    capture_path: str | None = None,
    rt_priority: int | None = None,
    drive_faults: dict | None = None,
    drive_tx_faults: dict | None = None,
    controller_tx_faults: TxFaults | None = None,
    bad_rpdo_at=None,
    tpdo_timeout_s: float | None = None,
    max_misses: int = 3,
    heartbeat_ms: int = 100,
    heartbeat_timeout_s: float | None = None,
) -> HilResult:
    """Controller and every drive in this process and thread, each on its own bus handle of ``bus_spec``.

    ``drive_faults`` maps a 0-based axis to DriveFaults, ``drive_tx_faults``
    a 0-based axis to TxFaults on that drive's sent frames. Not RT-safe.
    """
    ids = _check_node_ids(resolved, node_ids)
    n = len(ids)
    buses = []
    try:
        spec = bus_spec
        if bus_spec == "virtual":
            from hil.bus import parse_bus_spec

            spec = parse_bus_spec("virtual")  # one private channel shared by the nodes of this run
        cbus = open_bus(spec)
        buses.append(cbus)
        drives = []
        for a in range(n):
            dbus = open_bus(spec)
            buses.append(dbus)
            f = (drive_tx_faults or {}).get(a)
            tx = FaultyTx(dbus, f) if f is not None and f.active else dbus
            drives += make_drives(tx, resolved, ids, [a], heartbeat_ms, drive_faults)
        for d in drives:
            d.start()
        return run_controller(
            cbus,
            resolved,
            node_ids=ids,
            mode=mode,
            local_drives=drives,
            capture_path=capture_path,
            rt_priority=rt_priority,
            tpdo_timeout_s=tpdo_timeout_s,
            max_misses=max_misses,
            heartbeat_ms=heartbeat_ms,
            heartbeat_timeout_s=heartbeat_timeout_s,
            bus_name=bus_spec,
            tx_faults=controller_tx_faults,
            bad_rpdo_at=bad_rpdo_at,
        )
    finally:
        for b in buses:
            close_bus(b)


def serve_drives(
    bus, resolved: dict, axes: list[int], *, node_ids=None, idle_timeout_s: float = 30.0, heartbeat_ms: int = 100
) -> list[DriveNode]:
    """Run the drives of the 0-based ``axes`` until the controller stops them (NMT stop after a run).

    Raises HilError when nothing arrives for ``idle_timeout_s``. Not RT-safe.
    """
    ids = _check_node_ids(resolved, node_ids)
    drives = make_drives(bus, resolved, ids, axes, heartbeat_ms)
    for d in drives:
        d.start()
    last = time.monotonic()
    while not all(d.exit_requested for d in drives):
        msg = bus.recv(0.02)
        now = time.monotonic()
        if msg is not None:
            last = now
            for d in drives:  # each drive ignores the frames of other nodes
                d.handle(msg)
        elif now - last > idle_timeout_s:
            raise HilError(f"drive(s) idle for {idle_timeout_s:g} s: no frame from a controller on the bus")
        for d in drives:
            d._heartbeat_due()
    return drives


def simulate_reference(resolved: dict) -> SimResult:
    """The closed loop with the frames' rounding and no bus (see hil._reference). Not RT-safe."""
    ctrl, plant = S.build(resolved)
    n = _n_cycles(resolved)
    N = ctrl.n_axes
    logs = [
        np.zeros((n, N)),
        np.zeros((n, N)),
        np.zeros((n, N)),
        np.zeros((n, N)),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n, dtype=np.int64),
    ]
    lsb = np.array([C.setpoint_lsb_v(v) for v in full_scale_v(resolved)])
    m = reference_loop(
        *ctrl.arrays,
        plant.params,
        plant.state,
        int(resolved["scenario"]["substeps"]),
        C.POSITION_LSB_MM,
        lsb,
        float(C.SETPOINT_FULL_SCALE),
        np.zeros(N),
        ctrl.command,
        np.zeros(N),
        *logs,
    )
    x, ref, y, dx, tau, lp, sync, fault = (a[:m] for a in logs)
    ref_t = np.zeros(m)
    idx = 0
    for k in range(m):
        idx, ref_t[k], _, _ = _kernels.path_eval(ctrl.segments, int(ctrl.params[0]["n_segments"]), idx, k * ctrl.dt_s)
    return SimResult(
        t_s=np.arange(m) * ctrl.dt_s,
        x_mm=x,
        x_ref_mm=ref,
        x_ref_undelayed_mm=ref_t,
        command_v=y,
        pa_pa=np.full_like(x, np.nan),
        pb_pa=np.full_like(x, np.nan),
        delta_x_mm=dx,
        tau_s=tau,
        l_s=lp,
        sync_error_mm=sync,
        fault=fault,
        controller=ctrl,
        plant=plant,
        meta=resolved,
    )


def hil_summary(result: HilResult, bitrate_bit_s: float = 1e6) -> dict:
    """drsc_rt's summary keys of the run plus the HIL keys (frames, deadlines, lateness, bus load, fault)."""
    log = result.log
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
    out["hil_fault"] = result.fault.as_dict() if result.fault is not None else None
    bus_time_s = max(n, 1) * result.sim.controller.dt_s
    out.update(
        {
            "mode": result.mode,
            "bus": result.bus,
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
            "lateness_us": lateness_stats(log.lateness_s) if result.mode == "realtime" else None,
            "cycle_time_us": lateness_stats(log.cycle_time_s),
            "bitrate_bit_s": bitrate_bit_s,
            "bus_load_percent": 100.0 * c["bits"] / (bus_time_s * bitrate_bit_s),
            "bus_load_worst_percent": 100.0 * c["bits_worst"] / (bus_time_s * bitrate_bit_s),
            "controller_fault": ctrl_fault,
            "sensor_resolution_mm": [t["sensor_resolution_mm"] for t in result.sim.meta["plant"].values()],
            "wall_time_s": result.wall_time_s,
            "capture": result.capture,
        }
    )
    return out


def drive_fault_spec(text: str) -> DriveFaults:
    """``stop=N,emcy=N,bad_tpdo=N:short|garbage,offset=N:MM`` -> DriveFaults (for the CLI)."""
    f = DriveFaults()
    for item in filter(None, (text or "").split(",")):
        key, _, value = item.partition("=")
        try:
            if key == "stop":
                f.stop_at = int(value)
            elif key == "emcy":
                f.emcy_at = int(value)
            elif key == "bad_tpdo":
                at, _, kind = value.partition(":")
                f.bad_tpdo_at, f.bad_tpdo_kind = int(at), kind or "short"
            elif key == "offset":
                at, _, mm = value.partition(":")
                f.offset_at, f.offset_mm = int(at), float(mm)
            else:
                raise ValueError
        except ValueError:
            raise HilError(f"--inject {item!r}: use stop=N, emcy=N, bad_tpdo=N:short|garbage, offset=N:MM") from None
    return f
