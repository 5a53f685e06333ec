"""The identity and defaults of the device to emulate (issue 21 item 6): --identity, --eds (hil/identity.py).

A PLC project checks 0x1018 (CiA 301 7.5.2.21: vendor-ID, product code,
revision number, serial number) against the device it was configured for;
the user's EDS gives that identity and the reset values of the objects. The
EDS files here are the drive's own (hil/files.py) with the edits a
different device's file would have.
"""

from __future__ import annotations

import configparser
import io
import struct

import can
import pytest

from drsc_rt import cli
from hil import codec as C
from hil import files as F
from hil.errors import HilError
from hil.identity import eds_defaults, not_emulated, parse_identity
from hil.testing import no_bus_leak  # noqa: F401  (autouse)


def _eds(tmp_path, edit) -> str:
    """The drive's EDS with ``edit(ini)`` applied, written to a file; its path."""
    ini = configparser.RawConfigParser()
    ini.optionxform = str
    ini.read_string(F.eds_text())
    edit(ini)
    out = io.StringIO()
    ini.write(out, space_around_delimiters=False)
    path = tmp_path / "device.eds"
    path.write_text(out.getvalue(), encoding="ascii")
    return str(path)


def _other_device(ini) -> None:
    ini.set("1018sub1", "DefaultValue", "0x000004A2")
    ini.set("1018sub2", "DefaultValue", "0x00408001")
    ini.set("1018sub3", "DefaultValue", "0x00030002")
    ini.set("1018sub4", "DefaultValue", "0x12345678")
    ini.set("1017", "DefaultValue", "250")
    ini.set("1400sub5", "DefaultValue", "40")
    ini.set("6314sub1", "DefaultValue", "-500")
    ini.set("1A00sub0", "DefaultValue", "1")  # TPDO1 carries the position only
    ini.set("1A00sub1", "DefaultValue", "0x66010120")
    ini.set("1A00sub2", "DefaultValue", "0x00000000")
    ini.set("1A00sub3", "DefaultValue", "0x00000000")
    ini.add_section("2000")  # a manufacturer object the emulator does not have
    for key, value in (("ParameterName", "Vendor thing"), ("ObjectType", "0x7"), ("DataType", "0x0007"),
                       ("AccessType", "rw"), ("DefaultValue", "0"), ("PDOMapping", "0")):  # fmt: skip
        ini.set("2000", key, value)


def test_parse_identity():
    assert parse_identity("0x4A2:0x408001:196610").revision == 0x30002
    for bad in ("1:2", "a:b:c", "1:2:3:4", "-1:2:3", "0x100000000:1:1"):
        with pytest.raises(HilError, match="give VENDOR:PRODUCT:REVISION") as info:
            parse_identity(bad)
        assert "\n" not in str(info.value)


def test_bad_identity_is_a_one_line_error(capsys):
    code = cli.main(["hil", "drive", "path1", "-i", "udp_multicast", "-c", "239.74.9.9", "--identity", "1:2"])
    err = capsys.readouterr().err
    assert code == 2 and "--identity '1:2'" in err and err.count("\n") == 1, err


def test_eds_gives_the_identity_and_the_reset_values(tmp_path, scenarios):
    from hil.run import make_drives, prepare

    path = _eds(tmp_path, _other_device)
    identity, defaults = eds_defaults(path)
    assert (identity.vendor_id, identity.product_code, identity.revision, identity.serial) == (
        0x4A2,
        0x408001,
        0x30002,
        0x12345678,
    )
    assert not_emulated(path) == [0x2000]
    r = prepare(scenarios.resolved("path1"))
    bus = can.Bus(interface="virtual", channel=f"identity-{id(tmp_path)}")
    try:
        (drive,) = make_drives(bus, r, [1, 2], [1], identity=identity, defaults=defaults)
        for _ in range(2):  # as built, and after an NMT reset node: these are its reset values
            read = drive._sdo_read  # the object access of the SDO server (the bus side is tested elsewhere)
            assert [struct.unpack("<I", read(0x1018, s))[0] for s in (1, 2, 3, 4)] == [
                0x4A2,
                0x408001,
                0x30002,
                0x12345678,
            ]
            assert struct.unpack("<H", read(0x1017, 0))[0] == 250
            assert struct.unpack("<H", read(0x1400, 5))[0] == 40
            assert struct.unpack("<h", read(0x6314, 1))[0] == -500
            assert struct.unpack("<B", read(0x1A00, 0))[0] == 1 and drive.tpdos[0].layout.size == 4
            assert struct.unpack("<I", read(0x1800, 1))[0] == C.COB_TPDO1 + 2  # node-relative, valid again
            drive.handle(can.Message(arbitration_id=0, data=bytes([C.NMT_RESET_NODE, 2]), is_extended_id=False))
    finally:
        bus.shutdown()


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda ini: ini.set("1000", "DefaultValue", "0x00020192"), "CiA 402"),
        (lambda ini: ini.set("1800sub2", "DefaultValue", "252"), "0x1800:02 = 0xFC"),
        (lambda ini: ini.set("1A00sub1", "DefaultValue", "0x20000110"), "0x1A00:01"),
    ],
    ids=["profile", "rtr-tpdo", "unknown-mapped-object"],
)
def test_an_eds_the_emulator_cannot_do_is_refused_in_one_line(tmp_path, capsys, edit, words):
    path = _eds(tmp_path, edit)
    code = cli.main(["hil", "drive", "path1", "-i", "udp_multicast", "-c", "239.74.9.9", "--eds", path])
    err = capsys.readouterr().err
    assert code == 2 and words in err and "Traceback" not in err, err
    assert err.strip().count("\n") == 0, err


def test_an_eds_with_a_third_tpdo_enabled_is_refused(tmp_path):
    def third(ini):
        ini.add_section("1802")
        for key, value in (("ParameterName", "TPDO3"), ("ObjectType", "0x9"), ("SubNumber", "0x2")):
            ini.set("1802", key, value)
        for sub, (name, dtype, value) in enumerate((("Highest", "0x0005", "1"), ("COB-ID", "0x0007", "$NODEID+0x380"))):
            sec = f"1802sub{sub}"
            ini.add_section(sec)
            for key, v in (("ParameterName", name), ("ObjectType", "0x7"), ("DataType", dtype),
                           ("AccessType", "rw"), ("DefaultValue", value), ("PDOMapping", "0")):  # fmt: skip
                ini.set(sec, key, v)

    with pytest.raises(HilError, match="TPDO3 .0x1802. is enabled by default"):
        eds_defaults(_eds(tmp_path, third))


def test_a_file_that_is_not_an_eds(tmp_path):
    path = tmp_path / "x.eds"
    path.write_text("not an ini file at all\n")
    with pytest.raises(HilError, match="canopen cannot read it"):
        eds_defaults(str(path))
    with pytest.raises(HilError, match="no such file"):
        eds_defaults(str(tmp_path / "missing.eds"))


def test_hil_drive_with_an_eds_says_what_it_does_not_emulate(tmp_path):
    """`drsc hil drive --eds FILE` (the default text output): the objects not emulated, then each drive's line."""
    import random
    import subprocess
    import sys

    path = _eds(tmp_path, _other_device)
    group, port = f"239.74.{random.randint(1, 250)}.{random.randint(1, 250)}", random.randint(20000, 60000)
    cmd = [sys.executable, "-m", "drsc_rt", "hil", "drive", "path1", "-i", "udp_multicast", "-c", group]
    cmd += ["--bus-kwargs", f"port={port}", "--node", "2", "--eds", path, "--idle-timeout", "1"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert lines[0] == (
        f"drsc: hil drive: --eds {path}: 1 object(s) not emulated, an SDO to them aborts 0x06020000: 0x2000"
    ), lines
    assert lines[1].startswith("drive node 2: 0 SYNC cycles") and "INIT" in lines[1], lines
    assert lines[2] == "drsc: hil drive: idle for 1 s (no frame from another node): ended", lines
