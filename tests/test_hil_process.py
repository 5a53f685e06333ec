"""Fail-safe reactions across processes: signals on the controller, SIGKILL of a drive process or of the controller.

Each test runs the real command line (``python -m drsc_rt.cli hil ...``) in
subprocesses. Between processes on this host the bus is python-can's
``udp_multicast`` (this kernel has no CAN support; the same runs on vcan0 in
the VM, tests/test_hil_vcan.py). What is asserted is the reaction and its
detection time in cycles, never a wall-clock time:

- SIGINT / SIGTERM on ``hil run``: the run stops at the next cycle boundary
  (at most one cycle after the signal arrived), every drive gets HOLD
  (RPDO1 control word 0x3, setpoint 0) and a SYNC to apply it, then NMT
  pre-operational; the JSON is written with ``fault`` naming the signal;
  exit 130 / 143.
- a drive process killed with SIGKILL: the controller holds the last
  position for 3 cycles and latches ``tpdo-timeout`` at the 4th consecutive
  missing TPDO, then the safe stop.
- the controller killed with SIGKILL: the drives' RPDO1 event timer
  (0x1400:05, written at configure) expires: EMCY 0x8250, FAULT_HOLD with
  the spool on the hold setpoint, NMT pre-operational (0x1029:01 = 0); the
  drive process stays on the bus (a powered valve does not leave it) until
  it is signalled: SIGTERM, exit 143, each drive's last state on stderr.
"""

from __future__ import annotations

import json
import os
import random
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from hil import codec as C

DRSC = [sys.executable, "-m", "drsc_rt.cli", "hil"]
TIMEOUT_S = 120


def _wait_for_syncs(path: Path, n: int, proc: subprocess.Popen, timeout_s: float = TIMEOUT_S) -> None:
    """Wait until the capture (python-can .log text) holds ``n`` SYNC frames."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the process ended early (exit {proc.returncode}): {err[-2000:]}")
        if path.exists() and path.read_text(errors="replace").count(" 080#") >= n:
            return
        time.sleep(0.1)
    pytest.fail(f"no {n} SYNCs in {path} within {timeout_s} s")


def _frames(path: Path) -> list:
    return list(can.LogReader(str(path)))


def _start(args: list[str]) -> subprocess.Popen:
    """``drsc hil ARGS`` in its own process, its output captured as text."""
    return subprocess.Popen([*DRSC, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _reap(*procs: subprocess.Popen) -> None:
    """Kill and collect whatever is still running (a test never leaves a process behind)."""
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.communicate()  # also when it had ended: closes its pipes


def _bus() -> list[str]:
    """udp_multicast options of a private bus: a group and a port of its own.

    A group alone does not isolate: python-can binds to ("", port) and Linux (IP_MULTICAST_ALL, on by
    default) hands that socket every group joined on the host at that port, so two pytest sessions on the
    default port would hear each other.
    """
    group = f"239.74.{random.randint(1, 250)}.{random.randint(1, 250)}"
    return ["-i", "udp_multicast", "-c", group, "--bus-kwargs", f"port={random.randint(20000, 60000)}"]


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_on_hil_run_holds_the_drives_and_writes_the_json(tmp_path, signum, code):
    cap = tmp_path / "cap.log"
    proc = _start(["run", "path1", "--mode", "realtime", "--duration", "60", "--json", "--log", str(cap)])
    try:
        _wait_for_syncs(cap, 300, proc)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=TIMEOUT_S)
    finally:
        _reap(proc)
    assert proc.returncode == code, err
    assert "Traceback" not in err
    summary = json.loads(out)
    fault = summary["hil_fault"]
    name = "SIGINT" if signum == signal.SIGINT else "SIGTERM"
    assert fault["kind"] == name.lower() and name in summary["fault"]
    received = int(fault["reason"].split("received in cycle ")[1].rstrip(")"))
    assert 0 <= fault["cycle"] - received <= 1  # detection: at the next cycle boundary
    assert summary["cycles"] == fault["cycle"] and summary["cycles"] < 60000
    frames = _frames(cap)
    syncs = [m for m in frames if m.arbitration_id == C.COB_SYNC]
    assert len(syncs) == fault["cycle"] + 1  # every cycle run, and the safe stop's SYNC
    last_sync = max(i for i, m in enumerate(frames) if m.arbitration_id == C.COB_SYNC)
    holds = [m for m in frames[last_sync - 2 : last_sync] if m.arbitration_id in (0x201, 0x202)]
    assert len(holds) == 2 and all(C.decode_rpdo1(m.data) == (C.CW_HOLD, 0) for m in holds)
    after = frames[last_sync:]
    nmt = [bytes(m.data) for m in after if m.arbitration_id == C.COB_NMT]
    assert nmt == [bytes([C.NMT_PRE_OPERATIONAL, node]) for node in (1, 2)]  # one per drive
    # the drives answered the final SYNC in HOLD: the stop confirmed by their TPDOs at the first attempt
    assert summary["drives_after_stop"] == {"1": "HOLD", "2": "HOLD"}
    assert summary["stop"]["attempts"] == 1 and summary["stop"]["unconfirmed"] == []
    assert {v["via"] for v in summary["stop"]["confirmed"].values()} == {"TPDO"}


def test_a_drive_process_killed_is_detected_in_four_cycles(tmp_path):
    bus = _bus()
    cap = tmp_path / "cap.log"
    drive = _start(["drive", "path1", *bus, "--idle-timeout", "60"])
    ctl = _start(
        ["controller", "path1", *bus, "--duration", "60", "--json", "--log", str(cap)]
        + ["--wait-nodes", "60", "--tpdo-timeout-ms", "50"]
    )
    try:
        _wait_for_syncs(cap, 500, ctl)
        drive.send_signal(signal.SIGKILL)
        drive.communicate(timeout=TIMEOUT_S)
        out, err = ctl.communicate(timeout=TIMEOUT_S)
    finally:
        _reap(drive, ctl)
    assert ctl.returncode == 1, err
    summary = json.loads(out)
    fault = summary["hil_fault"]
    assert fault["kind"] == "tpdo-timeout" and fault["node"] in (1, 2)
    # the cycle of the dead node's last TPDO, from the capture: SYNCs before it, minus one
    frames = _frames(cap)
    syncs_seen, last_tpdo_cycle = 0, None
    for m in frames:
        if m.arbitration_id == C.COB_SYNC:
            syncs_seen += 1
        elif m.arbitration_id == C.COB_TPDO1 + fault["node"] and m.is_rx:
            last_tpdo_cycle = syncs_seen - 1
    assert last_tpdo_cycle is not None
    assert fault["cycle"] == last_tpdo_cycle + 4  # 3 cycles ridden through, the 4th miss latches
    assert "Traceback" not in err


class _Listener:
    """This test process on the private udp_multicast bus ``bus`` (from ``_bus()``): a thread reads every frame
    (a socket not read for seconds overflows and drops the newest datagrams), kept for ``wait_for_emcy``."""

    def __init__(self, bus: list[str]):
        self.bus = can.Bus(interface="udp_multicast", channel=bus[3], port=int(bus[5].split("=")[1]))
        self.emcy: list[tuple[int, int]] = []  # (node, error code)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-listener", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is not None:
                self._on(msg)

    def _on(self, msg) -> None:
        if 0x81 <= msg.arbitration_id <= 0xFF and len(msg.data) == C.EMCY_DLC:
            self.emcy.append((msg.arbitration_id - C.COB_EMCY, C.decode_emcy(msg.data)[0]))

    def wait_for_emcy(self, code: int, nodes: set[int], timeout_s: float = TIMEOUT_S) -> None:
        """Until each of ``nodes`` has sent EMCY ``code`` (since the listener started)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if nodes <= {n for n, c in list(self.emcy) if c == code}:
                return
            time.sleep(0.05)
        pytest.fail(f"no EMCY 0x{code:04X} from each of node(s) {sorted(nodes)} within {timeout_s} s: {self.emcy}")

    def shutdown(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.bus.shutdown()


def test_the_controller_killed_leaves_the_drives_holding_on_the_bus(tmp_path):
    bus = _bus()
    cap = tmp_path / "cap.log"
    listener = _Listener(bus)
    drive = _start(["drive", "path1", *bus])
    ctl = _start(
        ["controller", "path1", *bus, "--duration", "60", "--json", "--log", str(cap), "--wait-nodes", "60"]
        + ["--rpdo-timeout-ms", "100"]
    )
    try:
        _wait_for_syncs(cap, 500, ctl)
        ctl.send_signal(signal.SIGKILL)
        ctl.communicate(timeout=TIMEOUT_S)
        listener.wait_for_emcy(C.EMCY_RPDO_TIMEOUT, {1, 2})
        time.sleep(0.5)
        assert drive.poll() is None, "the drive process left the bus"
        drive.send_signal(signal.SIGTERM)
        _, drive_err = drive.communicate(timeout=TIMEOUT_S)
    finally:
        listener.shutdown()
        _reap(drive, ctl)
    # each drive: RPDO1 event timer expired -> EMCY 0x8250, FAULT_HOLD on the hold setpoint, pre-operational
    for node in (1, 2):
        line = next((ln for ln in drive_err.splitlines() if ln.startswith(f"drive node {node}:")), "")
        assert "FAULT_HOLD" in line and "EMCY 0x8250" in line and "spool demand 0" in line, drive_err
        assert "pre-operational" in line, line
    assert drive.returncode == 143, drive_err  # ended by SIGTERM, after its last lines
    assert os.path.getsize(cap) > 0


def test_a_drive_process_on_udp_multicast_idles_out_despite_its_own_echoed_frames():
    """udp_multicast hands a process its own frames back: the drive's own heartbeats must not keep it alive."""
    proc = subprocess.run(
        [*DRSC, "drive", "path1", *_bus(), "--heartbeat-ms", "20", "--idle-timeout", "2"],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    # --idle-timeout is the end asked for: exit 0 (no drive in a fault), each drive's line, then the reason
    assert proc.returncode == 0 and "idle for 2 s" in proc.stderr, proc.stderr
    assert "drive node 1: 0 SYNC cycles" in proc.stderr and "INIT" in proc.stderr, proc.stderr


def test_cia408_conformance_subset_against_a_drive_process_on_udp_multicast(tmp_path):
    """test_hil_vcan's conformance subset (canopen master here, `drsc hil drive` in its own process) on the host."""
    from test_hil_vcan import _cia408_subset_against_a_drive_process  # its module's tests skip here (no vcan0)

    _, _, _, group, _, port = _bus()
    _cia408_subset_against_a_drive_process("udp_multicast", group, tmp_path, False, port=int(port.split("=")[1]))


def test_hil_controller_prints_its_text_summary_against_a_drive_process():
    """``drsc hil controller`` without --json: the text summary, exit 0 (it crashed with a TypeError)."""
    bus = _bus()
    drive = _start(["drive", "path1", *bus, "--idle-timeout", "60"])
    try:
        ctl = subprocess.run(
            [*DRSC, "controller", "path1", *bus, "--duration", "0.3", "--wait-nodes", "60"],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
    finally:
        _reap(drive)
    assert ctl.returncode == 0, ctl.stderr
    assert "Traceback" not in ctl.stderr and "internal error" not in ctl.stderr
    lines = ctl.stdout.splitlines()
    assert lines[0].startswith("scenario path1: drsc"), ctl.stdout
    assert any(ln.lstrip().startswith("hil ") and "300 cycles" in ln for ln in lines), ctl.stdout


def test_one_drive_process_serves_two_controller_runs(tmp_path):
    """The drives stay on the bus after a run (issue 21): the master gone, their heartbeat consumer (0x1016)
    faults them (EMCY 0x8130, FAULT_HOLD, pre-operational); the next `hil controller` resets the fault at
    configure and runs again from where the axes are (they did not go back to the start: --start-from-measured;
    without it the start check refuses, one line)."""
    bus = _bus()
    listener = _Listener(bus)
    drive = _start(["drive", "path1", *bus])
    runs = []
    try:
        for k in range(3):
            cmd = [*DRSC, "controller", "path1", *bus, "--duration", "0.3", "--json", "--wait-nodes", "60"]
            ctl = subprocess.run(
                cmd + (["--start-from-measured"] if k == 2 else []), capture_output=True, text=True, timeout=TIMEOUT_S
            )
            if k == 1:  # the axes are where the first run left them, 10 mm from the path's start
                assert ctl.returncode == 2 and "from the path's start" in ctl.stderr, ctl.stderr
                continue
            assert ctl.returncode == 0, ctl.stderr
            runs.append(json.loads(ctl.stdout))
            if k == 0:
                listener.wait_for_emcy(C.EMCY_HEARTBEAT, {1, 2})  # the master's heartbeat is gone
        assert drive.poll() is None
        drive.send_signal(signal.SIGTERM)
        _, drive_err = drive.communicate(timeout=TIMEOUT_S)
    finally:
        listener.shutdown()
        _reap(drive)
    for s in runs:
        assert s["cycles"] == 300 and s["fault"] is None, s
    assert "drive node 1: 602 SYNC cycles" in drive_err, drive_err  # 2 x (300 + the safe stop's SYNC)


def test_frame_waiting_polls_the_udp_multicast_socket_and_is_none_without_one():
    """hil.rt.frame_waiting: True exactly while a datagram is queued (the cyclic loops skip python-can's recv(0)
    on False); a bus with no file descriptor (virtual) gets None, and the loops ask the bus itself."""
    from hil.rt import frame_waiting

    opts = _bus()
    bus = can.Bus(interface="udp_multicast", channel=opts[3], port=int(opts[5].split("=")[1]))
    try:
        waiting = frame_waiting(bus)
        assert waiting is not None and not waiting()
        bus.send(can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False))  # handed back to us
        deadline = time.monotonic() + 2.0
        while not waiting() and time.monotonic() < deadline:
            time.sleep(1e-3)
        assert waiting()
        assert bus.recv(0.0).arbitration_id == 0x80
        assert not waiting()
    finally:
        bus.shutdown()
    virtual = can.Bus(interface="virtual", channel="frame_waiting_test")
    try:
        assert frame_waiting(virtual) is None
    finally:
        virtual.shutdown()


class _ThirdNode(_Listener):
    """A third node on the private bus (issue 22's red team): a _Listener whose thread also counts the SYNCs, keeps
    every SDO answer of the drives and calls ``act(self, msg)`` on each frame (it sends from there)."""

    def __init__(self, bus: list[str], act=None):
        self.act = act
        self.syncs = 0
        self.struck = False
        self.before = 0  # len(sdo_answers) when it struck: the answers to its own requests come after
        self.sdo_answers: list[tuple[int, bytes]] = []  # (node, data) of every SDO answer on the bus
        super().__init__(bus)

    def _on(self, msg) -> None:
        super()._on(msg)
        cob = msg.arbitration_id
        if cob == C.COB_SYNC:
            self.syncs += 1
        elif C.COB_SDO_TX < cob <= C.COB_SDO_TX + 0x7F and len(msg.data) == 8:
            self.sdo_answers.append((cob - C.COB_SDO_TX, bytes(msg.data)))
        if self.act is not None:
            self.act(self, msg)

    def send(self, cob: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))

    def sdo_answer(self, node: int, index: int, sub: int, after: int = 0, download: bool = False) -> bytes:
        """The first SDO answer of ``node`` for ``index``:``sub`` among the answers from number ``after`` on
        (``download``: only a download's, 0x60 or an abort, not the master's reads of the same object)."""
        mux = struct.pack("<HB", index, sub)
        end = time.monotonic() + TIMEOUT_S
        while time.monotonic() < end:
            for n, data in self.sdo_answers[after:]:
                if n == node and data[1:4] == mux and (not download or data[0] in (0x60, 0x80)):
                    return data
            time.sleep(0.01)
        pytest.fail(f"no SDO answer of node {node} for 0x{index:04X}:{sub} within {TIMEOUT_S} s")

    def sdo_read(self, node: int, index: int, sub: int = 0) -> int:
        """Expedited upload of an integer object of ``node`` (this node as an SDO client)."""
        after = len(self.sdo_answers)
        self.send(C.COB_SDO_RX + node, struct.pack("<BHB4x", 0x40, index, sub))
        data = self.sdo_answer(node, index, sub, after)
        assert data[0] & 0xE0 == 0x40, f"SDO read 0x{index:04X}:{sub} of node {node}: {data.hex()}"
        size = 4 - ((data[0] >> 2) & 0x3) if data[0] & 0x01 else 4
        return int.from_bytes(data[4 : 4 + size], "little", signed=True)


def _controller_against_a_third_node(tmp_path, act, extra: list[str] = ()):
    """`hil drive` and `hil controller` processes and a third node ``act`` on one private bus: the controller runs
    to its end; then each drive's status word (the third node's SDO read) and its last line (SIGTERM).

    Returns (controller's JSON summary, its exit code, {node: status word}, {node: the drive's line}, third node).
    """
    bus = _bus()
    cap = tmp_path / "cap.log"
    third = _ThirdNode(bus, act)
    drive = _start(["drive", "path1", *bus])
    ctl = _start(
        ["controller", "path1", *bus, "--duration", "60", "--json", "--log", str(cap), "--wait-nodes", "60", *extra]
    )
    try:
        out, err = ctl.communicate(timeout=TIMEOUT_S)
        assert "Traceback" not in err, err
        status = {node: third.sdo_read(node, 0x6041) & 0xFFFF for node in (1, 2)}
        assert drive.poll() is None, "the drive process left the bus"
        drive.send_signal(signal.SIGTERM)
        _, drive_err = drive.communicate(timeout=TIMEOUT_S)
    finally:
        third.shutdown()
        _reap(drive, ctl)
    lines = {}
    for node in (1, 2):
        lines[node] = next((ln for ln in drive_err.splitlines() if ln.startswith(f"drive node {node}:")), drive_err)
    return json.loads(out), ctl.returncode, status, lines, third


def _assert_held(status: dict, lines: dict) -> None:
    """Every drive, from its own side: HOLD or FAULT_HOLD (status word 0x6041 and its last line), spool demand 0,
    NMT pre-operational, not OPERATIONAL."""
    for node in (1, 2):
        assert status[node] & C.SW_STATE_MASK in (C.HOLD, C.FAULT_HOLD), (node, hex(status[node]))
        line = lines[node]
        assert ("HOLD" in line or "FAULT_HOLD" in line) and "ACTIVE" not in line, line
        assert "spool demand 0 counts" in line and "NMT pre-operational" in line, line


FORGED_NMT = {"stop": C.NMT_STOP, "pre-op": C.NMT_PRE_OPERATIONAL, "reset-comm": C.NMT_RESET_COMMUNICATION}


@pytest.mark.parametrize("what", FORGED_NMT)
def test_a_forged_nmt_command_from_a_third_process_holds_the_drives(tmp_path, what):
    """Issue 22 item 7: a third node sends NMT stop / pre-operational / reset communication to drive 2 while
    `hil controller` runs against a `hil drive` process: nmt-forged, exit 1, both drives held, not OPERATIONAL."""

    def act(node, msg):
        if msg.arbitration_id == C.COB_SYNC and node.syncs == 300 and not node.struck:
            node.struck = True
            node.send(C.COB_NMT, bytes([FORGED_NMT[what], 2]))

    summary, code, status, lines, third = _controller_against_a_third_node(tmp_path, act)
    fault = summary["hil_fault"]
    assert code == 1 and fault["kind"] == "nmt-forged" and fault["node"] == 2, summary["fault"]
    assert third.struck
    assert f"NMT 0x{FORGED_NMT[what]:02X}" in fault["reason"], fault
    # detection: in the cycle the forged frame came in (the SYNCs before it in the capture, minus one) or the next
    frames = _frames(tmp_path / "cap.log")
    sent = bytes([FORGED_NMT[what], 2])
    first_sync = next(i for i, m in enumerate(frames) if m.arbitration_id == C.COB_SYNC)
    forged = next(
        i for i, m in enumerate(frames) if i > first_sync and m.arbitration_id == C.COB_NMT and bytes(m.data) == sent
    )
    came_in = sum(m.arbitration_id == C.COB_SYNC for m in frames[:forged]) - 1
    assert came_in >= 299 and 0 <= fault["cycle"] - came_in <= 1, (fault, came_in)
    # the capture: the forged frame the only NMT frame received; the master's own, handed back by udp_multicast,
    # are in it once, as sent (as its own SYNCs are)
    received = [(i, bytes(m.data)) for i, m in enumerate(frames) if m.arbitration_id == C.COB_NMT and m.is_rx]
    assert received == [(forged, sent)], received
    assert summary["stop"]["unconfirmed"] == [], summary["stop"]
    _assert_held(status, lines)


def test_a_hold_setpoint_poisoned_by_a_third_process_in_the_configure_window_is_refused(tmp_path):
    """Issue 22 item 7: right after drive 2 answered the master's read-back of 0x6314:01 in configure, a third node
    writes it to 16384 (+100 %: every hold would open the valve fully). The read-back after NMT start finds it:
    config-changed, the setpoint written back to 0, no cycle run, exit 1; both drives hold with spool 0."""
    mux = struct.pack("<HB", 0x6314, 1)

    def act(node, msg):
        upload = msg.arbitration_id == C.COB_SDO_TX + 2 and len(msg.data) == 8 and msg.data[0] & 0xE0 == 0x40
        if upload and bytes(msg.data[1:4]) == mux and not node.struck:
            node.struck, node.before = True, len(node.sdo_answers)
            node.send(C.COB_SDO_RX + 2, bytes([0x2B]) + mux + struct.pack("<hxx", 16384))

    summary, code, status, lines, third = _controller_against_a_third_node(tmp_path, act)
    fault = summary["hil_fault"]
    assert code == 1 and fault["kind"] == "config-changed" and fault["node"] == 2, summary["fault"]
    assert "0x6314:01 (hold setpoint) reads 16384, configured 0" in fault["reason"], fault
    assert "written back to 0)" in fault["reason"], fault
    assert third.struck and third.sdo_answer(2, 0x6314, 1, third.before, True)[0] == 0x60  # taken (pre-operational)
    assert fault["cycle"] == 0 and summary["cycles"] == 0, summary
    assert summary["stop"]["unconfirmed"] == [], summary["stop"]
    _assert_held(status, lines)


def test_watchdogs_switched_off_by_a_third_process_in_operational_then_the_controller_killed(tmp_path):
    """Issue 22 item 7: in OPERATIONAL a third node writes each drive's RPDO1 event timer 0x1400:05 = 0 and consumer
    heartbeat 0x1016:01 = 0, then the controller is killed with SIGKILL. This drive refuses both in OPERATIONAL
    (abort 0x08000022, hil/drive.py's safety-related objects), so nothing changed for the background read-back to
    find, and the watchdogs it kept stop the valves: EMCY 0x8250, FAULT_HOLD, spool 0, pre-operational."""
    bus = _bus()
    cap = tmp_path / "cap.log"
    writes = [(0x1400, 5, 2), (0x1016, 1, 4)]  # (index, sub, size), value 0: the watchdog off

    def act(node, msg):
        if msg.arbitration_id == C.COB_SYNC and node.syncs == 300 and not node.struck:
            node.struck = True
            node.before = len(node.sdo_answers)
            for drive in (1, 2):
                for index, sub, size in writes:
                    node.send(C.COB_SDO_RX + drive, struct.pack("<BHB4x", 0x23 | (4 - size) << 2, index, sub))

    third = _ThirdNode(bus, act)
    drive = _start(["drive", "path1", *bus])
    ctl = _start(["controller", "path1", *bus, "--duration", "60", "--json", "--log", str(cap), "--wait-nodes", "60"])
    try:
        _wait_for_syncs(cap, 300, ctl)
        end = time.monotonic() + TIMEOUT_S
        while not third.struck and time.monotonic() < end:
            time.sleep(0.01)
        answers = {(d, i, s): third.sdo_answer(d, i, s, third.before, True) for d in (1, 2) for i, s, _ in writes}
        # more than one round of the background read-back (46 objects, one every 20 cycles: 920 cycles): had a
        # write been taken, the controller would have held on it (config-changed) and exited before this
        _wait_for_syncs(cap, 300 + 1000, ctl)
        ctl.send_signal(signal.SIGKILL)
        ctl.communicate(timeout=TIMEOUT_S)
        third.wait_for_emcy(C.EMCY_RPDO_TIMEOUT, {1, 2})
        status = {node: third.sdo_read(node, 0x6041) & 0xFFFF for node in (1, 2)}
        drive.send_signal(signal.SIGTERM)
        _, drive_err = drive.communicate(timeout=TIMEOUT_S)
    finally:
        third.shutdown()
        _reap(drive, ctl)
    for key, data in answers.items():
        assert data[0] == 0x80 and struct.unpack_from("<I", data, 4)[0] == 0x08000022, (key, data.hex())
    assert ctl.returncode == -signal.SIGKILL
    for node in (1, 2):
        assert status[node] & C.SW_STATE_MASK == C.FAULT_HOLD, (node, hex(status[node]))
        line = next((ln for ln in drive_err.splitlines() if ln.startswith(f"drive node {node}:")), drive_err)
        assert "FAULT_HOLD" in line and "EMCY 0x8250" in line and "spool demand 0 counts" in line, line
        assert "NMT pre-operational" in line, line


def test_a_second_controller_run_after_an_rpdo_timeout_fault_recovers_the_drives(tmp_path):
    """The controller killed (SIGKILL) mid-run: the drives' RPDO timers fault them (EMCY 0x8250, FAULT_HOLD,
    pre-operational). A second `hil controller` on the same drive process, without a power cycle, resets the
    fault at configure (0x6040 0x3 then 0xB) and runs from where the axes are: exit 0, no fault, stop confirmed."""
    bus = _bus()
    cap = tmp_path / "cap.log"
    listener = _Listener(bus)
    drive = _start(["drive", "path1", *bus])
    ctl = _start(["controller", "path1", *bus, "--duration", "60", "--log", str(cap), "--wait-nodes", "60"])
    try:
        _wait_for_syncs(cap, 500, ctl)
        ctl.send_signal(signal.SIGKILL)
        ctl.communicate(timeout=TIMEOUT_S)
        listener.wait_for_emcy(C.EMCY_RPDO_TIMEOUT, {1, 2})
        again = subprocess.run(
            [*DRSC, "controller", "path1", *bus, "--duration", "0.3", "--json", "--wait-nodes", "60"]
            + ["--start-from-measured"],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
        assert drive.poll() is None
        drive.send_signal(signal.SIGTERM)
        _, drive_err = drive.communicate(timeout=TIMEOUT_S)
    finally:
        listener.shutdown()
        _reap(drive, ctl)
    assert again.returncode == 0, again.stderr
    summary = json.loads(again.stdout)
    assert summary["fault"] is None and summary["cycles"] == 300, summary
    assert summary["stop"]["unconfirmed"] == [] and summary["drives_after_stop"] == {"1": "HOLD", "2": "HOLD"}
    for node in (1, 2):
        line = next((ln for ln in drive_err.splitlines() if ln.startswith(f"drive node {node}:")), drive_err)
        assert "EMCY 0x8250" in line and "spool demand 0 counts" in line and "NMT pre-operational" in line, line
        assert "HOLD" in line and "ACTIVE" not in line, line
