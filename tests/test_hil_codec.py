"""hil.codec without a bus: round trips, rounding, the DBC and EDS decode the same bytes, bus-load arithmetic."""

from __future__ import annotations

import math
import struct

import canopen
import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil import codec as C
from hil.drive import dbc_path, eds_path
from hil.testing import no_bus_leak  # noqa: F401  (autouse)


@pytest.fixture(scope="module")
def dbc():
    return cantools.database.load_file(dbc_path())


def _pdo_maps(node_cls, node_id):
    net = canopen.Network()  # no bus: PDO maps only decode
    node = node_cls(node_id, eds_path())
    net.add_node(node)
    node.tpdo.read(from_od=True)
    node.rpdo.read(from_od=True)
    return node


@given(pos=st.integers(C.INT32_MIN, C.INT32_MAX), sw=st.integers(0, 0xFFFF), ctr=st.integers(1, 240))
def test_tpdo_round_trip(pos, sw, ctr):
    buf = bytearray(C.TPDO1_DLC)
    C.encode_tpdo1(buf, pos, sw, ctr)
    assert C.decode_tpdo1(buf) == (pos, sw, ctr)
    assert bytes(buf) == struct.pack("<iHB", pos, sw, ctr)


@given(cw=st.integers(0, 0xFFFF), sp=st.integers(-10000, 10000), ctr=st.integers(1, 240))
def test_rpdo_round_trip(cw, sp, ctr):
    buf = bytearray(C.RPDO1_DLC)
    C.encode_rpdo1(buf, cw, sp, ctr)
    assert C.decode_rpdo1(buf) == (cw, sp, ctr)


def test_small_frames_round_trip():
    b = bytearray(8)
    C.encode_emcy(b, C.EMCY_PDO_LENGTH, 1, 17)
    assert C.decode_emcy(b) == (0x8210, 1, 17) and b[4:] == b"\0\0\0\0"
    b = bytearray(2)
    C.encode_nmt(b, C.NMT_START, 0)
    assert bytes(b) == b"\x01\x00" and C.decode_nmt(b) == (1, 0)
    b = bytearray(1)
    C.encode_sync(b, 240)
    assert C.decode_sync(b) == 240 and C.decode_sync(b"") == 0
    C.encode_heartbeat(b, C.STATE_OPERATIONAL)
    assert C.decode_heartbeat(b) == 5


def test_scaling_rounds_half_up_and_saturates():
    lsb = C.setpoint_lsb_v(5.0)
    assert lsb == 5e-4
    assert C.setpoint_counts(5.0, lsb) == 10000
    assert C.setpoint_counts(7.0, lsb) == 10000 and C.setpoint_counts(-7.0, lsb) == -10000
    assert C.setpoint_counts(0.00025, lsb) == 1  # half a count rounds up
    assert C.setpoint_counts(-0.00025, lsb) == 0  # ... towards +inf, also for negatives
    assert C.setpoint_counts(math.nan, lsb) == 0
    assert C.setpoint_v(-10000, lsb) == -5.0
    assert C.position_counts(-55.0) == -550000 and C.position_mm(-550000) == pytest.approx(-55.0, abs=1e-12)
    assert C.position_counts(0.00005) == 1 and C.position_counts(-0.00005) == 0
    assert C.position_counts(math.inf) == C.INT32_MAX and C.position_counts(-1e9) == C.INT32_MIN


@given(x=st.floats(-1e4, 1e4))
def test_position_quantisation_error_is_half_a_count(x):
    assert abs(C.position_mm(C.position_counts(x)) - x) <= 0.5 * C.POSITION_LSB_MM * (1 + 1e-9) + 1e-12


def test_sync_counter_wraps_and_gaps():
    assert C.next_sync_counter(1) == 2 and C.next_sync_counter(240) == 1
    assert C.sync_gap(239, 240) == 1 and C.sync_gap(240, 1) == 1 and C.sync_gap(240, 3) == 3


def test_hand_packed_frames_decode_identically_with_cantools(dbc):
    buf = bytearray(C.TPDO1_DLC)
    C.encode_tpdo1(buf, C.position_counts(-12.3456), C.SW_ENABLED | C.SW_ACTIVE, 17)
    d = dbc.decode_message(0x181, bytes(buf))
    assert d["PositionActual"] == pytest.approx(-12.3456, abs=1e-9)
    assert d["StatusWord"] == 3 and d["SyncCounter"] == 17
    rb = bytearray(C.RPDO1_DLC)
    lsb = C.setpoint_lsb_v(5.0)
    C.encode_rpdo1(rb, C.CW_ENABLE | C.CW_ACTIVE, C.setpoint_counts(-2.5, lsb), 17)
    d = dbc.decode_message(0x202, bytes(rb))
    assert d["SpoolSetpoint"] == pytest.approx(-50.0) and d["ControlWord"] == 3 and d["SyncCounter"] == 17
    # and cantools' encoder gives the very bytes of the hot path
    assert dbc.encode_message(0x202, {"ControlWord": 3, "SpoolSetpoint": -50.0, "SyncCounter": 17}) == bytes(rb)
    sb = bytearray(1)
    C.encode_sync(sb, 9)
    assert dbc.decode_message(0x80, bytes(sb)) == {"SyncCounter": 9}
    eb = bytearray(8)
    C.encode_emcy(eb, C.EMCY_SETPOINT_RANGE, 1, 4)
    d = dbc.decode_message(0x81, bytes(eb), decode_choices=False)
    assert (d["EmcyErrorCode"], d["EmcyErrorRegister"], d["EmcySyncCounter"]) == (0x6320, 1, 4)
    assert str(dbc.decode_message(0x701, b"\x05")["NmtState"]) == "operational"


@pytest.mark.parametrize("node_cls", [canopen.RemoteNode, canopen.LocalNode])
def test_hand_packed_frames_decode_identically_with_canopen_pdo_maps(node_cls):
    node = _pdo_maps(node_cls, 2)
    tpdo, rpdo = node.tpdo[1], node.rpdo[1]
    assert tpdo.cob_id == C.COB_TPDO1 + 2 and rpdo.cob_id == C.COB_RPDO1 + 2
    assert tpdo.trans_type == 1 and rpdo.trans_type == 1  # synchronous, every SYNC
    assert [v.index for v in tpdo.map] == [0x6601, 0x6041, 0x2001]
    assert [v.index for v in rpdo.map] == [0x6040, 0x6300, 0x2002]
    buf = bytearray(C.TPDO1_DLC)
    C.encode_tpdo1(buf, -550000, 0x0803, 240)
    tpdo.on_message(tpdo.cob_id, bytes(buf), 0.0)
    assert [v.raw for v in tpdo.map] == [-550000, 0x0803, 240]
    assert tpdo.length == 8 * C.TPDO1_DLC
    rb = bytearray(C.RPDO1_DLC)
    C.encode_rpdo1(rb, 0x0003, -10000, 5)
    rpdo.on_message(rpdo.cob_id, bytes(rb), 0.0)
    assert [v.raw for v in rpdo.map] == [3, -10000, 5]


def test_eds_objects():
    od = canopen.import_od(eds_path(), 7)
    assert od[0x1000].default & 0xFFFF == 408
    for index in (0x6040, 0x6041, 0x6042, 0x6043, 0x6300, 0x6301, 0x6314, 0x6601, 0x1017, 0x1006, 0x1019):
        assert index in od
    assert od[0x1800][1].default == 0x187 and od[0x1400][1].default == 0x207 and od[0x1014].default == 0x87
    assert od[0x2100].default == 5000  # full command, mV


def test_frame_bits_and_bus_load():
    assert C.frame_bits(8) == 111 and C.frame_bits(8, True) == 135
    assert C.frame_bits(0) == 47 and C.frame_bits(0, True) == 55
    assert C.frame_bits(8, extended_id=True) == 131
    with pytest.raises(ValueError):
        C.frame_bits(9)
    load = C.bus_load(C.cycle_frames(2), 1e-3, 1e6)
    assert load["bits"] == 55 + 2 * (103 + 87) and load["percent"] == pytest.approx(43.5)
    assert load["bits_worst"] == sum(C.frame_bits(d, True) for d in C.cycle_frames(2))
    # the anchors' figure: SYNC + 4 eight-byte frames each ms = 49-60 %
    four = C.bus_load([0, 8, 8, 8, 8], 1e-3, 1e6)
    assert round(four["percent"]) == 49 and round(four["percent_worst"]) == 60
