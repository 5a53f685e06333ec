"""The controller node's safe stop: HOLD to every drive, confirmed by TPDO or SDO, retries, NMT pre-operational.

Functions of the hil.controller.ControllerNode they are given (``node``), on its bus, its clock, its
preallocated frames and its ``stop`` (a StopRecord); ``ControllerNode._safe_stop`` calls ``safe_stop``,
and the node's frame intake confirms a drive by its TPDO while ``node._stop_confirming`` is set.

``safe_stop(node)``, on a fault, a stop request, an internal error and at
the end of a healthy run alike, is a sequence with acknowledgements:

1. the frames already waiting are taken in (a late TPDO of the last cycle
   confirms nothing); a drive out of NMT OPERATIONAL (a foreign NMT
   command, or its heartbeat says so) gets NMT start first;
2. every drive not yet confirmed gets RPDO1 with control word 0x3 (HOLD:
   spool on the hold setpoint written at configure) and setpoint 0, then
   one SYNC so the synchronous RPDO takes effect;
3. its TPDO after that SYNC confirms the stop when its status word shows a
   safe state (``SAFE_STATES``: HOLD, FAULT_HOLD, or the fail-safe DISABLED,
   FAULT_DISABLED, INIT, NOT_READY);
   a drive in another process gets one window for it
   (``SupervisionSettings.stop_window_s``: ``stop_timeout_s`` / (2 x
   STOP_ATTEMPTS), 50 ms by default); a drive still unconfirmed is asked
   its status word 0x6041 by SDO (one window);
4. steps 2-3 again, STOP_ATTEMPTS (3) times in all, for the drives still
   unconfirmed: at most STOP_ATTEMPTS x (1 + unconfirmed drives) windows;
5. NMT pre-operational to each drive (to all at once with ``nmt_broadcast``).

A drive nothing confirmed latches ``stop-unconfirmed`` (unless a fault
latched before: the first stays the one named) and is in
``stop.unconfirmed``. A send, receive or SDO error during the stop is noted
in ``stop.errors`` (``_error``) and the stop goes on.

Not RT-safe (it waits for answers, reads by SDO); it never raises.
"""

from __future__ import annotations

from functools import partial

from hil import codec as C
from hil import commissioning as CM
from hil.supervisor import STOP_ATTEMPTS

__all__ = ["safe_stop"]


def safe_stop(node) -> None:
    """The confirmed safe stop (module docstring): HOLD, confirmation by TPDO or SDO, retries, NMT. Not RT-safe.

    Never raises: a send, receive or SDO error is recorded in ``stop.errors`` and the stop goes on with
    what is left; a drive no answer confirmed is in ``stop.unconfirmed`` and latches ``stop-unconfirmed``
    (when no fault had latched before; the first fault stays the one named).
    """
    sup = node.supervisor
    sup.collecting = False
    sup.stopping = True
    rec = node.stop
    window = node.settings.stop_window_s()
    _drain(node, window)  # what came before the stop (late TPDOs of the last cycle) confirms nothing
    node._stop_confirming = True
    node._stop_t0 = node.clock()
    pending = list(node.node_ids)
    # a drive out of OPERATIONAL (a foreign NMT command, or its heartbeat says so) takes no RPDO: NMT start
    # to it first, so the HOLD reaches it and its TPDO can confirm
    restart = set(node.left_operational)
    if sup.fault is not None and sup.fault.kind == "nmt-state":
        states = zip(node.node_ids, sup.hb_state, strict=True)
        restart |= {nid for nid, st in states if st not in (None, C.STATE_OPERATIONAL)}
    for nid in node.node_ids:
        if nid in restart:
            try:
                CM.nmt_command(node, C.NMT_START, nid)
            except Exception as exc:  # noqa: BLE001
                _error(node, exc)
    _service(node)
    for _attempt in range(STOP_ATTEMPTS):
        rec.attempts += 1
        for i, nid in enumerate(node.node_ids):
            if nid in pending:
                m = node._rpdo[i]
                # a hold setpoint changed in the run would open the valve in HOLD: DISABLED (fail-safe) instead
                unsafe_hold = nid in node.hold_changed or nid in node.no_hold_setpoint
                C.encode_rpdo1(m.data, C.CW_DISABLED if unsafe_hold else C.CW_HOLD, 0)
                _send(node, m)
        node.counter = C.next_sync_counter(node.counter)
        C.encode_sync(node._sync.data, node.counter)
        _send(node, node._sync)
        _service(node)
        # their TPDOs after this SYNC (a drive in another process: up to one window; local drives answer at
        # once, their frames are read until none is left); never longer than one window, whatever else
        # keeps the bus busy
        now = node.clock()
        end, hard_end = now + (0.0 if node.local_drives else window), now + window
        while any(nid not in rec.confirmed for nid in pending):
            msg = _recv(node, max(0.0, min(end - node.clock(), 0.01)))
            now = node.clock()
            if (msg is None and now >= end) or now >= hard_end:
                break
        pending = [nid for nid in pending if nid not in rec.confirmed]
        for nid in pending:  # no TPDO said so (lost, or the drive left OPERATIONAL): ask its status word
            try:
                status = node.sdo_read(nid, 0x6041, timeout_s=window)
            except Exception as exc:  # noqa: BLE001 - an SDO abort, no answer, a dead bus: not confirmed
                _error(node, exc)
                continue
            rec.confirm(nid, status, "SDO", node.clock() - node._stop_t0)
        pending = [nid for nid in pending if nid not in rec.confirmed]
        if not pending:
            break
    node._stop_confirming = False
    CM.nmt_all(node, C.NMT_PRE_OPERATIONAL, on_error=partial(_error, node))
    _service(node)
    _drain(node, window)  # what the drives still had to say (EMCY, heartbeats) goes to the capture
    rec.unconfirmed = pending
    node.final_status = {nid: v["status_word"] for nid, v in sorted(rec.confirmed.items())}
    if pending:
        names = ", ".join(map(str, pending))
        sup.latch(
            "stop-unconfirmed",
            node.node_ids.index(pending[0]) if len(pending) == 1 else None,
            f"the safe stop was not confirmed by node(s) {names}: no safe state (HOLD, FAULT_HOLD or a fail-safe "
            f"state) in a TPDO or an SDO read of 0x6041 after {rec.attempts} attempt(s)",
        )


def _drain(node, limit_s: float) -> None:
    """Take in the frames waiting (to the capture, and the supervisor's counters), for at most ``limit_s``."""
    end = node.clock() + limit_s
    while _recv(node, 0.0) is not None and node.clock() < end:
        pass


def _send(node, msg) -> bool:
    """Send ``msg``; False (the error noted) when the bus refuses it."""
    try:
        node._send(msg)
        return True
    except Exception as exc:  # noqa: BLE001 - the stop goes on on every path left
        _error(node, exc)
        return False


def _recv(node, timeout: float):
    """One frame (or None) through the node's intake; None (the error noted) when the bus fails."""
    try:
        return node._recv(timeout)
    except Exception as exc:  # noqa: BLE001 - a bus that fails while the stop listens: nothing more to hear
        _error(node, exc)
        return None


def _service(node) -> None:
    """The local drives' turn (their answers into the queue); an error is noted."""
    try:
        node._service_local()
    except Exception as exc:  # noqa: BLE001
        _error(node, exc)


def _error(node, exc: BaseException) -> None:
    """``exc`` into ``stop.errors`` as one line (at most 8, each once)."""
    errors = node.stop.errors
    text = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    if len(errors) < 8 and text not in errors:
        errors.append(text)
