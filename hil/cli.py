"""The ``drsc hil`` subcommands (registered into drsc_rt.cli by ``register``).

    drsc hil run SCENARIO [BUS] [--mode lockstep|realtime] [--controller MODE] [--k K] [--duration S]
                          [--log FILE] [--out DIR] [--json] [--check] [--rt-priority N] [--node-ids 1,2]
                          [--inject AXIS:SPEC] [--frame-loss RATE] [timeouts]
    drsc hil drive SCENARIO [BUS] [--node N ...] [--mode lockstep|realtime] [--idle-timeout S]
                           [--identity VENDOR:PRODUCT:REVISION] [--eds FILE]
    drsc hil controller SCENARIO [BUS] [--mode ...] [--log FILE] [--out DIR] [--json] [--check] [timeouts]
    drsc hil busload [--drives N] [--period S] [--bitrate B]
    drsc hil files --out DIR [--node-ids 1,2]

    BUS       python-can's own options (can.cli.add_bus_arguments): -i INTERFACE -c CHANNEL
              -b BITRATE --fd --data-bitrate B --timing K=V ... --bus-kwargs K=V ...;
              --bus SPEC is their deprecated alias (hil.bus.parse_bus_spec)
    timeouts  --heartbeat-ms --rpdo-timeout-ms --tpdo-timeout-ms --state-timeout-ms --max-misses --wait-nodes
              --stop-timeout-ms --nmt-broadcast --readback-ms --jump-margin
    limits    --max-lateness-ms --start-tolerance-mm

The bus and the exit status are described in ``HIL_EPILOG`` (the commands'
``--help``). Nothing here is RT-safe; the cyclic loop is in hil.controller.
The parsers are built from drsc_rt.vocabulary and hil.bus's constants only (no
numpy, no numba: ``--help`` stays quick); each command imports what it runs, and
nothing here imports drsc_rt.cli back.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import math
import os
import signal
import sys
import time

from drsc_rt._argtypes import id_list, number, text
from drsc_rt.errors import DrscError
from drsc_rt.vocabulary import CONTROLLER_MODES

__all__ = ["register", "HIL_EPILOG"]

EXIT_OK = 0
EXIT_FAULT = 1  # a fault latched (controller or drive)
EXIT_ERROR = 2  # bad input, a bus or node error before the run (drsc_rt.cli.main turns DrscError into this)
EXIT_INTERNAL = 3  # an internal error (a bug), after the safe stop when it happened during the run
EXIT_SIGINT = 128 + signal.SIGINT  # 130, the shell's convention for "killed by signal N"
EXIT_SIGTERM = 128 + signal.SIGTERM  # 143

#: HilFault.kind -> exit status; every other kind is a latched fault (EXIT_FAULT).
_FAULT_EXIT = {"sigint": EXIT_SIGINT, "sigterm": EXIT_SIGTERM, "internal-error": EXIT_INTERNAL}

PROGRESS_MIN_RUN_S = 3.0  # realtime runs longer than this show progress on stderr
PROGRESS_INTERVAL_S = 1.0

_BUS_HELP = """\
CAN bus: python-can's options and configuration; each setting comes from the first that has it:
  1. the options -i/--interface, -c/--channel, -b/--bitrate, --fd, --data-bitrate, --timing, --bus-kwargs
  2. the environment: CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE, CAN_CONFIG (a JSON object)
  3. the files ~/can.conf, /etc/can.conf, ~/.can, ~/.canrc (section [default]; python-can's format)
  {default}
  The bitrate is only what is configured (a socketcan device's is set with `ip link`); without one
  the bus-load figure assumes 1 Mbit/s and the JSON says "bitrate_nominal": true.
  --bus SPEC (virtual, INTERFACE:CHANNEL[,key=value...], config) is a deprecated alias.
"""

HIL_EPILOG = (
    _BUS_HELP.format(default="With none of them, `hil run` uses an in-process bus (-i drsc_inproc, a private channel).")
    + """
exit status:
  0    the run completed
  1    a fault latched, controller or drive: the JSON's "hil_fault" says which node, when and why;
       or a drive did not confirm the safe stop (named in the JSON's "stop", "unconfirmed"), whatever ended the run
  2    bad input, or a bus or node error before the run (unknown scenario, bad option, --log suffix
       python-can cannot write, no bus configured, a drive that does not answer); one line on stderr;
       or an --out file that cannot be written (a full disk): the previous file is left as it was, and
       the JSON (stdout, summary.json if it can be written) is still written with "output_error"
  3    an internal error: one line on stderr; during the run, after the safe stop, JSON still written
       (DRSC_TRACEBACK=1 prints the traceback too)
  130  stopped by SIGINT (Ctrl-C), 143 by SIGTERM: every drive to HOLD, NMT pre-operational, then the
       JSON, --out and --log are written as for a completed run, with "fault" naming the signal
       (a signal before the run (loading, compiling, opening the bus): one line, no JSON; while the
       --out files are written: the JSON with "output_error" naming the signal)
"""
)

_DRIVE_EPILOG = (
    _BUS_HELP.format(default="`hil drive` needs one of them (the in-process buses exist inside one process only).")
    + """
The drives stay on the bus like powered devices through every NMT state and command (a master may
stop, reconfigure, reset and start them again) until the process is signalled, or --idle-timeout
seconds pass without a frame from another node. At the end a line on stderr gives the process's CPU
time per SYNC cycle (from one SYNC to the next: p50, p99, max), then each drive's line its SYNC
cycles, state, spool demand, NMT state and EMCYs.

exit status:
  0    ended by --idle-timeout, no drive in a fault state
  1    ended by --idle-timeout with a drive in a fault state (e.g. its RPDO timer expired: the
       master vanished)
  2    bad input (a bad --identity or --eds) or a bus error
  3    an internal error (one line on stderr; DRSC_TRACEBACK=1 prints the traceback)
  130  stopped by SIGINT (Ctrl-C), 143 by SIGTERM (the bus is closed first)
"""
)


#: CANopen node ids of drives: 1..126 (127 is the controller's, hil.codec.MASTER_NODE_ID)
NODE_ID_MIN, NODE_ID_MAX = 1, 126
#: Bit rates of `hil busload`: hil.bus.BITRATE_MIN, BITRATE_MAX (not imported here: busload needs no
#: python-can, hil.bus does); tests/test_hostile_args.py checks they are the same.
BUSLOAD_BITRATE_MIN, BUSLOAD_BITRATE_MAX = 5_000, 1_000_000


class _Terminated(BaseException):
    """SIGTERM outside a run's own handling (raised by ``_raise_terminated``, so buses are closed on the way out)."""

    signame = "SIGTERM"  # drsc_rt._interrupt.signal_name: drsc_rt.output.files.write_outputs notes it in the summary


# ----------------------------------------------------------------- arguments


def _bus_args(p, *, controller_side: bool) -> None:
    """python-can's bus options, and ``--bus`` as their deprecated alias."""
    import can.cli

    default = "else an in-process bus (drsc_inproc)" if controller_side else "which must name a bus"
    can.cli.add_bus_arguments(
        p, group_title=f"CAN bus (python-can's options; none given: its configuration, {default})"
    )
    _timing_note_to_stderr(p)
    from hil.bus import BITRATE_MAX, BITRATE_MIN, DATA_BITRATE_MAX

    for option, hi in (("--bitrate", BITRATE_MAX), ("--data-bitrate", DATA_BITRATE_MAX)):
        action = p._option_string_actions[option]  # python-can's int type, bounded (argparse has no public lookup)
        action.type = number(BITRATE_MIN, hi, integer=True)
        action.help = f"{action.help.rstrip('.')}, bit/s"
    p.add_argument(
        "--bus",
        metavar="SPEC",
        help="deprecated, use the CAN bus options below: virtual, INTERFACE:CHANNEL[,key=value...] "
        "(socketcan:vcan0 = -i socketcan -c vcan0) or config (= no bus option)",
    )


def _timing_note_to_stderr(p) -> None:
    """python-can's ``--timing`` action prints the parsed timing on stdout: move that to stderr (for ``--json``)."""
    action = p._option_string_actions["--timing"]  # argparse has no public lookup of an action by option
    base = type(action)

    class _TimingToStderr(base):
        def __call__(self, *args, **kwargs):
            with contextlib.redirect_stdout(sys.stderr):
                super().__call__(*args, **kwargs)

    action.__class__ = _TimingToStderr


class _NodeIds(argparse.Action):
    """Node ids the one way every hil command takes them: a comma list, or the option repeated (the lists
    joined); an id given twice is refused in one line."""

    def __call__(self, parser, namespace, values, option_string=None):
        ids = list(getattr(namespace, self.dest, None) or [])
        twice = [v for v in values if v in ids]
        if twice:
            raise argparse.ArgumentError(
                self, f"{twice[0]} is given twice (distinct node ids {NODE_ID_MIN}..{NODE_ID_MAX})"
            )
        setattr(namespace, self.dest, ids + list(values))


class _PerNode(argparse.Action):
    """A per-node option: ``NODE=VALUE`` (repeat the option for more nodes) or one ``VALUE`` for every node;
    a node given twice, or VALUE for all next to a NODE=VALUE, is refused in one line."""

    def __call__(self, parser, namespace, values, option_string=None):
        given = dict(getattr(namespace, self.dest, None) or {})
        node, sep, value = values.partition("=")
        if sep:
            if not node.strip().isdigit() or not NODE_ID_MIN <= int(node) <= NODE_ID_MAX:
                raise argparse.ArgumentError(self, f"{values!r}: NODE=VALUE with NODE {NODE_ID_MIN}..{NODE_ID_MAX}")
            key = int(node)
        else:
            key, value = None, values
        if not value.strip():
            raise argparse.ArgumentError(self, f"{values!r}: NODE=VALUE or VALUE (for every node), VALUE not empty")
        if key in given or (given and (key is None or None in given)):
            raise argparse.ArgumentError(
                self, f"{values!r}: each node once (NODE=VALUE, repeated), or one VALUE for every node"
            )
        given[key] = value.strip()
        setattr(namespace, self.dest, given)


def _per_node(given: dict | None, ids: list[int], option: str) -> dict:
    """A _PerNode option's values for the run's node ids (a NODE not among them is refused in one line)."""
    from hil.errors import HilError

    if not given:
        return {}
    if None in given:
        return dict.fromkeys(ids, given[None])
    unknown = sorted(set(given) - set(ids))
    if unknown:
        raise HilError(f"{option} {unknown[0]}=...: node {unknown[0]} is not one of the run's node ids {ids}")
    return dict(given)


def _common(p, *, controller_side: bool) -> None:
    p.add_argument(
        "scenario", metavar="SCENARIO", type=text("scenario"), help="built-in scenario name or path of a TOML file"
    )
    _bus_args(p, controller_side=controller_side)
    p.add_argument(
        "--node-ids",
        metavar="N[,N...]",
        type=id_list(NODE_ID_MIN, NODE_ID_MAX),
        action=_NodeIds,
        help="CANopen node id of axis 1, 2, ... (a comma list, or repeat the option; default: 1,2,...)",
    )
    p.add_argument(
        "--duration",
        type=number(0.0, 1e5, lo_open=True, key="scenario.duration_s"),
        metavar="S",
        help="run time, s; the logs must fit in memory (default: the scenario's)",
    )
    p.add_argument(
        "--heartbeat-ms",
        type=number(1, 65535, integer=True),
        default=100,
        metavar="MS",
        help="drive heartbeat period 0x1017, ms (default: %(default)s)",
    )


def _controller_args(p) -> None:
    p.add_argument(
        "--commands",
        metavar="FILE",
        help="a command script for the run, instead of the scenario's [[commands]]: TOML ([[commands]]) or JSON "
        "lines, one command a line, keys as in `drsc scenario show path1_commands` (docs/motion.md)",
    )
    p.add_argument(
        "--mode",
        choices=["lockstep", "realtime"],
        default="lockstep",
        help="lockstep: one plant period per SYNC, as fast as possible, deterministic; "
        "realtime: SYNC on the wall clock at dt_s (default: %(default)s)",
    )
    p.add_argument("--controller", choices=list(CONTROLLER_MODES), help="controller mode (default: scenario's)")
    p.add_argument(
        "--backend",
        metavar="numba|c:DIR|st:DIR",
        default="numba",
        type=text("--backend"),
        help="what steps the controller: the numba kernel, c:DIR the C library of `drsc export c SCENARIO "
        "--out DIR` (its drsc_step.c compiled and called through ctypes on the scenario's arrays), or st:DIR "
        "the DRSC_STEP of `drsc export st SCENARIO --out DIR` compiled by MATIEC's iec2c (default: %(default)s)",
    )
    p.add_argument(
        "--k",
        type=number(0.0, 1e6, key="controller.k"),
        metavar="K",
        help="DRSC gain k, 1/(mm^2 s) (default: the scenario's)",
    )
    p.add_argument(
        "--log",
        metavar="FILE",
        type=text("--log file"),
        help="capture every frame; python-can picks the format by suffix (.asc, .blf, .csv, .db, .log, .trc, "
        ".txt, NAME.EXT.gz; .mf4 with asammdf)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        type=text("--out folder"),
        help="write timeseries.csv, summary.json and the plots of `drsc simulate --out` to DIR "
        "(realtime: also lateness.png, cycle_time.png)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object (and no progress)")
    p.add_argument(
        "--rt-priority",
        type=number(1, 99, integer=True, key="SCHED_FIFO's priority"),
        metavar="N",
        help="SCHED_FIFO priority N plus mlockall (realtime mode)",
    )
    p.add_argument(
        "--rpdo-timeout-ms",
        type=number(0, 65535, integer=True),
        default=100,
        metavar="MS",
        help="drive's RPDO event timer 0x1400:05, written at configure: no command for this long -> the drive "
        "holds and faults, ms; 0 = off (default: %(default)s)",
    )
    p.add_argument(
        "--state-timeout-ms",
        type=number(1.0, 3_600_000.0),
        default=1000.0,
        metavar="MS",
        help="configure: how long a drive may take for a device state transition (0x6040 written, 0x6041 read "
        "until it shows the state), ms (default: %(default)g)",
    )
    p.add_argument(
        "--start-hold-ms",
        type=number(0.0, 3_600_000.0),
        default=0.0,
        metavar="MS",
        help="at the run's start a drive may still report HOLD for 10 cycles or this long, whichever is longer "
        "(a valve slow to switch HOLD -> ACTIVE), ms (default: %(default)g: the 10 cycles)",
    )
    p.add_argument(
        "--tpdo-timeout-ms",
        type=number(1e-3, 60000.0),
        metavar="MS",
        help="TPDO deadline after SYNC, ms (default: lockstep 1000, realtime dt/2)",
    )
    p.add_argument(
        "--stop-timeout-ms",
        type=number(20.0, 60000.0),
        default=300.0,
        metavar="MS",
        help="the safe stop's confirmation: 3 attempts of HOLD + SYNC, each waiting for the TPDOs and then asking "
        "an unconfirmed drive's status word by SDO, a sixth of this each; a drive not confirmed is a fault, ms "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--readback-ms",
        type=number(0.0, 60000.0),
        default=20.0,
        metavar="MS",
        help="during the run, one configured object of a drive is read back by SDO this often, in the background "
        "of the cycle (a value the master did not write is a fault), ms; 0 = off (default: %(default)g)",
    )
    p.add_argument(
        "--jump-margin",
        type=number(0.0, 1000.0),
        default=2.0,
        metavar="X",
        help="a measured position moving faster than X times the axis's no-load velocity is a position jump "
        "fault; 0 = off (realtime on a loaded host: a drive that integrates a stalled period moves that far "
        "at once) (default: %(default)g)",
    )
    p.add_argument(
        "--nmt-broadcast",
        action="store_true",
        help="send NMT start and pre-operational to all nodes at once (node 0) instead of to each drive",
    )
    p.add_argument(
        "--max-lateness-ms",
        type=number(0.0, 60000.0),
        default=100.0,
        metavar="MS",
        help="realtime: a SYNC this late after its deadline is an overrun fault, ms; 0 = off (default: %(default)s)",
    )
    p.add_argument(
        "--start-tolerance-mm",
        type=number(0.0, 1e4),
        default=1.0,
        metavar="MM",
        help="refuse to start when an axis (0x6601) is further than this from the path's start, mm; 0 = off "
        "(default: %(default)s); with --start-from-measured: the axes' largest spread",
    )
    p.add_argument(
        "--start-from-measured",
        action="store_true",
        help="start the path at the mean of the positions the drives report at configure (0x6601), the "
        "controller taking each axis's own (bumpless); --check then compares with a run from the scenario's start",
    )
    p.add_argument(
        "--max-misses",
        type=number(0, 1_000_000, integer=True),
        default=3,
        metavar="N",
        help="consecutive missing TPDOs ridden through (position held) before a fault (default: %(default)s)",
    )
    p.add_argument(
        "--wait-nodes",
        type=number(0.0, 3600.0, lo_open=True),
        default=10.0,
        metavar="S",
        help="how long to wait for the drives' heartbeats, s (default: %(default)s)",
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="also run the reference simulation (frames' rounding, the scenario's commands, no bus); "
        "report max_deviation_mm",
    )


def register(sub, commands: bool = True) -> None:
    """Add ``drsc hil run|drive|controller|busload|files`` to the ``drsc`` subparsers ``sub``; with
    ``commands=False`` only ``drsc hil`` itself (its line in ``drsc --help``), without python-can's import."""
    fmt = argparse.RawDescriptionHelpFormatter
    hil = sub.add_parser(
        "hil",
        help="soft hardware-in-the-loop over CAN (CANopen drives + controller)",
        epilog=HIL_EPILOG,
        formatter_class=fmt,
    )
    if not commands:
        return
    hsub = hil.add_subparsers(dest="hil_command", required=True, metavar="HIL_COMMAND")

    run = hsub.add_parser(
        "run", help="controller and drives together (one process, one thread)", epilog=HIL_EPILOG, formatter_class=fmt
    )
    _common(run, controller_side=True)
    _controller_args(run)
    run.add_argument(
        "--inject",
        action="append",
        default=[],
        metavar="AXIS:SPEC",
        help="drive fault on AXIS (1-based): stop=N,emcy=N,bad_tpdo=N,offset=N:MM,mute=N:CYCLES (N = cycle; "
        "N and CYCLES integers in [0, 1e9], MM finite, |MM| <= 10000)",
    )
    run.add_argument(
        "--frame-loss",
        type=number(0.0, 1.0),
        default=0.0,
        metavar="RATE",
        help="drop this share of every drive's TPDOs (seeded, deterministic; default: %(default)s)",
    )
    run.set_defaults(func=_run)

    drive = hsub.add_parser(
        "drive",
        help="emulated drive node(s) on a shared bus, until signalled (or --idle-timeout)",
        epilog=_DRIVE_EPILOG,
        formatter_class=fmt,
    )
    _common(drive, controller_side=False)
    drive.add_argument(
        "--node",
        type=id_list(NODE_ID_MIN, NODE_ID_MAX),
        action=_NodeIds,
        metavar="N[,N...]",
        help="node id(s) to emulate (a comma list, or repeat the option, as --node-ids; default: every axis's node)",
    )
    drive.add_argument(
        "--idle-timeout",
        type=number(0.0, 3600.0, lo_open=True),
        metavar="S",
        help="end after S seconds without a frame from another node (default: never, until signalled)",
    )
    drive.add_argument(
        "--mode",
        choices=["lockstep", "realtime"],
        default="lockstep",
        help="lockstep: the plant advances the cycle period 0x1006 per SYNC (the scenario's dt_s while 0x1006 "
        "= 0); realtime: the time elapsed between SYNCs (default: %(default)s)",
    )
    drive.add_argument(
        "--identity",
        metavar="VENDOR:PRODUCT:REVISION",
        type=text("--identity"),
        help="0x1018 vendor-ID, product code and revision number the drives answer (integers, 0x.. allowed; "
        "default: 0:0x408:0x30000)",
    )
    drive.add_argument(
        "--eds",
        metavar="FILE",
        type=text("--eds file"),
        help="an EDS/DCF of the device to emulate: its identity 0x1018 and the defaults of the objects this "
        "emulator has (refused in one line where it needs what the emulator cannot do)",
    )
    drive.set_defaults(func=_drive)

    ctl = hsub.add_parser(
        "controller",
        help="the controller node on a shared bus (drives run elsewhere)",
        epilog=HIL_EPILOG.replace(
            "With none of them, `hil run` uses an in-process bus (-i drsc_inproc, a private channel).",
            "`hil controller` needs one of them (the drives run in other processes).",
        ),
        formatter_class=fmt,
    )
    _common(ctl, controller_side=False)
    _controller_args(ctl)
    ctl.add_argument(
        "--position-unit",
        action=_PerNode,
        metavar="[NODE=]UNIT",
        help="unit of the drive's axis position 0x6601:01 where it has no 0x6601:02/03 to say it: nm, 0.01um, "
        "0.1um, um, 0.01mm, 0.1mm, mm (NODE=UNIT, repeat for more nodes, or one UNIT for all; default: 0.1um)",
    )
    ctl.add_argument(
        "--drive-eds",
        action=_PerNode,
        metavar="[NODE=]FILE",
        help="the drive's EDS/DCF: its object list replaces probing which optional objects it has (NODE=FILE, "
        "repeat for more nodes, or one FILE for all)",
    )
    ctl.set_defaults(func=_controller)

    bl = hsub.add_parser("busload", help="bus load per control period of SYNC + TPDO1 + RPDO1 per drive")
    bl.add_argument(
        "--drives",
        type=number(1, NODE_ID_MAX, integer=True),
        default=2,
        metavar="N",
        help="drives on the bus (default: %(default)s)",
    )
    bl.add_argument(
        "--period",
        type=number(1e-6, 1.0),
        default=1e-3,
        metavar="S",
        help="control period, s (default: %(default)s)",
    )
    bl.add_argument(
        "-b",
        "--bitrate",
        type=number(BUSLOAD_BITRATE_MIN, BUSLOAD_BITRATE_MAX),
        default=1e6,
        metavar="BIT_S",
        help="bit/s (default: %(default)g)",
    )
    bl.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    bl.set_defaults(func=_busload)

    files = hsub.add_parser("files", help="write the drive's EDS and the bus's DBC (hil/files.py) into a folder")
    files.add_argument(
        "--node-ids",
        type=id_list(NODE_ID_MIN, NODE_ID_MAX),
        action=_NodeIds,
        metavar="N[,N...]",
        help="drive node ids in the DBC (a comma list, or repeat the option; default 1,2)",
    )
    files.add_argument(
        "--out",
        required=True,
        type=text("--out folder"),
        metavar="DIR",
        help="folder to write drsc_drive.eds and .dbc into",
    )
    files.set_defaults(func=_files)

    for p in hsub.choices.values():  # no traceback from any `drsc hil` command (see _guarded)
        p.set_defaults(func=_guarded(p.get_default("func")))


def _files(args) -> int:
    from hil.files import check_node_ids, write_files

    for path in write_files(check_node_ids(args.node_ids or [1, 2]), args.out):
        print(path)
    return EXIT_OK


# ----------------------------------------------------------------- errors and exit status


def _guarded(func):
    """``func`` with every exception but DrscError (main() reports those, exit 2) turned into one line on stderr.

    KeyboardInterrupt outside the run (the run itself stops safely and
    returns a result) exits 130, SIGTERM likewise 143, anything else is an
    internal error, exit 3.
    """

    @functools.wraps(func)
    def call(args) -> int:
        # SIGTERM outside the run (run_controller has its own handlers during it) unwinds like Ctrl-C
        # does, so a bus is closed and the exit is one line; signal.signal works in the main thread only.
        previous = signal.signal(signal.SIGTERM, _raise_terminated) if _main_thread() else None
        try:
            return func(args)
        except DrscError:
            raise
        except KeyboardInterrupt:
            print("drsc: interrupted (SIGINT)", file=sys.stderr)
            return EXIT_SIGINT
        except _Terminated:
            print("drsc: terminated (SIGTERM)", file=sys.stderr)
            return EXIT_SIGTERM
        except Exception as exc:  # noqa: BLE001 - the one place that turns a bug into exit 3, not a traceback
            if os.environ.get("DRSC_TRACEBACK"):
                import traceback

                traceback.print_exc()
            message = " ".join(str(exc).split()) or "(no message)"
            print(
                f"drsc: internal error: {type(exc).__name__}: {message} (DRSC_TRACEBACK=1 shows where)",
                file=sys.stderr,
            )
            return EXIT_INTERNAL
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)

    return call


def _raise_terminated(signum, frame):
    raise _Terminated


def _exit_status(result, summary: dict) -> int:
    """The exit status of a finished run (its outputs already written), with its one line on stderr.

    A drive that did not confirm the safe stop is a fault (1) whatever else ended the run, but an internal
    error (3).
    """
    kind = result.fault.kind if result.fault is not None else None
    unconfirmed = result.stop.unconfirmed
    if kind == "internal-error":
        print(f"drsc: internal error during the run: {result.fault.message()}", file=sys.stderr)
        return EXIT_INTERNAL
    if unconfirmed and kind not in (None, "stop-unconfirmed"):  # the first fault is named; this matters more
        nodes = ", ".join(map(str, unconfirmed))
        print(
            f"drsc: fault latched: {summary['fault']}; the safe stop not confirmed by node(s) {nodes}", file=sys.stderr
        )
        return EXIT_FAULT
    if kind in ("sigint", "sigterm"):
        print(f"drsc: stopped by {kind.upper()}: {result.fault.message()}", file=sys.stderr)
        return _FAULT_EXIT[kind]
    if kind is not None or summary["fault"]:
        print(f"drsc: fault latched: {summary['fault']}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


# ----------------------------------------------------------------- the bus


def _bus_config(args, *, allow_virtual_default: bool) -> dict:
    """hil.bus.bus_config_from_args, with the deprecation note for ``--bus`` on stderr."""
    from hil.bus import bus_config_from_args

    config = bus_config_from_args(args, allow_virtual_default=allow_virtual_default)
    if args.bus is not None:  # after the checks, so an error stays the one line on stderr
        print(f"drsc: warning: --bus is deprecated; use {_bus_replacement(args.bus)}", file=sys.stderr)
    return config


def _bus_replacement(spec: str) -> str:
    """python-can's options that say what ``--bus spec`` says (for the deprecation note)."""
    from hil.bus import parse_bus_spec

    head, _, rest = spec.strip().partition(",")
    interface, _, channel = head.partition(":")
    if interface in ("", "config"):
        return "no bus option (python-can's configuration: CAN_INTERFACE, CAN_CHANNEL, ~/.canrc)"
    parts = [f"-i {interface}"] + ([f"-c {channel}"] if channel else [])
    try:
        extra = {k: v for k, v in parse_bus_spec(spec).items() if k not in ("interface", "channel")}
    except DrscError:
        extra = {}  # bus_config_from_args reports the malformed spec
    if "bitrate" in extra:
        parts.append(f"-b {extra.pop('bitrate')}")
    if extra:
        parts.append("--bus-kwargs " + " ".join(f"{k}={v}" for k, v in extra.items()))
    hint = " (or no bus option: `hil run` then uses its in-process bus)" if spec.strip() == "virtual" else ""
    return " ".join(parts) + hint


def _describe_bus(summary: dict) -> tuple[str, str]:
    """(interface:channel, the bitrate the bus load is given at) for the text summary."""
    where = f"{summary.get('interface')}:{summary.get('channel')}"
    bitrate = summary.get("bitrate_bit_s")
    if summary.get("bitrate_nominal") or not bitrate:
        return where, "1 Mbit/s nominal (no bitrate configured)"
    return where, f"{bitrate:g} bit/s"


# ----------------------------------------------------------------- progress


class _Progress:
    """The ``progress`` callable of a realtime run: one status line on stderr about once a second.

    On a terminal the line is rewritten in place (``\\r``); otherwise (a
    pipe, a log file) each update is a line of its own. Called from the
    controller's loop between cycles, so it only formats and writes.
    """

    def __init__(self, stream=None, interval_s: float = PROGRESS_INTERVAL_S):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s
        self._next = 0.0
        self._width = 0

    def __call__(self, p: dict) -> None:
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + 0.5 * self.interval_s  # tolerate a caller running a little early
        worst = p.get("worst_lateness_us")
        line = (
            f"hil {p['elapsed_s']:7.1f} s  {p['cycles']}/{p['n_cycles']} cycles  "
            f"{p['deadline_misses']} deadline misses  worst lateness "
            + (f"{worst:.0f} us" if worst is not None else "-")
        )
        if self.tty:
            self.stream.write("\r" + line.ljust(self._width))
            self._width = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()


def _progress(args, resolved: dict):
    if args.json or args.mode != "realtime" or resolved["scenario"]["duration_s"] <= PROGRESS_MIN_RUN_S:
        return None
    return _Progress()


# ----------------------------------------------------------------- commands


def _resolved(args) -> dict:
    from drsc_rt import runs, scenario
    from hil.run import prepare

    resolved = runs.resolve_case(
        scenario.load(args.scenario),
        controller=getattr(args, "controller", None),
        k=getattr(args, "k", None),
        duration_s=args.duration,
    )
    if getattr(args, "commands", None) is not None:  # a command script kept apart from the scenario
        from drsc_rt.motion import load_commands

        resolved["commands"] = load_commands(args.commands)
    repeat = resolved.get("learning", {}).get("repeat", 1)
    if repeat > 1:  # learning over cycles is drsc simulate's; a bus run is one cycle
        print(f"drsc hil: [learning] repeat = {repeat} is ignored: a HIL run is one cycle", file=sys.stderr)
    return prepare(resolved)


def _node_ids(args, n_axes: int):
    """``--node-ids`` (parsed and range-checked by its type), None without it; one id per axis."""
    if not args.node_ids:
        return None
    if len(args.node_ids) != n_axes:
        from drsc_rt.errors import ConfigError

        raise ConfigError(f"--node-ids gives {len(args.node_ids)} ids; the scenario has {n_axes} axes, one id each")
    return args.node_ids


#: Most cycles an --inject fault may name (about 11 days at 1 kHz); offsets up to the longest stroke.
_INJECT_CYCLE_MAX = 10**9
_INJECT_OFFSET_MAX_MM = 1e4


def _checked_faults(item: str, f):
    """hil.run.drive_fault_spec's DriveFaults with its numbers in range (cycles >= 0, a finite offset)."""
    from hil.errors import HilError

    for name in ("stop_at", "emcy_at", "bad_tpdo_at", "offset_at", "mute_at", "mute_cycles"):
        v = getattr(f, name)
        if v is not None and not 0 <= v <= _INJECT_CYCLE_MAX:
            raise HilError(f"--inject {item[:60]!r}: {name} = {v} must be a cycle count in [0, {_INJECT_CYCLE_MAX}]")
    if not (math.isfinite(f.offset_mm) and abs(f.offset_mm) <= _INJECT_OFFSET_MAX_MM):
        raise HilError(f"--inject {item[:60]!r}: the offset must be finite, at most {_INJECT_OFFSET_MAX_MM:g} mm")
    return f


def hil_bytes_per_cycle(n_axes: int, *, mode: str, check: bool, outputs: bool) -> int:
    """Bytes a controller-side HIL run holds per cycle, for the memory check before it starts.

    hil.controller.HilLog: x_mm, command_v, x_ref_mm, delta_x_mm (float64),
    held (bool) and status_word (int64) per axis; tau_s, l_s, sync_error_mm,
    fault, cycle_time_s and (realtime) lateness_s per cycle. hil.run's
    SimResult view adds t_s, the undelayed reference and two NaN pressure
    columns; ``--check`` the reference simulation's logs
    (drsc_rt.simulation.log_bytes_per_sample, its own copies included);
    ``--out`` the copies writing timeseries.csv makes.
    """
    from drsc_rt.simulation import log_bytes_per_sample

    per_cycle = (4 * 8 + 1 + 8) * n_axes + 5 * 8 + (8 if mode == "realtime" else 0)
    per_cycle += 2 * 8 * n_axes + 2 * 8
    if check:
        per_cycle += log_bytes_per_sample(n_axes)
    if outputs:
        per_cycle += log_bytes_per_sample(n_axes, outputs=True) - log_bytes_per_sample(n_axes)
    return per_cycle


def _before_run(args, resolved: dict):
    """Checked before a bus is opened: the logs fit in memory, ``--log``'s suffix, ``--out``'s folder (returned),
    ``--backend``."""
    from drsc_rt.export.backend import parse
    from drsc_rt.output.files import prepare_output_dir
    from drsc_rt.simulation import check_log_memory

    if getattr(args, "backend", None) is not None:
        parse(args.backend)

    sc = resolved["scenario"]
    n_axes = len(resolved["plant"])
    check_log_memory(
        int(round(sc["duration_s"] / sc["dt_s"])),
        n_axes,
        hil_bytes_per_cycle(n_axes, mode=args.mode, check=args.check, outputs=bool(args.out)),
        sc["dt_s"],
        what=f"the HIL run of {sc['name']!r}",
    )
    if args.log:
        from hil.bus import check_capture_path

        check_capture_path(args.log)
    return prepare_output_dir(args.out) if args.out else None


def _run_options(args) -> dict:
    """run_hil's / run_controller's keywords from the command line: the mode, the files, one SupervisionSettings."""
    from hil.supervisor import SupervisionSettings

    settings = SupervisionSettings(
        tpdo_timeout_s=args.tpdo_timeout_ms * 1e-3 if args.tpdo_timeout_ms is not None else None,
        max_misses=args.max_misses,
        heartbeat_ms=args.heartbeat_ms,
        rpdo_timeout_ms=args.rpdo_timeout_ms,
        max_lateness_s=args.max_lateness_ms * 1e-3 if args.max_lateness_ms > 0 else None,
        start_tolerance_mm=args.start_tolerance_mm if args.start_tolerance_mm > 0 else None,
        start_from_measured=args.start_from_measured,
        state_timeout_s=args.state_timeout_ms * 1e-3,
        stop_timeout_s=args.stop_timeout_ms * 1e-3,
        readback_period_s=args.readback_ms * 1e-3,
        jump_margin=args.jump_margin,
        nmt_broadcast=args.nmt_broadcast,
        start_hold_s=args.start_hold_ms * 1e-3,
    )
    return {
        "mode": args.mode,
        "capture_path": args.log,
        "rt_priority": args.rt_priority,
        "settings": settings,
        "backend": args.backend,
    }


def _finish(args, resolved: dict, result, out_dir) -> int:
    from drsc_rt.output.files import to_json
    from drsc_rt.output.text import format_summary
    from hil.run import hil_summary, simulate_reference

    summary = hil_summary(result)
    if args.check:
        import numpy as np

        ref = simulate_reference(resolved)
        n = min(len(ref.x_mm), len(result.sim.x_mm))
        summary["max_deviation_mm"] = float(np.abs(ref.x_mm[:n] - result.sim.x_mm[:n]).max()) if n else None
        summary["reference_samples"] = len(ref.x_mm)
    failed = None  # an OutputError or SIGINT/SIGTERM while writing --out: summary["output_error"] says which
    if out_dir is not None:
        from drsc_rt._interrupt import signal_name
        from hil.output import write_hil_run

        try:
            write_hil_run(result, summary, out_dir)
        except BaseException as exc:  # noqa: BLE001 - only an output error or a signal is kept for after the summary
            if "output_error" not in summary:
                raise
            failed, out_dir = exc, None
    if args.json:
        print(to_json(summary))  # the same text as summary.json
    else:
        if len(result.log.tau_s) >= 2:
            print(format_summary(summary))
        where, rate = _describe_bus(summary)
        print(
            f"  hil                {summary['mode']} on {where}, {summary['cycles']} cycles, "
            f"{summary['frames_tx']} frames sent, {summary['frames_rx']} received, "
            f"{summary['frames_lost']} lost, {summary['deadline_misses']} deadline misses, "
            f"bus load {summary['bus_load_percent']:.1f} % at {rate}"
        )
        lat = summary["lateness_us"]
        if lat:
            print(
                f"  lateness           p50 {lat['p50']:.1f} us, p99 {lat['p99']:.1f} us, "
                f"p99.9 {lat['p99.9']:.1f} us, max {lat['max']:.1f} us"
            )
        if "max_deviation_mm" in summary:
            print(f"  vs simulation      max |x_hil - x_sim| = {summary['max_deviation_mm']:.3g} mm")
        if out_dir is not None:
            print(f"  outputs            {out_dir}/")
    if failed is not None:
        if isinstance(failed, DrscError):
            raise failed  # drsc_rt.cli.main: the one line, exit 2
        name = signal_name(failed)
        print(f"drsc: stopped by {name} while writing the outputs", file=sys.stderr)
        return EXIT_SIGTERM if name == "SIGTERM" else EXIT_SIGINT
    return _exit_status(result, summary)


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
        faults[int(axis) - 1] = _checked_faults(item, drive_fault_spec(spec))
    ids = _node_ids(args, n) or list(range(1, n + 1))
    tx = (
        {a: TxFaults(loss_rate=args.frame_loss, seed=a + 1, cob_ids=frozenset({COB_TPDO1 + ids[a]})) for a in range(n)}
        if args.frame_loss
        else None
    )
    out_dir = _before_run(args, resolved)
    config = _bus_config(args, allow_virtual_default=True)
    progress = _progress(args, resolved)
    try:
        result = run_hil(
            resolved,
            config,
            node_ids=ids,
            drive_faults=faults,
            drive_tx_faults=tx,
            progress=progress,
            **_run_options(args),
        )
    finally:
        if progress is not None:
            progress.close()
    return _finish(args, resolved, result, out_dir)


def _drive_options(args, ids: list[int]) -> dict:
    """run_controller's position_units and drive_eds from --position-unit and --drive-eds (checked first, in
    one line each: a unit not in the list, an EDS/DCF not readable or without a mandatory object)."""
    from hil.drive_objects import eds_objects, position_unit

    units = _per_node(args.position_unit, ids, "--position-unit")
    for unit in units.values():
        position_unit(unit)
    eds = {nid: eds_objects(path, nid) for nid, path in _per_node(args.drive_eds, ids, "--drive-eds").items()}
    return {"position_units": [units.get(nid) for nid in ids], "drive_eds": eds}


def _controller(args) -> int:
    from hil.bus import close_bus, open_bus
    from hil.run import check_node_ids, run_controller

    resolved = _resolved(args)
    ids = _node_ids(args, len(resolved["plant"]))
    drive_options = _drive_options(args, check_node_ids(resolved, ids))
    out_dir = _before_run(args, resolved)
    config = _bus_config(args, allow_virtual_default=False)
    progress = _progress(args, resolved)
    bus = open_bus(config)
    try:
        result = run_controller(
            bus,
            resolved,
            node_ids=ids,
            **drive_options,
            wait_nodes_s=args.wait_nodes,
            bus_config=config,
            progress=progress,
            **_run_options(args),
        )
    finally:
        close_bus(bus)
        if progress is not None:
            progress.close()
    return _finish(args, resolved, result, out_dir)


def _drive(args) -> int:
    from hil.bus import IN_PROCESS_INTERFACES, close_bus, open_bus
    from hil.errors import HilError
    from hil.identity import eds_defaults, not_emulated, parse_identity
    from hil.rt import CpuPerCycle
    from hil.run import check_node_ids, make_drives, serve

    resolved = _resolved(args)
    config = _bus_config(args, allow_virtual_default=False)
    if config["interface"] in IN_PROCESS_INTERFACES:
        raise HilError(
            f"the {config['interface']} bus exists inside one process only: use `drsc hil run`, or a shared bus "
            "(-i socketcan -c vcan0, -i udp_multicast -c 239.74.163.2, a real adapter) for separate processes"
        )
    ids = check_node_ids(resolved, _node_ids(args, len(resolved["plant"])))
    wanted = args.node or ids
    unknown = [v for v in wanted if v not in ids]
    if unknown:
        given = "--node-ids" if args.node_ids else f"the default 1..{len(ids)}"
        raise HilError(f"--node {unknown[0]} is not one of the scenario's {len(ids)} node ids ({given})")
    identity, defaults = None, None
    if args.eds:
        identity, defaults = eds_defaults(args.eds)
        missing = not_emulated(args.eds)
        if missing:
            shown = ", ".join(f"0x{i:04X}" for i in missing[:8]) + (", ..." if len(missing) > 8 else "")
            print(
                f"drsc: hil drive: --eds {args.eds}: {len(missing)} object(s) not emulated, an SDO to them aborts "
                f"0x06020000: {shown}",
                file=sys.stderr,
            )
    if args.identity:
        identity = parse_identity(args.identity, base=identity)

    bus = open_bus(config)
    drives = []
    meter = CpuPerCycle()
    try:
        try:
            drives = make_drives(
                bus,
                resolved,
                ids,
                [ids.index(v) for v in wanted],
                args.heartbeat_ms,
                timing="elapsed" if args.mode == "realtime" else "period",
                identity=identity,
                defaults=defaults,
            )
        except ValueError as exc:  # a default of the user's EDS this drive refuses (DriveNode names the object)
            raise HilError(f"--eds {args.eds}: {exc}") from None
        ended = serve(bus, drives, idle_timeout_s=args.idle_timeout, meter=meter)
    finally:
        close_bus(bus)
        if meter.stats_us() is not None:  # the process's CPU time per cycle (hil.bench_realtime --processes),
            print(meter.line(), file=sys.stderr)  # once SYNCs came: never on a configuration error's one line
        for d in drives:  # also on a signal: what each drive was doing when it ended
            print(d.describe(), file=sys.stderr)
    if ended == "idle":
        print(f"drsc: hil drive: idle for {args.idle_timeout:g} s (no frame from another node): ended", file=sys.stderr)
    return EXIT_FAULT if any(d.faulted for d in drives) else EXIT_OK


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()  # signal.signal works there only


def _busload(args) -> int:
    from hil.codec import RPDO1_DLC, SYNC_DLC, TPDO1_DLC, bus_load, cycle_frames, frame_bits

    load = bus_load(cycle_frames(args.drives), args.period, args.bitrate)
    if args.json:
        from drsc_rt.output.files import to_json

        print(to_json({"drives": args.drives, "period_s": args.period, "bitrate_bit_s": args.bitrate, **load}))
        return EXIT_OK
    print(
        f"per period: SYNC ({frame_bits(SYNC_DLC)} bits) + {args.drives} x (TPDO1 {frame_bits(TPDO1_DLC)} + RPDO1 "
        f"{frame_bits(RPDO1_DLC)} bits) = {load['bits']} bits, {load['bits_worst']} with worst-case stuffing"
    )
    print(
        f"bus load at {args.bitrate:g} bit/s, {args.period * 1e3:g} ms period: {load['percent']:.1f} % "
        f"({load['percent_worst']:.1f} % worst case), heartbeats not included"
    )
    return EXIT_OK
