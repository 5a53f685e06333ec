"""Opening python-can buses from a ``--bus`` spec, fault injection on send, and the capture log.

Bus specs (``--bus``):

    virtual              python-can's in-process virtual bus (a private channel per run)
    virtual:NAME         the virtual bus channel NAME (in-process only)
    drsc_inproc[:NAME]   the same contract without a deep copy per frame and receiver (hil/inproc.py);
                         the bus of a run given no bus at all
    INTERFACE:CHANNEL    any python-can interface, e.g. socketcan:vcan0, pcan:PCAN_USBBUS1,
                         kvaser:0, udp_multicast:239.74.163.2 (works across processes
                         without kernel CAN support)
    INTERFACE:CHANNEL,key=value,...   extra keyword arguments for can.Bus (bitrate=500000, fd=False)
    config               everything from python-can's own configuration (~/.canrc,
                         CAN_INTERFACE / CAN_CHANNEL / CAN_BITRATE)

With ``INTERFACE:CHANNEL`` python-can still merges its own configuration for
everything not given (``can.Bus`` calls ``can.util.load_config``). Not RT-safe.

The command line now takes python-can's own bus options
(``can.cli.add_bus_arguments``: ``-i``, ``-c``, ``-b``, ``--bus-kwargs``, ...);
``bus_config_from_args`` resolves them (``--bus`` is its deprecated alias),
``bus_info`` says what the JSON reports, ``check_capture_path`` refuses a
``--log`` suffix python-can cannot write here.
"""

from __future__ import annotations

import copy
import itertools
import os
import random
import socket
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import can

from hil import codec as C
from hil.codec import COB_SYNC
from hil.errors import BusError

__all__ = [
    "IN_PROCESS_INTERFACES",
    "DEFAULT_INTERFACE",
    "parse_bus_spec",
    "open_bus",
    "close_bus",
    "open_buses",
    "FaultyTx",
    "TxFaults",
    "ControllerFaults",
    "ControllerFaultTx",
    "Capture",
    "bus_config_from_args",
    "bus_info",
    "check_capture_path",
    "capture_suffixes",
]

_OPEN: weakref.WeakSet = weakref.WeakSet()
_VIRTUAL_SEQ = itertools.count(1)

#: python-can interfaces that exist inside one process only: a channel of theirs cannot join processes
IN_PROCESS_INTERFACES = ("virtual", "drsc_inproc")
#: the interface of a run given no bus at all: hil/inproc.py (python-can's virtual deep-copies each frame
#: once per receiver, about 15 us a copy: a tenth of the 1 kHz period for the frames of two drives)
DEFAULT_INTERFACE = "drsc_inproc"


def parse_bus_spec(spec: str) -> dict:
    """``--bus`` text -> keyword arguments of ``can.Bus``. Raises BusError on a malformed spec."""
    spec = (spec or "").strip()
    if not spec:
        raise BusError("empty --bus spec: use virtual, INTERFACE:CHANNEL (e.g. socketcan:vcan0) or config")
    if spec == "config":
        return {}
    head, _, rest = spec.partition(",")
    interface, _, channel = head.partition(":")
    kwargs: dict = {"interface": interface}
    if interface in IN_PROCESS_INTERFACES and not channel:
        channel = f"drsc-hil-{os.getpid()}-{next(_VIRTUAL_SEQ)}"
    if channel:
        kwargs["channel"] = channel
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise BusError(f"--bus {spec!r}: option {item!r} is not key=value")
        kwargs[key] = _literal(value)
    return kwargs


def _literal(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(text, 0) if conv is int else conv(text)
        except ValueError:
            pass
    return text


def socketcan_problem(channel: str) -> str | None:
    """Why socketcan ``channel`` cannot work here, or None if it looks usable."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN (not Linux, or built without CAN support)"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return (
            f"the kernel refuses AF_CAN sockets ({exc.strerror}): no CAN support (CONFIG_CAN/can-raw module); "
            "run the vcan tests in the VM with hil/vm/run_in_vm.sh"
        )
    if not Path(f"/sys/class/net/{channel}").exists():
        return f"network interface {channel} does not exist; create it with hil/setup_vcan.sh {channel} (as root)"
    return None


def open_bus(spec: str | dict, **extra) -> can.BusABC:
    """Open a python-can bus from a spec string (see the module docstring) or a kwargs dict. Not RT-safe."""
    kwargs = dict(parse_bus_spec(spec) if isinstance(spec, str) else spec)
    kwargs.update(extra)
    if kwargs.get("interface") == "socketcan":
        problem = socketcan_problem(str(kwargs.get("channel", "")))
        if problem:
            raise BusError(f"cannot open socketcan:{kwargs.get('channel', '')}: {problem}")
    try:
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TypeError, NotImplementedError) as exc:
        shown = spec if isinstance(spec, str) else kwargs
        raise BusError(f"cannot open CAN bus {shown!r}: {' '.join(str(exc).split())}") from None
    _OPEN.add(bus)
    return bus


def close_bus(bus) -> None:
    """Shut a bus down (idempotent)."""
    if bus is not None:
        bus.shutdown()


def open_buses() -> list:
    """Buses opened by ``open_bus`` and not shut down yet (the tests' leak check)."""
    return [b for b in list(_OPEN) if not getattr(b, "_is_shutdown", False)]


# ----------------------------------------------------------------- fault injection


@dataclass
class TxFaults:
    """Faults injected on the frames one node sends (deterministic: a seeded generator).

    ``loss_rate``, ``duplicate_rate``, ``delay_rate`` are probabilities per
    frame (0..1); a delayed frame goes out after ``delay_frames`` further
    frames of that node. ``cob_ids`` limits the faults to those COB-IDs
    (empty: every frame).
    """

    loss_rate: float = 0.0
    duplicate_rate: float = 0.0
    delay_rate: float = 0.0
    delay_frames: int = 2
    seed: int = 1
    cob_ids: frozenset = field(default_factory=frozenset)

    def __post_init__(self):
        for name in ("loss_rate", "duplicate_rate", "delay_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise BusError(f"{name} = {v!r} must be a probability in [0, 1]")

    @property
    def active(self) -> bool:
        return self.loss_rate > 0 or self.duplicate_rate > 0 or self.delay_rate > 0


class FaultyTx:
    """A bus proxy whose ``send`` drops, duplicates or delays frames per ``TxFaults``; the rest passes through."""

    def __init__(self, bus, faults: TxFaults):
        self._bus = bus
        self._f = faults
        self._rng = random.Random(faults.seed)
        self._held: list[list] = []  # [frames to go, message copy]
        self.dropped = self.duplicated = self.delayed = 0

    def __getattr__(self, name):
        return getattr(self._bus, name)

    def send(self, msg, timeout=None):
        for item in self._held:
            item[0] -= 1
        due = [item for item in self._held if item[0] <= 0]
        self._held = [item for item in self._held if item[0] > 0]
        f = self._f
        if not f.cob_ids or msg.arbitration_id in f.cob_ids:
            r = self._rng.random()
            if r < f.loss_rate:
                self.dropped += 1
                msg = None
            elif r < f.loss_rate + f.delay_rate:
                self.delayed += 1
                self._held.append([f.delay_frames, copy.deepcopy(msg)])
                msg = None
            elif r < f.loss_rate + f.delay_rate + f.duplicate_rate:
                self.duplicated += 1
                self._bus.send(msg, timeout)
        if msg is not None:
            self._bus.send(msg, timeout)
        for _, held in due:
            self._bus.send(held, timeout)


@dataclass
class ControllerFaults:
    """Misbehaviour of the master, to test the drives' watchdogs (cycle numbers, 0-based), for ControllerFaultTx.

    ``mute_heartbeat_at``: from that cycle on the master's heartbeat does not reach the bus.
    ``mute_rpdo_at``: from that cycle on its cyclic RPDOs (control word ACTIVE) do not (SYNC goes on; the
    safe stop's HOLD RPDOs do).
    ``bad_rpdo_at``: in that cycle the first drive's RPDO goes out one byte short (the drive must refuse it).
    ``lose_holds``: the first drive's first ``lose_holds`` HOLD RPDOs (control word HOLD: the safe stop's)
    do not reach the bus (the stop must see that the drive did not hold, and send it again).
    """

    mute_heartbeat_at: int | None = None
    mute_rpdo_at: int | None = None
    bad_rpdo_at: int | None = None
    lose_holds: int = 0

    @property
    def active(self) -> bool:
        cycles = (self.mute_heartbeat_at, self.mute_rpdo_at, self.bad_rpdo_at)
        return any(v is not None for v in cycles) or self.lose_holds > 0


class ControllerFaultTx:
    """A bus proxy on the master's side applying ``ControllerFaults``; the rest passes through.

    The cycle is told by the SYNCs sent through it: the frames sent after the (k+1)-th SYNC belong to
    cycle k (the master sends its RPDOs and, in lockstep, its heartbeats after the cycle's SYNC). The
    test hooks live here, not in the master's cyclic loop. Not RT-safe (a test tool).
    """

    def __init__(self, bus, faults: ControllerFaults, rpdo_cob_ids, heartbeat_cob_id: int):
        self._bus = bus
        self._f = faults
        self._rpdo = frozenset(rpdo_cob_ids)
        self._first_rpdo = list(rpdo_cob_ids)[0]
        self._hb = heartbeat_cob_id
        self.syncs = 0  # SYNCs sent so far
        self.dropped = 0
        self.holds_lost = 0

    def __getattr__(self, name):
        return getattr(self._bus, name)

    def send(self, msg, timeout=None):
        cob, f = msg.arbitration_id, self._f
        if msg.is_extended_id:
            self._bus.send(msg, timeout)
            return
        if cob == COB_SYNC:
            self.syncs += 1
        cycle = self.syncs - 1  # the cycle whose SYNC went last
        if cob == self._hb and f.mute_heartbeat_at is not None and cycle >= f.mute_heartbeat_at:
            self.dropped += 1
            return
        control_word = C.decode_rpdo1(msg.data)[0] if cob in self._rpdo and len(msg.data) == C.RPDO1_DLC else None
        if control_word == C.CW_HOLD and cob == self._first_rpdo and self.holds_lost < f.lose_holds:
            self.holds_lost += 1
            self.dropped += 1
            return
        if control_word == C.CW_ACTIVE:
            if f.mute_rpdo_at is not None and cycle >= f.mute_rpdo_at:
                self.dropped += 1
                return
            if cob == self._first_rpdo and f.bad_rpdo_at == cycle:
                msg = can.Message(arbitration_id=cob, data=bytes(msg.data[:-1]), is_extended_id=False)
        self._bus.send(msg, timeout)


# ----------------------------------------------------------------- capture


class Capture:
    """Every frame a node sends and receives, in bus order, written with python-can's writers (.log, .asc, .blf, ...).

    The writer is chosen by the file's extension (``can.Logger``). Every
    frame carries the one ``channel`` name of the bus and the timestamp the
    node gives it (monotonic; in lockstep the simulated bus time).

    Nothing lost (issue 9, item 7): python-can's writers buffer (a text
    writer in its file object, 8 KiB: 12-30 cycles of two drives; the BLF
    writer in memory until a 128 KiB container is full), so a process killed
    with SIGKILL used to lose the last cycles. ``write`` therefore flushes
    right after each SYNC it writes: the text writers (.log, .asc, .trc,
    .csv, .txt, and their .gz, where the flush is a zlib sync flush) every
    SYNC, the BLF writer (a compressed container each time) every
    ``BLF_FLUSH_SYNCS`` SYNCs. Into the operating system, not onto the disk
    (no fsync): that survives the death of the process, which is the case
    here. The bound, for N drives: a SIGKILLed process's capture holds every
    frame up to and including the last SYNC flushed; lost are the frames
    after it (per cycle 2N PDOs, and the heartbeats, EMCYs and SDOs that
    came in between) and a SYNC sent but not yet written. In SYNCs: at most
    1 missing for the text writers, at most ``BLF_FLUSH_SYNCS`` for .blf
    (whose header still says 0 objects: python-can's BLFReader reads on to
    the end of the file anyway). tests/test_nothing_lost.py measures it.
    Not bounded: .db (python-can's SqliteWriter commits every 5 s or 500
    frames from its own thread) and .mf4 (asammdf writes only at ``close``).
    ``close`` flushes and closes (BLF writes its header then).
    """

    #: SYNCs per compressed BLF container (each flush is one zlib container: per SYNC would cost
    #: compression and file size for nothing a text writer does not already give)
    BLF_FLUSH_SYNCS = 10

    def __init__(self, path: str | os.PathLike, channel=None):
        try:
            self._logger = can.Logger(str(path))
        except (OSError, ValueError, ImportError) as exc:
            raise BusError(f"cannot write the capture {path}: {exc}") from None
        self.path = str(path)
        self.channel = channel
        w = self._logger
        self._blf = isinstance(w, can.BLFWriter)
        self._file = getattr(w, "file", None)  # the file object of python-can's FileIOMessageWriter subclasses
        if not hasattr(self._file, "flush") or isinstance(w, can.SqliteWriter):
            self._file = None  # a writer with its own buffering (sqlite's thread, asammdf's MDF)
        self._every = self.BLF_FLUSH_SYNCS if self._blf else 1
        self._syncs = 0
        self.flush()  # the BLF header (or a text writer's) on disk at once: a reader finds a valid file from the start

    def write(self, msg, timestamp: float, is_rx: bool) -> None:
        msg.timestamp = timestamp
        msg.is_rx = is_rx
        msg.channel = self.channel
        self._logger.on_message_received(msg)
        if msg.arbitration_id == COB_SYNC and not msg.is_extended_id and self._file is not None:
            self._syncs += 1
            if self._syncs >= self._every:
                self.flush()

    def flush(self) -> None:
        """Hand everything written so far to the operating system (a BLF container for the BLF writer)."""
        self._syncs = 0
        if self._file is None or self._file.closed:
            return
        if self._blf:
            self._logger._flush()  # python-can's BLFWriter: compress its buffer into one container (private)
        self._file.flush()

    def close(self) -> None:
        self._logger.stop()


# ----------------------------------------------------------------- python-can's command-line bus options

#: Namespace keys ``can.cli.add_bus_arguments`` sets (each absent unless given: its default is
#: ``argparse.SUPPRESS``), in the order ``can.cli.create_bus_from_namespace`` reads them.
BUS_ARGUMENTS = ("channel", "interface", "bitrate", "fd", "data_bitrate", "can_filters", "timing", "bus_kwargs")

#: Bit rates accepted from any source (-b, CAN_BITRATE, ~/.canrc, --bus ...,bitrate=, --bus-kwargs), bit/s:
#: classical CAN and CAN FD's nominal phase run 5 kbit/s (the slowest transceivers) to 1 Mbit/s (ISO 11898-1);
#: CAN FD's data phase up to 20 Mbit/s (CAN XL's top; FD transceivers reach 5 to 8 Mbit/s).
BITRATE_MIN, BITRATE_MAX, DATA_BITRATE_MAX = 5_000, 1_000_000, 20_000_000

_NOT_CONFIGURED = (
    "no CAN bus configured: give -i INTERFACE -c CHANNEL (e.g. -i socketcan -c vcan0), "
    "or set CAN_INTERFACE and CAN_CHANNEL, or write them to ~/.canrc (python-can's configuration)"
)


def bus_kwargs_from_namespace(namespace, *, prefix: str | None = None) -> dict:
    """The ``can.Bus`` keyword arguments of python-can's bus options in ``namespace``, before its configuration.

    This is the argument-to-kwargs step of ``can.cli.create_bus_from_namespace``
    (python-can 4.5+), copied because that function also opens the bus and
    ``run_hil`` opens one handle per node on the same channel: it starts from
    ``single_handle=True`` as python-can's tools do (Kvaser only: one handle
    with local echo, so the other handles on the channel see its frames), and
    ``--bus-kwargs`` are merged last, so they override. Not RT-safe.
    """
    config: dict = {"single_handle": True}
    for keyword in BUS_ARGUMENTS:
        key = f"{prefix}_{keyword}" if prefix else keyword
        if key in namespace:
            value = getattr(namespace, key)
            if keyword == "bus_kwargs":
                config.update(value)
            else:
                config[keyword] = value
    return config


def _configured(given: dict, key: str):
    """``key`` from ``given``, else from python-can's configuration sources (as ``load_config`` reads them)."""
    if given.get(key) not in (None, ""):
        return given[key]
    try:
        sources = (can.rc, can.util.load_environment_config(), can.util.load_file_config())
    except ValueError as exc:  # python-can parses CAN_CONFIG as JSON (json.JSONDecodeError is a ValueError)
        raise BusError(
            f"cannot read python-can's configuration: CAN_CONFIG or a config file is malformed ({exc}); "
            "CAN_CONFIG must be a JSON object, e.g. '{\"bitrate\": 500000}'"
        ) from None
    for source in sources:
        value = source.get(key)
        if value in (None, "") and key == "interface":
            value = source.get("bustype")  # python-can's legacy name, still honoured by load_config
        if value not in (None, ""):
            return value
    return None


def bus_config_from_args(namespace, *, allow_virtual_default: bool) -> dict:
    """The full ``can.Bus`` keyword dict for the command line in ``namespace``, python-can's configuration merged.

    Precedence is python-can's (``can.util.load_config``): the options
    (``-i``, ``-c``, ``-b``, ``--fd``, ``--data-bitrate``, ``--timing``,
    ``--bus-kwargs``), then ``CAN_INTERFACE`` / ``CAN_CHANNEL`` /
    ``CAN_BITRATE`` / ``CAN_CONFIG``, then ``~/can.conf``, ``/etc/can.conf``,
    ``~/.can``, ``~/.canrc``. ``namespace.bus`` (the deprecated ``--bus
    SPEC``, see ``parse_bus_spec``) stands in for the options and cannot be
    combined with them; ``--bus config`` requires a configuration.

    When no interface is configured anywhere: with ``allow_virtual_default``
    (and no channel either) the in-process virtual bus on a private channel,
    else BusError. The virtual interface without a channel also gets a
    private channel. The result always has ``interface`` and ``channel``.
    Raises BusError for an unknown interface or a bad configuration value.
    Not RT-safe.
    """
    given = bus_kwargs_from_namespace(namespace)
    spec = getattr(namespace, "bus", None)
    if spec is not None:
        options = [k for k in BUS_ARGUMENTS if k in namespace]
        if options:
            raise BusError(f"--bus with --{options[0].replace('_', '-')}: give the bus with python-can's options only")
        parsed = parse_bus_spec(spec)
        if not parsed:  # `--bus config`: python-can's configuration, which must name a bus
            allow_virtual_default = False
        given.update(parsed)
    if _configured(given, "interface") is None:
        channel = _configured(given, "channel")
        if not allow_virtual_default:
            raise BusError(_NOT_CONFIGURED)
        if channel is not None:
            raise BusError(
                f"CAN channel {channel!r} is configured but no interface: give -i INTERFACE "
                "(or CAN_INTERFACE / ~/.canrc), or no channel for the in-process virtual bus"
            )
        given["interface"] = DEFAULT_INTERFACE
        given["channel"] = parse_bus_spec(DEFAULT_INTERFACE)["channel"]
    try:
        config = dict(can.util.load_config(config=given))
    except can.CanInterfaceNotImplementedError:
        interface = _configured(given, "interface")
        raise BusError(
            f"cannot open CAN bus: unknown interface {interface!r}; python-can's interfaces: "
            f"{', '.join(sorted(can.VALID_INTERFACES))}"
        ) from None
    except (ValueError, TypeError) as exc:
        raise BusError(f"cannot open CAN bus: bad configuration: {' '.join(str(exc).split())}") from None
    if config["interface"] in IN_PROCESS_INTERFACES and config.get("channel") in (None, ""):
        config["channel"] = parse_bus_spec(config["interface"])["channel"]
    timing = config.get("timing")
    for key, hi in (("bitrate", BITRATE_MAX), ("data_bitrate", DATA_BITRATE_MAX)):
        value = config.get(key)
        if value is None and timing is not None:  # --timing: python-can's BitTiming / BitTimingFd
            value = getattr(timing, "nom_bitrate" if key == "bitrate" else "data_bitrate", None)
            value = getattr(timing, "bitrate", None) if value is None and key == "bitrate" else value
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or not BITRATE_MIN <= value <= hi
        ):
            raise BusError(
                f"CAN {key.replace('_', ' ')} {str(value)[:40]!r} is out of range: "
                f"an integer in [{BITRATE_MIN}, {hi}] bit/s"
            )
    return config


def bus_info(config: dict | None) -> dict:
    """``{"interface", "channel", "bitrate"}`` of a bus config for the JSON; bitrate (bit/s) None when not configured.

    The bitrate is the configured one (``-b``, ``CAN_BITRATE``, ``~/.canrc``,
    or the nominal bitrate of ``--timing``), as python-can passes it to the
    interface: a socketcan device's own bitrate is set with ``ip link`` and
    is not read back here. ``config`` None (a bus handed in without its
    configuration) gives all three None.
    """
    config = config or {}
    bitrate = config.get("bitrate")
    timing = config.get("timing")
    if bitrate in (None, "") and timing is not None:
        bitrate = getattr(timing, "nom_bitrate", None) or getattr(timing, "bitrate", None)
    return {
        "interface": config.get("interface"),
        "channel": config.get("channel"),
        "bitrate": int(bitrate) if bitrate not in (None, "") else None,
    }


# ----------------------------------------------------------------- capture file names

#: Writers that need an optional package (python-can imports them lazily and fails on first use).
_WRITER_NEEDS = {".mf4": "asammdf"}
#: Suffixes python-can refuses to gzip (can.io.logger._compress).
_NO_GZIP = (".blf", ".db")


def _missing(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is None


def capture_suffixes() -> list[str]:
    """The ``--log`` suffixes python-can can write in this environment (``can.Logger`` picks the writer by suffix).

    python-can's writers (``can.io.logger.MESSAGE_WRITERS``, plus writer
    plugins from entry points), less those whose optional package is missing
    (``.mf4`` needs asammdf), plus the ``.gz`` forms python-can compresses.
    Not RT-safe.
    """
    from can.io import generic, logger

    logger._update_writer_plugins()  # what can.Logger does first; private, but the only way to see plugins
    out = []
    for suffix, writer in sorted(logger.MESSAGE_WRITERS.items()):
        needs = _WRITER_NEEDS.get(suffix)
        if needs and _missing(needs):
            continue
        out.append(suffix)
        if suffix not in _NO_GZIP and issubclass(writer, (generic.TextIOMessageWriter, generic.BinaryIOMessageWriter)):
            out.append(suffix + ".gz")
    return out


def check_capture_path(path: str | os.PathLike) -> None:
    """Raise BusError (one line) unless python-can can write a capture to ``path``; opens nothing. Not RT-safe."""
    p = Path(path)
    suffixes = [s.lower() for s in p.suffixes]
    # can.Logger: the last suffix, or for .gz exactly two (NAME.EXT.gz)
    suffix = "".join(suffixes[-2:]) if suffixes[-1:] == [".gz"] and len(suffixes) == 2 else p.suffix.lower()
    usable = capture_suffixes()
    if suffix not in usable:
        base = suffix.removesuffix(".gz")
        if base in _WRITER_NEEDS and _missing(_WRITER_NEEDS[base]):
            why = (
                f"python-can cannot write {suffix} here ({base} needs the {_WRITER_NEEDS[base]} package, not installed)"
            )
        elif suffix.endswith(".gz") and base in _NO_GZIP:
            why = f"python-can does not compress {base}"
        elif suffixes[-1:] == [".gz"]:
            why = "a compressed capture is NAME.EXT.gz with exactly one EXT"
        elif not suffix:
            why = "python-can picks the format by the suffix, and there is none"
        else:
            why = f"python-can has no writer for {suffix} here"
        raise BusError(f"--log {p}: {why}; use one of {', '.join(usable)}")
    if not p.parent.is_dir():
        raise BusError(f"--log {p}: folder {str(p.parent)!r} does not exist")
