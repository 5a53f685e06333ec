"""Opening python-can buses from a ``--bus`` spec, fault injection on send, and the capture log.

Bus specs (``--bus``):

    virtual              python-can's in-process virtual bus (a private channel per run)
    virtual:NAME         the virtual bus channel NAME (in-process only)
    INTERFACE:CHANNEL    any python-can interface, e.g. socketcan:vcan0, pcan:PCAN_USBBUS1,
                         kvaser:0, udp_multicast:239.74.163.2 (works across processes
                         without kernel CAN support)
    INTERFACE:CHANNEL,key=value,...   extra keyword arguments for can.Bus (bitrate=500000, fd=False)
    config               everything from python-can's own configuration (~/.canrc,
                         CAN_INTERFACE / CAN_CHANNEL / CAN_BITRATE)

With ``INTERFACE:CHANNEL`` python-can still merges its own configuration for
everything not given (``can.Bus`` calls ``can.util.load_config``). Not RT-safe.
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

from hil.errors import BusError

__all__ = ["parse_bus_spec", "open_bus", "close_bus", "open_buses", "FaultyTx", "TxFaults", "Capture"]

_OPEN: weakref.WeakSet = weakref.WeakSet()
_VIRTUAL_SEQ = itertools.count(1)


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
    if interface == "virtual" and not channel:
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


# ----------------------------------------------------------------- capture


class Capture:
    """Every frame a node sends and receives, written with python-can's writers (.log, .asc, .blf, .csv, ...).

    The writer is chosen by the file's extension (``can.Logger``). Text
    writers write each frame at once, so the file keeps every frame up to a
    fault; ``close`` flushes and closes (BLF compresses on close).
    """

    def __init__(self, path: str | os.PathLike):
        try:
            self._logger = can.Logger(str(path))
        except (OSError, ValueError) as exc:
            raise BusError(f"cannot write the capture {path}: {exc}") from None
        self.path = str(path)

    def tx(self, msg, timestamp: float) -> None:
        msg.timestamp = timestamp
        msg.is_rx = False
        self._logger.on_message_received(msg)

    def rx(self, msg) -> None:
        self._logger.on_message_received(msg)

    def close(self) -> None:
        self._logger.stop()
