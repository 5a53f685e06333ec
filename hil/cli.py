"""The ``drsc hil`` subcommands (registered into drsc_rt.cli by ``register``).

    drsc hil run SCENARIO [--bus SPEC] [--mode lockstep|realtime] [--controller MODE] [--k K]
                          [--duration S] [--log FILE] [--json] [--rt-priority N] [--node-ids 1,2]
                          [--check] [--inject AXIS:SPEC] [--frame-loss RATE]
    drsc hil drive SCENARIO --bus SPEC [--node N ...]
    drsc hil controller SCENARIO --bus SPEC [--mode ...] [--log FILE] [--json] [--check]
    drsc hil busload [--drives N] [--period S] [--bitrate B]

Exit status as for ``drsc simulate``: 0 the run completed, 1 a fault latched
(the JSON's ``hil_fault`` says which node, when, why), 2 bad input or a bus /
node error, one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys

from drsc_rt import report

__all__ = ["register"]

EXIT_OK, EXIT_FAULT = 0, 1


def _common(p, bus_default: str | None = "virtual") -> None:
    p.add_argument("scenario", metavar="SCENARIO", help="built-in scenario name or path of a TOML file")
    p.add_argument(
        "--bus",
        default=bus_default,
        required=bus_default is None,
        metavar="SPEC",
        help="virtual (default of `hil run`), INTERFACE:CHANNEL[,key=value...] (socketcan:vcan0, pcan:PCAN_USBBUS1), "
        "or config (python-can's ~/.canrc / CAN_INTERFACE, CAN_CHANNEL)",
    )
    p.add_argument("--node-ids", metavar="LIST", help="CANopen node id of axis 1, 2, ... (default 1,2,...)")
    p.add_argument("--duration", type=float, metavar="S", help="run time, s (overrides the scenario)")
    p.add_argument("--heartbeat-ms", type=int, default=100, metavar="MS", help="drive heartbeat period 0x1017, ms")


def _controller_args(p) -> None:
    p.add_argument(
        "--mode",
        choices=["lockstep", "realtime"],
        default="lockstep",
        help="lockstep: one plant period per SYNC, as fast as possible, deterministic; "
        "realtime: SYNC on the wall clock at dt_s",
    )
    p.add_argument("--controller", choices=["independent", "master-slave", "drsc"], help="controller mode")
    p.add_argument("--k", type=float, metavar="K", help="DRSC gain k, 1/(mm^2 s)")
    p.add_argument("--log", metavar="FILE", help="capture every frame (.log candump-style, .asc, .blf, .csv)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--rt-priority", type=int, metavar="N", help="SCHED_FIFO priority N plus mlockall (realtime mode)")
    p.add_argument(
        "--tpdo-timeout-ms",
        type=float,
        metavar="MS",
        help="TPDO deadline after SYNC, ms (default: lockstep 1000, realtime dt/2)",
    )
    p.add_argument(
        "--max-misses",
        type=int,
        default=3,
        metavar="N",
        help="consecutive missing TPDOs ridden through (position held) before a fault (default 3)",
    )
    p.add_argument("--bitrate", type=float, default=1e6, metavar="BIT_S", help="bitrate for bus_load_percent")
    p.add_argument("--wait-nodes", type=float, default=10.0, metavar="S", help="how long to wait for the drives")
    p.add_argument(
        "--check",
        action="store_true",
        help="also run the reference simulation (frames' rounding, no bus) and report max_deviation_mm",
    )


def register(sub) -> None:
    """Add ``drsc hil run|drive|controller|busload`` to the ``drsc`` subparsers ``sub``."""
    from drsc_rt.cli import EPILOG

    fmt = argparse.RawDescriptionHelpFormatter
    hil = sub.add_parser("hil", help="soft hardware-in-the-loop over CAN (CANopen drives + controller)")
    hsub = hil.add_subparsers(dest="hil_command", required=True, metavar="HIL_COMMAND")

    run = hsub.add_parser(
        "run", help="controller and drives together (one process, one thread)", epilog=EPILOG, formatter_class=fmt
    )
    _common(run)
    _controller_args(run)
    run.add_argument(
        "--inject",
        action="append",
        default=[],
        metavar="AXIS:SPEC",
        help="drive fault on AXIS (1-based): stop=N,emcy=N,bad_tpdo=N:short|garbage,offset=N:MM (N = cycle)",
    )
    run.add_argument(
        "--frame-loss",
        type=float,
        default=0.0,
        metavar="RATE",
        help="drop this share of every drive's TPDOs (seeded, deterministic)",
    )
    run.set_defaults(func=_run)

    drive = hsub.add_parser("drive", help="emulated drive node(s) on a shared bus, until the controller stops them")
    _common(drive, bus_default=None)
    drive.add_argument(
        "--node", type=int, action="append", metavar="N", help="node id to emulate (repeat; default: every axis's node)"
    )
    drive.add_argument(
        "--idle-timeout", type=float, default=30.0, metavar="S", help="give up after S seconds without any frame"
    )
    drive.set_defaults(func=_drive)

    ctl = hsub.add_parser(
        "controller",
        help="the controller node on a shared bus (drives run elsewhere)",
        epilog=EPILOG,
        formatter_class=fmt,
    )
    _common(ctl, bus_default=None)
    _controller_args(ctl)
    ctl.set_defaults(func=_controller)

    bl = hsub.add_parser("busload", help="bus load per control period of SYNC + TPDO1 + RPDO1 per drive")
    bl.add_argument("--drives", type=int, default=2, metavar="N")
    bl.add_argument("--period", type=float, default=1e-3, metavar="S")
    bl.add_argument("--bitrate", type=float, default=1e6, metavar="BIT_S")
    bl.set_defaults(func=_busload)

    files = hsub.add_parser("files", help="write the drive's EDS and the bus's DBC (hil/files.py) into a folder")
    files.add_argument("--node-ids", default="1,2", metavar="LIST", help="drive node ids in the DBC (default 1,2)")
    files.add_argument("--out", required=True, metavar="DIR", help="folder to write drsc_drive.eds and .dbc into")
    files.set_defaults(func=_files)


def _files(args) -> int:
    from hil.files import parse_node_ids, write_files

    for path in write_files(parse_node_ids(args.node_ids), args.out):
        print(path)
    return EXIT_OK


def _resolved(args) -> dict:
    from drsc_rt.cli import _load
    from hil.run import prepare

    return prepare(
        report.resolve_case(
            _load(args.scenario),
            controller=getattr(args, "controller", None),
            k=getattr(args, "k", None),
            duration_s=args.duration,
        )
    )


def _node_ids(args):
    if not args.node_ids:
        return None
    from drsc_rt.errors import ConfigError

    try:
        return [int(v, 0) for v in args.node_ids.split(",")]
    except ValueError:
        raise ConfigError(f"--node-ids {args.node_ids!r}: a comma-separated list of integers") from None


def _finish(args, resolved: dict, result) -> int:
    from hil.run import hil_summary, simulate_reference

    summary = hil_summary(result, args.bitrate)
    if args.check:
        import numpy as np

        ref = simulate_reference(resolved)
        n = min(len(ref.x_mm), len(result.sim.x_mm))
        summary["max_deviation_mm"] = float(np.abs(ref.x_mm[:n] - result.sim.x_mm[:n]).max()) if n else None
        summary["reference_samples"] = len(ref.x_mm)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        if len(result.log.tau_s) >= 2:
            print(report.format_summary(summary))
        lat = summary["lateness_us"]
        print(
            f"  hil                {summary['mode']} on {summary['bus']}, {summary['cycles']} cycles, "
            f"{summary['frames_tx']} frames sent, {summary['frames_rx']} received, "
            f"{summary['frames_lost']} lost, {summary['deadline_misses']} deadline misses, "
            f"bus load {summary['bus_load_percent']:.1f} % at {args.bitrate:g} bit/s"
        )
        if lat:
            print(
                f"  lateness           p50 {lat['p50']:.1f} us, p99 {lat['p99']:.1f} us, "
                f"p99.9 {lat['p99.9']:.1f} us, max {lat['max']:.1f} us"
            )
        if "max_deviation_mm" in summary:
            print(f"  vs simulation      max |x_hil - x_sim| = {summary['max_deviation_mm']:.3g} mm")
    if summary["fault"]:
        print(f"drsc: fault latched: {summary['fault']}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def _run(args) -> int:
    from hil.bus import TxFaults
    from hil.codec import COB_TPDO1
    from hil.errors import HilError
    from hil.run import drive_fault_spec, run_hil

    resolved = _resolved(args)
    n = len(resolved["plant"])
    faults = {}
    for item in args.inject:
        axis, _, spec = item.partition(":")
        if not axis.isdigit() or not 1 <= int(axis) <= n:
            raise HilError(f"--inject {item!r}: AXIS:SPEC with AXIS in 1..{n}")
        faults[int(axis) - 1] = drive_fault_spec(spec)
    ids = _node_ids(args) or list(range(1, n + 1))
    tx = (
        {a: TxFaults(loss_rate=args.frame_loss, seed=a + 1, cob_ids=frozenset({COB_TPDO1 + ids[a]})) for a in range(n)}
        if args.frame_loss
        else None
    )
    result = run_hil(
        resolved,
        args.bus,
        node_ids=ids,
        mode=args.mode,
        capture_path=args.log,
        rt_priority=args.rt_priority,
        drive_faults=faults,
        drive_tx_faults=tx,
        tpdo_timeout_s=args.tpdo_timeout_ms * 1e-3 if args.tpdo_timeout_ms else None,
        max_misses=args.max_misses,
        heartbeat_ms=args.heartbeat_ms,
    )
    return _finish(args, resolved, result)


def _controller(args) -> int:
    from hil.bus import close_bus, open_bus
    from hil.run import run_controller

    resolved = _resolved(args)
    bus = open_bus(args.bus)
    try:
        result = run_controller(
            bus,
            resolved,
            node_ids=_node_ids(args),
            mode=args.mode,
            capture_path=args.log,
            rt_priority=args.rt_priority,
            tpdo_timeout_s=args.tpdo_timeout_ms * 1e-3 if args.tpdo_timeout_ms else None,
            max_misses=args.max_misses,
            heartbeat_ms=args.heartbeat_ms,
            wait_nodes_s=args.wait_nodes,
            bus_name=args.bus,
        )
    finally:
        close_bus(bus)
    return _finish(args, resolved, result)


def _drive(args) -> int:
    from hil.bus import close_bus, open_bus
    from hil.errors import HilError
    from hil.run import _check_node_ids, serve_drives

    resolved = _resolved(args)
    if args.bus.startswith("virtual"):
        raise HilError(
            "the virtual bus exists inside one process only: use `drsc hil run`, or a shared bus "
            "(socketcan:vcan0, udp_multicast:239.74.163.2, a real adapter) for separate processes"
        )
    ids = _check_node_ids(resolved, _node_ids(args))
    wanted = args.node or ids
    unknown = [v for v in wanted if v not in ids]
    if unknown:
        raise HilError(f"--node {unknown[0]}: the scenario's node ids are {ids} (see --node-ids)")
    bus = open_bus(args.bus)
    try:
        drives = serve_drives(
            bus,
            resolved,
            [ids.index(v) for v in wanted],
            node_ids=ids,
            idle_timeout_s=args.idle_timeout,
            heartbeat_ms=args.heartbeat_ms,
        )
    finally:
        close_bus(bus)
    for d in drives:
        print(
            f"drive node {d.node_id}: {d.cycles} SYNC cycles, {d.rpdo_rx} commands, {d.rpdo_bad} refused",
            file=sys.stderr,
        )
    return EXIT_OK


def _busload(args) -> int:
    from hil.codec import bus_load, cycle_frames, frame_bits

    load = bus_load(cycle_frames(args.drives), args.period, args.bitrate)
    print(
        f"per period: SYNC ({frame_bits(1)} bits) + {args.drives} x (TPDO1 {frame_bits(7)} + RPDO1 "
        f"{frame_bits(5)} bits) = {load['bits']} bits, {load['bits_worst']} with worst-case stuffing"
    )
    print(
        f"bus load at {args.bitrate:g} bit/s, {args.period * 1e3:g} ms period: {load['percent']:.1f} % "
        f"({load['percent_worst']:.1f} % worst case), heartbeats not included"
    )
    return EXIT_OK
