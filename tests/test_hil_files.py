"""hil.files: the shipped EDS and DBC are hil/od.py's and hil/codec.py's, read back by canopen and cantools."""

from __future__ import annotations

import configparser
import os
import re
import subprocess
import sys
from pathlib import Path

import can
import canopen
import cantools
import pytest
from canopen import objectdictionary as cod
from hypothesis import given
from hypothesis import strategies as st

from drsc_rt.cli import main
from hil import codec as C
from hil import files as F
from hil import od as OD
from hil.errors import HilError
from hil.testing import no_bus_leak  # noqa: F401  (autouse)

HIL = Path(F.__file__).parent
IDS = (1, 2, 3)

# CiA 306 section 4.6.1: the keys of [FileInfo]
CIA306_FILE_INFO = (
    "FileName",
    "FileVersion",
    "FileRevision",
    "EDSVersion",
    "Description",
    "CreationTime",
    "CreationDate",
    "CreatedBy",
    "ModificationTime",
    "ModificationDate",
    "ModifiedBy",
)
REGENERATE = f"run `{F.REGENERATE_COMMAND}` from the repository root"


def _ini(text: str) -> configparser.RawConfigParser:
    ini = configparser.RawConfigParser()
    ini.optionxform = str
    ini.read_string(text)
    return ini


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_string(F.dbc_text(IDS))  # strict, as a user loads it


# ----------------------------------------------------------------- shipped files
@pytest.mark.parametrize("name", [F.EDS_NAME, F.DBC_NAME])
def test_shipped_files_are_the_generated_ones(name):
    fresh = F.eds_text() if name == F.EDS_NAME else F.dbc_text(F.DEFAULT_NODE_IDS)
    # universal newlines on both sides: a checkout with core.autocrlf may turn cantools' CRLF into LF or back
    shipped = (HIL / name).read_text(encoding="ascii")
    assert shipped == fresh.replace("\r\n", "\n"), f"hil/{name} is not what hil/files.py generates: {REGENERATE}"


def test_eds_file_info_is_bumped_with_the_content():
    body = F.eds_body_sha256(F.eds_text())
    assert body == F.EDS_BODY_SHA256, (
        "the EDS's objects or device info changed: in hil/files.py bump FILE_REVISION (or FILE_VERSION) and "
        f"MODIFICATION_DATE/MODIFICATION_TIME, set EDS_BODY_SHA256 = {body!r}, then {REGENERATE}"
    )


def test_generated_text_is_the_same_in_another_process():
    """Nothing depends on the clock, on string hashing or on what ran before (canopen's shared default dict)."""
    code = "import sys; from hil import files; sys.stdout.write(files.eds_text() + files.dbc_text((1, 2, 3)))"
    env = dict(os.environ, PYTHONHASHSEED="12345")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, check=True, env=env, cwd=HIL.parent)
    assert out.stdout.decode("ascii") == F.eds_text() + F.dbc_text(IDS)
    assert F.eds_text() == F.eds_text()
    assert canopen.objectdictionary.eds.export_eds.__defaults__[1] == {}  # its mutable default left alone


def test_texts_are_ascii():
    F.eds_text().encode("ascii")
    F.dbc_text(IDS).encode("ascii")


# ----------------------------------------------------------------- EDS
def test_eds_file_info_is_complete_per_cia306():
    ini = _ini(F.eds_text())
    info = dict(ini.items("FileInfo"))
    assert tuple(info) == CIA306_FILE_INFO
    assert info["FileName"] == "drsc_drive.eds" and info["EDSVersion"] == "4.0"
    assert 0 <= int(info["FileVersion"]) <= 255 and 0 <= int(info["FileRevision"]) <= 255  # Unsigned8
    assert len(info["Description"]) <= 243 and info["Description"] == OD.DESCRIPTION
    for key in ("CreationDate", "ModificationDate"):
        assert re.fullmatch(r"(0[1-9]|1[0-2])-(0[1-9]|[12]\d|3[01])-\d{4}", info[key]), key  # mm-dd-yyyy
    for key in ("CreationTime", "ModificationTime"):
        assert re.fullmatch(r"(0[1-9]|1[0-2]):[0-5]\d(AM|PM)", info[key]), key  # hh:mm(AM|PM)
    rates = [int(k[9:]) for k in ini.options("DeviceInfo") if k.startswith("BaudRate_")]
    assert rates == [10, 20, 50, 125, 250, 500, 800, 1000]
    assert [int(ini.get("DeviceInfo", f"BaudRate_{r}")) for r in rates] == [0, 0, 0, 1, 1, 1, 0, 1]


def _variables(obj):
    if isinstance(obj, cod.ODVariable):
        return [obj]
    return [obj[s] for s in obj.subindices]


@pytest.mark.parametrize("node_id", [1, 5])
def test_eds_reads_back_as_build_od(tmp_path, node_id):
    path = tmp_path / F.EDS_NAME
    path.write_text(F.eds_text(), encoding="ascii")
    got, want = canopen.import_od(str(path), node_id), OD.build_od(node_id)
    assert list(got) == list(want) == sorted(o.index for o in OD.OBJECTS)
    for index in want:
        g, w = got[index], want[index]
        assert type(g) is type(w) and g.name == w.name, hex(index)
        assert [v.subindex for v in _variables(g)] == [v.subindex for v in _variables(w)], hex(index)
        for gv, wv in zip(_variables(g), _variables(w), strict=True):
            where = f"0x{index:04X}:{gv.subindex}"
            for attr in ("name", "data_type", "access_type", "default", "default_raw", "relative", "pdo_mappable"):
                assert getattr(gv, attr) == getattr(wv, attr), f"{where} {attr}"
            assert (gv.unit, gv.description) == ("", ""), where  # Unit=, Description=: not CiA 306 keywords
    # the node-id relative COB-IDs, resolved for this node
    assert got[0x1400][1].default == C.COB_RPDO1 + node_id and got[0x1800][1].default == C.COB_TPDO1 + node_id
    assert got[0x1401][1].default == OD.PDO_DISABLED | (C.COB_RPDO2 + node_id)
    assert got[0x1801][1].default == OD.PDO_DISABLED | (C.COB_TPDO2 + node_id)
    assert [got[0x1A00][i].default for i in (1, 2, 3)] == list(OD.DEFAULT_TPDO1_MAP)
    assert [got[0x1600][i].default for i in (1, 2)] == list(OD.DEFAULT_RPDO1_MAP)
    gi, wi = got.device_information, want.device_information
    for attr in ("vendor_name", "product_name", "product_number", "revision_number", "nr_of_RXPDO", "nr_of_TXPDO"):
        assert getattr(gi, attr) == getattr(wi, attr), attr
    assert gi.allowed_baudrates == wi.allowed_baudrates


# CiA 306 section 4.6.3 (object descriptions) and 4.6.2 (object lists): the keywords of an object section of an
# EDS (a DCF adds ParameterValue, Denotation; domains UploadFile/DownloadFile), the access types, the object codes
CIA306_OBJECT_KEYS = {
    "ParameterName", "ObjectType", "DataType", "AccessType", "DefaultValue", "PDOMapping", "SubNumber",
    "CompactSubObj", "LowLimit", "HighLimit", "ObjFlags",
}  # fmt: skip
CIA306_ACCESS = {"ro", "wo", "rw", "rwr", "rww", "const"}
CIA306_OBJECT_CODES = {0x7: "VAR", 0x8: "ARRAY", 0x9: "RECORD"}
CIA306_LISTS = ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects")


def test_eds_is_strict_cia306():
    """Only CiA 306 keywords in object sections, 0/1 booleans, no '=' inside a value, lists that match the sections."""
    text = F.eds_text()
    ini = configparser.RawConfigParser(strict=True)  # a key or section twice is an error
    ini.optionxform = str
    ini.read_string(text)
    for line in text.splitlines():
        if "=" in line:
            assert "=" not in line.split("=", 1)[1], f"'=' inside a value: {line}"
    objects = [sec for sec in ini.sections() if re.fullmatch(r"[0-9A-F]{4}", sec)]
    subs = [sec for sec in ini.sections() if re.fullmatch(r"[0-9A-F]{4}sub[0-9A-F]{1,2}", sec)]
    assert objects and subs
    for sec in objects + subs:
        keys = set(ini.options(sec))
        assert keys <= CIA306_OBJECT_KEYS, f"[{sec}] has {sorted(keys - CIA306_OBJECT_KEYS)}"
        code = int(ini.get(sec, "ObjectType"), 0)
        assert code in CIA306_OBJECT_CODES, sec
        if CIA306_OBJECT_CODES[code] == "VAR":
            assert ini.get(sec, "AccessType") in CIA306_ACCESS, sec
            assert ini.get(sec, "PDOMapping") in ("0", "1"), sec
            assert re.fullmatch(r"0x[0-9A-F]{4}", ini.get(sec, "DataType")), sec
            assert ini.get(sec, "DefaultValue") != "", sec
        else:
            present = [s for s in subs if s.startswith(f"{sec}sub")]
            assert int(ini.get(sec, "SubNumber"), 0) == len(present), sec
            highest = max(int(s[7:], 16) for s in present)
            if not (0x1600 <= int(sec, 16) < 0x1800 or 0x1A00 <= int(sec, 16) < 0x1C00):  # there: objects mapped
                assert int(ini.get(f"{sec}sub0", "DefaultValue"), 0) == highest, sec  # sub 0: highest sub-index
    listed = []
    for name in CIA306_LISTS:
        n = int(ini.get(name, "SupportedObjects"))
        entries = [int(ini.get(name, str(i)), 0) for i in range(1, n + 1)]
        assert len(ini.options(name)) == n + 1, name
        listed += entries
    assert sorted(listed) == sorted(int(sec, 16) for sec in objects)  # each object in exactly one list
    mandatory = {int(ini.get("MandatoryObjects", str(i)), 0) for i in range(1, 4)}
    assert mandatory == {0x1000, 0x1001, 0x1018}


def test_eds_passes_eds_utils_reader(tmp_path):
    """eds-utils' reader (an EDS editor's own parser, not canopen's) finds nothing to fix."""
    from eds_utils.core.file_io.read_eds import read_eds

    path = tmp_path / F.EDS_NAME
    path.write_text(F.eds_text(), encoding="ascii")
    eds, errors = read_eds(str(path))
    # eds-utils 0.3.1 tests `if manufacturer_objs:`, so an empty list ([ManufacturerObjects] SupportedObjects=0,
    # which CiA 306 allows and this EDS has) reads as "missing": that one message is its bug, not the file's
    assert errors == ["AUTO-FIXED: Section [ManufacturerObjects] was missing"], errors
    assert sorted(eds.indexes) == sorted(o.index for o in OD.OBJECTS)


def test_eds_defaults_are_the_live_devices_reset_values():
    """Every object's DefaultValue, resolved for the node, is what the device answers over SDO after a reset."""
    import threading

    from drsc_rt import scenario as S
    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.run import make_drives, prepare

    node_id = 3
    r = prepare(S.resolve(S.load("path1")))
    spec = parse_bus_spec("virtual")
    dbus = open_bus(spec)
    (drive,) = make_drives(dbus, r, [1, node_id], [1], heartbeat_ms=None)
    stop = threading.Event()
    t = threading.Thread(target=lambda: [drive.poll(0.005) for _ in iter(stop.is_set, True)], name="drive")
    t.start()
    net = canopen.Network()
    try:
        net.connect(interface="virtual", channel=spec["channel"])
        path = Path(os.environ.get("TMPDIR", "/tmp")) / f"drsc-eds-{os.getpid()}.eds"
        path.write_text(F.eds_text(), encoding="ascii")
        node = net.add_node(node_id, str(path))
        path.unlink()
        checked = 0
        for index in node.object_dictionary:
            for var in _variables(node.object_dictionary[index]):
                raw = node.sdo.upload(index, var.subindex)
                if index in (0x6301, 0x6601) and var.subindex == 1:
                    continue  # measured values of the plant (the axis at its start), not parameters
                if index == 0x6041:
                    assert var.decode_raw(raw) & 0xF == C.INIT  # the status word after initialisation
                    continue
                assert var.decode_raw(raw) == var.default, f"0x{index:04X}:{var.subindex}"
                checked += 1
        assert checked > 80
    finally:
        net.disconnect()
        stop.set()
        t.join(timeout=5.0)
        close_bus(dbus)


def test_eds_uses_node_id_relative_cob_ids():
    ini = _ini(F.eds_text())
    assert ini.get("1400sub1", "DefaultValue") == "$NODEID+0x200"
    assert ini.get("1800sub1", "DefaultValue") == "$NODEID+0x180"
    assert ini.get("1801sub1", "DefaultValue") == "$NODEID+0x80000280"


# ----------------------------------------------------------------- DBC
def test_dbc_decodes_every_frame_of_a_capture(tmp_path):
    """A `drsc hil run --log` capture (configuration by SDO, NMT, SYNC, PDOs, heartbeats, the safe stop): every
    frame decodes with cantools and the shipped DBC, the SDO ones in their initiate layout."""
    capture = tmp_path / "cap.log"
    assert main(["hil", "run", "path1", "--duration", "0.05", "--json", "--log", str(capture)]) == 0
    db = cantools.database.load_file(str(HIL / F.DBC_NAME))
    frames = list(can.LogReader(str(capture)))
    kinds = set()
    for m in frames:
        decoded = db.decode_message(m.arbitration_id, bytes(m.data))
        assert decoded, hex(m.arbitration_id)
        kinds.add(db.get_message_by_frame_id(m.arbitration_id).name.split("_")[0])
    assert kinds == {"NMT", "SYNC", "Heartbeat", "TPDO1", "RPDO1", "SDO"}, kinds  # no EMCY in a clean run
    sdo = [db.decode_message(m.arbitration_id, bytes(m.data)) for m in frames if m.arbitration_id == 0x601]
    assert {"SdoIndex": 0x1000, "SdoSubIndex": 0} in [{k: d[k] for k in ("SdoIndex", "SdoSubIndex")} for d in sdo]


def test_dbc_nodes_and_messages(db):
    assert [n.name for n in db.nodes] == ["Controller", "Drive1", "Drive2", "Drive3"]
    expected = {"NMT": (0x000, 2), "SYNC": (0x080, 1), "Heartbeat_Controller": (0x77F, 1)}
    for n in IDS:
        expected |= {
            f"EMCY_Drive{n}": (0x080 + n, 8),
            f"TPDO1_Drive{n}": (0x180 + n, 8),
            f"RPDO1_Drive{n}": (0x200 + n, 4),
            f"Heartbeat_Drive{n}": (0x700 + n, 1),
            f"SDO_tx_Drive{n}": (0x580 + n, 8),
            f"SDO_rx_Drive{n}": (0x600 + n, 8),
        }
    assert {m.name: (m.frame_id, m.length) for m in db.messages} == expected
    assert db.get_message_by_name("TPDO1_Drive3").senders == ["Drive3"]
    assert db.get_message_by_name("RPDO1_Drive3").senders == ["Controller"]
    tpdo = db.get_message_by_name("TPDO1_Drive1")
    pos, spool = tpdo.get_signal_by_name("PositionActual"), tpdo.get_signal_by_name("SpoolActual")
    assert (pos.scale, pos.unit, pos.is_signed) == (1e-4, "mm", True)
    assert (spool.scale, spool.unit, spool.is_signed) == (100 / 16384, "%", True)
    sp = db.get_message_by_name("RPDO1_Drive2").get_signal_by_name("SpoolSetpoint")
    assert (sp.scale, sp.unit, sp.minimum, sp.maximum) == (100 / 16384, "%", -100.0, 100.0)


def test_dbc_is_a_fixed_point_of_cantools(db):
    assert db.as_dbc_string() == F.dbc_text(IDS)


def _status_word(d: dict) -> int:
    """The word from its bit and remainder signals (each bit is in exactly one signal)."""
    parts = {"D": 0, "H": 1, "M": 2, "R": 3, "Bits4to9": 4, "LimitTouched": 10, "ControlDeviation": 11}
    return sum(d[f"StatusWord_{k}"] << b for k, b in parts.items()) | d["StatusWord_Bits12to15"] << 12


def _control_word(d: dict) -> int:
    parts = {"D": 0, "H": 1, "M": 2, "R": 3, "Bits4to15": 4}
    return sum(d[f"ControlWord_{k}"] << b for k, b in parts.items())


STATUS_WORDS = [1 << b for b in range(16)] + [
    *C.DEVICE_STATE_NAMES,
    C.ACTIVE | C.SW_LIMIT_TOUCHED,
    C.FAULT_HOLD | C.SW_CONTROL_DEVIATION,
    0xFFFF,
]


@pytest.mark.parametrize("node_id", IDS)
@pytest.mark.parametrize("status_word", STATUS_WORDS)
def test_dbc_decodes_codec_tpdo1(db, node_id, status_word):
    for counts, spool in ((C.position_counts(-12.3456), -C.SETPOINT_FULL_SCALE), (C.INT32_MIN, -1), (C.INT32_MAX, 1)):
        buf = bytearray(C.TPDO1_DLC)
        C.encode_tpdo1(buf, status_word, counts, spool)
        d = db.decode_message(C.COB_TPDO1 + node_id, bytes(buf))
        assert _status_word(d) == status_word
        for bit, letter in enumerate("DHMR"):
            assert d[f"StatusWord_{letter}"] == status_word >> bit & 1, letter
        assert d["StatusWord_LimitTouched"] == bool(status_word & C.SW_LIMIT_TOUCHED)
        assert d["StatusWord_ControlDeviation"] == bool(status_word & C.SW_CONTROL_DEVIATION)
        assert d["PositionActual"] == C.position_mm(counts)
        assert d["SpoolActual"] == spool * 100 / C.SETPOINT_FULL_SCALE
        assert db.encode_message(C.COB_TPDO1 + node_id, d) == bytes(buf)  # and back to the very bytes


@given(sw=st.integers(0, 0xFFFF), counts=st.integers(C.INT32_MIN, C.INT32_MAX), spool=st.integers(-(2**15), 2**15 - 1))
def test_dbc_tpdo1_round_trip_any_value(db, sw, counts, spool):
    buf = bytearray(C.TPDO1_DLC)
    C.encode_tpdo1(buf, sw, counts, spool)
    d = db.decode_message(C.COB_TPDO1 + 2, bytes(buf))
    assert (_status_word(d), d["PositionActual"], d["SpoolActual"]) == (sw, C.position_mm(counts), spool * 100 / 16384)
    assert db.encode_message(C.COB_TPDO1 + 2, d) == bytes(buf)


@pytest.mark.parametrize("node_id", IDS)
def test_dbc_decodes_codec_rpdo1(db, node_id):
    lsb = C.setpoint_lsb_v(5.0)
    words = [C.CW_D, C.CW_H, C.CW_M, C.CW_R, C.CW_DISABLED, C.CW_HOLD, C.CW_ACTIVE, C.CW_RESET_HOLD, 0xFFF0]
    setpoints = [-C.SETPOINT_FULL_SCALE, C.setpoint_counts(-2.5, lsb), -1, 0, 1, C.SETPOINT_FULL_SCALE]
    for cw in words:
        for sp in setpoints:
            buf = bytearray(C.RPDO1_DLC)
            C.encode_rpdo1(buf, cw, sp)
            d = db.decode_message(C.COB_RPDO1 + node_id, bytes(buf))
            assert _control_word(d) == cw
            assert [d[f"ControlWord_{k}"] for k in "DHMR"] == [cw >> b & 1 for b in range(4)]
            assert d["SpoolSetpoint"] == sp * 100 / C.SETPOINT_FULL_SCALE
            assert db.encode_message(C.COB_RPDO1 + node_id, d) == bytes(buf)
    buf = bytearray(C.RPDO1_DLC)
    C.encode_rpdo1(buf, C.CW_ACTIVE, C.setpoint_counts(-2.5, lsb))  # half the valve's 5 V, backwards
    assert db.decode_message(C.COB_RPDO1 + node_id, bytes(buf))["SpoolSetpoint"] == -50.0


@pytest.mark.parametrize("node_id", IDS)
def test_dbc_decodes_codec_emcy_and_heartbeat(db, node_id):
    for code, text in C.EMCY_TEXT.items():
        for register in (0, C.ERROR_REGISTER_GENERIC | C.ERROR_REGISTER_COMMUNICATION):
            buf = bytearray(C.EMCY_DLC)
            C.encode_emcy(buf, code, register)
            d = db.decode_message(C.COB_EMCY + node_id, bytes(buf))
            assert (str(d["EmcyErrorCode"]), d["EmcyErrorRegister"]) == (text, register)
            raw = db.decode_message(C.COB_EMCY + node_id, bytes(buf), decode_choices=False)
            assert raw["EmcyErrorCode"] == code
            assert db.encode_message(C.COB_EMCY + node_id, raw) == bytes(buf)
    for cob in (C.COB_HEARTBEAT + node_id, C.COB_HEARTBEAT + C.MASTER_NODE_ID):
        for state, name in C.NMT_STATE_NAMES.items():
            buf = bytearray(C.HEARTBEAT_DLC)
            C.encode_heartbeat(buf, state)
            assert str(db.decode_message(cob, bytes(buf))["NmtState"]) == name
            assert db.decode_message(cob, bytes(buf), decode_choices=False) == {"NmtState": state}


def test_dbc_decodes_codec_sync_and_nmt(db):
    for counter in (1, 17, C.SYNC_COUNTER_MAX):
        buf = bytearray(C.SYNC_DLC)
        C.encode_sync(buf, counter)
        assert db.decode_message(C.COB_SYNC, bytes(buf)) == {"SyncCounter": counter}
    commands = (C.NMT_START, C.NMT_STOP, C.NMT_PRE_OPERATIONAL, C.NMT_RESET_NODE, C.NMT_RESET_COMMUNICATION)
    for command in commands:
        for node_id in (0, *IDS):
            buf = bytearray(C.NMT_DLC)
            C.encode_nmt(buf, command, node_id)
            d = db.decode_message(C.COB_NMT, bytes(buf), decode_choices=False)
            assert d == {"NmtCommand": command, "NmtNodeId": node_id}
            assert db.encode_message(C.COB_NMT, d) == bytes(buf)
    assert str(db.decode_message(C.COB_NMT, b"\x01\x00")["NmtCommand"]) == "start"


# ----------------------------------------------------------------- node ids, write_files, CLI
@pytest.mark.parametrize(
    "ids, words",
    [
        ((0,), ["0", "1..126"]),
        ((128,), ["128", "1..126"]),
        ((127,), ["127", "controller", "1..126"]),
        ((1, 2, 1), ["1", "twice"]),
        ((), ["no drive node ids"]),
        ((1.0,), ["1.0", "integer"]),
    ],
)
def test_bad_node_ids_are_one_line_errors(tmp_path, ids, words):
    for call in (lambda: F.dbc_database(ids), lambda: F.write_files(ids, tmp_path / "out")):
        with pytest.raises(HilError) as exc:
            call()
        message = str(exc.value)
        assert "\n" not in message and all(w in message for w in words), message
    assert not (tmp_path / "out").exists()


def test_parse_node_ids():
    assert F.parse_node_ids("1, 2,0x10") == (1, 2, 16)
    with pytest.raises(HilError, match="comma-separated"):
        F.parse_node_ids("1,x")


def test_write_files(tmp_path):
    out = tmp_path / "a" / "b"
    paths = F.write_files([5, 9], out)
    assert paths == [out / F.EDS_NAME, out / F.DBC_NAME]
    assert paths[0].read_bytes() == F.eds_text().encode("ascii")
    assert paths[1].read_bytes() == F.dbc_text((5, 9)).encode("ascii")  # cantools' CRLF kept
    assert cantools.database.load_file(str(paths[1])).get_message_by_name("TPDO1_Drive9").frame_id == 0x189


def test_cli_writes_both_files(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["hil", "files", "--node-ids", "1,2,3", "--out", str(out)]) == 0
    assert capsys.readouterr().out.split() == [str(out / F.EDS_NAME), str(out / F.DBC_NAME)]
    assert (out / F.DBC_NAME).read_bytes() == F.dbc_text(IDS).encode("ascii")
    assert (out / F.EDS_NAME).read_bytes() == F.eds_text().encode("ascii")


def test_cli_defaults_to_the_shipped_node_ids(tmp_path, capsys):
    assert main(["hil", "files", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    assert (tmp_path / F.DBC_NAME).read_text(encoding="ascii") == (HIL / F.DBC_NAME).read_text(encoding="ascii")


@pytest.mark.parametrize("ids", ["1,127", "1,1", "0", "1,x"])
def test_cli_refuses_bad_node_ids(tmp_path, capsys, ids):
    assert main(["hil", "files", "--node-ids", ids, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("drsc: error: ") and "1..126" in err, err
    assert not (tmp_path / "out").exists()
