"""Soak benchmark (not a test; issue 9): realtime HIL with drives and controller in two processes.

    python -m benchmarks.hil_soak [--duration 600] [--scenario path1] [--priority 80] [--out DIR]

Starts ``drsc hil drive`` and ``drsc hil controller --mode realtime`` as two separate processes on
python-can's ``udp_multicast`` interface (the host bus without vcan), and next to them the bare C loop
(hil/bare_loop.c) at the same period, priority and duration: every latency figure is to be read
against the bare loop's of the same run, never as an absolute promise. While they run it samples the
resident memory (VmRSS, /proc/PID/status) of both processes every 5 s. It writes, into DIR
(``./hil-soak`` by default):

* ``soak.json``: the memory at start (first sample after the run began), at the end and its peak per
  process, the growth between them and the growth expected from the controller's logs (allocated for
  the whole run, their pages touched as the run goes: a steady growth of that size is the logs, not a
  leak); the faults seen (the controller's summary ``hil_fault``, the drive's final state, the exit
  codes), the frame and deadline counters, the SYNC lateness of the HIL against the bare loop's;
* the controller's summary (``controller.json``), both processes' stderr, the bare loop's JSON.

The scenario runs with its ``duration_s`` set to ``--duration``; the controller rides through missed
TPDOs (``--max-misses`` 1000000) and late SYNCs (``--max-lateness-ms 0``), so a host stall is counted,
not a fault: a soak is about what goes wrong slowly (memory, counters, drift), and every miss and every
late cycle is in the counters (a first run with the default 100 ms overrun limit stopped at 34.6 s on a
114 ms host stall, with other jobs starting on the machine).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GROUP = "239.74.200.9"  # a multicast group of our own (administratively scoped), not python-can's default
# ... and a port of our own: python-can binds udp_multicast to ("", port), and Linux (IP_MULTICAST_ALL,
# on by default) delivers to that socket every group any socket on the host joined on the port, so
# another run on python-can's default port 43113 would be on our bus whatever its group
PORT = 43219
COUNTERS = ("cycles", "frames_tx", "frames_rx", "frames_lost", "tpdo_missing", "tpdo_stale", "deadline_misses", "emcy")
WARMUP_S = 10.0  # memory "at start" is the first sample after this (imports, numba, configure, mlockall)


def rss_kib(pid: int) -> int | None:
    """Resident memory of ``pid`` in KiB, or None once it is gone."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def build_bare(tmp: Path) -> Path | None:
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        return None
    exe = tmp / "bare_loop"
    subprocess.run([cc, "-O2", "-std=c99", "-o", str(exe), str(ROOT / "hil" / "bare_loop.c"), "-lm"], check=True)
    return exe


def scenario_file(name: str, duration_s: float, tmp: Path) -> Path:
    from drsc_rt import scenario as S

    data = S.apply_overrides(S.load(name), duration_s=duration_s)
    path = tmp / f"{name}_soak.toml"
    path.write_text(S.dumps(S.resolve(data)), encoding="utf-8")
    return path


def hil_log_bytes_per_cycle(n_axes: int) -> int:
    """Bytes per cycle of the controller's logs (hil.controller.HilLog), allocated for the whole run."""
    from hil.run import HilLog  # noqa: F401  (the fields counted below)

    per_axis = 4 * 8 + 1 + 8  # x, command, x_ref, delta_x (f8); held (bool); status word
    shared = 3 * 8 + 8 + 2 * 8  # tau, l, sync error; fault (i8); lateness, cycle time
    return per_axis * n_axes + shared


def memory_figures(samples: list[tuple[float, int | None]]) -> dict:
    values = [(t, v) for t, v in samples if v is not None and t >= WARMUP_S]
    if not values:
        return {"samples": 0}
    (t0, first), (t1, last) = values[0], values[-1]
    return {
        "samples": len(values),
        "start_mib": first / 1024,
        "end_mib": last / 1024,
        "peak_mib": max(v for _, v in values) / 1024,
        "growth_mib": (last - first) / 1024,
        "growth_mib_per_min": (last - first) / 1024 / max((t1 - t0) / 60.0, 1e-9),
        "first_sample_s": t0,
        "last_sample_s": t1,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="seconds of realtime run (default 600)")
    ap.add_argument("--scenario", default="path1")
    ap.add_argument("--priority", type=int, default=80, help="SCHED_FIFO priority of all three (0: SCHED_OTHER)")
    ap.add_argument("--out", default="hil-soak")
    args = ap.parse_args(argv)
    if not 1.0 <= args.duration <= 86400.0:
        ap.error(f"--duration {args.duration:g} s: allowed 1 to 86400 s")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, NUMBA_CACHE_DIR=os.environ.get("NUMBA_CACHE_DIR", str(ROOT / ".ci" / "numba-cache")))
    py = [sys.executable, "-m", "drsc_rt"]
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        scen = scenario_file(args.scenario, args.duration, tmp)
        bare = build_bare(tmp)
        bus = ["-i", "udp_multicast", "-c", GROUP, "--bus-kwargs", f"port={PORT}"]
        prio = ["chrt", "-f", str(args.priority)] if args.priority > 0 and shutil.which("chrt") else []
        drive_err = open(out / "drive.err", "w", encoding="utf-8")  # noqa: SIM115 - closed below
        ctrl_err = open(out / "controller.err", "w", encoding="utf-8")  # noqa: SIM115
        drive = subprocess.Popen(
            [*prio, *py, "hil", "drive", str(scen), *bus, "--idle-timeout", "300"],
            stdout=subprocess.DEVNULL, stderr=drive_err, env=env,
        )  # fmt: skip
        time.sleep(3.0)  # the drive compiles and listens before the master looks for it
        ctrl_cmd = [*py, "hil", "controller", str(scen), *bus, "--mode", "realtime", "--max-misses", "1000000",
                    "--max-lateness-ms", "0", "--wait-nodes", "60", "--json"]  # fmt: skip
        if args.priority > 0:
            ctrl_cmd += ["--rt-priority", str(args.priority)]
        ctrl = subprocess.Popen(ctrl_cmd, stdout=subprocess.PIPE, stderr=ctrl_err, text=True, env=env)
        bare_proc = None
        if bare is not None:
            bare_proc = subprocess.Popen(
                [*prio, str(bare), "1000", str(int(args.duration)), str(args.priority)],
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            )  # fmt: skip
        t0 = time.monotonic()
        mem = {"controller": [], "drive": []}
        while ctrl.poll() is None:
            t = time.monotonic() - t0
            mem["controller"].append((t, rss_kib(ctrl.pid)))
            mem["drive"].append((t, rss_kib(drive.pid)))
            time.sleep(5.0)
        ctrl_out = ctrl.stdout.read()
        ctrl.wait()
        drive.send_signal(signal.SIGTERM)  # the drive stays on the bus after the run (issue 21) until signalled
        try:
            drive_rc = drive.wait(timeout=150)
        except subprocess.TimeoutExpired:
            drive.kill()
            drive_rc = drive.wait()
        bare_json = None
        if bare_proc is not None:
            bare_text = bare_proc.communicate()[0]
            (out / "bare.json").write_text(bare_text, encoding="utf-8")
            try:
                bare_json = json.loads(bare_text)
            except ValueError:
                bare_json = {"error": bare_text.strip()[:200]}
        drive_err.close()
        ctrl_err.close()
    (out / "controller.json").write_text(ctrl_out, encoding="utf-8")
    try:
        summary = json.loads(ctrl_out)
    except ValueError:
        summary = {"error": "no JSON summary from the controller", "stdout": ctrl_out[-500:]}
    per_sample = hil_log_bytes_per_cycle(2)
    if not isinstance(summary, dict):
        summary = {}
    report = {
        "duration_s": args.duration,
        "scenario": args.scenario,
        "priority": args.priority,
        "host": platform.node(),
        "exit_codes": {"controller": ctrl.returncode, "drive": drive_rc},
        "fault": summary.get("hil_fault"),
        "drive_final_state": (ROOT / out / "drive.err").read_text(encoding="utf-8").strip().splitlines()[-3:],
        "counters": {k: summary.get(k) for k in COUNTERS},
        "lateness_us": summary.get("lateness_us"),
        "cycle_time_us": summary.get("cycle_time_us"),
        "bare_loop": bare_json,
        "memory": {name: memory_figures(samples) for name, samples in mem.items()},
        "log_bytes_expected_mib": per_sample * args.duration * 1000 / 2**20 if per_sample else None,
    }
    (out / "soak.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
