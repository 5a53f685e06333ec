"""A foreign master commissions `drsc hil drive` the way a PLC does (issue 21, item 8).

The master side is python ``canopen`` only (``Network``, ``RemoteNode`` from
the device's EDS, SDO, NMT, SYNC producer, ``node.rpdo``/``node.tpdo``
read/save/start, EMCY consumer); nothing of drsc_rt or hil/ runs on it. The
drive is `drsc hil drive path1 --node 1 --mode realtime --identity ...` in its
own process over python-can's udp_multicast (each process receives its own
frames too; a private group and port per test). The walk:

boot-up -> identity check (0x1018 as --identity says) -> SDO configuration in
pre-operational (heartbeat producer 0x1017, consumer 0x1016 of this master,
0x1029, 0x1006 = 2 ms, hold setpoint, modes) -> PDO mapping with canopen's
read/save -> OPERATIONAL, SYNC every 2 ms, RPDO1 every 2 ms -> setpoints (the
axis moves) -> NMT stop (the drive stays on the bus, heartbeat 0x04, holds)
-> pre-operational, reconfigure (0x1006 = 10 ms, RPDO1 event timer; a safety
object refused in OPERATIONAL) -> start again at 10 ms (the axis moves at the
same speed: the plant advances by the time between SYNCs) -> the axis at
rest, the master's RPDOs stop: EMCY 0x8250, FAULT_HOLD, pre-operational ->
fault reset over SDO -> start again, ACTIVE, the axis moves -> NMT reset
node: boot-up, the axis where it was. The drive ends on SIGTERM (exit 143).

tests/test_hil_vcan.py runs the same walk on vcan0 in the VM.
"""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

canopen = pytest.importorskip("canopen")

ROOT = Path(__file__).resolve().parents[1]
EDS = ROOT / "hil" / "drsc_drive.eds"  # the device's EDS, as a PLC project imports it
NODE = 1
MASTER = 100  # this master's node id (heartbeat 0x764)
IDENTITY = (0x0000_04A2, 0x0040_8001, 0x0003_0002)  # what "the user's project" expects: vendor, product, revision
BOOT_S = 120  # the drive process imports numba and compiles from the cache first
WAIT_S = 10.0
# spool setpoint, 16384 = 100 %: about -9 mm/s, away from path1's environment at -30 mm (the axis starts at
# -55 mm of +/-100 mm): the walk's 2.4 s of motion end near -75 mm, in free travel all the way
SETPOINT = -800
# In the emulated VM (slow) the periods grow 10x, so a velocity window needs longer holds to see 10 TPDOs at a
# 100 ms SYNC: there the walk moves 3x as long at half the setpoint (about -4 mm/s, 7.2 s: near -80 mm). The
# periods' 10x on the holds as well drove the axis into its end of travel at -100 mm (0.00 mm/s at 100 ms).
SLOW_HOLD, SLOW_SETPOINT = 3, SETPOINT // 2
FREE_TRAVEL_END_COUNTS = -950_000  # -95 mm (0.1 um): the end of travel is at -100 mm
EMCY_RPDO_TIMEOUT, EMCY_RESET = 0x8250, 0x0000
ABORT_DEVICE_STATE = 0x08000022


def udp_bus() -> tuple[str, int]:
    """A private udp_multicast group and port (python-can binds ("", port): a port of its own isolates)."""
    return f"239.74.{random.randint(1, 250)}.{random.randint(1, 250)}", random.randint(20000, 60000)


def drive_command(interface: str, channel: str, port: int | None) -> list[str]:
    cmd = [sys.executable, "-m", "drsc_rt", "hil", "drive", "path1", "-i", interface, "-c", channel, "--node", "1"]
    if port is not None:
        cmd += ["--bus-kwargs", f"port={port}"]
    return cmd + ["--mode", "realtime", "--identity", ":".join(f"0x{v:X}" for v in IDENTITY)]


class Positions:
    """TPDO1's axis position 0x6601:01 with canopen's reception time, recorded by a PDO callback."""

    def __init__(self, tpdo):
        self.samples: list[tuple[float, int]] = []
        self.lock = threading.Lock()
        tpdo.add_callback(self._on_tpdo)

    def _on_tpdo(self, pdo) -> None:
        with self.lock:
            self.samples.append((pdo.timestamp, pdo[0x6601].raw))

    def velocity(self, t0: float, t1: float) -> float:
        """Mean velocity between the first sample after t0 and the last before t1, counts/s."""
        with self.lock:
            window = [s for s in self.samples if t0 <= s[0] <= t1]
        assert len(window) >= 10, f"{len(window)} TPDO1 in the window"
        (ta, xa), (tb, xb) = window[0], window[-1]
        # a window that reached the end of travel measures the stop, not the speed of the plant's integration
        assert min(xa, xb) > FREE_TRAVEL_END_COUNTS, f"the axis reached {min(xa, xb) * 1e-4:.2f} mm: end of travel"
        return (xb - xa) / (tb - ta)


def wait_emcy(node, code: int, since: int, timeout: float = WAIT_S):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for e in node.emcy.log[since:]:
            if e.code == code:
                return e
        time.sleep(0.01)
    return None


def commission(master_bus_kwargs: dict, drive_cmd: list[str], tmp_path: Path, slow: bool = False) -> None:
    """The whole walk against the drive process started with ``drive_cmd``; asserts at every step."""
    scale = 10 if slow else 1  # the emulated VM runs Python ~35x slower: periods and waits grow
    hold, setpoint = (SLOW_HOLD, SLOW_SETPOINT) if slow else (1, SETPOINT)  # the travel stays inside the stroke
    err_path = tmp_path / "drive.err"
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05
    network.connect(**master_bus_kwargs)
    node = canopen.RemoteNode(NODE, str(EDS))
    node.sdo.RESPONSE_TIMEOUT = 2.0 * scale
    network.add_node(node)
    heartbeat = None
    with open(err_path, "w") as err:  # a file, not a pipe: nothing can block the drive's writes
        drive = subprocess.Popen(drive_cmd, stdout=subprocess.DEVNULL, stderr=err)
    try:
        # ---------------------------------------------------------------- boot-up and identity
        node.nmt.wait_for_bootup(BOOT_S * scale)
        assert node.nmt.state == "PRE-OPERATIONAL"
        identity = tuple(node.sdo[0x1018][sub].raw for sub in (1, 2, 3))
        assert identity == IDENTITY, [hex(v) for v in identity]
        assert node.sdo[0x1000].raw & 0xFFFF == 408  # CiA 408 device profile
        # ---------------------------------------------------------------- SDO configuration
        node.nmt.state = "PRE-OPERATIONAL"
        heartbeat = network.send_periodic(0x700 + MASTER, bytes([0x05]), 0.05 * scale)
        node.sdo[0x1017].raw = 50 * scale  # the drive's heartbeat
        node.sdo[0x1016][1].raw = MASTER << 16 | 500 * scale  # it watches this master
        node.sdo[0x1029][1].raw = 0  # communication error: to pre-operational
        node.sdo[0x1006].raw = 2000 * scale  # 2 ms PLC task
        node.sdo[0x6314][1].raw = 0
        node.sdo[0x6042].raw = 1
        node.sdo[0x6043].raw = 2
        node.nmt.wait_for_heartbeat(WAIT_S * scale)
        assert node.nmt.state == "PRE-OPERATIONAL"
        # ---------------------------------------------------------------- PDO mapping, canopen's way
        node.rpdo.read()
        node.tpdo.read()
        rpdo, tpdo = node.rpdo[1], node.tpdo[1]
        rpdo.clear()
        rpdo.add_variable(0x6040)
        rpdo.add_variable(0x6300, 1)
        rpdo.trans_type = 1
        rpdo.event_timer = 100 * scale
        rpdo.enabled = True
        rpdo.save()
        tpdo.clear()
        tpdo.add_variable(0x6041)
        tpdo.add_variable(0x6601, 1)
        tpdo.trans_type = 1
        tpdo.enabled = True
        tpdo.save()
        positions = Positions(tpdo)

        def run_phase(period_s: float, words: tuple[int, ...], setpoint: int, hold_s: float) -> tuple[float, float]:
            """OPERATIONAL, SYNC and RPDO1 every period_s, control words in turn, then the setpoint: its window."""
            node.nmt.state = "OPERATIONAL"
            rpdo[0x6040].raw = words[0]
            rpdo[0x6300].raw = 0
            rpdo.start(period_s)
            network.sync.start(period_s)
            for cw in words:
                rpdo[0x6040].raw = cw
                rpdo.update()
                time.sleep(10 * period_s)
            rpdo[0x6300].raw = setpoint
            rpdo.update()
            t0 = time.time()
            time.sleep(hold_s)
            return t0 + 0.3 * hold_s, t0 + hold_s

        # ---------------------------------------------------------------- 2 ms: operational, setpoints
        window = run_phase(0.002 * scale, (0x1, 0x3, 0x7), setpoint, 0.8 * hold)
        assert node.sdo[0x6041].raw & 0xF == 0b1111  # ACTIVE
        v_2ms = positions.velocity(*window)
        assert abs(v_2ms) > 1000 * 10, v_2ms  # > 1 mm/s (0.1 um counts): the comparison can fail
        # ---------------------------------------------------------------- stop: the drive stays, holding
        network.sync.stop()
        rpdo.stop()
        node.nmt.state = "STOPPED"
        time.sleep(0.3 * scale)
        assert drive.poll() is None, "the drive process left the bus on NMT stop"
        node.nmt.wait_for_heartbeat(WAIT_S * scale)
        assert node.nmt.state == "STOPPED"
        # ---------------------------------------------------------------- reconfigure in pre-operational
        node.nmt.state = "PRE-OPERATIONAL"
        node.nmt.wait_for_heartbeat(WAIT_S * scale)
        assert node.sdo[0x6041].raw & 0xF == 0b1011  # HOLD: it left OPERATIONAL while ACTIVE
        node.sdo[0x1006].raw = 10000 * scale  # a 10 ms PLC task now
        rpdo.event_timer = 300 * scale
        rpdo.save()
        # ---------------------------------------------------------------- start again at 10 ms
        window = run_phase(0.010 * scale, (0x3, 0x7), setpoint, 1.0 * hold)
        try:
            node.sdo[0x1400][5].raw = 0  # a watchdog off in operation: refused
            refused = None
        except canopen.SdoAbortedError as exc:
            refused = exc.code
        assert refused == ABORT_DEVICE_STATE, refused
        v_10ms = positions.velocity(*window)
        print(f"axis velocity at a 2 ms SYNC {v_2ms * 1e-4:.2f} mm/s, at 10 ms {v_10ms * 1e-4:.2f} mm/s")  # pytest -s
        # the plant advanced by the time between SYNCs: the same speed at 10 ms as at 2 ms (it was 5x slower).
        # Measured -9.09 and -8.50 mm/s: the plant's own speeds where the axis is then (path1 axis 1 in lockstep
        # at 1 ms: -9.09 mm/s over -57..-62 mm, -8.49 over -65..-71 mm), hence 15 % and not less
        assert abs(v_10ms - v_2ms) <= 0.15 * abs(v_2ms), (v_2ms, v_10ms)
        # ---------------------------------------------------------------- fault: the master's RPDOs stop
        rpdo[0x6300].raw = 0  # the axis at rest first: it does not travel on while the event timer runs
        rpdo.update()
        time.sleep(10 * 0.010 * scale)
        mark = len(node.emcy.log)
        rpdo.stop()
        emcy = wait_emcy(node, EMCY_RPDO_TIMEOUT, mark, WAIT_S * scale)
        assert emcy is not None, "no EMCY 0x8250 after the RPDOs stopped"
        network.sync.stop()
        node.nmt.wait_for_heartbeat(WAIT_S * scale)
        assert node.nmt.state == "PRE-OPERATIONAL"  # 0x1029:01 = 0
        assert node.sdo[0x6041].raw & 0xF == 0b0011  # FAULT_HOLD
        # ---------------------------------------------------------------- reset, recover
        mark = len(node.emcy.log)
        node.sdo[0x6040].raw = 0x3
        node.sdo[0x6040].raw = 0xB  # rising edge of R: TR11
        assert node.sdo[0x6041].raw & 0xF == 0b1011  # HOLD
        assert wait_emcy(node, EMCY_RESET, mark, WAIT_S * scale) is not None  # error reset
        window = run_phase(0.010 * scale, (0x3, 0x7), setpoint, 0.6 * hold)
        assert node.sdo[0x6041].raw & 0xF == 0b1111  # ACTIVE again, no power cycle
        assert positions.velocity(*window) * v_2ms > 0  # moving again, the same way
        network.sync.stop()
        rpdo.stop()
        # ---------------------------------------------------------------- reset node: the axis stays where it is
        node.nmt.state = "PRE-OPERATIONAL"
        where = node.sdo[0x6601][1].raw
        # the boot-up caught by a subscription armed before the command: python-canopen's wait_for_bootup, called
        # after it, misses a boot-up that arrived before it waits, or that a heartbeat overwrote before it read it
        # (it reads outside its lock); with `drsc hil drive` answering faster (1c0410f) 4 of 8 runs timed out
        booted = threading.Event()

        def on_boot(can_id, data, timestamp):
            if len(data) == 1 and data[0] == 0:
                booted.set()

        network.subscribe(0x700 + NODE, on_boot)
        node.nmt.state = "RESET"
        assert booted.wait(WAIT_S * scale), "no boot-up after NMT reset node"
        network.unsubscribe(0x700 + NODE, on_boot)
        print(f"the axis at the end of the walk: {where * 1e-4:.2f} mm")  # pytest -s
        assert node.sdo[0x6601][1].raw == where
        assert node.sdo[0x6041].raw & 0xF == 0b1000  # INIT
        assert node.sdo[0x1006].raw == 0 and node.sdo[0x1400][5].raw == 100  # reset values
        assert drive.poll() is None
    finally:
        if heartbeat is not None:
            heartbeat.stop()
        network.disconnect()
        if drive.poll() is None:
            drive.send_signal(signal.SIGTERM)
        try:
            drive.wait(timeout=60 * scale)
        except subprocess.TimeoutExpired:
            drive.kill()
            drive.wait()
    text = err_path.read_text()
    assert drive.returncode == 143, text
    assert "drive node 1:" in text and "Traceback" not in text, text


def test_a_foreign_master_commissions_the_drive_process(tmp_path):
    group, port = udp_bus()
    commission(
        {"interface": "udp_multicast", "channel": group, "port": port},
        drive_command("udp_multicast", group, port),
        tmp_path,
    )
