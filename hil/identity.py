"""The identity and defaults of the device to emulate: ``--identity VENDOR:PRODUCT:REVISION`` or the user's EDS/DCF.

A PLC project (CODESYS, TwinCAT) checks 0x1018 at boot against the device
it was configured for; ``drsc hil drive --identity`` or ``--eds`` make the
emulated drive answer as that device will (CiA 301 7.5.2.21: vendor-ID,
product code, revision number, serial number).

``eds_defaults(path)`` reads an EDS or DCF with canopen's importer and
returns the identity it describes and the reset values of the objects this
emulator has: the communication objects (0x1005, 0x1006, 0x1014, 0x1016,
0x1017, 0x1029, the PDO parameters and mappings of RPDO1/2 and TPDO1/2) and
0x6042, 0x6043, 0x6314:01; DriveNode checks each as an SDO write in
pre-operational would be. Refused, in one line: a file canopen cannot read,
a device type that is not CiA 408, more PDOs enabled than the emulator has,
a default the emulator refuses (a PDO mapping of an object it does not
have, an unsupported transmission type). Objects of the file the emulator
does not have are listed by ``not_emulated`` (an SDO to them aborts
0x06020000 as it would on a device without them).

Not RT-safe (configuration time).
"""

from __future__ import annotations

from hil import od as OD
from hil.drive import Identity
from hil.errors import HilError

__all__ = ["parse_identity", "eds_defaults", "not_emulated"]

_IDENTITY_HELP = "give VENDOR:PRODUCT:REVISION, three integers 0..0xFFFFFFFF (0x.. allowed), e.g. 0x40:0x408:0x10000"
#: objects whose default a user's EDS may set here (the rest of od.py is live state or read-only)
_TAKEN = (0x1005, 0x1006, 0x1014, 0x1016, 0x1017, 0x1029, 0x6042, 0x6043, 0x6314)
_PDO_RANGES = ((0x1400, 0x1600), (0x1600, 0x1800), (0x1800, 0x1A00), (0x1A00, 0x1C00))


def parse_identity(text: str, base: Identity | None = None) -> Identity:
    """``"0x40:0x408:0x10000"`` -> Identity (the serial number from ``base``); a one-line HilError otherwise."""
    parts = text.split(":")
    if len(parts) != 3:
        raise HilError(f"--identity {text!r}: {_IDENTITY_HELP}")
    try:
        vendor, product, revision = (int(p.strip(), 0) for p in parts)
        return Identity(vendor, product, revision, base.serial if base else 0)
    except ValueError:
        raise HilError(f"--identity {text!r}: {_IDENTITY_HELP}") from None


def _read(path: str):
    import canopen

    try:
        return canopen.import_od(path)
    except FileNotFoundError:
        raise HilError(f"--eds {path}: no such file") from None
    except Exception as exc:  # noqa: BLE001 - canopen's importer raises anything from configparser to KeyError
        message = " ".join(str(exc).split()) or type(exc).__name__
        raise HilError(f"--eds {path}: canopen cannot read it as an EDS/DCF ({message})") from None


def _default(var):
    """The value an EDS/DCF gives a variable: ParameterValue (DCF) before DefaultValue; node-relative kept as text."""
    if getattr(var, "relative", False) and isinstance(var.default_raw, str) and "$NODEID" in var.default_raw.upper():
        raw = var.default_raw.upper().replace(" ", "")
        offset = raw.replace("$NODEID", "").strip("+") or "0"
        return f"$NODEID+{int(offset, 0)}"
    return var.value if var.value is not None else var.default


def eds_defaults(path: str) -> tuple[Identity, dict]:
    """The identity and the reset values (``(index, sub) -> value``) of the device an EDS/DCF describes."""
    import canopen.objectdictionary as cod

    od = _read(path)
    info = od.device_information

    def sub_value(index, sub, fallback):
        if index in od and isinstance(od[index], (cod.ODRecord, cod.ODArray)) and sub in od[index]:
            v = _default(od[index][sub])
            if isinstance(v, int):
                return v
        return fallback if fallback is not None else 0

    if 0x1000 in od and isinstance(od[0x1000], cod.ODVariable) and od[0x1000].default is not None:
        profile = int(od[0x1000].default) & 0xFFFF
        if profile != OD.DEVICE_TYPE & 0xFFFF:
            raise HilError(
                f"--eds {path}: device type 0x{int(od[0x1000].default):08X} is of CiA {profile}, this emulator is a "
                f"CiA {OD.DEVICE_TYPE & 0xFFFF} (fluid power) device"
            )
    identity = Identity(
        sub_value(0x1018, 1, info.vendor_number),
        sub_value(0x1018, 2, info.product_number),
        sub_value(0x1018, 3, info.revision_number),
        sub_value(0x1018, 4, 0),
    )
    defaults: dict = {}
    for index in od:
        obj = od[index]
        pdo = any(lo <= index < hi for lo, hi in _PDO_RANGES)
        if not pdo and index not in _TAKEN:
            continue
        if pdo and OD.find(index) is None:  # a PDO beyond RPDO2/TPDO2: refused if it is enabled by default
            if index < 0x1600 or 0x1800 <= index < 0x1A00:
                cob = _default(obj[1]) if not isinstance(obj, cod.ODVariable) and 1 in obj else None
                if isinstance(cob, str) or (isinstance(cob, int) and not cob & OD.PDO_DISABLED):
                    kind = "RPDO" if index < 0x1600 else "TPDO"
                    raise HilError(
                        f"--eds {path}: {kind}{(index & 0x1FF) + 1} (0x{index:04X}) is enabled by default; this "
                        f"emulator has RPDO1-{OD.N_RPDO} and TPDO1-{OD.N_TPDO}"
                    )
            continue
        members = [obj] if isinstance(obj, cod.ODVariable) else [obj[s] for s in obj.subindices]
        for var in members:
            e = OD.entry(index, var.subindex)
            if e is None or e.access in ("ro", "const"):
                continue
            value = _default(var)
            if value is None:
                continue
            defaults[(index, var.subindex)] = value
    return identity, defaults


def not_emulated(path: str) -> list[int]:
    """Indices of the objects an EDS/DCF has that this emulator does not (an SDO to them aborts 0x06020000)."""
    od = _read(path)
    return sorted(index for index in od if OD.find(index) is None)
