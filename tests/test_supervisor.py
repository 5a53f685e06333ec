"""hil.supervisor alone: the master's supervision decisions from decoded frames and times, no bus.

The same decisions run inside every HIL test (tests/test_hil_faults.py, tests/test_fault_matrix.py);
here each rule is given its inputs by hand, and the test hooks' bus wrapper (hil.bus.ControllerFaultTx)
is checked on a list of frames.
"""

from __future__ import annotations

import can
import numpy as np
import pytest

from hil import codec as C
from hil.bus import ControllerFaults, ControllerFaultTx
from hil.errors import NodeError
from hil.supervisor import SAFE_STATES, START_HOLD_CYCLES, STOP_ATTEMPTS, StopRecord, SupervisionSettings, Supervisor

COUNTERS = ("tpdo_fresh", "tpdo_stale", "tpdo_duplicate", "tpdo_missing", "deadline_misses", "emcy", "heartbeats")


def _sup(n=2, max_step_mm=None, **settings) -> Supervisor:
    sup = Supervisor(
        [1, 2][:n], 1e-3, np.zeros(n), dict.fromkeys(COUNTERS, 0), SupervisionSettings(**settings), max_step_mm
    )
    sup.last_hb = [0.0] * n
    sup.last_hb_wall = [0.0] * n
    return sup


def _cycle(sup, k, answers, held=None, status=None):
    """One cycle: SYNC, the given TPDOs (axis -> (status, counts)), the deadline, the end of collection."""
    held = held if held is not None else np.zeros((k + 1, sup.n), dtype=bool)
    status = status if status is not None else np.zeros((k + 1, sup.n), dtype=np.int64)
    sup.cycle = k
    sup.begin_collection()
    for i, (sw, counts) in answers:
        sup.on_tpdo(i, sw, counts)
    sup.collecting = False
    sup.end_of_collection(k, held, status)
    return held


def test_a_fresh_tpdo_gives_its_position_and_an_identical_second_is_a_duplicate():
    sup = _sup()
    _cycle(sup, 0, [(0, (C.ACTIVE, 1000)), (1, (C.ACTIVE, 2000)), (1, (C.ACTIVE, 2000))])
    assert sup.fault is None and list(sup.x) == [C.position_mm(1000), C.position_mm(2000)]
    assert sup.counters["tpdo_fresh"] == 2 and sup.counters["tpdo_duplicate"] == 1


def test_a_second_different_tpdo_is_a_conflict_unless_it_was_owed():
    sup = _sup()
    _cycle(sup, 0, [(0, (C.ACTIVE, 1000)), (1, (C.ACTIVE, 2000)), (1, (C.ACTIVE, 2500))])
    assert sup.fault.kind == "tpdo-conflict" and sup.fault.node == 2 and sup.fault.cycle == 0
    # owed: drive 2 missed cycle 0's deadline; its late answer comes first in cycle 1, then the current one
    sup = _sup()
    held = _cycle(sup, 0, [(0, (C.ACTIVE, 1000))], held=np.zeros((2, 2), dtype=bool))
    assert held[0, 1] and sup.misses[1] == 1
    _cycle(sup, 1, [(0, (C.ACTIVE, 1000)), (1, (C.ACTIVE, 2000)), (1, (C.ACTIVE, 2001))], held=held)
    assert sup.fault is None and sup.x[1] == C.position_mm(2001) and sup.counters["tpdo_stale"] == 1


def test_max_misses_are_bridged_and_one_more_latches():
    sup = _sup(max_misses=3)
    held = np.zeros((5, 2), dtype=bool)
    for k in range(4):
        _cycle(sup, k, [(0, (C.ACTIVE, 0))], held=held)
        assert (sup.fault is None) == (k < 3), k
    assert sup.fault.kind == "tpdo-timeout" and sup.fault.node == 2 and sup.fault.cycle == 3
    assert held[:4, 1].all() and not held[:, 0].any()


def test_hold_is_accepted_only_in_the_start_window_and_before_active():
    sup = _sup()
    for k in range(START_HOLD_CYCLES):
        _cycle(sup, k, [(0, (C.HOLD, 0)), (1, (C.HOLD, 0))])
    assert sup.fault is None
    _cycle(sup, START_HOLD_CYCLES, [(0, (C.HOLD, 0)), (1, (C.ACTIVE, 0))])
    assert sup.fault.kind == "drive-state" and sup.fault.node == 1 and "HOLD" in sup.fault.reason
    sup = _sup()  # once seen ACTIVE, HOLD is a fault at once, even in the window
    _cycle(sup, 0, [(0, (C.ACTIVE, 0)), (1, (C.ACTIVE, 0))])
    _cycle(sup, 1, [(0, (C.HOLD, 0)), (1, (C.ACTIVE, 0))])
    assert sup.fault.kind == "drive-state" and sup.fault.cycle == 1


def test_a_position_faster_than_the_margin_is_a_jump():
    sup = _sup(max_step_mm=[0.5, 0.5])
    _cycle(sup, 0, [(0, (C.ACTIVE, 0)), (1, (C.ACTIVE, 0))])
    _cycle(sup, 1, [(0, (C.ACTIVE, C.position_counts(0.4))), (1, (C.ACTIVE, 0))])
    assert sup.fault is None
    _cycle(sup, 2, [(0, (C.ACTIVE, C.position_counts(1.0))), (1, (C.ACTIVE, 0))])
    assert sup.fault.kind == "position-jump" and sup.fault.node == 1 and "+0.6000 mm in 1 cycle" in sup.fault.reason


def test_heartbeats_emcy_sync_and_the_first_fault_stays():
    sup = _sup(heartbeat_timeout_s=0.05)
    sup.on_heartbeat(0, C.STATE_OPERATIONAL, 0.01, 0.01)
    sup.on_heartbeat(1, C.STATE_OPERATIONAL, 0.01, 0.01)
    sup.check_heartbeats(0.05)
    assert sup.fault is None
    sup.check_heartbeats(0.07)
    assert sup.fault.kind == "heartbeat-lost" and sup.fault.node == 1
    sup.on_emcy(1, 0x8130, 0x11)  # a later fault does not replace the first
    assert sup.fault.kind == "heartbeat-lost"
    sup = _sup()
    sup.on_heartbeat(1, C.STATE_PRE_OPERATIONAL, 0.0, 0.0)
    sup.check_heartbeats(0.0)
    assert sup.fault.kind == "nmt-state" and sup.fault.node == 2 and "0x7F" in sup.fault.reason
    sup = _sup()
    sup.on_emcy(0, C.EMCY_NO_ERROR, 0)
    assert sup.fault is None and sup.counters["emcy"] == 1
    sup.on_emcy(0, 0x8210, 0x11)
    assert sup.fault.kind == "emcy" and "0x8210" in sup.fault.reason
    sup = _sup()
    sup.stopping = True  # the safe stop's own traffic is not a fault
    sup.on_foreign_sync()
    assert sup.fault is None
    sup.stopping = False
    sup.on_foreign_sync()
    assert sup.fault.kind == "sync-producer"


def test_lateness_and_stop_requests():
    sup = _sup(max_lateness_s=0.002)
    assert not sup.check_lateness(0.002) and sup.check_lateness(0.0021)
    assert sup.fault.kind == "overrun" and "limit 2 ms" in sup.fault.reason
    sup = _sup()
    sup.cycle = 7
    sup.stop_requested("sigterm", 6)
    assert sup.fault.kind == "sigterm" and sup.fault.reason == "stopped by SIGTERM (received in cycle 6)"


@pytest.mark.parametrize(
    "key, value",
    [
        ("tpdo_timeout_s", float("nan")),
        ("heartbeat_ms", 0),
        ("rpdo_timeout_ms", 70000),
        ("max_misses", -1),
        ("stop_timeout_s", 0.0),
        ("stop_timeout_s", float("inf")),
        ("jump_margin", -1.0),
        ("jump_margin", float("nan")),
    ],
)
def test_settings_are_checked_once_when_built(key, value):
    with pytest.raises(NodeError) as err:
        SupervisionSettings(**{key: value})
    assert key in str(err.value) and "\n" not in str(err.value)
    s = SupervisionSettings(heartbeat_ms=20)
    assert (s.tpdo_deadline_s("lockstep", 1e-3), s.tpdo_deadline_s("realtime", 1e-3)) == (1.0, 0.5e-3)
    assert (s.heartbeat_lost_s(), s.consumer_ms()) == (0.5, 60)
    assert s.stop_window_s() == pytest.approx(0.3 / (2 * STOP_ATTEMPTS))  # 300 ms over the attempts' two waits


def test_the_stop_record_keeps_the_first_safe_answer_of_each_drive():
    rec = StopRecord()
    assert not rec.confirm(1, 0x0400 | C.ACTIVE, "TPDO", 0.001)  # ACTIVE: a late TPDO, or a HOLD that was lost
    assert not rec.confirm(2, C.FAULT_REACTION, "SDO", 0.002)  # on its way to a fault: not yet safe
    assert rec.confirm(1, 0x0400 | C.HOLD, "SDO", 0.0125) and not rec.confirm(1, C.FAULT_HOLD, "TPDO", 0.02)
    rec.unconfirmed = [2]
    assert rec.as_dict()["confirmed"] == {"1": {"state": "HOLD", "status_word": 0x040B, "via": "SDO", "after_ms": 12.5}}
    # what is known of the drive nothing confirmed: its last answer (the confirmed one's past is not repeated)
    assert rec.as_dict()["last_unsafe"] == {
        "2": {"state": "FAULT_REACTION", "status_word": 7, "via": "SDO", "after_ms": 2.0}
    }
    safe = {"HOLD", "FAULT_HOLD", "DISABLED", "FAULT_DISABLED", "INIT", "NOT_READY"}  # the spool held or fail-safe
    assert {C.device_state_name(s) for s in SAFE_STATES} == safe


class _Sent:
    def __init__(self):
        self.frames = []

    def send(self, msg, timeout=None):
        self.frames.append((msg.arbitration_id, bytes(msg.data)))


def _rpdo(node, cw):
    data = bytearray(C.RPDO1_DLC)
    C.encode_rpdo1(data, cw, 100)
    return can.Message(arbitration_id=C.COB_RPDO1 + node, data=data, is_extended_id=False)


def test_the_test_hooks_act_on_the_wire_by_cycle():
    """Cycle k's frames follow its SYNC (the (k+1)-th): mute and truncate by that count; HOLD always passes."""
    sent = _Sent()
    hb = C.COB_HEARTBEAT + C.MASTER_NODE_ID
    tx = ControllerFaultTx(
        sent, ControllerFaults(mute_rpdo_at=2, bad_rpdo_at=1, mute_heartbeat_at=1), [0x201, 0x202], hb
    )
    sync = can.Message(arbitration_id=C.COB_SYNC, data=b"\x01", is_extended_id=False)
    beat = can.Message(arbitration_id=hb, data=b"\x05", is_extended_id=False)
    for _k in range(3):
        tx.send(sync)
        tx.send(beat)
        tx.send(_rpdo(1, C.CW_ACTIVE))
        tx.send(_rpdo(2, C.CW_ACTIVE))
    tx.send(_rpdo(1, C.CW_HOLD))
    tx.send(_rpdo(2, C.CW_HOLD))
    ids = [(cob, len(d)) for cob, d in sent.frames]
    assert ids == [
        (0x80, 1), (hb, 1), (0x201, 4), (0x202, 4),  # cycle 0: all of it
        (0x80, 1), (0x201, 3), (0x202, 4),  # cycle 1: the heartbeat muted, drive 1's RPDO one byte short
        (0x80, 1),  # cycle 2: the cyclic RPDOs muted
        (0x201, 4), (0x202, 4),  # the safe stop's HOLD
    ]  # fmt: skip


def test_lose_holds_drops_the_first_drives_first_holds_only():
    sent = _Sent()
    tx = ControllerFaultTx(sent, ControllerFaults(lose_holds=2), [0x201, 0x202], C.COB_HEARTBEAT + C.MASTER_NODE_ID)
    for cw in (C.CW_ACTIVE, C.CW_HOLD, C.CW_HOLD, C.CW_HOLD):
        tx.send(_rpdo(1, cw))
        tx.send(_rpdo(2, cw))
    words = [(cob, C.decode_rpdo1(d)[0]) for cob, d in sent.frames]
    assert words == [(0x201, C.CW_ACTIVE), (0x202, C.CW_ACTIVE)] + [(0x202, C.CW_HOLD)] * 2 + [
        (0x201, C.CW_HOLD),
        (0x202, C.CW_HOLD),
    ]
    assert tx.holds_lost == 2 and tx.dropped == 2
