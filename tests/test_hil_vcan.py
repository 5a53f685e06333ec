"""HIL over a real SocketCAN vcan0: drives and controller as separate processes, lockstep equals the simulation.

Marked ``vcan``: they run where vcan0 exists and skip with the reason
elsewhere (this project's build machine has no AF_CAN in its kernel). Inside
a VM with a full kernel (boots it, creates vcan0, sets TEST_VCAN=1):

    hil/vm/run_in_vm.sh python3 -m pytest -m vcan tests/test_hil_vcan.py

With TEST_VCAN=1 a missing vcan0 is a failure, not a skip. Python runs about
35x slower in that software-emulated VM: the runs are short and every wait
is generous.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from hil.bus import socketcan_problem  # light: this module must not pull in numba (minutes to import in the VM)
from hil.testing import no_bus_leak  # noqa: F401  (autouse)

CHANNEL = "vcan0"
PROBLEM = socketcan_problem(CHANNEL)
if PROBLEM and os.environ.get("TEST_VCAN") == "1":
    raise RuntimeError(f"TEST_VCAN=1 but socketcan {CHANNEL} is unusable: {PROBLEM}")

pytestmark = [pytest.mark.vcan, pytest.mark.skipif(PROBLEM is not None, reason=f"socketcan {CHANNEL}: {PROBLEM}")]

DURATION_S = "0.2"
SLOW = os.environ.get("TEST_VCAN") == "1"  # in the emulated VM: each process needs ~2 min to import numba
TIMEOUT_S = 800 if SLOW else 120


def test_drives_and_controller_as_separate_processes(tmp_path):
    drsc = [sys.executable, "-m", "drsc_rt.cli", "hil"]
    bus = ["-i", "socketcan", "-c", CHANNEL, "--duration", DURATION_S, "--heartbeat-ms", "500" if SLOW else "100"]
    # one process emulating both drive nodes (one numba import less in the slow VM), one controller process
    drive = subprocess.Popen(
        [*drsc, "drive", "path1", *bus, "--node", "1", "--node", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    controller = [*drsc, "controller", "path1", *bus, "--json", "--check", "--wait-nodes", str(TIMEOUT_S)]
    controller += ["--tpdo-timeout-ms", "10000" if SLOW else "1000", "--log", str(tmp_path / "vcan.log")]
    controller += ["--rpdo-timeout-ms", "20000" if SLOW else "1000"]  # the drives' receive deadline (wall time)
    try:
        ctl = subprocess.run(controller, capture_output=True, text=True, timeout=TIMEOUT_S)
        assert drive.poll() is None, "the drive process left the bus after the run"  # a powered device stays
        drive.send_signal(signal.SIGTERM)
        _, drive_err = drive.communicate(timeout=120)
    finally:
        if drive.poll() is None:
            drive.kill()
            drive.communicate()
    assert ctl.returncode == 0, ctl.stderr
    assert drive.returncode == 143, drive_err  # ended by the SIGTERM, after each drive's line
    summary = json.loads(ctl.stdout)
    assert summary["cycles"] == 200 and summary["frames_lost"] == 0 and summary["fault"] is None
    # --check: the controller process ran the reference simulation (frames' rounding, no bus) and compared
    # every one of the 200 samples: the largest deviation must be within 1e-9 mm (it is 0 here)
    assert summary["reference_samples"] == 200 and summary["max_deviation_mm"] <= 1e-9
    # 200 cycles and the safe stop's SYNC, after which the drives hold
    assert "drive node 1: 201 SYNC cycles" in drive_err and "drive node 2: 201 SYNC cycles" in drive_err
    assert summary["drives_after_stop"] == {"1": "HOLD", "2": "HOLD"}
    assert (tmp_path / "vcan.log").stat().st_size > 0


def _cia408_subset_against_a_drive_process(interface: str, channel: str, tmp_path, slow: bool, port=None) -> None:
    """tests/test_cia408_conformance.py's boot-up, state walk, TPDO remap and RPDO timeout checks, from this process
    (canopen on ``interface``/``channel``, udp_multicast's ``port``) against `drsc hil drive` in its own process."""
    # lazily, so collection stays light; test_cia408_conformance imports canopen, not numba (the drive is elsewhere)
    import can
    import test_cia408_conformance as K

    node = 1
    timeout_s = 800 if slow else 120  # boot-up: the drive process imports numba first
    event_timer_ms, rpdo_period_s = (3000, 0.3) if slow else (300, 0.05)
    bus_kwargs = {} if port is None else {"port": port}
    bus = can.Bus(interface=interface, channel=channel, **bus_kwargs)
    master = K.Master(bus, node_id=node, sdo_timeout_s=30 if slow else 5)
    cmd = [sys.executable, "-m", "drsc_rt.cli", "hil", "drive", "path1", "-i", interface, "-c", channel]
    cmd += [] if port is None else ["--bus-kwargs", f"port={port}"]
    cmd += ["--node", str(node), "--heartbeat-ms", "500" if slow else "100"]
    err_path = tmp_path / "drive.err"
    drive = None
    try:
        with open(err_path, "w") as err_file:  # a file, not a pipe: nothing can block the drive's writes
            drive = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err_file, text=True)
        K.check_boot_up(master, timeout_s=timeout_s)
        K.check_state_walk(master)  # INIT -> DISABLED -> HOLD -> ACTIVE by SDO, pre-operational
        K.remap_tpdo1_to_position(master)
        master.nmt(K.NMT_START)
        # first SYNCs in OPERATIONAL: any slow first plant step happens here, before the RPDO deadline is armed
        K.check_tpdo1_carries_position_only(master, timeout_s=timeout_s)
        # the reaction takes the drive to pre-operational; it stays on the bus and answers SDO (FAULT_HOLD)
        K.check_rpdo_timeout(master, event_timer_ms, rpdo_period_s, timeout_s=timeout_s)
        drive.send_signal(signal.SIGTERM)
        drive.wait(timeout=timeout_s)
    finally:
        if drive is not None and drive.poll() is None:
            drive.kill()
            drive.wait()
        master.close()
    err = err_path.read_text()
    assert drive.returncode == 143, err  # ended by the SIGTERM
    # `hil drive --help`: each drive's line, then why the process ended (here the signal's line, as after --idle-timeout
    # its "idle" line); the drive faulted on its RPDO timer and stayed on the bus in pre-operational until then
    *_, line, last = err.strip().splitlines()
    assert last == "drsc: terminated (SIGTERM)", err
    assert line.startswith(f"drive node {node}:") and "FAULT_HOLD" in line and "EMCY 0x8250" in line, err
    assert "NMT pre-operational" in line, line


def test_cia408_conformance_subset_against_a_drive_process(tmp_path):
    _cia408_subset_against_a_drive_process("socketcan", CHANNEL, tmp_path, SLOW)


def test_a_foreign_master_commissions_the_drive_process_on_vcan(tmp_path):
    """tests/test_foreign_master.py's PLC-like walk (python-canopen only on the master side) on vcan0."""
    import test_foreign_master as M  # canopen, no numba: light in the VM

    M.commission(
        {"interface": "socketcan", "channel": CHANNEL},
        M.drive_command("socketcan", CHANNEL, None),
        tmp_path,
        slow=SLOW,
    )


def test_the_exported_controller_steps_the_loop_on_vcan_as_numba_does(tmp_path):
    """issue 23 item 8 on a real SocketCAN bus: `drsc hil controller --backend c:DIR` (and st:DIR where iec2c is
    built: in the VM, `VM_PASS_ENV=DRSC_MATIEC_HOME` with the folder st_tools.sh built it in) against a drive
    process each, lockstep, --check: every sample equals the numba reference simulation."""
    export = (  # one process (one numba import in the slow VM); the kinds it exported, in a file
        "from drsc_rt import cli\nfrom drsc_rt.export import backend\nkinds = []\n"
        "import os\nfrom pathlib import Path\nhome = os.environ.get('DRSC_MATIEC_HOME')\n"
        "def have(kind):  # an iec2c already built (in the slow VM, never build it)\n"
        "    return kind == 'c' or bool(home) and Path(home, 'matiec', 'iec2c').exists()\n"
        "for kind in ('c', 'st'):\n"
        "    if f'{kind}:DIR' in backend.BACKENDS and have(kind):\n"
        f"        assert cli.main(['export', kind, 'path1', '--out', {str(tmp_path)!r} + '/' + kind]) == 0\n"
        "        kinds.append(kind)\n"
        f"open({str(tmp_path / 'kinds')!r}, 'w').write(' '.join(kinds))\n"
    )
    done = subprocess.run([sys.executable, "-c", export], capture_output=True, text=True, timeout=TIMEOUT_S)
    assert done.returncode == 0, done.stderr
    kinds = (tmp_path / "kinds").read_text().split()
    drsc = [sys.executable, "-m", "drsc_rt.cli", "hil"]
    bus = ["-i", "socketcan", "-c", CHANNEL, "--duration", DURATION_S, "--heartbeat-ms", "500" if SLOW else "100"]
    summaries = {}
    for kind in kinds:  # a drive process each: after a run its axes are where the path left them
        drive = subprocess.Popen(
            [*drsc, "drive", "path1", *bus, "--node", "1", "--node", "2"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            controller = [*drsc, "controller", "path1", *bus, "--json", "--check", "--wait-nodes", str(TIMEOUT_S)]
            controller += ["--tpdo-timeout-ms", "10000" if SLOW else "1000", "--backend", f"{kind}:{tmp_path / kind}"]
            controller += ["--rpdo-timeout-ms", "20000" if SLOW else "1000"]
            ctl = subprocess.run(controller, capture_output=True, text=True, timeout=TIMEOUT_S)
            assert ctl.returncode == 0, (kind, ctl.stderr)
            summaries[kind] = json.loads(ctl.stdout)
        finally:
            drive.send_signal(signal.SIGTERM)
            try:
                drive.communicate(timeout=120)
            finally:
                if drive.poll() is None:
                    drive.kill()
                    drive.communicate()
    assert "c" in summaries, kinds
    matiec = os.environ.get("DRSC_MATIEC_HOME")  # hil/vm: VM_PASS_ENV=DRSC_MATIEC_HOME, as .ci/run does
    if matiec and os.path.exists(os.path.join(matiec, "matiec", "iec2c")):
        assert "st" in summaries, kinds
    for kind, s in summaries.items():
        assert s["cycles"] == 200 and s["fault"] is None and s["frames_lost"] == 0, (kind, s["fault"])
        # bit for bit: the reference is the numba kernel's closed loop with the frames' rounding
        assert s["reference_samples"] == 200 and s["max_deviation_mm"] == 0.0, (kind, s["max_deviation_mm"])
        assert s["drives_after_stop"] == {"1": "HOLD", "2": "HOLD"}, kind
