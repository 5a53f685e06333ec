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
        [*drsc, "drive", "path1", *bus, "--node", "1", "--node", "2", "--idle-timeout", str(TIMEOUT_S)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    controller = [*drsc, "controller", "path1", *bus, "--json", "--check", "--wait-nodes", str(TIMEOUT_S)]
    controller += ["--tpdo-timeout-ms", "10000" if SLOW else "1000", "--log", str(tmp_path / "vcan.log")]
    controller += ["--rpdo-timeout-ms", "20000" if SLOW else "1000"]  # the drives' receive deadline (wall time)
    try:
        ctl = subprocess.run(controller, capture_output=True, text=True, timeout=TIMEOUT_S)
        _, drive_err = drive.communicate(timeout=120)
    finally:
        if drive.poll() is None:
            drive.kill()
            drive.communicate()
    assert ctl.returncode == 0, ctl.stderr
    assert drive.returncode == 0, drive_err
    summary = json.loads(ctl.stdout)
    assert summary["cycles"] == 200 and summary["frames_lost"] == 0 and summary["fault"] is None
    # --check: the controller process ran the reference simulation (frames' rounding, no bus) and compared
    # every one of the 200 samples: the largest deviation must be within 1e-9 mm (it is 0 here)
    assert summary["reference_samples"] == 200 and summary["max_deviation_mm"] <= 1e-9
    # 200 cycles and the safe stop's SYNC, after which the drives hold
    assert "drive node 1: 201 SYNC cycles" in drive_err and "drive node 2: 201 SYNC cycles" in drive_err
    assert summary["drives_after_stop"] == {"1": "HOLD", "2": "HOLD"}
    assert (tmp_path / "vcan.log").stat().st_size > 0
