"""What a CiA 408 drive that is not ours has: its objects (probed, or from its EDS/DCF) and its position unit.

``configure`` (hil/commissioning.py) writes (or, the EMCY COB-ID 0x1014, reads)
only standard objects. Of those, the mandatory ones (``MANDATORY``) must be there; the optional ones
(``OPTIONAL``) may be missing: a write aborted with CiA 301's "object does
not exist" (0x06020000) or "sub-index does not exist" (0x06090011), or an
EDS/DCF (``--drive-eds``) that does not list them, and the controller does
what ``OPTIONAL`` says instead, in one warning line per node.

The axis position 0x6601:01 is counted in the unit the drive says, where it
has CiA 408's unit and prefix sub-objects of the value record (0x6601:02
unit, CiA 303-2 code 0x01 = metre; 0x6601:03 prefix, a power of ten, INT8:
-7 = 0.1 um); else in ``--position-unit`` (``POSITION_UNITS``, default
0.1um, the emulated drive's).
"""

from __future__ import annotations

from hil.errors import HilError, NodeError

__all__ = [
    "ABORT_NO_OBJECT",
    "ABORT_NO_SUB",
    "MANDATORY",
    "OPTIONAL",
    "POSITION_UNITS",
    "DEFAULT_POSITION_UNIT",
    "eds_objects",
    "position_unit",
    "unit_of_prefix",
]

ABORT_NO_OBJECT = 0x06020000  # CiA 301 SDO abort: object does not exist in the object dictionary
ABORT_NO_SUB = 0x06090011  # CiA 301 SDO abort: sub-index does not exist
ABSENT = frozenset({ABORT_NO_OBJECT, ABORT_NO_SUB})

#: (index, sub) the controller cannot do without, and their names (a drive without one is refused, exit 2)
MANDATORY = {
    (0x1000, 0): "device type",
    (0x1018, 1): "identity",
    (0x1400, 1): "RPDO1 communication parameter",
    (0x1600, 0): "RPDO1 mapping",
    (0x1800, 1): "TPDO1 communication parameter",
    (0x1A00, 0): "TPDO1 mapping",
    (0x6040, 0): "control word",
    (0x6041, 0): "status word",
    (0x6300, 1): "spool position setpoint",
    (0x6301, 1): "spool position actual",
    (0x6601, 1): "axis position actual",
}

#: the optional objects: key -> ((index, sub) configure writes or reads, name, what the controller does without it)
OPTIONAL = {
    "0x1014": (
        (0x1014, 0),
        "EMCY COB-ID",
        "the drive's EMCY (listened for at 0x80 + node id, CiA 301's default) cannot be verified nor read back: "
        "an EMCY switched off is not noticed; its status word in each TPDO still is",
    ),
    "0x1029": (
        (0x1029, 1),
        "error behaviour",
        "on a communication error the drive reacts as its own default says (CiA 301 leaves it to the device "
        "without 0x1029), not necessarily by going pre-operational; the master's safe stop is unchanged",
    ),
    "0x1401": (
        (0x1401, 1),
        "RPDO2",
        "no RPDO2 to switch off nor to read back (the run uses RPDO1 only: nothing is lost)",
    ),
    "0x1801": (
        (0x1801, 1),
        "TPDO2",
        "no TPDO2 to switch off nor to read back (the run uses TPDO1 only: nothing is lost)",
    ),
    "0x6314": (
        (0x6314, 1),
        "hold setpoint",
        "the hold setpoint cannot be set to 0 nor verified: the safe stop commands DISABLED (the valve's "
        "fail-safe spool position) instead of HOLD, and until the run starts the drive holds on its own "
        "hold setpoint",
    ),
}

#: --position-unit: name -> mm per count of 0x6601:01, and the CiA 408 prefix (power of ten of a metre) it is
POSITION_UNITS = {
    "nm": (1e-6, -9),
    "0.01um": (1e-5, -8),
    "0.1um": (1e-4, -7),
    "um": (1e-3, -6),
    "0.01mm": (1e-2, -5),
    "0.1mm": (1e-1, -4),
    "mm": (1.0, -3),
}
DEFAULT_POSITION_UNIT = "0.1um"  # the emulated drive's (hil/codec.py POSITION_LSB_MM)
UNIT_METRE = 0x01  # CiA 303-2 physical unit code of the metre


def position_unit(name: str) -> tuple[str, float]:
    """``--position-unit`` value -> (name, mm per count); one-line HilError naming the units allowed."""
    key = name.strip().replace("µ", "u")
    if key not in POSITION_UNITS:
        raise HilError(f"position unit {name!r}: one of {', '.join(POSITION_UNITS)}")
    return key, POSITION_UNITS[key][0]


def unit_of_prefix(node_id: int, unit: int, prefix: int) -> tuple[str, float]:
    """The drive's 0x6601:02 unit and 0x6601:03 prefix -> (name, mm per count); NodeError where not a length
    this controller knows (a metre with a prefix of -9..-3)."""
    if unit != UNIT_METRE:
        raise NodeError(
            f"node {node_id}: 0x6601:02 (position unit) is 0x{unit:02X}, not 0x01 (metre, CiA 303-2): "
            "the axis position is not a length this controller can use"
        )
    for name, (lsb, p) in POSITION_UNITS.items():
        if p == prefix:
            return name, lsb
    raise NodeError(
        f"node {node_id}: 0x6601:03 (position prefix) is {prefix}, not one of -9..-3 ({', '.join(POSITION_UNITS)})"
    )


def eds_objects(path: str, node_id: int) -> frozenset:
    """The (index, sub) an EDS/DCF lists, read with canopen's own parser (a plain variable is sub 0).

    One-line HilError when the file cannot be read or lacks a mandatory object.
    """
    import canopen

    try:
        od = canopen.objectdictionary.import_od(path, node_id)
    except Exception as exc:  # noqa: BLE001 - a missing file, a parse error: one line naming the file
        raise HilError(f"--drive-eds {path}: cannot be read as an EDS/DCF ({' '.join(str(exc).split())})") from None
    have = set()
    for obj in od.values():
        if isinstance(obj, canopen.objectdictionary.ODVariable):
            have.add((obj.index, 0))
        else:
            have.update((obj.index, sub) for sub in obj.subindices)
    lacking = [f"0x{i:04X}:{s:02X} ({what})" for (i, s), what in MANDATORY.items() if (i, s) not in have]
    if lacking:
        raise HilError(f"--drive-eds {path}: node {node_id} lacks mandatory object(s) {', '.join(lacking)}")
    return frozenset(have)
