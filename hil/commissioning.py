"""Commissioning of the drives over SDO and NMT: the controller node's configure, before the run.

Functions of the hil.controller.ControllerNode they are given (``node``), on its bus, its clock and
its state (``configured``, ``drive_objects``, the read-back's entries); the node's methods of the same
names (``configure``, ``check_configuration``, ``sdo_read``, ``sdo_write``) call them. No bus of
their own and no thread: an SDO request is sent with ``node._send`` and its answer waited for with
``node._recv`` (the node's frame intake hands it over in ``node._sdo_data``).

Before the run, ``configure`` sets every drive up through SDO with CiA 301 /
CiA 408 objects only, as it would a real valve (Moog, Bosch Rexroth,
Parker): it waits for the node to answer (0x1000 device type = 408), sends
it to NMT pre-operational, sets its consumer heartbeat 0x1016 for this node
(before this master's first heartbeat: the drive judges it by the time set
here, not by a default), resets a latched fault (0x6040: 0x3 then 0xB),
selects DISABLED, device mode 0x6042 = 1 (setpoint via bus) and control mode
0x6043 = 2 (spool position), writes and reads back the hold setpoint
0x6314:01 = 0, maps RPDO1 (0x6040, 0x6300:01) and TPDO1 (0x6041,
0x6601:01, 0x6301:01) the CiA 301 way (disable, sub 0 = 0, entries,
sub 0 = n, enable), both synchronous (type 1), sets the RPDO1 event timer
0x1400:05 (the drive's receive deadline), the SYNC COB-ID 0x1005 and
period 0x1006, the drive's heartbeat 0x1017, reads the EMCY COB-ID 0x1014
(EMCY on at 0x80 + node id, written so where it is not) and sets 0x1029
(communication error: pre-operational); then HOLD (0x6040 = 0x3), reads the axis position
0x6601:01 and starts the nodes (NMT start). After each control word it reads
the status word 0x6041 until it shows the state asked for, at most
``state_timeout_s`` (a real valve takes time for a transition; a fault state
ends the wait at once). The master produces its own heartbeat (0x700 +
``master_node_id``) once every drive is configured, before NMT start.
Of these objects 0x1014, 0x1029, RPDO2/TPDO2 (0x1401/0x1801) and 0x6314 are
optional (hil/drive_objects.py): an SDO aborted "object / sub-index does
not exist", or an EDS/DCF (``drive_eds``) without them, marks them missing
(``drive_objects``, one warning line per node on stderr), and a drive
without 0x6314 is stopped in DISABLED instead of HOLD. The unit of
0x6601:01 is the drive's 0x6601:02/03 where it has them, else
``position_units`` (default 0.1 um).

After NMT start, ``check_configuration`` reads every object configure wrote back once; in the run,
``readback_step`` asks one of them every ``readback_period_s`` without waiting (its answer,
``readback_answer``, comes with the cycle's other frames): a value another node changed latches
``config-changed``.

Not RT-safe, except ``nmt_command``, ``readback_step`` and ``readback_answer`` (the cyclic loop's and
the frame intake's: preallocated frames, no wait).
"""

from __future__ import annotations

import gc
import struct
import sys

import can
import numpy as np

from hil import codec as C
from hil import drive_objects as DO
from hil import od as OD
from hil.errors import NodeError

__all__ = [
    "configure",
    "check_configuration",
    "sdo_read",
    "sdo_write",
    "nmt_command",
    "nmt_all",
    "readback_step",
    "readback_answer",
    "SdoAbort",
    "StopRequested",
    "SDO_ABORT_TEXT",
    "STATE_POLL_S",
    "READBACK_TIMEOUT_S",
]

SDO_ABORT_TEXT = {
    0x05040000: "SDO protocol timed out",
    0x06010002: "attempt to write a read-only object",
    0x06020000: "object does not exist",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "the mapped objects would exceed the PDO length",
    0x06070010: "data type does not match",
    0x06090011: "sub-index does not exist",
    0x06090030: "value range exceeded",
    0x060A0023: "resource not available",
    0x08000022: "not possible in the present device state",
}

#: names of the objects configure writes, for the read-back's message
_OBJECT_NAMES = {
    0x1005: "SYNC COB-ID",
    0x1006: "communication cycle period",
    0x1016: "consumer heartbeat",
    0x1014: "EMCY COB-ID",
    0x1017: "producer heartbeat",
    0x1029: "error behaviour",
    0x6042: "device mode",
    0x6043: "control mode",
    0x6314: "hold setpoint",
}
_PDO_PARAMETERS = {0: "entries", 1: "COB-ID", 2: "transmission type", 5: "event timer"}


def _object_name(index: int, sub: int) -> str:
    """``0x1400:05`` -> "RPDO1 event timer", ``0x1A00:01`` -> "TPDO1 mapping entry 1", ``0x6314`` -> its name."""
    for base, kind in ((0x1400, "RPDO"), (0x1600, "RPDO"), (0x1800, "TPDO"), (0x1A00, "TPDO")):
        if base <= index < base + 0x200:
            pdo = f"{kind}{index - base + 1}"
            if base in (0x1600, 0x1A00):
                return f"{pdo} mapping " + ("entries" if sub == 0 else f"entry {sub}")
            return f"{pdo} {_PDO_PARAMETERS.get(sub, f'parameter {sub}')}"
    return _OBJECT_NAMES.get(index, "object")


def _shown(value: int, index: int, size: int) -> str:
    """An object's value for a message: the hold setpoint signed (I16), the rest in hex."""
    if index == 0x6314:
        return str(value - (1 << 16) if value >= 1 << 15 else value)
    return f"0x{value:0{2 * size}X}"


#: configure: the status word is read again this often (s) while a transition is under way
STATE_POLL_S = 0.01
#: the run's background read-back: an answer not come within this (s) is given up, the next object asked
READBACK_TIMEOUT_S = 0.5


class SdoAbort(NodeError):
    """An SDO request the drive aborted: ``code`` is CiA 301's abort code."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


class StopRequested(Exception):
    """Raised inside ``configure`` when a stop was requested before the run began."""


def _sdo(node, node_id: int, request: bytes, what: str, timeout_s: float) -> bytes:
    """One expedited SDO request to ``node_id`` and its answer (8 bytes); an abort is an ``SdoAbort``, no answer
    within ``timeout_s`` a NodeError, a stop request (outside the safe stop) ``StopRequested``. Not RT-safe."""
    msg = can.Message(arbitration_id=C.COB_SDO_RX + node_id, data=request, is_extended_id=False)
    node._sdo_waiting, node._sdo_data, node._sdo_mux = node_id, None, bytes(request[1:4])
    node._send(msg)
    end = node.clock() + timeout_s
    while node._sdo_data is None:
        if node.stop_request is not None and not node.supervisor.stopping:
            raise StopRequested(node.stop_request)
        remaining = end - node.clock()
        if remaining <= 0:
            node._sdo_waiting = None
            raise NodeError(f"node {node_id}: no SDO answer to {what} within {timeout_s:g} s")
        node._recv(min(remaining, 0.05))
    node._sdo_waiting = None
    reply = node._sdo_data
    if reply[0] == 0x80:
        (abort,) = struct.unpack_from("<I", reply, 4)
        text = SDO_ABORT_TEXT.get(abort, "aborted")
        raise SdoAbort(f"node {node_id}: SDO {what} aborted with 0x{abort:08X} ({text})", abort)
    return reply


def _expedited_upload(reply: bytes, signed: bool = False) -> int | None:
    """The integer an expedited SDO upload answer carries (little endian, its size from the command byte when
    indicated, else 4 bytes); None when ``reply`` is not one (an abort, a segmented answer). RT-safe."""
    if reply[0] & 0xE2 != 0x42:
        return None
    size = 4 - ((reply[0] >> 2) & 0x3) if reply[0] & 0x01 else 4
    return int.from_bytes(reply[4 : 4 + size], "little", signed=signed)


def sdo_read(node, node_id: int, index: int, sub: int = 0, timeout_s: float = 2.0, signed: bool = False) -> int:
    """Expedited SDO upload of an integer object (little endian, size from the reply). Not RT-safe."""
    reply = _sdo(node, node_id, struct.pack("<BHB4x", 0x40, index, sub), f"read 0x{index:04X}:{sub}", timeout_s)
    value = _expedited_upload(reply, signed)
    if value is None:
        raise NodeError(f"node {node_id}: SDO read 0x{index:04X}:{sub}: not an expedited answer")
    return value


def sdo_write(node, node_id: int, index: int, sub: int, value: int, size: int, timeout_s: float = 2.0) -> None:
    """Expedited SDO download of ``size`` bytes. Not RT-safe."""
    cmd = 0x23 | ((4 - size) << 2)
    data = struct.pack("<BHB", cmd, index, sub) + value.to_bytes(size, "little", signed=value < 0).ljust(4, b"\0")
    reply = _sdo(node, node_id, data, f"write 0x{index:04X}:{sub} = 0x{value & 0xFFFFFFFF:X}", timeout_s)
    if reply[0] != 0x60:
        raise NodeError(f"node {node_id}: SDO write 0x{index:04X}:{sub}: unexpected answer 0x{reply[0]:02X}")
    if index != 0x6040 and node_id in node.configured:  # the control word is a command, not a setting
        node.configured[node_id][(index, sub)] = (value & ((1 << (8 * size)) - 1), size)


def nmt_command(node, command: int, node_id: int = 0) -> None:
    """One NMT frame: ``command`` to ``node_id`` (0: every node). RT-safe (the preallocated frame)."""
    C.encode_nmt(node._nmt.data, command, node_id)
    node._send(node._nmt)


def nmt_all(node, command: int, on_error=None) -> None:
    """``command`` to every drive: one NMT frame per node, or one to all (node 0) with ``nmt_broadcast``.

    ``on_error`` (the safe stop's): a send error is given to it and the other nodes still get theirs;
    None: the error is raised.
    """
    targets = [0] if node.settings.nmt_broadcast else node.node_ids
    for nid in targets:
        if on_error is not None:
            try:
                nmt_command(node, command, nid)
            except Exception as exc:  # noqa: BLE001
                on_error(exc)
        else:
            nmt_command(node, command, nid)


def _wait_for_node(node, nid: int, end: float) -> int:
    """Device type 0x1000 of ``nid``, asked until it answers or ``end`` (clock) passes.

    A request left unanswered is followed by NMT enter pre-operational to that node: a node left in STOPPED
    (by another master, or its 0x1029 reaction) answers no SDO but hears NMT (CiA 301), and pre-operational
    is where configure puts it anyway; to a node not there yet it is one frame nobody takes.
    """
    while True:
        try:
            return sdo_read(node, nid, 0x1000, timeout_s=max(0.05, min(0.5, end - node.clock())))
        except NodeError:
            nmt_command(node, C.NMT_PRE_OPERATIONAL, nid)
            if node.clock() >= end:
                raise NodeError(
                    f"node {nid} did not answer (SDO 0x1000) in time: is `drsc hil drive` running on the "
                    "same bus with that node id?"
                ) from None


def _set_state(node, nid: int, control_word: int, want: int) -> int:
    """Write the control word 0x6040, then read the status word 0x6041 until it shows ``want``: its value.

    At most ``state_timeout_s`` (a device takes time for a transition); a
    fault state ends the wait at once (only the reset bit leaves it).
    """
    sdo_write(node, nid, 0x6040, 0, control_word, 2)
    end = node.clock() + node.state_timeout_s
    while True:
        status = sdo_read(node, nid, 0x6041)
        state = status & C.SW_STATE_MASK
        if state == want:
            return status
        faulted = state in (C.FAULT_DISABLED, C.FAULT_HOLD, C.FAULT_REACTION)
        remaining = end - node.clock()
        if faulted or remaining <= 0:
            waited = "" if faulted else f" within --state-timeout-ms {node.state_timeout_s * 1e3:g}"
            raise NodeError(
                f"node {nid}: control word 0x{control_word:X} left the drive in {C.device_state_name(status)} "
                f"(status word 0x{status:04X}), not {C.DEVICE_STATE_NAMES[want]}{waited}"
            )
        node._recv(min(remaining, STATE_POLL_S))  # frames and the master's heartbeat go on meanwhile


def _map_pdo(node, nid: int, comm: int, mapping: int, cob_id: int, entries, event_timer_ms: int | None) -> None:
    """CiA 301 PDO (re)mapping: disable, sub 0 = 0, entries, sub 0 = n, transmission type, enable."""
    sdo_write(node, nid, comm, 1, OD.PDO_DISABLED | cob_id, 4)
    sdo_write(node, nid, mapping, 0, 0, 1)
    for k, raw in enumerate(entries, start=1):
        sdo_write(node, nid, mapping, k, raw, 4)
    sdo_write(node, nid, mapping, 0, len(entries), 1)
    sdo_write(node, nid, comm, 2, 1, 1)  # synchronous, every SYNC
    if event_timer_ms is not None:
        sdo_write(node, nid, comm, 5, event_timer_ms, 2)
    sdo_write(node, nid, comm, 1, cob_id, 4)


def configure(node, timeout_s: float = 10.0) -> dict:
    """Set every drive up over SDO with standard objects (module docstring), NMT start. Not RT-safe.

    Returns what was read per node (device type, status word, axis position).
    """
    if node.mode == "realtime":  # the loop runs with the collector off (run): collect here, before this
        gc.collect()  # master's heartbeat arms the drives' watchdogs (a big process's full collection can
        # outlast their consumer heartbeat: EMCY 0x8130 at cycle 0, seen late in the test suite)
    end = node.clock() + timeout_s
    info = {}
    node._next_master_hb = None  # no heartbeat of this master until every drive watches it (below)
    for nid in node.node_ids:
        device_type = _wait_for_node(node, nid, end)
        if device_type & 0xFFFF != 408:
            raise NodeError(f"node {nid}: device type 0x{device_type:08X} is not a CiA 408 device")
        nmt_command(node, C.NMT_PRE_OPERATIONAL, nid)
        # CiA 301: a consumer heartbeat is armed by the producer's first heartbeat. Set before this master's
        # first one (after this loop) and before the state is read: a drive watching node 127 with its default
        # time (300 ms) would fault on a slower master's second heartbeat while it is configured
        sdo_write(node, nid, 0x1016, 1, (node.master_node_id << 16) | node.consumer_heartbeat_ms, 4)
        status = sdo_read(node, nid, 0x6041)
        state = status & C.SW_STATE_MASK
        if state in (C.FAULT_HOLD, C.FAULT_REACTION):
            sdo_write(node, nid, 0x6040, 0, C.CW_HOLD, 2)
            _set_state(node, nid, C.CW_RESET_HOLD, C.HOLD)
        elif state == C.FAULT_DISABLED:
            sdo_write(node, nid, 0x6040, 0, C.CW_DISABLED, 2)
            _set_state(node, nid, C.CW_R | C.CW_DISABLED, C.DISABLED)
        _set_state(node, nid, C.CW_DISABLED, C.DISABLED)
        sdo_write(node, nid, 0x6042, 0, 1, 1)  # device mode: setpoint via bus
        sdo_write(node, nid, 0x6043, 0, 2, 1)  # control mode: spool position closed loop
        missing: list[str] = []
        # hold setpoint: spool centred
        if _optional(node, nid, "0x6314", missing, 0, 2) is not None:
            if sdo_read(node, nid, 0x6314, 1, signed=True) != 0:
                raise NodeError(f"node {nid}: the hold setpoint 0x6314:01 does not read back as 0")
        else:
            node.no_hold_setpoint.add(nid)
        _map_pdo(node, nid, 0x1400, 0x1600, C.COB_RPDO1 + nid, OD.DEFAULT_RPDO1_MAP, node.rpdo_timeout_ms)
        _map_pdo(node, nid, 0x1800, 0x1A00, C.COB_TPDO1 + nid, OD.DEFAULT_TPDO1_MAP, None)
        for key, cob in (("0x1401", C.COB_RPDO2), ("0x1801", C.COB_TPDO2)):
            _optional(node, nid, key, missing, OD.PDO_DISABLED | (cob + nid), 4)  # RPDO2/TPDO2 off
        if "0x1401" not in missing:
            # RPDO2's deadline is not the master's to set (RPDO2 is off): the value found is the one kept
            node.configured[nid][(0x1401, 5)] = (sdo_read(node, nid, 0x1401, 5), 2)
        sdo_write(node, nid, 0x1005, 0, C.COB_SYNC, 4)
        sdo_write(node, nid, 0x1006, 0, int(round(node.dt_s * 1e6)), 4)
        sdo_write(node, nid, 0x1017, 0, node.heartbeat_ms, 2)
        _emcy_on(node, nid, missing)
        # communication error: to pre-operational
        _optional(node, nid, "0x1029", missing, 0, 1)
        status = _set_state(node, nid, C.CW_HOLD, C.HOLD)
        unit, lsb_mm, source = _position_unit(node, nid)
        node.supervisor.lsb_mm[node.node_ids.index(nid)] = lsb_mm
        missing.sort()
        node.drive_objects[nid] = {"missing": missing, "position_unit": unit, "position_unit_from": source}
        if missing:
            print(_missing_warning(nid, missing), file=sys.stderr)
        pos = sdo_read(node, nid, 0x6601, 1, signed=True)
        x_mm = pos * lsb_mm
        info[nid] = {"device_type": device_type, "status_word": status, "position_mm": x_mm}
        tol, start = node.start_tolerance_mm, node.start_mm
        if not node.start_from_measured and tol is not None and start is not None and abs(x_mm - start) > tol:
            raise NodeError(
                f"node {nid}: the axis is at {x_mm:.3f} mm, {x_mm - start:+.3f} mm from the path's start "
                f"{start:g} mm (more than --start-tolerance-mm {tol:g}): move it there first, raise it, "
                "or use --start-from-measured"
            )
    if node.start_from_measured:
        _start_where_the_axes_are(node, [info[nid]["position_mm"] for nid in node.node_ids])
    sup = node.supervisor
    sup.hb_state = [None] * node.n
    node._next_master_hb = node.node_clock()  # every drive watches this master now, at the period it was given
    nmt_all(node, C.NMT_START)
    while any(st != C.STATE_OPERATIONAL for st in sup.hb_state):
        if node.stop_request is not None:
            raise StopRequested(node.stop_request)
        remaining = end - node.clock()
        if remaining <= 0:
            late = [node.node_ids[i] for i, st in enumerate(sup.hb_state) if st != C.STATE_OPERATIONAL]
            raise NodeError(f"node(s) {', '.join(map(str, late))} did not report OPERATIONAL after NMT start")
        node._recv(min(remaining, 0.05))
    now = node.node_clock()
    sup.last_hb = [now] * node.n  # monitoring starts now
    sup.last_hb_wall = [node.clock()] * node.n
    sup.fault = None  # an EMCY from before the reset above is history: every drive is in HOLD now
    node.drive_info = info
    check_configuration(node)
    return info


def _optional(node, nid: int, key: str, missing: list, value: int | None, size: int) -> int | None:
    """Write ``value`` (``size`` bytes) into optional object ``key`` (drive_objects.OPTIONAL's index and
    sub-index), or with ``value`` None read it: the value written or read, None when the drive lacks it.

    Absent (its EDS/DCF does not list it, or the SDO aborts with "object" / "sub-index does not
    exist"): ``key`` is added to ``missing``, None. Any other abort is an error, as for every object.
    """
    index, sub = DO.OPTIONAL[key][0]
    listed = node.drive_eds.get(nid)
    if listed is not None and (index, sub) not in listed:
        missing.append(key)
        return None
    try:
        if value is None:
            return sdo_read(node, nid, index, sub)
        sdo_write(node, nid, index, sub, value, size)
    except SdoAbort as exc:
        if exc.code not in DO.ABSENT:
            raise
        missing.append(key)
        return None
    return value


def _emcy_on(node, nid: int, missing: list) -> None:
    """The EMCY COB-ID 0x1014 (where the drive has it): EMCY on at 0x80 + ``nid``, where this master listens;
    written so where it reads otherwise (switched off, bit 31; at another id: off first, CiA 301 lets the
    id change only then), and kept in ``configured`` for the read-backs either way."""
    found = _optional(node, nid, "0x1014", missing, None, 4)
    want = C.COB_EMCY + nid
    if found is None:
        return
    if found != want:
        if not found & OD.PDO_DISABLED:
            sdo_write(node, nid, 0x1014, 0, OD.PDO_DISABLED | found, 4)
        sdo_write(node, nid, 0x1014, 0, want, 4)
    node.configured[nid][(0x1014, 0)] = (want, 4)


def _position_unit(node, nid: int) -> tuple[str, float, str]:
    """The unit of 0x6601:01: (name, mm per count, where from). The drive's 0x6601:02/03 where it has
    them (a --position-unit that disagrees is refused), else --position-unit, else the default 0.1um."""
    given = node.position_units[node.node_ids.index(nid)]
    listed = node.drive_eds.get(nid)
    unit = None
    if listed is None or (0x6601, 2) in listed:
        try:
            unit = sdo_read(node, nid, 0x6601, 2)
        except SdoAbort as exc:
            if exc.code not in DO.ABSENT:
                raise
    if unit is None:
        name, lsb = DO.position_unit(given or DO.DEFAULT_POSITION_UNIT)
        return name, lsb, "--position-unit" if given else "default"
    name, lsb = DO.unit_of_prefix(nid, unit, sdo_read(node, nid, 0x6601, 3, signed=True))
    if given is not None and DO.position_unit(given)[0] != name:
        raise NodeError(f"node {nid}: --position-unit {given} but the drive counts 0x6601:01 in {name} (0x6601:02/03)")
    return name, lsb, "drive 0x6601:02/03"


def _missing_warning(nid: int, missing: list[str]) -> str:
    """The one warning line of a drive without some optional objects: what is missing, what is done instead."""
    names = ", ".join(f"{key} ({DO.OPTIONAL[key][1]})" for key in missing)
    instead = "; ".join(DO.OPTIONAL[key][2] for key in missing)
    return f"drsc: warning: node {nid} has no {names}: {instead}"


def check_configuration(node) -> bool:
    """Read back every object configure wrote (``configured``); True when each reads as written. Not RT-safe.

    A value that changed (another node wrote it after the master's own read-back) latches
    ``config-changed`` for the first such drive, one line naming the object, the value configured and
    the value read: the run does not start (``run`` goes straight to the safe stop). A changed hold
    setpoint 0x6314:01 would make that hold open the valve: the drive is sent to NMT pre-operational
    (where 0x6314 is writable), the setpoint written back to 0 and read again first.
    """
    ok = True
    node._readback = [
        (i, nid, index, sub, want, size)
        for i, nid in enumerate(node.node_ids)
        for (index, sub), (want, size) in node.configured[nid].items()
    ]
    for i, nid in enumerate(node.node_ids):
        for (index, sub), (want, size) in node.configured[nid].items():
            got = sdo_read(node, nid, index, sub)
            if got == want:
                continue
            ok = False
            restored = ""
            if (index, sub) == (0x6314, 1):
                nmt_command(node, C.NMT_PRE_OPERATIONAL, nid)
                sdo_write(node, nid, 0x6314, 1, 0, 2)
                back = sdo_read(node, nid, 0x6314, 1, signed=True)
                restored = " (written back to 0" + (")" if back == 0 else f", but reads {back})")
            _config_changed(node, i, index, sub, want, size, f"reads {_shown(got, index, size)}", restored)
            break
    return ok


def _config_changed(node, i: int, index: int, sub: int, want: int, size: int, found: str, note: str = "") -> None:
    what = f"0x{index:04X}:{sub:02X} ({_object_name(index, sub)})"
    found += f", configured {_shown(want, index, size)}"
    node.supervisor.latch("config-changed", i, f"{what} {found}: another node changed it after configure{note}")


def readback_step(node, k: int) -> None:
    """Cycle ``k``: ask the next configured object (one SDO upload request), unless one is still out. RT-safe:
    the answer is taken in with the other frames (``readback_answer``), never waited for."""
    p = node._rb_pending
    if p is not None:
        if k - p[3] < node._rb_timeout:
            return
        node.counters["readback_unanswered"] = node.counters.get("readback_unanswered", 0) + 1
    j = node._rb_next
    node._rb_next = (j + 1) % len(node._readback)
    nid, index, sub = node._readback[j][1:4]
    m = node._rb_msg
    m.arbitration_id = C.COB_SDO_RX + nid
    struct.pack_into("<BHB4x", m.data, 0, 0x40, index, sub)
    node._rb_pending = (nid, bytes(m.data[1:4]), j, k)
    node._send(m)


def readback_answer(node, j: int, reply: bytes) -> None:
    """The drive's answer to the background read of entry ``j``: a value that changed latches config-changed."""
    i, nid, index, sub, want, size = node._readback[j]
    if node.supervisor.stopping or node.supervisor.fault is not None:
        return
    got = _expedited_upload(reply)
    if reply[0] == 0x80:
        found = f"aborts 0x{struct.unpack_from('<I', reply, 4)[0]:08X}"
    elif got is not None:
        if got == want:
            return
        found = f"reads {_shown(got, index, size)}"
    else:
        return
    if (index, sub) == (0x6314, 1):
        node.hold_changed.add(nid)
    _config_changed(node, i, index, sub, want, size, found, " (in the run)")


def _start_where_the_axes_are(node, xs: list[float]) -> None:
    """The path from the mean of the measured positions; each axis's controller state from its own."""
    tol = node.start_tolerance_mm
    spread = max(xs) - min(xs)
    if tol is not None and spread > tol:
        raise NodeError(
            f"the axes are {spread:.3f} mm apart (0x6601: {', '.join(f'{x:.3f}' for x in xs)} mm), more than "
            f"--start-tolerance-mm {tol:g}: they cannot start one path together; line them up first"
        )
    start = float(np.mean(xs))
    node.ctrl.replan_start(start)
    node.ctrl.reset(np.array(xs, dtype=np.float64))
    node.start_mm = start
