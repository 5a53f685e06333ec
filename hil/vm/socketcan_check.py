#!/usr/bin/env python3
"""Smoke test for a real SocketCAN interface (default vcan0) via python-can.

1. in one process: two socketcan Bus objects; a frame sent on one is
   received on the other;
2. across processes: a spawned child opens its own Bus and sends a frame,
   the parent receives it and answers, and the child must receive the answer
   (controller and drives run as separate processes in the real tests).

Exits 0 and prints one line starting "socketcan_check: OK" on success,
exits 1 with one line starting "socketcan_check: FAIL" otherwise.

    python3 hil/vm/socketcan_check.py [--channel vcan0] [--timeout 60]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time

REQ_ID, REPLY_ID = 0x123, 0x124
REQ_DATA, REPLY_DATA = bytes([0xDE, 0xAD, 0xBE, 0xEF]), bytes([0x01, 0x02, 0x03])


def _bus(channel: str):
    import can

    return can.Bus(interface="socketcan", channel=channel)


def _recv_matching(bus, arb_id: int, timeout: float):
    """First frame with arb_id within timeout seconds, else None."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None and msg.arbitration_id == arb_id:
            return msg
    return None


def _child(channel: str, timeout: float, result) -> None:
    """Spawned process: send the request, wait for the parent's reply."""
    import can

    try:
        with _bus(channel) as bus:
            bus.send(can.Message(arbitration_id=REQ_ID, data=REQ_DATA, is_extended_id=False))
            msg = _recv_matching(bus, REPLY_ID, timeout)
            if msg is None:
                result.put(f"child: no reply frame within {timeout:.0f} s")
            elif bytes(msg.data) != REPLY_DATA:
                result.put(f"child: reply data {bytes(msg.data).hex()} != {REPLY_DATA.hex()}")
            else:
                result.put("ok")
    except Exception as exc:  # report, do not hang the parent
        result.put(f"child: {type(exc).__name__}: {exc}")


def in_process(channel: str, timeout: float) -> None:
    import can

    with _bus(channel) as tx, _bus(channel) as rx:
        tx.send(can.Message(arbitration_id=REQ_ID, data=REQ_DATA, is_extended_id=False))
        msg = _recv_matching(rx, REQ_ID, timeout)
        if msg is None:
            raise AssertionError(f"in-process: no frame received within {timeout:.0f} s")
        if bytes(msg.data) != REQ_DATA:
            raise AssertionError(f"in-process: data {bytes(msg.data).hex()} != {REQ_DATA.hex()}")


def cross_process(channel: str, timeout: float) -> None:
    import can

    ctx = mp.get_context("spawn")
    result = ctx.Queue()
    # The parent's socket is bound before the child exists, so it cannot miss
    # the child's frame (CAN does not buffer for late listeners).
    with _bus(channel) as bus:
        child = ctx.Process(target=_child, args=(channel, timeout, result), daemon=True)
        child.start()
        try:
            msg = _recv_matching(bus, REQ_ID, timeout)
            if msg is None:
                raise AssertionError(f"cross-process: no frame from child within {timeout:.0f} s")
            if bytes(msg.data) != REQ_DATA:
                raise AssertionError(f"cross-process: data {bytes(msg.data).hex()} != {REQ_DATA.hex()}")
            bus.send(can.Message(arbitration_id=REPLY_ID, data=REPLY_DATA, is_extended_id=False))
            try:
                verdict = result.get(timeout=timeout)
            except Exception:
                verdict = f"child: no result within {timeout:.0f} s"
            if verdict != "ok":
                raise AssertionError("cross-process: " + verdict)
            child.join(timeout)
            if child.exitcode != 0:
                raise AssertionError(f"cross-process: child exit code {child.exitcode}")
        finally:
            if child.is_alive():
                child.kill()
                child.join(5)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument(
        "--timeout", type=float, default=60.0, help="seconds per receive (generous: the VM emulates the CPU)"
    )
    args = ap.parse_args(argv)
    t0 = time.monotonic()
    step = "import can"
    try:
        import can

        step = "in-process"
        in_process(args.channel, args.timeout)
        t1 = time.monotonic()
        step = "cross-process"
        cross_process(args.channel, args.timeout)
        t2 = time.monotonic()
    except Exception as exc:
        print(f"socketcan_check: FAIL ({step} on {args.channel}): {type(exc).__name__}: {exc}", flush=True)
        return 1
    print(
        f"socketcan_check: OK: python-can {can.__version__} socketcan {args.channel}: "
        f"in-process frame ({t1 - t0:.2f} s), spawned-child frame + reply ({t2 - t1:.2f} s)",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
