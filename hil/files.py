"""The drive's EDS and the bus's DBC, generated from the one description (hil/od.py, hil/codec.py).

    eds_text()               CiA 306 EDS of the drive, written by canopen's own exporter from
                             ``od.build_od(None)`` (COB-IDs as ``$NODEID+0x180``, valid for every node id),
                             object sections cut to CiA 306's keywords, PDOMapping as 0/1
    dbc_database(node_ids)   cantools ``Database`` of the frames on a bus with drives ``node_ids``
    dbc_text(node_ids)       ``dbc_database(node_ids).as_dbc_string()``
    write_files(node_ids, out_dir)
                             writes drsc_drive.eds and drsc_drive.dbc; ``drsc hil files`` calls it

The shipped hil/drsc_drive.eds and hil/drsc_drive.dbc (drives 1 and 2) are
this module's output; tests/test_hil_files.py fails when they differ from a
fresh run. After changing od.py or the frame layout, bump ``FILE_REVISION``
(or ``FILE_VERSION``) and ``MODIFICATION_DATE``/``MODIFICATION_TIME`` here,
update ``EDS_BODY_SHA256`` to what the test prints, and run (from the
repository root) ``drsc hil files --out hil``.

DBC layout choices:

* cantools rejects overlapping signals (``load_string`` is strict by
  default), so the control and status words are not signals of their own:
  each named bit is a 1-bit signal (``ControlWord_D`` ... ``StatusWord_R``,
  ``StatusWord_LimitTouched``, ``StatusWord_ControlDeviation``) and the
  remaining bits are unsigned "remainder" signals (``ControlWord_Bits4to15``,
  ``StatusWord_Bits4to9``, ``StatusWord_Bits12to15``), so every bit of a
  word is in exactly one signal and the word is the sum of ``bit << start``.
  For the same reason the CiA 408 device state (bits 0-3) has no value
  table; the TPDO1 comment lists the states.
* Spool setpoint and actual are in % (factor 100/16384, exact in binary);
  the setpoint's range is the +/-100 % the drive accepts, the actual's the
  whole INT16. Position actual is in mm (factor 0.0001 = 0.1 um per count).
* Value tables come from codec's own name tables (NMT commands and states,
  EMCY error codes), so a code added there shows up here.
* Besides the brief's frames the controller's own heartbeat 0x77F is
  described (the drives consume it, 0x1016), and the SDO frames of each
  drive in the layout of an initiate / expedited / abort frame (command
  byte, index, sub-index, 4 data bytes): a DBC cannot switch layouts on the
  command specifier, so a segment frame decodes in that layout too, and
  every frame of a capture decodes.

Not RT-safe (configuration / build time only).
"""

from __future__ import annotations

import hashlib
import io
import re
import warnings
from collections import OrderedDict
from collections.abc import Iterable
from configparser import RawConfigParser
from pathlib import Path

import canopen.objectdictionary.eds as canopen_eds
from cantools.database.can import Bus, Database, Message, Node, Signal
from cantools.database.conversion import BaseConversion

from drsc_rt._atomic import atomic_write
from hil import codec as C
from hil import od as OD
from hil.errors import HilError

__all__ = [
    "EDS_NAME",
    "DBC_NAME",
    "DEFAULT_NODE_IDS",
    "FILE_INFO",
    "REGENERATE_COMMAND",
    "check_node_ids",
    "parse_node_ids",
    "eds_text",
    "eds_body_sha256",
    "dbc_database",
    "dbc_text",
    "write_files",
]

EDS_NAME = "drsc_drive.eds"
DBC_NAME = "drsc_drive.dbc"
DEFAULT_NODE_IDS = (1, 2)  # the shipped DBC's drives
REGENERATE_COMMAND = "drsc hil files --out hil"  # from the repository root: rewrites the shipped files

# ----------------------------------------------------------------- [FileInfo] (CiA 306), bumped by hand
FILE_VERSION = 3  # Unsigned8; 2: TPDO1/RPDO1 without sync counter, 16384 = 100 %, CiA 408 0x6301/0x6601;
# 3: watchdogs on by default, 0x1017 = 100 ms, 0x1014 rw, revision 3, CiA 306 keywords only (issue 21)
FILE_REVISION = 2  # Unsigned8; 2: the DBC describes the SDO frames
CREATION_DATE, CREATION_TIME = "12-13-2026", "01:30PM"  # CiA 306: mm-dd-yyyy, hh:mm(AM|PM)
MODIFICATION_DATE, MODIFICATION_TIME = "12-18-2026", "11:30PM"
#: sha256 of the EDS without its [FileInfo] section: a change of the description fails the test
#: until FILE_REVISION and MODIFICATION_* are bumped and this is updated.
EDS_BODY_SHA256 = "3d2a13eb0cae3b7238ea309e793123acc0be6de080851e2f61d22b8462e57d12"

FILE_INFO = {
    "FileName": EDS_NAME,
    "FileVersion": str(FILE_VERSION),
    "FileRevision": str(FILE_REVISION),
    "EDSVersion": "4.0",
    "Description": OD.DESCRIPTION,
    "CreationTime": CREATION_TIME,
    "CreationDate": CREATION_DATE,
    "CreatedBy": "drsc_rt",
    "ModificationTime": MODIFICATION_TIME,
    "ModificationDate": MODIFICATION_DATE,
    "ModifiedBy": "drsc_rt hil/files.py",
}

#: CiA 306 (4.6.3) keywords of an object (or sub-object) section of an EDS; a DCF adds the last three
CIA306_OBJECT_KEYS = (
    "ParameterName",
    "ObjectType",
    "DataType",
    "AccessType",
    "DefaultValue",
    "PDOMapping",
    "SubNumber",
    "CompactSubObj",
    "LowLimit",
    "HighLimit",
    "ObjFlags",
    "ParameterValue",
    "Denotation",
    "UploadFile",
    "DownloadFile",
)
_OBJECT_SECTION = re.compile(r"[0-9A-Fa-f]{4}(sub[0-9A-Fa-f]{1,2})?")

_EDS_COMMENTS = (
    "Generated by hil/files.py from hil/od.py (canopen's EDS exporter): do not edit by hand.",
    f"Regenerate with `{REGENERATE_COMMAND}` from the repository root.",
)


# ----------------------------------------------------------------- node ids
def check_node_ids(node_ids: Iterable[int]) -> tuple[int, ...]:
    """The drives' node ids as a tuple, or a one-line ``HilError``: distinct integers 1..126.

    127 (``codec.MASTER_NODE_ID``) is the controller's own node id (heartbeat 0x77F).
    """
    ids = tuple(node_ids)
    allowed = f"distinct CANopen node ids 1..{C.MASTER_NODE_ID - 1} ({C.MASTER_NODE_ID} is the controller's)"
    if not ids:
        raise HilError(f"no drive node ids given: give at least one, {allowed}")
    for n in ids:
        if isinstance(n, bool) or not isinstance(n, int):
            raise HilError(f"node id {n!r} is not an integer: give {allowed}")
        if n == C.MASTER_NODE_ID:
            raise HilError(
                f"node id {n} is the controller's own (heartbeat 0x{C.COB_HEARTBEAT + n:X}): "
                f"give distinct drive node ids 1..{C.MASTER_NODE_ID - 1}"
            )
        if not 1 <= n <= C.MASTER_NODE_ID - 1:
            raise HilError(f"node id {n} is out of range: give {allowed}")
    dupes = sorted({n for n in ids if ids.count(n) > 1})
    if dupes:
        raise HilError(f"node id {dupes[0]} is given twice: give {allowed}")
    return ids


def parse_node_ids(text: str) -> tuple[int, ...]:
    """``"1,2,0x10"`` -> (1, 2, 16), checked by ``check_node_ids``; a one-line ``HilError`` otherwise."""
    try:
        ids = [int(v.strip(), 0) for v in text.split(",")]
    except ValueError:
        raise HilError(f"node ids {text!r}: give a comma-separated list of integers 1..126, e.g. 1,2,3") from None
    return check_node_ids(ids)


# ----------------------------------------------------------------- EDS
def _export(od) -> str:
    buf = io.StringIO()
    with warnings.catch_warnings():
        # canopen's exporter computes a default "now" with datetime.utcnow() (deprecated from Python 3.12)
        # even when every date is given; the value is discarded below.
        warnings.filterwarnings("ignore", message=r".*utcnow", category=DeprecationWarning)
        canopen_eds.export_eds(od, buf, file_info=dict(FILE_INFO))  # a fresh dict: the default is shared
    return buf.getvalue()


def eds_text() -> str:
    """The drive's EDS (CiA 306), as canopen's exporter writes ``od.build_od(None)``, made deterministic.

    Two fixes on the exporter's output, through configparser (no text
    surgery): [FileInfo] keeps exactly ``FILE_INFO`` (the exporter adds its
    own ``EdsVersion`` and "now" dates where a key is missing), and the
    ``BaudRate_*`` keys, which it writes in the iteration order of a set,
    are written in ascending rate.
    """
    od = OD.build_od(None)
    od.comments = "\n".join(_EDS_COMMENTS)
    eds = RawConfigParser()
    eds.optionxform = str  # keep the keys' case, as canopen does
    eds.read_string(_export(od))
    for key in list(eds.options("FileInfo")):
        if key not in FILE_INFO:
            eds.remove_option("FileInfo", key)
    for section in eds.sections():
        if not _OBJECT_SECTION.fullmatch(section):
            continue
        for key in list(eds.options(section)):
            if key not in CIA306_OBJECT_KEYS:
                eds.remove_option(section, key)  # canopen writes Description= and Unit=: not CiA 306 keywords
        if eds.has_option(section, "PDOMapping"):  # CiA 306: a BOOLEAN, 0 or 1 (canopen writes 0x0/0x1)
            eds.set(section, "PDOMapping", str(int(eds.get(section, "PDOMapping"), 0)))
    if not eds.has_option("ManufacturerObjects", "SupportedObjects"):
        eds.set("ManufacturerObjects", "SupportedObjects", "0")  # CiA 306: the section lists none, explicitly
    rates = sorted((k for k in eds.options("DeviceInfo") if k.startswith("BaudRate_")), key=lambda k: int(k[9:]))
    values = {k: eds.get("DeviceInfo", k) for k in rates}
    for k in rates:
        eds.remove_option("DeviceInfo", k)
    for k in rates:
        eds.set("DeviceInfo", k, values[k])
    out = io.StringIO()
    eds.write(out, space_around_delimiters=False)
    return out.getvalue()


def eds_body_sha256(text: str) -> str:
    """sha256 of an EDS's text without its [FileInfo] section (what ``EDS_BODY_SHA256`` records)."""
    eds = RawConfigParser()
    eds.optionxform = str
    eds.read_string(text)
    eds.remove_section("FileInfo")
    out = io.StringIO()
    eds.write(out, space_around_delimiters=False)
    return hashlib.sha256(out.getvalue().encode()).hexdigest()


# ----------------------------------------------------------------- DBC
_PERCENT_PER_COUNT = 100.0 / C.SETPOINT_FULL_SCALE  # 0.006103515625, exact in binary
_INT16_MIN, _INT16_MAX = -(2**15), 2**15 - 1


def _signal(
    name: str,
    start: int,
    length: int,
    receivers: list[str],
    *,
    signed: bool = False,
    scale: float = 1,
    unit: str | None = None,
    minimum: float | None = None,
    maximum: float | None = None,
    choices: dict[int, str] | None = None,
    comment: str | None = None,
) -> Signal:
    """A little-endian signal; the range defaults to the raw field's, scaled."""
    raw_min, raw_max = (-(2 ** (length - 1)), 2 ** (length - 1) - 1) if signed else (0, 2**length - 1)
    return Signal(
        name,
        start,
        length,
        byte_order="little_endian",
        is_signed=signed,
        conversion=BaseConversion.factory(
            scale=scale, offset=0, choices=OrderedDict(sorted(choices.items())) if choices else None
        ),
        minimum=raw_min * scale if minimum is None else minimum,
        maximum=raw_max * scale if maximum is None else maximum,
        unit=unit,
        receivers=receivers,
        comment=comment,
    )


def _control_word(receivers: list[str]) -> list[Signal]:
    """0x6040 in bits 0-15: D H M R, then bits 4-15 as one remainder (see the module docstring)."""
    bits = [
        ("D", C.CW_D, "0x6040 bit 0 D: disable (leave INIT)"),
        ("H", C.CW_H, "0x6040 bit 1 H: hold"),
        ("M", C.CW_M, "0x6040 bit 2 M: device mode active"),
        ("R", C.CW_R, "0x6040 bit 3 R: reset fault (rising edge)"),
    ]
    out = [_signal(f"ControlWord_{n}", mask.bit_length() - 1, 1, receivers, comment=c) for n, mask, c in bits]
    out.append(_signal("ControlWord_Bits4to15", 4, 12, receivers, comment="0x6040 bits 4-15 (not used, 0)"))
    return out


def _status_word(receivers: list[str]) -> list[Signal]:
    """0x6041 in bits 0-15: D H M R, bits 10 and 11, and the rest as two remainders."""
    bits = [
        ("D", 0, "0x6041 bit 0 D"),
        ("H", 1, "0x6041 bit 1 H"),
        ("M", 2, "0x6041 bit 2 M"),
        ("R", 3, "0x6041 bit 3 R: ready (no fault)"),
    ]
    out = [_signal(f"StatusWord_{n}", b, 1, receivers, comment=c) for n, b, c in bits]
    out += [
        _signal("StatusWord_Bits4to9", 4, 6, receivers, comment="0x6041 bits 4-9 (not used, 0)"),
        _signal(
            "StatusWord_LimitTouched",
            C.SW_LIMIT_TOUCHED.bit_length() - 1,
            1,
            receivers,
            comment="0x6041 bit 10: limit touched (a setpoint beyond 100 % was limited)",
        ),
        _signal(
            "StatusWord_ControlDeviation",
            C.SW_CONTROL_DEVIATION.bit_length() - 1,
            1,
            receivers,
            comment="0x6041 bit 11: control deviation",
        ),
        _signal("StatusWord_Bits12to15", 12, 4, receivers, comment="0x6041 bits 12-15 (not used, 0)"),
    ]
    return out


def _device_states() -> str:
    return ", ".join(f"{name} {value:04b}" for value, name in C.DEVICE_STATE_NAMES.items())


def _drive_messages(n: int) -> list[Message]:
    drive, ctrl = f"Drive{n}", ["Controller"]
    emcy = Message(
        frame_id=C.COB_EMCY + n,
        name=f"EMCY_{drive}",
        length=C.EMCY_DLC,
        senders=[drive],
        comment=f"EMCY of node {n} (CiA 301): error code, error register 0x1001, bytes 3-7 zero",
        signals=[
            _signal("EmcyErrorCode", 0, 16, ctrl, choices=C.EMCY_TEXT, comment="CiA 301 / 408 emergency error code"),
            _signal(
                "EmcyErrorRegister",
                16,
                8,
                ctrl,
                comment="0x1001: bit 0 generic error, bit 4 communication error",
            ),
        ],
    )
    tpdo1 = Message(
        frame_id=C.COB_TPDO1 + n,
        name=f"TPDO1_{drive}",
        length=C.TPDO1_DLC,
        senders=[drive],
        comment=(
            f"TPDO1 of node {n}, sent after each SYNC (transmission type 1): status word 0x6041, "
            f"position actual 0x6601:01, spool actual 0x6301:01. Device state = StatusWord bits 3-0 R M H D: "
            f"{_device_states()}"
        ),
        signals=[
            *_status_word(ctrl),
            _signal(
                "PositionActual",
                16,
                32,
                ctrl,
                signed=True,
                scale=C.POSITION_LSB_MM,
                unit="mm",
                comment="0x6601:01 axis position actual, 1 count = 0.1 um",
            ),
            _signal(
                "SpoolActual",
                48,
                16,
                ctrl,
                signed=True,
                scale=_PERCENT_PER_COUNT,
                unit="%",
                comment="0x6301:01 spool position actual, 16384 = 100 % of the valve's opening",
            ),
        ],
    )
    rpdo1 = Message(
        frame_id=C.COB_RPDO1 + n,
        name=f"RPDO1_{drive}",
        length=C.RPDO1_DLC,
        senders=["Controller"],
        comment=f"RPDO1 to node {n}, acts from the next SYNC on: control word 0x6040, spool setpoint 0x6300:01",
        signals=[
            *_control_word([drive]),
            _signal(
                "SpoolSetpoint",
                16,
                16,
                [drive],
                signed=True,
                scale=_PERCENT_PER_COUNT,
                unit="%",
                minimum=-100.0,
                maximum=100.0,
                comment="0x6300:01 spool position setpoint, 16384 = 100 %; the drive refuses more",
            ),
        ],
    )
    heartbeat = Message(
        frame_id=C.COB_HEARTBEAT + n,
        name=f"Heartbeat_{drive}",
        length=C.HEARTBEAT_DLC,
        senders=[drive],
        comment=f"heartbeat of node {n} (period 0x1017)",
        signals=[_signal("NmtState", 0, 8, ctrl, maximum=0x7F, choices=C.NMT_STATE_NAMES, comment="NMT state")],
    )
    sdo = [
        Message(
            frame_id=cob + n,
            name=f"SDO_{kind}_{drive}",
            length=8,
            senders=[sender],
            comment=(
                f"SDO {'requests to' if kind == 'rx' else 'answers of'} node {n} (CiA 301), in the layout of an "
                "initiate / expedited / abort frame: command specifier, index, sub-index, 4 data bytes (in an "
                "abort the abort code; a segment frame carries 7 data bytes after its command byte)"
            ),
            signals=[
                _signal("SdoCommand", 0, 8, [receiver], comment="command specifier (bits 7-5), n, e, s bits"),
                _signal("SdoIndex", 8, 16, [receiver], comment="object index"),
                _signal("SdoSubIndex", 24, 8, [receiver], comment="sub-index"),
                _signal("SdoData", 32, 32, [receiver], comment="expedited data, size or abort code"),
            ],
        )
        for cob, kind, sender, receiver in (
            (C.COB_SDO_TX, "tx", drive, "Controller"),
            (C.COB_SDO_RX, "rx", "Controller", drive),
        )
    ]
    return [emcy, tpdo1, rpdo1, *sdo, heartbeat]


def _nmt_commands() -> dict[int, str]:
    return {
        C.NMT_START: "start",
        C.NMT_STOP: "stop",
        C.NMT_PRE_OPERATIONAL: "enter pre-operational",
        C.NMT_RESET_NODE: "reset node",
        C.NMT_RESET_COMMUNICATION: "reset communication",
    }


def dbc_database(node_ids: Iterable[int] = DEFAULT_NODE_IDS) -> Database:
    """The frames of a bus with the controller (node 127) and drives ``node_ids``, as a cantools database.

    Nodes ``Controller`` and ``Drive<n>``; messages NMT, SYNC, the
    controller's heartbeat and, per drive, EMCY, TPDO1, RPDO1, SDO tx/rx and heartbeat,
    in the order of their COB-IDs. Bad node ids: ``HilError``.
    """
    ids = check_node_ids(node_ids)
    drives = [f"Drive{n}" for n in ids]
    nodes = [Node("Controller", comment=f"the DRSC controller, CANopen node {C.MASTER_NODE_ID}: SYNC, NMT, RPDOs")]
    nodes += [Node(f"Drive{n}", comment=f"emulated CiA 408 axis drive, CANopen node {n}") for n in ids]
    messages = [
        Message(
            frame_id=C.COB_NMT,
            name="NMT",
            length=C.NMT_DLC,
            senders=["Controller"],
            comment="NMT module control (CiA 301)",
            signals=[
                _signal("NmtCommand", 0, 8, drives, choices=_nmt_commands(), comment="NMT command specifier"),
                _signal("NmtNodeId", 8, 8, drives, maximum=127, comment="addressed node, 0 = all nodes"),
            ],
        ),
        Message(
            frame_id=C.COB_SYNC,
            name="SYNC",
            length=C.SYNC_DLC,
            senders=["Controller"],
            comment=f"SYNC with counter 1..{C.SYNC_COUNTER_MAX} (CiA 301); one control period per SYNC",
            signals=[
                _signal(
                    "SyncCounter",
                    0,
                    8,
                    drives,
                    minimum=1,
                    maximum=C.SYNC_COUNTER_MAX,
                    comment="SYNC counter, wraps to 1",
                )
            ],
        ),
        Message(
            frame_id=C.COB_HEARTBEAT + C.MASTER_NODE_ID,
            name="Heartbeat_Controller",
            length=C.HEARTBEAT_DLC,
            senders=["Controller"],
            comment="the controller's heartbeat, consumed by the drives (0x1016)",
            signals=[_signal("NmtState", 0, 8, drives, maximum=0x7F, choices=C.NMT_STATE_NAMES, comment="NMT state")],
        ),
    ]
    for n in ids:
        messages += _drive_messages(n)
    messages.sort(key=lambda m: m.frame_id)
    bus = Bus(
        "CANopen",
        comment=(
            f"drsc_rt soft-HIL (hil/), file version {FILE_VERSION}.{FILE_REVISION}: CANopen CiA 301 framing, "
            f"CiA 408 objects, drives {', '.join(map(str, ids))}. Generated by hil/files.py: do not edit by hand."
        ),
    )
    return Database(messages=messages, nodes=nodes, buses=[bus], version=f"drsc_drive {FILE_VERSION}.{FILE_REVISION}")


def dbc_text(node_ids: Iterable[int] = DEFAULT_NODE_IDS) -> str:
    """``dbc_database(node_ids).as_dbc_string()`` (CRLF line ends, as cantools writes them)."""
    return dbc_database(node_ids).as_dbc_string()


# ----------------------------------------------------------------- files
def write_files(node_ids: Iterable[int], out_dir: str | Path) -> list[Path]:
    """Write ``drsc_drive.eds`` and ``drsc_drive.dbc`` into ``out_dir`` (created); return their paths.

    Text is written as generated (no newline translation: the DBC keeps
    cantools' CRLF). Bad node ids: a one-line ``HilError`` before anything is
    written; a folder that cannot be created: a one-line ``HilError``; a file that cannot be written (a full
    disk): a one-line ``OutputError``, the previous file left as it was (each written atomically).
    """
    ids = check_node_ids(node_ids)
    texts = {EDS_NAME: eds_text(), DBC_NAME: dbc_text(ids)}
    out = Path(out_dir)
    paths = []
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HilError(f"cannot write {exc.filename or out}: {exc.strerror or exc}") from None
    for name, text in texts.items():
        path = out / name
        with atomic_write(path, encoding="ascii", newline="") as f:  # OutputError (one line) on a full disk
            f.write(text)
        paths.append(path)
    return paths
