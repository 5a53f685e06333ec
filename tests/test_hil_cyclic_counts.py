"""The HIL's cyclic path by counts, not times (issue 25's CI-safe guard; timing lives in benchmarks/).

* no ``can.Message`` constructed per cycle: a lockstep run twice as long
  constructs exactly as many (the drives and the controller send
  preallocated messages; drsc_inproc builds each receiver's copy without
  the constructor);
* drsc_inproc builds each receiver's frame only where its filters accept
  it: every frame a drive is handed is one it acts on;
* a drive's cyclic path (SYNC, RPDO, TPDO, watchdogs, plant) keeps no
  memory from one cycle to the next once warm (tracemalloc).
"""

from __future__ import annotations

import collections
import tracemalloc

import can
import pytest

from drsc_rt import scenario as S
from hil import codec as C
from hil import inproc
from hil.drive import DriveNode
from hil.run import hil_summary, make_drives, prepare, run_hil
from hil.supervisor import SupervisionSettings


@pytest.fixture
def counted(monkeypatch):
    """Counter of Message constructor calls ("init"), frames drsc_inproc built ("built"), the drives' frames
    by (node id, COB-ID) ("handled") and the frames a drive was handed but does not consume ("foreign")."""
    n = collections.Counter()
    init = can.Message.__init__
    new = inproc._new_message
    handle = DriveNode.handle

    def counting_init(self, *args, **kwargs):
        n["init"] += 1
        init(self, *args, **kwargs)

    def counting_new(cls):
        n["built"] += 1
        return new(cls)

    def counting_handle(self, msg):
        if msg.arbitration_id not in self.consumed_cob_ids():
            n["foreign"] += 1
        handle(self, msg)

    monkeypatch.setattr(can.Message, "__init__", counting_init)
    monkeypatch.setattr(inproc, "_new_message", counting_new)
    monkeypatch.setattr(DriveNode, "handle", counting_handle)
    return n


def _run(counted, duration_s):
    counted.clear()
    res = run_hil(prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=duration_s))))
    return dict(counted), hil_summary(res)


def test_no_message_is_constructed_per_cycle_and_drives_get_only_what_they_consume(counted):
    short, s_short = _run(counted, 0.3)
    long, s_long = _run(counted, 0.6)
    cycles = s_long["cycles"] - s_short["cycles"]
    assert cycles >= 290
    assert long["init"] == short["init"]  # setup only (boot-up, NMT, SDO), none per cycle
    assert short.get("foreign", 0) == long.get("foreign", 0) == 0
    # per cycle: SYNC to 2 drives, each RPDO1 to its drive, each TPDO1 to the master; heartbeats every 100 ms;
    # the master's background read-back: one SDO request and its answer every readback_period_s (path1: 1 ms)
    frames = long["built"] - short["built"]
    every = round(SupervisionSettings().readback_period_s / 1e-3)
    assert 6 * cycles <= frames <= 6 * cycles + 4 * (cycles // 100 + 1) + 2 * (cycles // every + 1)


def test_a_drives_cyclic_path_keeps_no_memory_once_warm():
    resolved = prepare(S.resolve(S.load("path1")))
    master = can.Bus(interface="drsc_inproc", channel="t-cyclic-mem")
    dbus = can.Bus(interface="drsc_inproc", channel="t-cyclic-mem")
    try:
        (drive,) = make_drives(dbus, resolved, [1, 2], [0], filter_bus=True)
        nmt = can.Message(arbitration_id=C.COB_NMT, data=bytearray(C.NMT_DLC), is_extended_id=False)
        C.encode_nmt(nmt.data, C.NMT_START, 1)
        sync = can.Message(arbitration_id=C.COB_SYNC, data=bytearray(C.SYNC_DLC), is_extended_id=False)
        rpdo = can.Message(arbitration_id=C.COB_RPDO1 + 1, data=bytearray(C.RPDO1_DLC), is_extended_id=False)
        master.send(nmt)
        drive.poll()

        def cycles(k0, n):
            for k in range(k0, k0 + n):
                C.encode_sync(sync.data, k % 240 + 1)
                master.send(sync)
                C.encode_rpdo1(rpdo.data, C.CW_ACTIVE, (k % 200) - 100)
                master.send(rpdo)
                drive.poll()
                while master.recv(0) is not None:
                    pass

        cycles(0, 300)  # warm: the device state reached, every branch of the cyclic path taken once
        tracemalloc.start()
        try:
            cycles(300, 100)  # the first traced cycles keep what tracing itself starts with (~200 bytes, once)
            before = tracemalloc.get_traced_memory()[0]
            cycles(400, 2000)
            kept = tracemalloc.get_traced_memory()[0] - before
        finally:
            tracemalloc.stop()
        assert drive.state == C.ACTIVE and drive.tpdo_tx == drive.cycles == 2400  # a TPDO1 per SYNC
        assert kept <= 0, f"{kept} bytes kept over 2000 cycles"
    finally:
        master.shutdown()
        dbus.shutdown()
