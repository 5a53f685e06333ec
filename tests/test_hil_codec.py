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


@given(sw=st.integers(0, 0xFFFF), pos=st.integers(C.INT32_MIN, C.INT32_MAX), spool=st.integers(-(2**15), 2**15 - 1))
def test_tpdo_round_trip(sw, pos, spool):
    buf = bytearray(C.TPDO1_DLC)
    C.encode_tpdo1(buf, sw, pos, spool)
    assert C.decode_tpdo1(buf) == (sw, pos, spool)
    assert bytes(buf) == struct.pack("<Hih", sw, pos, spool)  # 0x6041, 0x6601:01, 0x6301:01


@given(cw=st.integers(0, 0xFFFF), sp=st.integers(-C.SETPOINT_FULL_SCALE, C.SETPOINT_FULL_SCALE))
def test_rpdo_round_trip(cw, sp):
    buf = bytearray(C.RPDO1_DLC)
    C.encode_rpdo1(buf, cw, sp)
    assert C.decode_rpdo1(buf) == (cw, sp)
    assert bytes(buf) == struct.pack("<Hh", cw, sp)  # 0x6040, 0x6300:01


def test_small_frames_round_trip():
    b = bytearray(8)
    C.encode_emcy(b, C.EMCY_PDO_LENGTH, C.ERROR_REGISTER_COMMUNICATION)
    assert C.decode_emcy(b) == (0x8210, 0x10) and b[3:] == bytes(5)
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
    assert lsb == 5.0 / 16384  # CiA 408: 16384 = 100 % = the valve's full command
    assert C.setpoint_counts(5.0, lsb) == 16384 and C.setpoint_counts(-2.5, lsb) == -8192
    assert C.setpoint_counts(7.0, lsb) == 16384 and C.setpoint_counts(-7.0, lsb) == -16384
    assert C.setpoint_counts(0.5 * lsb, lsb) == 1  # half a count rounds up
    assert C.setpoint_counts(-0.5 * lsb, lsb) == 0  # ... towards +inf, also for negatives
    assert C.setpoint_counts(math.nan, lsb) == 0
    assert C.setpoint_v(-16384, lsb) == -5.0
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
    """The shipped DBC (tests/test_hil_files.py checks every frame and bit; this is the quick look)."""
    buf = bytearray(C.TPDO1_DLC)
    C.encode_tpdo1(buf, C.ACTIVE | C.SW_CONTROL_DEVIATION, C.position_counts(-12.3456), -C.SETPOINT_FULL_SCALE // 4)
    d = dbc.decode_message(0x181, bytes(buf))
    assert d["PositionActual"] == pytest.approx(-12.3456, abs=1e-9) and d["SpoolActual"] == -25.0
    assert [d[f"StatusWord_{k}"] for k in "DHMR"] == [1, 1, 1, 1]
    assert (d["StatusWord_LimitTouched"], d["StatusWord_ControlDeviation"]) == (0, 1)
    assert d["StatusWord_Bits4to9"] == 0 and d["StatusWord_Bits12to15"] == 0
    rb = bytearray(C.RPDO1_DLC)
    lsb = C.setpoint_lsb_v(5.0)
    C.encode_rpdo1(rb, C.CW_HOLD, C.setpoint_counts(-2.5, lsb))
    d = dbc.decode_message(0x202, bytes(rb))
    assert d["SpoolSetpoint"] == -50.0 and [d[f"ControlWord_{k}"] for k in "DHMR"] == [1, 1, 0, 0]
    # and cantools' encoder gives the very bytes of the hot path
    cw = {"ControlWord_D": 1, "ControlWord_H": 1, "ControlWord_M": 0, "ControlWord_R": 0, "ControlWord_Bits4to15": 0}
    assert dbc.encode_message(0x202, {**cw, "SpoolSetpoint": -50.0}) == bytes(rb)
    sb = bytearray(1)
    C.encode_sync(sb, 9)
    assert dbc.decode_message(0x80, bytes(sb)) == {"SyncCounter": 9}
    eb = bytearray(8)
    C.encode_emcy(eb, C.EMCY_RPDO_TIMEOUT, C.ERROR_REGISTER_COMMUNICATION)
    d = dbc.decode_message(0x81, bytes(eb), decode_choices=False)
    assert (d["EmcyErrorCode"], d["EmcyErrorRegister"]) == (0x8250, 0x10)
    assert str(dbc.decode_message(0x81, bytes(eb))["EmcyErrorCode"]) == "RPDO timeout"
    assert str(dbc.decode_message(0x701, b"\x05")["NmtState"]) == "operational"


@pytest.mark.parametrize("node_cls", [canopen.RemoteNode, canopen.LocalNode])
def test_hand_packed_frames_decode_identically_with_canopen_pdo_maps(node_cls):
    node = _pdo_maps(node_cls, 2)
    tpdo, rpdo = node.tpdo[1], node.rpdo[1]
    assert tpdo.cob_id == C.COB_TPDO1 + 2 and rpdo.cob_id == C.COB_RPDO1 + 2
    assert tpdo.trans_type == 1 and rpdo.trans_type == 1  # synchronous, every SYNC
    assert [(v.index, v.subindex) for v in tpdo.map] == [(0x6041, 0), (0x6601, 1), (0x6301, 1)]
    assert [(v.index, v.subindex) for v in rpdo.map] == [(0x6040, 0), (0x6300, 1)]
    assert not node.tpdo[2].enabled and not node.rpdo[2].enabled  # COB-ID bit 31
    buf = bytearray(C.TPDO1_DLC)
    C.encode_tpdo1(buf, C.FAULT_HOLD | C.SW_LIMIT_TOUCHED, -550000, -C.SETPOINT_FULL_SCALE)
    tpdo.on_message(tpdo.cob_id, bytes(buf), 0.0)
    assert [v.raw for v in tpdo.map] == [0x0403, -550000, -16384]
    assert tpdo.length == 8 * C.TPDO1_DLC
    rb = bytearray(C.RPDO1_DLC)
    C.encode_rpdo1(rb, C.CW_ACTIVE, -C.SETPOINT_FULL_SCALE)
    rpdo.on_message(rpdo.cob_id, bytes(rb), 0.0)
    assert [v.raw for v in rpdo.map] == [C.CW_ACTIVE, -16384]
    assert rpdo.length == 8 * C.RPDO1_DLC


def test_eds_objects():
    """The shipped EDS for node 7 (tests/test_hil_files.py compares every entry with hil/od.py)."""
    od = canopen.import_od(eds_path(), 7)
    assert od[0x1000].default & 0xFFFF == 408  # CiA 408 device profile
    for index in (0x6040, 0x6041, 0x6042, 0x6043, 0x6300, 0x6301, 0x6314, 0x6601, 0x1016, 0x1017, 0x1029):
        assert index in od
    assert od[0x1800][1].default == 0x187 and od[0x1400][1].default == 0x207 and od[0x1005].default == 0x80
    assert od[0x1801][1].default == 0x80000287 and od[0x1401][1].default == 0x80000307  # TPDO2/RPDO2 off
    assert od[0x6300][1].pdo_mappable and od[0x6301][1].pdo_mappable and od[0x6601][1].pdo_mappable
    assert not od[0x6314][1].pdo_mappable and od[0x6301][1].access_type == "ro"
    assert od[0x6300][1].data_type == canopen.objectdictionary.INTEGER16
    assert od[0x6601][1].data_type == canopen.objectdictionary.INTEGER32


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
