"""CANopen frames of the emulated hydraulic axis drive: pure encode/decode, no bus.

The layout follows CANopen (CiA 301) with the CiA 408 fluid-power profile as
the model. Node ids n = 1..127; one drive node per axis.

====================  =========  ===  ==========================================================
frame                 COB-ID     DLC  payload (little endian)
====================  =========  ===  ==========================================================
NMT                   0x000      2    u8 command (0x01 start, 0x02 stop, 0x80 pre-op,
                                      0x81 reset node, 0x82 reset comm.), u8 node id (0 = all)
SYNC                  0x080      1    u8 SYNC counter 1..240 (CiA 301 0x1019 = 240), from the
                                      controller each period
EMCY                  0x080+n    8    u16 error code (0x1000 generic, 0x8210 PDO length,
                                      0x6320 setpoint out of range, 0x8130 heartbeat/life guard),
                                      u8 error register (0x1001), u8 SYNC counter, 4 bytes zero
TPDO1 drive -> ctrl   0x180+n    7    i32 axis position actual (0x6601), 1 count = 0.1 um;
                                      u16 status word (0x6041); u8 SYNC counter this answers
RPDO1 ctrl -> drive   0x200+n    5    u16 control word (0x6040); i16 spool setpoint (0x6300),
                                      1 count = 0.01 % of the valve's full command, range
                                      -10000..+10000 (= -100..+100 % = -5..+5 V for the
                                      Table 1 valve, 0.5 mV per count); u8 SYNC counter
SDO tx / rx           0x580+n /  8    CiA 301 expedited SDO (served by canopen's LocalNode)
                      0x600+n
heartbeat             0x700+n    1    u8 NMT state (0x00 boot-up, 0x04 stopped,
                                      0x05 operational, 0x7F pre-operational)
====================  =========  ===  ==========================================================

Control word (0x6040), in the spirit of CiA 408's device control bits:
bit 0 ENABLE (leave DISABLED for HOLD), bit 1 ACTIVE (HOLD -> ACTIVE: the
setpoint drives the spool), bit 3 FAULT_RESET (FAULT_HOLD -> HOLD on a rising
edge). Status word (0x6041): bit 0 ENABLED, bit 1 ACTIVE, bit 3 FAULT,
bit 8 COMMAND_REJECTED (the last RPDO was refused), bit 11 the CiA 408
"control deviation" bit (position out of the stroke window).

Drive states (CiA 408 spirit): DISABLED (spool centred) -> HOLD (hold
setpoint 0x6314, spool centred by default) -> ACTIVE (spool follows 0x6300)
and FAULT_HOLD (hold setpoint; entered with an EMCY; left by FAULT_RESET).

Scaling and rounding (the same functions run in the drive, the controller
and the reference simulation, so the HIL run and the simulation see the
same numbers): ``position_counts(x_mm) = floor(x_mm / 1e-4 + 0.5)`` and back
``counts * 1e-4`` mm; ``setpoint_counts(y_v, lsb_v) = floor(y_v / lsb_v + 0.5)``
clamped to +/-10000, and back ``counts * lsb_v`` V with
``lsb_v = full_scale_v / 10000``.

Every encoder writes into a caller-owned, preallocated ``bytearray`` with
``struct.pack_into`` (RT-safe: no allocation besides Python's small ints);
decoders read with ``unpack_from`` and return plain tuples. A decoder never
raises on a frame of the right length; frames of the wrong length are the
caller's to reject (``*_DLC`` constants).
"""

from __future__ import annotations

import math
import struct

__all__ = [
    "COB_NMT",
    "COB_SYNC",
    "COB_EMCY",
    "COB_TPDO1",
    "COB_RPDO1",
    "COB_SDO_TX",
    "COB_SDO_RX",
    "COB_HEARTBEAT",
    "POSITION_LSB_MM",
    "SETPOINT_FULL_SCALE",
    "SYNC_COUNTER_MAX",
    "frame_bits",
    "bus_load",
]

# ----------------------------------------------------------------- COB-IDs
COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080  # + node id
COB_TPDO1 = 0x180  # + node id
COB_RPDO1 = 0x200  # + node id
COB_SDO_TX = 0x580  # + node id (server -> client)
COB_SDO_RX = 0x600  # + node id (client -> server)
COB_HEARTBEAT = 0x700  # + node id

FUNCTION_MASK = 0x780  # COB-ID = function code | node id
NODE_MASK = 0x07F

# ----------------------------------------------------------------- NMT
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82

STATE_BOOTUP = 0x00
STATE_STOPPED = 0x04
STATE_OPERATIONAL = 0x05
STATE_PRE_OPERATIONAL = 0x7F

# ----------------------------------------------------------------- CiA 408-style words
CW_ENABLE = 0x0001
CW_ACTIVE = 0x0002
CW_FAULT_RESET = 0x0008

SW_ENABLED = 0x0001
SW_ACTIVE = 0x0002
SW_FAULT = 0x0008
SW_COMMAND_REJECTED = 0x0100
SW_CONTROL_DEVIATION = 0x0800

DRIVE_DISABLED = 0
DRIVE_HOLD = 1
DRIVE_ACTIVE = 2
DRIVE_FAULT_HOLD = 3
DRIVE_STATE_NAMES = {
    DRIVE_DISABLED: "disabled",
    DRIVE_HOLD: "hold",
    DRIVE_ACTIVE: "active",
    DRIVE_FAULT_HOLD: "fault-hold",
}

# ----------------------------------------------------------------- EMCY error codes (CiA 301 / 408)
EMCY_NO_ERROR = 0x0000
EMCY_GENERIC = 0x1000
EMCY_SETPOINT_RANGE = 0x6320  # software: parameter (setpoint) out of range
EMCY_HEARTBEAT = 0x8130  # life guard / heartbeat error
EMCY_PDO_LENGTH = 0x8210  # PDO not processed due to length error
EMCY_TEXT = {
    EMCY_NO_ERROR: "error reset / no error",
    EMCY_GENERIC: "generic error",
    EMCY_SETPOINT_RANGE: "spool setpoint out of range",
    EMCY_HEARTBEAT: "heartbeat / life guard error",
    EMCY_PDO_LENGTH: "RPDO not processed: length error",
}
ERROR_REGISTER_GENERIC = 0x01

# ----------------------------------------------------------------- scaling
POSITION_LSB_MM = 1e-4  # one position count, mm (0.1 um)
SETPOINT_FULL_SCALE = 10000  # setpoint counts for 100 % of the valve's full command
SYNC_COUNTER_MAX = 240  # SYNC counter runs 1..240 (CiA 301 synchronous counter overflow value)
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1

# ----------------------------------------------------------------- frame layouts
SYNC_DLC = 1
NMT_DLC = 2
HEARTBEAT_DLC = 1
EMCY_DLC = 8
TPDO1_DLC = 7
RPDO1_DLC = 5

_SYNC = struct.Struct("<B")
_NMT = struct.Struct("<BB")
_HEARTBEAT = struct.Struct("<B")
_EMCY = struct.Struct("<HBB4x")
_TPDO1 = struct.Struct("<iHB")
_RPDO1 = struct.Struct("<HhB")
assert _TPDO1.size == TPDO1_DLC and _RPDO1.size == RPDO1_DLC and _EMCY.size == EMCY_DLC


def next_sync_counter(counter: int) -> int:
    """The SYNC counter after ``counter`` (1..240, wrapping to 1). RT-safe."""
    return 1 if counter >= SYNC_COUNTER_MAX else counter + 1


def sync_gap(previous: int, current: int) -> int:
    """How many SYNC periods lie from counter ``previous`` to ``current`` (1 = consecutive). RT-safe."""
    return (current - previous) % SYNC_COUNTER_MAX or SYNC_COUNTER_MAX


# ----------------------------------------------------------------- scaling functions
def position_counts(x_mm: float) -> int:
    """Position (mm) -> TPDO counts (0.1 um), rounded half up, saturated to int32. RT-safe."""
    if not math.isfinite(x_mm):
        return INT32_MAX  # a non-finite reading becomes an out-of-stroke value, never a crash
    c = math.floor(x_mm / POSITION_LSB_MM + 0.5)
    return INT32_MIN if c < INT32_MIN else (INT32_MAX if c > INT32_MAX else c)


def position_mm(counts: int) -> float:
    """TPDO counts -> position, mm. RT-safe."""
    return counts * POSITION_LSB_MM


def setpoint_lsb_v(full_scale_v: float) -> float:
    """Volts per setpoint count for a valve whose full command (100 %) is ``full_scale_v``."""
    return full_scale_v / SETPOINT_FULL_SCALE


def setpoint_counts(y_v: float, lsb_v: float) -> int:
    """Valve command (V) -> RPDO counts, rounded half up, clamped to +/-10000. RT-safe.

    A non-finite command becomes 0 (spool centred): the controller's kernel
    never outputs one, this is the codec's own guard.
    """
    if not math.isfinite(y_v):
        return 0
    c = math.floor(y_v / lsb_v + 0.5)
    return -SETPOINT_FULL_SCALE if c < -SETPOINT_FULL_SCALE else (SETPOINT_FULL_SCALE if c > SETPOINT_FULL_SCALE else c)


def setpoint_v(counts: int, lsb_v: float) -> float:
    """RPDO counts -> valve command, V. RT-safe."""
    return counts * lsb_v


# ----------------------------------------------------------------- encoders (into preallocated buffers)
def encode_sync(buf: bytearray, counter: int) -> None:
    _SYNC.pack_into(buf, 0, counter)


def encode_nmt(buf: bytearray, command: int, node_id: int) -> None:
    _NMT.pack_into(buf, 0, command, node_id)


def encode_heartbeat(buf: bytearray, state: int) -> None:
    _HEARTBEAT.pack_into(buf, 0, state)


def encode_emcy(buf: bytearray, error_code: int, error_register: int, sync_counter: int) -> None:
    _EMCY.pack_into(buf, 0, error_code, error_register, sync_counter)


def encode_tpdo1(buf: bytearray, position_counts_: int, status_word: int, sync_counter: int) -> None:
    _TPDO1.pack_into(buf, 0, position_counts_, status_word, sync_counter)


def encode_rpdo1(buf: bytearray, control_word: int, setpoint_counts_: int, sync_counter: int) -> None:
    _RPDO1.pack_into(buf, 0, control_word, setpoint_counts_, sync_counter)


# ----------------------------------------------------------------- decoders
def decode_sync(data) -> int:
    """SYNC counter, or 0 for a SYNC without counter (DLC 0)."""
    return _SYNC.unpack_from(data, 0)[0] if len(data) >= SYNC_DLC else 0


def decode_nmt(data) -> tuple[int, int]:
    return _NMT.unpack_from(data, 0)


def decode_heartbeat(data) -> int:
    return _HEARTBEAT.unpack_from(data, 0)[0]


def decode_emcy(data) -> tuple[int, int, int]:
    """(error code, error register, SYNC counter)."""
    return _EMCY.unpack_from(data, 0)


def decode_tpdo1(data) -> tuple[int, int, int]:
    """(position counts, status word, SYNC counter)."""
    return _TPDO1.unpack_from(data, 0)


def decode_rpdo1(data) -> tuple[int, int, int]:
    """(control word, setpoint counts, SYNC counter)."""
    return _RPDO1.unpack_from(data, 0)


# ----------------------------------------------------------------- bus load
def frame_bits(dlc: int, worst_case_stuffing: bool = False, extended_id: bool = False) -> int:
    """Bits on the wire of one classic CAN data frame with ``dlc`` data bytes, interframe space included.

    Standard (11-bit) id: 47 + 8 dlc bits (SOF 1, id 11, RTR 1, IDE 1, r0 1,
    DLC 4, data 8 dlc, CRC 15, CRC delimiter 1, ACK 2, EOF 7, IFS 3): 111 for
    8 bytes. Bit stuffing applies to the 34 + 8 dlc bits from SOF to the end
    of the CRC; the worst case adds floor((34 + 8 dlc - 1) / 4) bits: 135 for
    8 bytes. (Extended 29-bit id: 67 + 8 dlc, stuffed region 54 + 8 dlc.)
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN frames carry 0..8 data bytes, not {dlc}")
    fixed, stuffed = (67, 54) if extended_id else (47, 34)
    bits = fixed + 8 * dlc
    if worst_case_stuffing:
        bits += (stuffed + 8 * dlc - 1) // 4
    return bits


def cycle_frames(n_drives: int) -> list[int]:
    """DLCs of the frames of one control period: a SYNC, then one TPDO1 and one RPDO1 per drive."""
    return [SYNC_DLC] + [TPDO1_DLC, RPDO1_DLC] * n_drives


def bus_load(dlcs, period_s: float, bitrate_bit_s: float = 1e6) -> dict:
    """Bits per period and bus load (%) of the frames ``dlcs`` sent once per ``period_s``.

    Returns ``{"bits": nominal, "bits_worst": worst-case stuffing,
    "percent": ..., "percent_worst": ...}``.
    """
    bits = sum(frame_bits(d) for d in dlcs)
    worst = sum(frame_bits(d, True) for d in dlcs)
    per_s = period_s * bitrate_bit_s
    return {"bits": bits, "bits_worst": worst, "percent": 100.0 * bits / per_s, "percent_worst": 100.0 * worst / per_s}
