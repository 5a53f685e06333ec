"""The emulated drive's object dictionary: one description of it, source of the live dictionary, the EDS and the DBC.

Objects are CiA 301 communication objects and CiA 408 (fluid power) device
objects; nothing a controller needs is manufacturer-specific. Every entry
gives its data type, access, default, whether it can be PDO-mapped and its
unit. ``build_od(node_id)`` turns the description into a canopen
``ObjectDictionary`` (node-id relative defaults resolved, as
``canopen.import_od`` would give for the EDS); hil/files.py writes the EDS
and the DBC from it.

Scaling (CiA 408): spool setpoint, spool actual and hold setpoint are INT16
with 16384 = 100 % of the valve's opening (the device's full command);
the axis position actual 0x6601 is INT32 in increments of 0.1 um
(``POSITION_INCREMENT_MM``), fixed in this emulator.

Default PDO mapping (what ``ControllerNode.configure`` also writes, the
CiA 301 way, so a drive with another default works unchanged):

=====  =========  ========================================================  =====
PDO    COB-ID     mapping (little endian)                                   bytes
=====  =========  ========================================================  =====
RPDO1  0x200+n    0x6040:00 control word U16, 0x6300:01 spool setpoint I16  4
TPDO1  0x180+n    0x6041:00 status word U16, 0x6601:01 position I32,        8
                  0x6301:01 spool actual I16
RPDO2  0x300+n    disabled (COB-ID bit 31), no mapping                      -
TPDO2  0x280+n    disabled (COB-ID bit 31), no mapping                      -
=====  =========  ========================================================  =====

Not RT-safe (configuration-time only).
"""

from __future__ import annotations

from dataclasses import dataclass

import canopen
from canopen import objectdictionary as cod

__all__ = [
    "Entry",
    "Obj",
    "OBJECTS",
    "build_od",
    "DEVICE_TYPE",
    "N_RPDO",
    "N_TPDO",
    "PDO_DISABLED",
    "SETPOINT_100_PERCENT",
    "POSITION_INCREMENT_MM",
    "DEFAULT_RPDO1_MAP",
    "DEFAULT_TPDO1_MAP",
    "map_entry",
    "DESCRIPTION",
    "find",
    "entry",
]

#: 0x1018:03 (major << 16 | minor): 3 = the device of issue 21 (lives through NMT, any cycle, CiA 301 PDOs)
REVISION_NUMBER = 0x00030000
PRODUCT_CODE = 0x408
DEVICE_TYPE = 0x00000198  # CiA 408 in the low 16 bits (device profile number), no additional information
SETPOINT_100_PERCENT = 16384  # INT16 counts for 100 % (CiA 408)
POSITION_INCREMENT_MM = 1e-4  # 0x6601: one increment = 0.1 um
N_RPDO = 2
N_TPDO = 2
PDO_DISABLED = 0x80000000  # COB-ID bit 31: the PDO does not exist (CiA 301)
PDO_NO_RTR = 0x40000000  # COB-ID bit 30: no RTR allowed (TPDO; reserved in an RPDO)
PDO_EXTENDED = 0x20000000  # COB-ID bit 29: 29-bit CAN identifier (not supported here)
MASTER_NODE_ID = 127  # the node whose heartbeat the drive consumes by default (hil.codec.MASTER_NODE_ID)
#: reset values of the watchdogs (CiA 301 leaves them to the device; on here, so a reset never leaves the
#: valve unwatched): RPDO event timer 0x1400+n:05, consumer heartbeat 0x1016:01 (node 127, 3 master periods)
RPDO_EVENT_TIMER_MS = 100
CONSUMER_HEARTBEAT_MS = 300
PRODUCER_HEARTBEAT_MS = 100  # 0x1017 reset value (`drsc hil drive --heartbeat-ms` sets another)
#: 0x1006 communication cycle period: the range accepted (0 = none set: the scenario's period), us
CYCLE_PERIOD_MIN_US = 100
CYCLE_PERIOD_MAX_US = 100_000
#: TPDO transmission types supported (CiA 301): 0 synchronous acyclic, 1-240 every n-th SYNC,
#: 254/255 event-driven (inhibit time sub 3, event timer sub 5); 252/253 (RTR) are not
TPDO_TRANSMISSION_TYPES = (0, *range(1, 241), 254, 255)
RPDO_TRANSMISSION_TYPES = (*range(0, 241), 254, 255)

_TYPES = {
    "BOOLEAN": cod.BOOLEAN,
    "I8": cod.INTEGER8,
    "I16": cod.INTEGER16,
    "I32": cod.INTEGER32,
    "U8": cod.UNSIGNED8,
    "U16": cod.UNSIGNED16,
    "U32": cod.UNSIGNED32,
    "VSTR": cod.VISIBLE_STRING,
}
BITS = {"BOOLEAN": 1, "I8": 8, "I16": 16, "I32": 32, "U8": 8, "U16": 16, "U32": 32}


def map_entry(index: int, sub: int, bits: int) -> int:
    """A PDO mapping entry (CiA 301): index << 16 | sub << 8 | length in bits."""
    return (index << 16) | (sub << 8) | bits


DEFAULT_RPDO1_MAP = (map_entry(0x6040, 0, 16), map_entry(0x6300, 1, 16))
DEFAULT_TPDO1_MAP = (map_entry(0x6041, 0, 16), map_entry(0x6601, 1, 32), map_entry(0x6301, 1, 16))


@dataclass(frozen=True)
class Entry:
    """One variable: a VAR object (sub 0) or a sub-index of a RECORD/ARRAY.

    ``default`` is an int or a str; ``node_offset`` True means the default
    is ``$NODEID + default`` (a COB-ID). ``access``: ro, rw, const, wo.
    """

    sub: int
    name: str
    dtype: str
    access: str
    default: int | str = 0
    pdo: bool = False
    unit: str = ""
    node_offset: bool = False
    description: str = ""


@dataclass(frozen=True)
class Obj:
    """One object of the dictionary: VAR (one entry, sub 0), RECORD or ARRAY."""

    index: int
    name: str
    kind: str  # VAR | RECORD | ARRAY
    entries: tuple[Entry, ...]


def _var(index, name, dtype, access, default=0, pdo=False, unit="", description="", node_offset=False) -> Obj:
    return Obj(index, name, "VAR", (Entry(0, name, dtype, access, default, pdo, unit, node_offset, description),))


def _record(index, name, *entries, kind="RECORD") -> Obj:
    highest = max(e.sub for e in entries)
    sub0 = Entry(0, "Highest sub-index supported", "U8", "const" if kind == "RECORD" else "ro", highest)
    return Obj(index, name, kind, (sub0, *entries))


def _value_record(index, name, dtype, access, default=0, pdo=True, unit="", description="") -> Obj:
    """A CiA 408 value object: a record whose value is in sub-index 1."""
    return _record(index, name, Entry(1, name, dtype, access, default, pdo, unit, description=description))


def _rpdo_comm(n: int) -> Obj:
    cob = 0x200 + 0x100 * (n - 1)
    enabled = n == 1
    return _record(
        0x1400 + n - 1,
        f"RPDO{n} communication parameter",
        Entry(1, "COB-ID used by RPDO", "U32", "rw", cob if enabled else PDO_DISABLED | cob, node_offset=True),
        Entry(
            2,
            "Transmission type",
            "U8",
            "rw",
            1,
            description="0..240 synchronous (the data received last acts at the next SYNC), 254/255 at once",
        ),
        Entry(
            5,
            "Event timer",
            "U16",
            "rw",
            RPDO_EVENT_TIMER_MS,
            unit="ms",
            description="receive deadline: no RPDO for this long -> EMCY 0x8250, FAULT_HOLD (0 = off)",
        ),
    )


def _tpdo_comm(n: int) -> Obj:
    cob = 0x180 + 0x100 * (n - 1)
    enabled = n == 1
    return _record(
        0x1800 + n - 1,
        f"TPDO{n} communication parameter",
        Entry(1, "COB-ID used by TPDO", "U32", "rw", cob if enabled else PDO_DISABLED | cob, node_offset=True),
        Entry(
            2,
            "Transmission type",
            "U8",
            "rw",
            1,
            description="0 on the next SYNC after a change, 1..240 every n-th SYNC, 254/255 on a change",
        ),
        Entry(3, "Inhibit time", "U16", "rw", 0, unit="100 us"),
        Entry(5, "Event timer", "U16", "rw", 0, unit="ms"),
        Entry(6, "SYNC start value", "U8", "rw", 0),
    )


def _mapping(index: int, name: str, default: tuple[int, ...]) -> Obj:
    entries = [Entry(0, "Number of mapped objects", "U8", "rw", len(default))]
    for i in range(1, 9):
        entries.append(Entry(i, f"Mapped object {i}", "U32", "rw", default[i - 1] if i <= len(default) else 0))
    return Obj(index, name, "RECORD", tuple(entries))


OBJECTS: tuple[Obj, ...] = (
    # ---------------------------------------------------------------- CiA 301 communication profile
    _var(0x1000, "Device type", "U32", "ro", DEVICE_TYPE),
    _var(0x1001, "Error register", "U8", "ro", 0, pdo=True),
    _var(0x1005, "COB-ID SYNC", "U32", "rw", 0x80, description="bit 30 = 0: this device consumes SYNC"),
    _var(
        0x1006,
        "Communication cycle period",
        "U32",
        "rw",
        0,
        unit="us",
        description="0 (the scenario's period) or 100..100000: lockstep, the plant advances this per SYNC",
    ),
    _var(0x1008, "Manufacturer device name", "VSTR", "const", "drsc_rt axis drive emulator"),
    _var(0x100A, "Manufacturer software version", "VSTR", "const", "drsc_rt hil 3"),
    _var(0x1014, "COB-ID EMCY", "U32", "rw", 0x80, description="bit 31 = 0: EMCY exists", node_offset=True),
    _record(
        0x1016,
        "Consumer heartbeat time",
        Entry(
            1,
            "Consumer heartbeat time 1",
            "U32",
            "rw",
            MASTER_NODE_ID << 16 | CONSUMER_HEARTBEAT_MS,
            description="node id << 16 | time in ms; no heartbeat for this long -> EMCY 0x8130, FAULT_HOLD",
        ),
        kind="ARRAY",
    ),
    _var(0x1017, "Producer heartbeat time", "U16", "rw", PRODUCER_HEARTBEAT_MS, unit="ms"),
    _record(
        0x1018,
        "Identity object",
        Entry(1, "Vendor-ID", "U32", "ro", 0),
        Entry(2, "Product code", "U32", "ro", PRODUCT_CODE),
        Entry(3, "Revision number", "U32", "ro", REVISION_NUMBER),
        Entry(4, "Serial number", "U32", "ro", 0),
    ),
    _record(
        0x1029,
        "Error behavior",
        Entry(
            1,
            "Communication error",
            "U8",
            "rw",
            0,
            description="NMT state on a heartbeat or RPDO timeout: 0 pre-operational, 1 no change, 2 stopped",
        ),
        kind="ARRAY",
    ),
    *(_rpdo_comm(n) for n in range(1, N_RPDO + 1)),
    _mapping(0x1600, "RPDO1 mapping parameter", DEFAULT_RPDO1_MAP),
    _mapping(0x1601, "RPDO2 mapping parameter", ()),
    *(_tpdo_comm(n) for n in range(1, N_TPDO + 1)),
    _mapping(0x1A00, "TPDO1 mapping parameter", DEFAULT_TPDO1_MAP),
    _mapping(0x1A01, "TPDO2 mapping parameter", ()),
    # ---------------------------------------------------------------- CiA 408 device profile
    _var(
        0x6040,
        "Control word",
        "U16",
        "rw",
        0,
        pdo=True,
        description="bit 0 D disable, 1 H hold, 2 M device mode active, 3 R reset fault (rising edge)",
    ),
    _var(
        0x6041,
        "Status word",
        "U16",
        "ro",
        0,
        pdo=True,
        description="bits 0-3 D H M R (state), 10 limit touched, 11 control deviation",
    ),
    _var(0x6042, "Device mode", "I8", "rw", 1, description="1 = setpoint input via the bus (the only one here)"),
    _var(
        0x6043,
        "Device control mode",
        "I8",
        "rw",
        2,
        description="1 spool position open loop, 2 spool position closed loop (others refused)",
    ),
    _value_record(0x6300, "Spool position setpoint", "I16", "rw", 0, unit="16384 = 100 %"),
    _value_record(0x6301, "Spool position actual", "I16", "ro", 0, unit="16384 = 100 %"),
    _value_record(0x6314, "Spool position hold setpoint", "I16", "rw", 0, pdo=False, unit="16384 = 100 %"),
    _value_record(0x6601, "Axis position actual", "I32", "ro", 0, unit="0.1 um"),
)

DESCRIPTION = "Emulated hydraulic axis drive of drsc_rt (hil/): CiA 301 + CiA 408 spool position control"


def find(index: int) -> Obj | None:
    for obj in OBJECTS:
        if obj.index == index:
            return obj
    return None


def entry(index: int, sub: int) -> Entry | None:
    """The description of ``index:sub``, or None."""
    obj = find(index)
    if obj is None:
        return None
    for e in obj.entries:
        if e.sub == sub:
            return e
    return None


def _make_var(e: Entry, index: int, node_id: int | None) -> cod.ODVariable:
    var = cod.ODVariable(e.name, index, e.sub)
    var.data_type = _TYPES[e.dtype]
    var.access_type = e.access
    var.pdo_mappable = e.pdo
    var.unit = e.unit
    var.description = e.description
    if e.node_offset:
        var.default_raw = f"$NODEID+0x{e.default:X}"
        var.relative = True
        var.default = e.default + (node_id or 0)
    elif e.dtype == "VSTR":
        var.default = e.default
        var.default_raw = e.default
    elif (0x1600 <= index < 0x1800 or 0x1A00 <= index < 0x1C00) and e.sub:
        var.default = int(e.default)
        var.default_raw = f"0x{int(e.default):08X}"  # a mapping entry in 8 hex digits (eds-utils reads no other)
    else:
        var.default = int(e.default)
        var.default_raw = f"0x{int(e.default):X}" if e.dtype.startswith("U") and int(e.default) > 9 else str(e.default)
    return var


def build_od(node_id: int | None = None) -> canopen.ObjectDictionary:
    """The object dictionary as canopen objects, node-id relative defaults resolved for ``node_id``."""
    od = canopen.ObjectDictionary()
    od.node_id = node_id
    info = od.device_information
    info.vendor_name = "drsc_rt"
    info.vendor_number = 0
    info.product_name = "DRSC emulated axis drive"
    info.product_number = PRODUCT_CODE
    info.revision_number = REVISION_NUMBER
    info.order_code = "hil"
    info.simple_boot_up_master = False
    info.simple_boot_up_slave = True
    info.granularity = 8
    info.dynamic_channels_supported = False
    info.group_messaging = False
    info.nr_of_RXPDO = N_RPDO
    info.nr_of_TXPDO = N_TPDO
    info.LSS_supported = False
    info.allowed_baudrates = {125e3, 250e3, 500e3, 1000e3}
    for obj in OBJECTS:
        if obj.kind == "VAR":
            od.add_object(_make_var(obj.entries[0], obj.index, node_id))
            continue
        cont = cod.ODRecord(obj.name, obj.index) if obj.kind == "RECORD" else cod.ODArray(obj.name, obj.index)
        for e in obj.entries:
            cont.add_member(_make_var(e, obj.index, node_id))
        od.add_object(cont)
    return od
