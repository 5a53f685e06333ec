"""Faults and bad input on the bus, each one a test: detection by counter, ride-through, latch, hold, NMT stop.

Policy under test (hil.controller): a missing, stale, duplicated or malformed
TPDO is ignored and the last position is held for up to 3 consecutive cycles;
the 4th consecutive miss, a lost heartbeat, a non-operational heartbeat, an
EMCY or a controller fault latch a fault: hold (valve centred) to every drive,
NMT stop, and the result names node, cycle and reason.
"""

from __future__ import annotations

import json

import can
import numpy as np
import pytest

from drsc_rt import cli
from hil import codec as C
from hil.bus import TxFaults
from hil.drive import DriveFaults
from hil.run import hil_summary, prepare, run_hil, simulate_reference
from hil.testing import no_bus_leak  # noqa: F401  (autouse)

FAST = {"tpdo_timeout_s": 0.02}  # a missing TPDO costs 20 ms of wall time, not 1 s


@pytest.fixture(scope="module")
def short(scenarios):
    return prepare(scenarios.resolved("path1", duration_s=0.4))


@pytest.fixture(scope="module")
def reference(short):
    return simulate_reference(short)


def _tpdo_faults(node: int, **kw) -> TxFaults:
    return TxFaults(cob_ids=frozenset({C.COB_TPDO1 + node}), **kw)


def test_frame_loss_is_detected_and_ridden_through(short, reference):
    res = run_hil(short, drive_tx_faults={0: _tpdo_faults(1, loss_rate=0.05, seed=3)}, **FAST)
    c = res.log.counters
    assert res.fault is None and len(res.sim.x_mm) == 400
    assert c["tpdo_missing"] > 5 and c["tpdo_missing"] == res.log.held[:, 0].sum() and not res.log.held[:, 1].any()
    assert hil_summary(res)["frames_lost"] == c["tpdo_missing"]
    # held positions: the run departs from the reference, but stays close (0.1 um steps of a slow axis)
    dev = np.abs(res.sim.x_mm - reference.x_mm).max()
    assert 0 < dev < 0.5


def test_duplicated_frames_change_nothing(short, reference):
    res = run_hil(short, drive_tx_faults={1: _tpdo_faults(2, duplicate_rate=0.2, seed=4)}, **FAST)
    c = res.log.counters
    # the copy arrives after the controller has its frame: next cycle, stale by its counter
    assert res.fault is None and c["tpdo_duplicate"] + c["tpdo_stale"] > 30 and c["tpdo_missing"] == 0
    np.testing.assert_allclose(res.sim.x_mm, reference.x_mm, rtol=0, atol=1e-9)


def test_delayed_frames_are_stale_by_their_counter(short):
    res = run_hil(short, drive_tx_faults={0: _tpdo_faults(1, delay_rate=0.05, delay_frames=1, seed=5)}, **FAST)
    c = res.log.counters
    assert res.fault is None
    assert c["tpdo_stale"] > 5 and c["tpdo_missing"] >= c["tpdo_stale"]


@pytest.mark.parametrize("muted, faulted", [(3, False), (4, True)])
def test_consecutive_misses_ride_through_up_to_three(short, muted, faulted):
    res = run_hil(short, drive_faults={1: DriveFaults(mute_at=100, mute_cycles=muted)}, **FAST)
    assert (res.fault is not None) == faulted
    if faulted:
        assert res.fault.kind == "tpdo-timeout" and res.fault.node == 2 and res.fault.cycle == 103
    else:
        assert res.log.held[100:103, 1].all() and res.log.held[:, 1].sum() == 3


def test_a_drive_that_stops(short, tmp_path):
    log = tmp_path / "cap.log"
    res = run_hil(
        short,
        drive_faults={1: DriveFaults(stop_at=120)},
        capture_path=str(log),
        heartbeat_ms=20,
        heartbeat_timeout_s=0.05,
        **FAST,
    )
    f = res.fault
    assert f is not None and f.node == 2 and f.axis == 2
    assert f.kind in ("tpdo-timeout", "heartbeat-lost") and 120 <= f.cycle <= 124
    assert len(res.sim.x_mm) == f.cycle  # the faulted cycle did not step
    frames = list(can.LogReader(str(log)))
    syncs = [m for m in frames if m.arbitration_id == C.COB_SYNC]
    assert len(syncs) == f.cycle + 1  # every frame up to the fault is in the capture
    tail = frames[-6:]
    holds = [m for m in tail if m.arbitration_id in (0x201, 0x202)]
    assert len(holds) == 2 and all(C.decode_rpdo1(m.data)[:2] == (C.CW_ENABLE, 0) for m in holds)
    nmt = [m for m in tail if m.arbitration_id == C.COB_NMT]
    assert nmt and bytes(nmt[-1].data) == bytes([C.NMT_STOP, 0])


def test_emcy_from_a_drive(short):
    res = run_hil(short, drive_faults={0: DriveFaults(emcy_at=50)}, **FAST)
    assert res.fault.kind == "emcy" and res.fault.node == 1 and res.fault.cycle == 50
    assert "0x1000" in res.fault.reason


@pytest.mark.parametrize("kind", ["short", "garbage"])
def test_malformed_tpdo_is_ignored(short, kind):
    res = run_hil(short, drive_faults={0: DriveFaults(bad_tpdo_at=30, bad_tpdo_kind=kind)}, **FAST)
    assert res.fault is None
    assert res.log.counters["tpdo_bad"] == 1 and res.log.held[30, 0] and res.log.held.sum() == 1


def test_position_out_of_stroke(short):
    res = run_hil(short, drive_faults={0: DriveFaults(offset_at=40, offset_mm=500.0)}, **FAST)
    f = res.fault
    assert f.kind == "controller-fault" and f.node == 1 and f.cycle == 40 and "outside the stroke" in f.reason
    assert res.sim.command_v[-1].tolist() == [0.0, 0.0]  # the kernel's safe command


@pytest.mark.parametrize("kind, code", [("range", C.EMCY_SETPOINT_RANGE), ("length", C.EMCY_PDO_LENGTH)])
def test_a_command_the_drive_cannot_accept(short, kind, code):
    res = run_hil(short, bad_rpdo_at=(20, kind), **FAST)
    f = res.fault
    assert f.kind == "emcy" and f.node == 1 and f"0x{code:04X}" in f.reason and f.cycle == 21


def test_cli_reports_the_fault_in_json_and_exit_code(capsys):
    code = cli.main(
        ["hil", "run", "path1", "--duration", "0.3", "--json", "--inject", "2:stop=50", "--tpdo-timeout-ms", "20"]
    )
    out = json.loads(capsys.readouterr().out)
    assert code == 1
    assert out["hil_fault"]["node"] == 2 and out["hil_fault"]["cycle"] >= 50
    assert out["fault"].startswith("node 2 (axis 2)")
