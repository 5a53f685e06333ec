"""Test helpers of hil/: a fixture that fails a test leaking a CAN bus, a third node that forges frames, a master's
bus whose sends fail and a capture whose writes fail.

Import the fixture into a test module (``from hil.testing import no_bus_leak``)
to make it autouse there; tests/conftest.py already fails leaked threads.
"""

from __future__ import annotations

import errno
import struct

import can
import pytest
from can.interfaces import virtual

from hil import codec as C
from hil.bus import Capture, open_buses


@pytest.fixture(autouse=True)
def no_bus_leak():
    """Fail a test that leaves a bus opened by hil.bus.open_bus, or a virtual channel, open."""
    before = {id(b) for b in open_buses()}
    channels_before = set(virtual.channels)
    yield
    leaked = [b for b in open_buses() if id(b) not in before]
    stale = set(virtual.channels) - channels_before
    for b in leaked:
        b.shutdown()
    if leaked or stale:
        pytest.fail(
            f"test leaked {len(leaked)} bus(es) and virtual channel(s) {sorted(map(str, stale))}", pytrace=False
        )


NMT_FORGERIES = {
    "nmt-stop": C.NMT_STOP,
    "nmt-pre-op": C.NMT_PRE_OPERATIONAL,
    "nmt-reset-comm": C.NMT_RESET_COMMUNICATION,
}


class Forger:
    """A third node on the bus: at SYNC number ``start`` it sends one forged frame, ``what``:

    "tpdo" (a TPDO1 of node ``node``, 3 mm off), "sync" (a second SYNC), "rpdo" (an RPDO1 for drive
    ``node``, full opening), "extended" (that TPDO1 with a 29-bit identifier), "nmt-stop", "nmt-pre-op",
    "nmt-reset-comm" (that NMT command to drive ``node``), "watchdogs-off" (SDO writes of drive ``node``'s
    RPDO1 event timer 0x1400:05 = 0 and consumer heartbeat 0x1016:01 = 0), "emcy-off" (an SDO write of its EMCY
    COB-ID 0x1014 with bit 31 set: EMCY switched off). Polled like a drive.
    """

    def __init__(self, bus, node: int, start: int, what: str):
        self.bus, self.node, self.start, self.what, self.syncs = bus, node, start, what, 0

    def poll(self, timeout=0.0):
        msg = self.bus.recv(0.0)
        while msg is not None:
            if msg.arbitration_id == C.COB_SYNC:
                self.syncs += 1
                if self.syncs == self.start:
                    self._strike()
            msg = self.bus.recv(0.0)

    def _strike(self):
        if self.what == "tpdo":
            data = bytearray(8)
            C.encode_tpdo1(data, C.ACTIVE, C.position_counts(-50.0), 0)
            self.bus.send(can.Message(arbitration_id=C.COB_TPDO1 + self.node, data=data, is_extended_id=False))
        elif self.what == "sync":
            self.bus.send(can.Message(arbitration_id=C.COB_SYNC, data=b"\x07", is_extended_id=False))
        elif self.what == "rpdo":  # a command of its own for drive ``node``, full opening, before the master's
            data = bytearray(4)
            C.encode_rpdo1(data, C.CW_ACTIVE, C.SETPOINT_FULL_SCALE)
            self.bus.send(can.Message(arbitration_id=C.COB_RPDO1 + self.node, data=data, is_extended_id=False))
        elif self.what in NMT_FORGERIES:  # an NMT command to drive ``node`` from a second master
            data = bytes([NMT_FORGERIES[self.what], self.node])
            self.bus.send(can.Message(arbitration_id=C.COB_NMT, data=data, is_extended_id=False))
        elif self.what == "watchdogs-off":  # expedited downloads, value 0: 2 bytes (0x2B), 4 bytes (0x23)
            for cmd, index, sub in ((0x2B, 0x1400, 5), (0x23, 0x1016, 1)):
                data = struct.pack("<BHB4x", cmd, index, sub)
                self.bus.send(can.Message(arbitration_id=C.COB_SDO_RX + self.node, data=data, is_extended_id=False))
        elif self.what == "emcy-off":  # the EMCY COB-ID 0x1014 with bit 31 set: the drive's EMCY switched off
            data = struct.pack("<BHBI", 0x23, 0x1014, 0, 0x80000000 | (C.COB_EMCY + self.node))
            self.bus.send(can.Message(arbitration_id=C.COB_SDO_RX + self.node, data=data, is_extended_id=False))
        elif self.what == "extended":
            data = bytearray(8)
            C.encode_tpdo1(data, C.ACTIVE, C.position_counts(-50.0), 0)
            self.bus.send(can.Message(arbitration_id=C.COB_TPDO1 + self.node, data=data, is_extended_id=True))


class SdoPoisoner:
    """A third node that writes ``value`` into drive ``node``'s object ``index``:``sub`` (expedited SDO, 2 bytes)
    right after the drive answered someone's read of that object (the master's read-back in its configure
    window), once. Polled like a drive."""

    def __init__(self, bus, node: int, index: int, sub: int, value: int):
        self.bus, self.node, self.mux = bus, node, struct.pack("<HB", index, sub)
        self.value, self.struck = value, False

    def poll(self, timeout=0.0):
        msg = self.bus.recv(0.0)
        while msg is not None:
            upload_answer = msg.arbitration_id == C.COB_SDO_TX + self.node and msg.data[0] & 0xE0 == 0x40
            if upload_answer and bytes(msg.data[1:4]) == self.mux and not self.struck:
                self.struck = True
                data = bytes([0x2B]) + self.mux + struct.pack("<hxx", self.value)
                self.bus.send(can.Message(arbitration_id=C.COB_SDO_RX + self.node, data=data, is_extended_id=False))
            msg = self.bus.recv(0.0)


class SendFails:
    """The master's bus, whose ``send`` raises from the SYNC of cycle ``at`` on: once (a full transmit buffer),
    or for ever (bus-off); ``failures`` counts the sends refused. The rest passes through."""

    def __init__(self, bus, at: int, forever: bool):
        self._bus, self.at, self.forever = bus, at, forever
        self.syncs = self.failures = 0

    def __getattr__(self, name):
        return getattr(self._bus, name)

    def send(self, msg, timeout=None):
        self.syncs += msg.arbitration_id == C.COB_SYNC
        if self.syncs > self.at and (self.forever or not self.failures):
            self.failures += 1
            raise can.CanOperationError("Failed to transmit: bus-off" if self.forever else "transmit buffer full")
        self._bus.send(msg, timeout)


def failing_capture(syncs: int) -> type:
    """A hil.bus.Capture whose writer raises EFBIG (a file past the size limit) at the SYNC after the first
    ``syncs`` SYNCs: the capture holds those and what came before."""

    class FailingCapture(Capture):
        written = 0

        def write(self, msg, timestamp, is_rx):
            if msg.arbitration_id == C.COB_SYNC:
                if self.written >= syncs:
                    raise OSError(errno.EFBIG, "File too large")
                self.written += 1
            super().write(msg, timestamp, is_rx)

    return FailingCapture
