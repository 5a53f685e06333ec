"""CANopen frames of the emulated hydraulic axis drive (CiA 301 + CiA 408): pure encode/decode, no bus.

Node ids n = 1..127; one drive node per axis; the controller is a node too
(``MASTER_NODE_ID`` by default) and produces SYNC and its heartbeat.

====================  =========  ===  ==========================================================
frame                 COB-ID     DLC  payload (little endian)
====================  =========  ===  ==========================================================
NMT                   0x000      2    u8 command (0x01 start, 0x02 stop, 0x80 pre-op,
                                      0x81 reset node, 0x82 reset comm.), u8 node id (0 = all)
SYNC                  0x080      1    u8 SYNC counter 1..240 (CiA 301: the producer's 0x1019 =
                                      240 puts it in the frame); DLC 0 without counter
EMCY                  0x080+n    8    u16 error code, u8 error register (0x1001), 5 bytes zero
TPDO1 drive -> ctrl   0x180+n    8    u16 status word 0x6041, i32 axis position actual 0x6601:01
                                      (0.1 um), i16 spool position actual 0x6301:01
RPDO1 ctrl -> drive   0x200+n    4    u16 control word 0x6040, i16 spool setpoint 0x6300:01
SDO tx / rx           0x580+n /  8    CiA 301 SDO (served by hil/sdo_server.py)
                      0x600+n
heartbeat             0x700+n    1    u8 NMT state (0x00 boot-up, 0x04 stopped,
                                      0x05 operational, 0x7F pre-operational)
====================  =========  ===  ==========================================================

PDOs carry no counter of their own: a TPDO belongs to the cycle of the SYNC
it follows (CiA 301 synchronous transmission type 1), and the controller
takes it only until its deadline; an RPDO received between SYNC k and
SYNC k+1 acts from SYNC k+1 on.

Control word 0x6040 (CiA 408 device control, low bits R M H D): bit 0 D
(disable), bit 1 H (hold), bit 2 M (device mode active), bit 3 R (reset
fault, rising edge). 0x1 DISABLED, 0x3 HOLD, 0x7 ACTIVE; 0xB = HOLD with
the reset bit.

Status word 0x6041, bits 0-3 R M H D (bit 3 R = ready, i.e. no fault):
NOT_READY 0000, INIT 1000, DISABLED 1001, HOLD 1011, ACTIVE 1111,
FAULT_DISABLED 0001, FAULT_HOLD 0011, FAULT_REACTION 0111; bit 10 limit
touched (a setpoint beyond 100 % was limited), bit 11 control deviation.

Scaling and rounding (the same functions run in the drive, the controller
and the reference simulation, so the HIL run and the simulation see the
same numbers): ``position_counts(x_mm) = floor(x_mm / 1e-4 + 0.5)`` and back
``counts * 1e-4`` mm; ``setpoint_counts(y_v, lsb_v) = floor(y_v / lsb_v + 0.5)``
clamped to +/-16384 (CiA 408: 16384 = 100 %), and back ``counts * lsb_v`` V
with ``lsb_v = full_scale_v / 16384``: the scenario's ``command_max_v`` is
the valve's 100 %.

Every encoder writes into a caller-owned, preallocated ``bytearray`` with
``struct.pack_into`` (RT-safe: no allocation besides Python's small ints);
decoders read with ``unpack_from`` and return plain tuples. A decoder never
raises on a frame of the right length; frames of the wrong length are the
caller's to reject (``*_DLC`` constants).
"""

from __future__ import annotations

import struct

from drsc_rt.quantise import INT32_MAX, INT32_MIN, to_counts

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
COB_TPDO2 = 0x280  # + node id
COB_RPDO1 = 0x200  # + node id
COB_RPDO2 = 0x300  # + node id
COB_SDO_TX = 0x580  # + node id (server -> client)
COB_SDO_RX = 0x600  # + node id (client -> server)
COB_HEARTBEAT = 0x700  # + node id

MASTER_NODE_ID = 127  # the controller's own node id (heartbeat 0x77F), by default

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
NMT_STATE_NAMES = {
    STATE_BOOTUP: "boot-up",
    STATE_STOPPED: "stopped",
    STATE_OPERATIONAL: "operational",
    STATE_PRE_OPERATIONAL: "pre-operational",
}

# ----------------------------------------------------------------- CiA 408 device control
CW_D = 0x0001  # disable (leave INIT)
CW_H = 0x0002  # hold
CW_M = 0x0004  # device mode active
CW_R = 0x0008  # reset fault, rising edge
CW_DISABLED = CW_D
CW_HOLD = CW_D | CW_H
CW_ACTIVE = CW_D | CW_H | CW_M
CW_RESET_HOLD = CW_R | CW_HOLD

SW_STATE_MASK = 0x000F
SW_LIMIT_TOUCHED = 0x0400  # bit 10
SW_CONTROL_DEVIATION = 0x0800  # bit 11

# device states: the status word's low bits R M H D
NOT_READY = 0b0000
INIT = 0b1000
DISABLED = 0b1001
HOLD = 0b1011
ACTIVE = 0b1111
FAULT_DISABLED = 0b0001
FAULT_HOLD = 0b0011
FAULT_REACTION = 0b0111
DEVICE_STATE_NAMES = {
    NOT_READY: "NOT_READY",
    INIT: "INIT",
    DISABLED: "DISABLED",
    HOLD: "HOLD",
    ACTIVE: "ACTIVE",
    FAULT_DISABLED: "FAULT_DISABLED",
    FAULT_HOLD: "FAULT_HOLD",
    FAULT_REACTION: "FAULT_REACTION",
}


def device_state_name(status_word: int) -> str:
    """The CiA 408 state the status word's bits 0-3 name ("0x5?" for a combination the profile has not)."""
    s = status_word & SW_STATE_MASK
    return DEVICE_STATE_NAMES.get(s, f"unknown 0x{s:X}")


# ----------------------------------------------------------------- EMCY error codes (CiA 301 / 408)
EMCY_NO_ERROR = 0x0000
EMCY_GENERIC = 0x1000
EMCY_HEARTBEAT = 0x8130  # life guard / heartbeat error
EMCY_CAN_ID_COLLISION = 0x8150  # CAN-ID collision: a second producer of one COB-ID
EMCY_PDO_LENGTH = 0x8210  # PDO not processed due to length error
EMCY_RPDO_TIMEOUT = 0x8250  # RPDO timeout
EMCY_TEXT = {
    EMCY_NO_ERROR: "error reset / no error",
    EMCY_GENERIC: "generic error",
    EMCY_HEARTBEAT: "heartbeat / life guard error",
    EMCY_CAN_ID_COLLISION: "CAN-ID collision",
    EMCY_PDO_LENGTH: "PDO not processed due to length error",
    EMCY_RPDO_TIMEOUT: "RPDO timeout",
}
#: CiA 301's error code classes (table 21): (code, mask, label), the first match names a code not in EMCY_TEXT;
#: the same classes as canopen.emcy.EmcyError.DESCRIPTIONS, with CiA 301's sub-classes where it has them
EMCY_CLASSES = (
    (0x0000, 0xFF00, "error reset / no error"),
    (0x1000, 0xFF00, "generic error"),
    (0x2100, 0xFF00, "current, device input side"),
    (0x2200, 0xFF00, "current inside the device"),
    (0x2300, 0xFF00, "current, device output side"),
    (0x2000, 0xF000, "current"),
    (0x3100, 0xFF00, "voltage: mains voltage"),
    (0x3200, 0xFF00, "voltage inside the device"),
    (0x3300, 0xFF00, "voltage: output voltage"),
    (0x3000, 0xF000, "voltage"),
    (0x4100, 0xFF00, "temperature: ambient"),
    (0x4200, 0xFF00, "temperature: device"),
    (0x4000, 0xF000, "temperature"),
    (0x5000, 0xFF00, "device hardware"),
    (0x6100, 0xFF00, "device software: internal software"),
    (0x6200, 0xFF00, "device software: user software"),
    (0x6300, 0xFF00, "device software: data set"),
    (0x6000, 0xF000, "device software"),
    (0x7000, 0xFF00, "additional modules"),
    (0x8100, 0xFF00, "monitoring: communication"),
    (0x8200, 0xFF00, "monitoring: protocol error"),
    (0x8000, 0xF000, "monitoring"),
    (0x9000, 0xFF00, "external error"),
    (0xF000, 0xFF00, "additional functions"),
    (0xFF00, 0xFF00, "device specific"),
)
#: CiA 301's other communication codes by name (EMCY_TEXT has the ones the emulated drive sends, as its DBC)
_EMCY_COMMUNICATION_TEXT = {
    0x8100: "communication: generic",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8140: "recovered from bus off",
    0x8200: "protocol error: generic",
    0x8220: "PDO length exceeded",
    0x8230: "DAM MPDO not processed, destination object not available",
    0x8240: "unexpected SYNC data length",
}


def emcy_text(code: int) -> str:
    """What an EMCY error code means (CiA 301): its own name, else its class ("voltage: mains voltage"),
    else "reserved error code" (no CiA 301 class has it). Not RT-safe (a table walk; used for messages)."""
    text = EMCY_TEXT.get(code) or _EMCY_COMMUNICATION_TEXT.get(code)
    if text is not None:
        return text
    for value, mask, label in EMCY_CLASSES:
        if code & mask == value:
            return label
    return "reserved error code"


ERROR_REGISTER_GENERIC = 0x01
ERROR_REGISTER_COMMUNICATION = 0x10

# ----------------------------------------------------------------- scaling
POSITION_LSB_MM = 1e-4  # one position increment of 0x6601, mm (0.1 um)
SETPOINT_FULL_SCALE = 16384  # CiA 408: INT16 counts for 100 % of the valve's opening
SYNC_COUNTER_MAX = 240  # SYNC counter runs 1..240 (CiA 301 synchronous counter overflow value)

# ----------------------------------------------------------------- frame layouts
SYNC_DLC = 1
NMT_DLC = 2
HEARTBEAT_DLC = 1
EMCY_DLC = 8
TPDO1_DLC = 8
RPDO1_DLC = 4

_SYNC = struct.Struct("<B")
_NMT = struct.Struct("<BB")
_HEARTBEAT = struct.Struct("<B")
_EMCY = struct.Struct("<HB5x")
_TPDO1 = struct.Struct("<Hih")
_RPDO1 = struct.Struct("<Hh")
assert _TPDO1.size == TPDO1_DLC and _RPDO1.size == RPDO1_DLC and _EMCY.size == EMCY_DLC


def next_sync_counter(counter: int) -> int:
    """The SYNC counter after ``counter`` (1..240, wrapping to 1). RT-safe."""
    return 1 if counter >= SYNC_COUNTER_MAX else counter + 1


def sync_gap(previous: int, current: int) -> int:
    """How many SYNC periods lie from counter ``previous`` to ``current`` (1 = consecutive). RT-safe."""
    return (current - previous) % SYNC_COUNTER_MAX or SYNC_COUNTER_MAX


# ----------------------------------------------------------------- scaling functions
def position_counts(x_mm: float) -> int:
    """Position (mm) -> TPDO counts (0.1 um), rounded half up, saturated to int32. RT-safe.

    A non-finite reading becomes an out-of-stroke value (INT32_MAX), never a crash
    (drsc_rt.quantise.to_counts: the rounding the simulated reference compiles too).
    """
    return to_counts(x_mm, POSITION_LSB_MM, INT32_MIN, INT32_MAX, INT32_MAX)


def position_mm(counts: int) -> float:
    """TPDO counts -> position, mm. RT-safe."""
    return counts * POSITION_LSB_MM


def setpoint_lsb_v(full_scale_v: float) -> float:
    """Volts per setpoint count for a valve whose full command (100 %) is ``full_scale_v``."""
    return full_scale_v / SETPOINT_FULL_SCALE


def setpoint_counts(y_v: float, lsb_v: float) -> int:
    """Valve command (V) -> RPDO counts, rounded half up, clamped to +/-16384 (100 %). RT-safe.

    A non-finite command becomes 0 (spool centred): the controller's kernel
    never outputs one, this is the codec's own guard (drsc_rt.quantise.to_counts).
    """
    return to_counts(y_v, lsb_v, -SETPOINT_FULL_SCALE, SETPOINT_FULL_SCALE, 0)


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


def encode_emcy(buf: bytearray, error_code: int, error_register: int) -> None:
    _EMCY.pack_into(buf, 0, error_code, error_register)


def encode_tpdo1(buf: bytearray, status_word: int, position_counts_: int, spool_actual: int) -> None:
    _TPDO1.pack_into(buf, 0, status_word, position_counts_, spool_actual)


def encode_rpdo1(buf: bytearray, control_word: int, setpoint_counts_: int) -> None:
    _RPDO1.pack_into(buf, 0, control_word, setpoint_counts_)


# ----------------------------------------------------------------- decoders
def decode_sync(data) -> int:
    """SYNC counter, or 0 for a SYNC without counter (DLC 0)."""
    return _SYNC.unpack_from(data, 0)[0] if len(data) >= SYNC_DLC else 0


def decode_nmt(data) -> tuple[int, int]:
    return _NMT.unpack_from(data, 0)


def decode_heartbeat(data) -> int:
    return _HEARTBEAT.unpack_from(data, 0)[0]


def decode_emcy(data) -> tuple[int, int]:
    """(error code, error register)."""
    return _EMCY.unpack_from(data, 0)


def decode_tpdo1(data) -> tuple[int, int, int]:
    """(status word, position counts, spool actual counts)."""
    return _TPDO1.unpack_from(data, 0)


def decode_rpdo1(data) -> tuple[int, int]:
    """(control word, setpoint counts)."""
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
