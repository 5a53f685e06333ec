"""Benchmark (not a test): the real-time HIL loop next to a bare C loop measured in the same run.

    python3 -m hil.bench_realtime [--rate-khz 1,2,4] [--duration 10] [--priority 0,80]
                                  [--scenario path1] [--rpdo-timeout-ms 100] [--tpdo-timeout-us US]
                                  [--max-misses 3] [--bare-work-us 0] [--no-bare] [--json]
                                  [--interface drsc_inproc|virtual]
    python3 -m hil.bench_realtime --profile [--rate-khz 1] [--duration 20] [--priority 0] [--interface ...]
    python3 -m hil.bench_realtime --processes [--rate-khz 1] [--axes N] [--max-lateness-ms 100] [--route lo|host]
                                  [--profile] [...]

For each rate and each priority (0: SCHED_OTHER; N > 0: SCHED_FIFO N +
mlockall, through ``run_hil(..., rt_priority=N)``), it first runs
``hil/bare_loop.c`` (compiled now with the system ``cc`` into a temporary
folder) at the same period, for the same duration, with the same
scheduling and the same wait as the HIL (sleep to the deadline minus the
HIL's spin, then spin), then ``hil.run.run_hil`` in realtime mode on a
private in-process bus (``--interface``, drsc_inproc by default), drives in-process (one thread). It prints both side
by side:

* SYNC lateness (sent minus its absolute deadline t_0 + k dt) against the
  bare loop's lateness: p50 / p99 / p99.9 / max in us, cycles more than
  1 ms and more than one period late;
* the HIL's deadline misses (cycles where a TPDO was missing at its
  deadline, dt/2 after the SYNC by default) and its cycle work time (SYNC ->
  TPDOs -> step -> RPDOs, the drives' plant included, the wait excluded);
* the 1-minute load average before, between and after the pair, and the
  CPU time the hypervisor stole from this guest during each (/proc/stat);
* the fault a run ended with (for instance the drive's RPDO event timer,
  ``--rpdo-timeout-ms``, tripping when the host stalls the process for
  longer; or ``tpdo-timeout`` after ``--max-misses`` missed TPDOs).

The machine sets the tails: every HIL figure is to be read against the bare
loop's of the same configuration, never as an absolute promise. Figures,
not asserts. ``--bare-work-us`` makes the bare loop also busy-spin that long
after each deadline, as busy as the HIL's cycle, to see what the host does
to a loop that uses the CPU as much. No compiler: the baseline is skipped
with the reason.

``--profile`` runs the HIL instead with a timer around each function of the
cyclic path (the in-process bus's send and recv, the drives' ``_on_sync``, the
master's ``_on_frame``, the controller's step, ...) and prints the mean time per
cycle of each (inclusive) over the cyclic loop only (configure, the drives'
first numba calls and the safe stop excluded), with the timers' own cost.

``--processes`` runs the drives (``drsc hil drive``) and the controller
(``drsc hil controller --mode realtime``) in separate processes over a
private udp_multicast bus instead (``measure_processes``): the
controller's figures from its JSON summary, the drive process's CPU time
per SYNC cycle from its stderr line, each next to the bare loop's. Both
processes run in a private network namespace with the multicast over
``lo`` (``--route lo``, the default, ``hil.netns``; root), so that no frame
goes out on the host's NIC (there, in a VM, each send is an exit to the
hypervisor); ``--route host`` uses the host's routing instead. The
controller's cycle work is wall time from its SYNC to its last RPDO: it
*includes* the round trip to the drive process (the wait for its TPDOs);
the controller's own CPU time in the same span is reported beside it.
With ``--profile`` both processes run under cProfile
(``DRSC_HIL_PROFILE``, ``hil.rt.CyclicProfile``) and each one's functions
of most own time per cycle are printed under the row.

Changing the rate sets the scenario's ``dt_s``. Everything the controller
derives from it (filters, integrators, the path's sample times) follows
(``drsc_rt.config.build_params``); the plant's RK4 sub-steps are scaled so
its step stays at most the scenario's (``scaled_substeps``). The HIL's
frame counts per cycle do not change, so the nominal bus load grows with
the rate (reported; an in-process bus has no bitrate); its TPDO deadline is
dt/2 and its miss limit counts cycles, both per period.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import inspect
import json
import math
import os
import platform
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np

from drsc_rt import scenario as S
from hil.bus import DEFAULT_INTERFACE, IN_PROCESS_INTERFACES, parse_bus_spec
from hil.controller import ControllerNode
from hil.errors import HilError, RealtimeError
from hil.netns import loopback_multicast
from hil.rt import CyclicProfile
from hil.run import hil_summary, prepare, run_hil
from hil.supervisor import SupervisionSettings

__all__ = [
    "BareLoopUnavailable",
    "build_bare_loop",
    "run_bare_loop",
    "scenario_at_rate",
    "with_axes",
    "scaled_substeps",
    "stalls",
    "measure",
    "measure_processes",
    "resolved_at_rate",
    "drive_cpu_us",
    "udp_bus_args",
    "format_process_row",
    "format_header",
    "format_row",
    "hil_spin_s",
    "main",
]

BARE_LOOP_C = Path(__file__).with_name("bare_loop.c")
CONCURRENT_MARGIN_S = 3.0  # --concurrent: the bare loop runs this much longer than the HIL's loop, s


class BareLoopUnavailable(HilError):
    """The bare C loop cannot be built or run here (no C compiler, a compile error): the reason says which."""


def hil_spin_s() -> float:
    """The HIL's spin before each deadline, s (``ControllerNode``'s default ``spin_s``, which run_hil keeps)."""
    return float(inspect.signature(ControllerNode).parameters["spin_s"].default)


def build_bare_loop(directory: str | os.PathLike) -> str:
    """Compile hil/bare_loop.c into ``directory`` with the system ``cc`` (or ``gcc``); return the executable.

    Raises BareLoopUnavailable when there is no compiler or it fails. Not RT-safe.
    """
    if not BARE_LOOP_C.is_file():
        raise BareLoopUnavailable(f"{BARE_LOOP_C} is missing (not installed with the package): use the source tree")
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise BareLoopUnavailable("no C compiler (cc or gcc) on PATH: the bare-loop baseline is not measured")
    exe = str(Path(directory) / "bare_loop")
    cmd = [cc, "-O2", "-std=c99", "-Wall", "-o", exe, str(BARE_LOOP_C)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BareLoopUnavailable(f"{' '.join(cmd)} failed: {exc}") from None
    if done.returncode != 0:
        raise BareLoopUnavailable(f"{' '.join(cmd)} failed (exit {done.returncode}): {done.stderr.strip()[:500]}")
    return exe


def _bare_cmd(exe: str, period_s: float, duration_s: float, priority: int, spin_s: float, work_s: float) -> list:
    period_us = int(round(period_s * 1e6))
    return [
        exe,
        str(period_us),
        f"{duration_s:g}",
        str(int(priority or 0)),
        str(int(round(spin_s * 1e6))),
        str(int(round(work_s * 1e6))),
    ]


def _bare_result(cmd: list, returncode: int, stdout: str, stderr: str) -> dict:
    if returncode != 0:
        raise BareLoopUnavailable(f"{' '.join(cmd)} exited {returncode}: {stderr.strip()[:500]}")
    out = json.loads(stdout)
    out["lateness_us"]["stalls"] = out["stalls"]  # next to the HIL's, same definition
    return out


def run_bare_loop(
    exe: str, period_s: float, duration_s: float, priority: int = 0, spin_s: float = 0.0, work_s: float = 0.0
) -> dict:
    """Run the bare C loop; return its JSON (lateness in us, ``sched_fifo``, ``not_permitted``). Not RT-safe.

    ``work_s``: a busy spin after each deadline, standing in for a cycle's work (0: an empty loop).
    """
    cmd = _bare_cmd(exe, period_s, duration_s, priority, spin_s, work_s)
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=duration_s + 60.0)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BareLoopUnavailable(f"{' '.join(cmd)} failed: {exc}") from None
    return _bare_result(cmd, done.returncode, done.stdout, done.stderr)


def _stall_list(lateness_s, t_first_s: float, dt_s: float, limit_s: float = 1e-3) -> list:
    """[deadline time (s, CLOCK_MONOTONIC), first cycle, worst lateness (us)] of each run of cycles > limit late."""
    la = np.asarray(lateness_s)
    over = la > limit_s
    out = []
    k, n = 0, len(la)
    while k < n:
        if over[k]:
            j = k
            while j < n and over[j]:
                j += 1
            out.append([t_first_s + k * dt_s, k, float(la[k:j].max()) * 1e6])
            k = j
        else:
            k += 1
    return out


def _shared(a: list, b: list, slack_s: float = 1e-3) -> list[bool]:
    """For each stall of ``a``: does a stall of ``b`` overlap it (each spans its deadline + its worst lateness)?"""
    spans = [(t - slack_s, t + m * 1e-6 + slack_s) for t, _k, m in b]
    return [any(lo <= t + m * 1e-6 and t <= hi for lo, hi in spans) for t, _k, m in a]


def scaled_substeps(substeps: int, dt_old_s: float, dt_new_s: float) -> int:
    """RK4 sub-steps per period at ``dt_new_s`` so the plant's step is at most what it was at ``dt_old_s``."""
    return max(1, math.ceil(substeps * dt_new_s / dt_old_s - 1e-9))


def with_axes(data: dict, n_axes: int) -> dict:
    """Raw scenario data with ``n_axes`` axes: axis k > 2 is a copy of axis 1 or 2 (alternating), in the
    controller's and the plant's tables; fewer axes than the scenario has are refused (one line)."""
    have = len(data["plant"])
    if n_axes < have:
        raise HilError(f"--axes {n_axes}: the scenario has {have} axes; give {have} or more (copies of axes 1 and 2)")
    out = copy.deepcopy(data)
    for table in ("controller", "plant"):
        for k in range(have + 1, n_axes + 1):
            out[table][f"axis{k}"] = copy.deepcopy(data[table][f"axis{(k - 1) % 2 + 1}"])
    return out


def scenario_at_rate(name: str, rate_khz: float | None, duration_s: float, axes: int | None = None) -> dict:
    """The scenario ``name`` resolved and prepared for the HIL at ``rate_khz`` (None: its own dt_s).

    ``apply_overrides`` has no ``dt_s``: it is set in the raw data here, with
    the plant's sub-steps scaled to keep its step (``scaled_substeps``).
    ``axes``: that many axes (``with_axes``; None: the scenario's), one drive each.
    """
    return prepare(resolved_at_rate(name, rate_khz, duration_s, axes))


def resolved_at_rate(name: str, rate_khz: float | None, duration_s: float, axes: int | None = None) -> dict:
    """``scenario_at_rate`` before ``prepare``: what ``drsc_rt.scenario.dumps`` writes as a TOML file."""
    data = S.apply_overrides(S.load(name), duration_s=duration_s)
    if axes is not None:
        data = with_axes(data, axes)
    if rate_khz is not None:
        base = S.resolve(data)["scenario"]  # the scenario's own dt_s and substeps, defaults filled
        dt_s = 1e-3 / rate_khz
        data["scenario"]["dt_s"] = dt_s
        data["scenario"]["substeps"] = scaled_substeps(base["substeps"], base["dt_s"], dt_s)
    return S.resolve(data)


def _over(values_s, limit_s: float) -> int:
    a = np.asarray(values_s)
    return int(np.count_nonzero(a > limit_s))


def stalls(lateness_s, limit_s: float = 1e-3) -> int:
    """Runs of consecutive cycles more than ``limit_s`` late (as bare_loop.c counts them): one per host stall."""
    over = np.asarray(lateness_s) > limit_s
    if not over.size:
        return 0
    return int(over[0]) + int(np.count_nonzero(over[1:] & ~over[:-1]))


def _load() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def _steal_s() -> float | None:
    """CPU time the hypervisor gave to others while this guest wanted it, all CPUs, s (/proc/stat 'steal')."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _delta_ms(a, b):
    return None if a is None or b is None else 1e3 * (b - a)


def _row_head(resolved: dict, interface: str, priority: int, rpdo_timeout_ms, tpdo_timeout_s, max_misses) -> dict:
    """The keys every row starts with: the bus, the scenario's rate and size, the scheduling and the limits."""
    sc = resolved["scenario"]
    return {
        "interface": interface,
        "axes": len(resolved["plant"]),
        "rate_khz": 1e-3 / sc["dt_s"],
        "period_us": sc["dt_s"] * 1e6,
        "duration_s": sc["duration_s"],
        "substeps": sc["substeps"],
        "priority": priority,
        "spin_us": hil_spin_s() * 1e6,
        "rpdo_timeout_ms": rpdo_timeout_ms,
        "tpdo_timeout_us": None if tpdo_timeout_s is None else tpdo_timeout_s * 1e6,
        "max_misses": max_misses,
    }


def measure(
    resolved: dict,
    priority: int,
    bare_exe: str | None,
    rpdo_timeout_ms: int = 100,
    bare_work_s: float = 0.0,
    tpdo_timeout_s: float | None = None,
    max_misses: int = 3,
    concurrent: bool = False,
    interface: str = DEFAULT_INTERFACE,
) -> dict:
    """One configuration: the bare loop (when ``bare_exe``), then the HIL, same period and duration. Not RT-safe.

    ``rpdo_timeout_ms``, ``tpdo_timeout_s`` (None: the HIL's dt/2) and
    ``max_misses`` go to ``run_hil``. ``concurrent``: the bare loop runs
    during the HIL run instead (from before its configuration to after its
    end, ``CONCURRENT_MARGIN_S`` longer), and each stall of either is matched
    with the other's in time (``row["concurrent"]``): a stall both saw is the
    host's. Returns ``{"bare": ..., "hil": ..., "load_before", "load_after",
    "steal_ms", ...}``; ``hil`` is None with ``hil_error`` when SCHED_FIFO is
    not permitted. ``interface``: the in-process python-can interface the nodes share (a private channel).
    """
    sc = resolved["scenario"]
    dt_s, duration_s = sc["dt_s"], sc["duration_s"]
    spin_s = hil_spin_s()
    row = _row_head(resolved, interface, priority, rpdo_timeout_ms, tpdo_timeout_s, max_misses)
    row.update(bare_work_us=bare_work_s * 1e6, load_before=_load(), bare=None, bare_error=None, hil=None,
               hil_error=None, concurrent=None)  # fmt: skip
    steal0 = _steal_s()
    proc = cmd = None
    if bare_exe is not None and concurrent:
        cmd = _bare_cmd(bare_exe, dt_s, duration_s + CONCURRENT_MARGIN_S, priority, spin_s, bare_work_s)
        try:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        except OSError as exc:
            row["bare_error"] = f"{' '.join(cmd)} failed: {exc}"
        time.sleep(0.2)  # its mlockall and first cycles before the HIL starts
    elif bare_exe is not None:
        try:
            row["bare"] = run_bare_loop(bare_exe, dt_s, duration_s, priority, spin_s, bare_work_s)
        except BareLoopUnavailable as exc:
            row["bare_error"] = str(exc)
    row["load_between"] = _load()
    steal1 = _steal_s()
    origin = {}

    def progress(info):  # the loop's start on perf_counter (CLOCK_MONOTONIC), from its first progress report
        origin.setdefault("t_wall0", time.perf_counter() - info["elapsed_s"])

    result = None
    try:
        result = run_hil(
            resolved,
            parse_bus_spec(interface),
            mode="realtime",
            rt_priority=priority or None,
            settings=SupervisionSettings(
                rpdo_timeout_ms=rpdo_timeout_ms, tpdo_timeout_s=tpdo_timeout_s, max_misses=max_misses
            ),
            progress=progress if proc is not None else None,
        )
    except RealtimeError as exc:
        row["hil_error"] = f"SCHED_FIFO {priority} not permitted: {exc}"
    finally:
        if proc is not None:
            out, err = proc.communicate(timeout=duration_s + CONCURRENT_MARGIN_S + 60.0)
            try:
                row["bare"] = _bare_result(cmd, proc.returncode, out, err)
            except BareLoopUnavailable as exc:
                row["bare_error"] = str(exc)
    if result is not None:
        s = hil_summary(result)
        lat, work = s["lateness_us"], s["cycle_time_us"]
        # the summary counts in periods; the table also counts > 1 ms, as the bare loop does
        if lat is not None:
            lat["over_1ms"] = _over(result.log.lateness_s, 1e-3)
            lat["stalls"] = stalls(result.log.lateness_s)
        if work is not None:
            work["over_1ms"] = _over(result.log.cycle_time_s, 1e-3)
        row["hil"] = {
            "cycles": s["cycles"],
            "cycles_planned": int(round(duration_s / dt_s)),
            "deadline_misses": s["deadline_misses"],
            "frames_lost": s["frames_lost"],
            "tpdo_stale": s["tpdo_stale"],
            "lateness_us": lat,
            "cycle_time_us": work,
            "bus_load_percent": s["bus_load_percent"],
            "bitrate_nominal": s["bitrate_nominal"],
            "fault": s["fault"],
            "hil_fault": s["hil_fault"],
            "wall_time_s": s["wall_time_s"],
        }
    row["load_after"] = _load()
    row["steal_ms"] = {"bare": _delta_ms(steal0, steal1), "hil": _delta_ms(steal1, _steal_s())}
    if concurrent:
        row["steal_ms"] = {"both": _delta_ms(steal0, _steal_s())}
        if row["bare"] is not None and result is not None and "t_wall0" in origin:
            row["concurrent"] = _concurrent(row["bare"], result.log.lateness_s, origin["t_wall0"] + dt_s, dt_s)
    return row


def _concurrent(bare: dict, hil_lateness_s, t_first_s: float, dt_s: float) -> dict:
    """Which stalls (runs of cycles > 1 ms late) the HIL and the concurrent bare loop had at the same time."""
    hil = _stall_list(hil_lateness_s, t_first_s, dt_s)
    t_end = t_first_s + len(hil_lateness_s) * dt_s
    b = [s for s in bare["first_stalls"] if t_first_s <= s[0] <= t_end]  # inside the HIL's loop
    h_shared, b_shared = _shared(hil, b), _shared(b, hil)

    def worst(items, flags, want):
        picked = sorted((s for s, f in zip(items, flags, strict=True) if f == want), key=lambda s: -s[2])
        return [[round(s[0] - t_first_s, 4), round(s[2], 1)] for s in picked[:5]]

    return {
        "hil_stalls": len(hil),
        "hil_shared": sum(h_shared),
        "bare_stalls": len(b),
        "bare_shared": sum(b_shared),
        "bare_stalls_listed_all": bare["stalls"] <= len(bare["first_stalls"]),
        "hil_only_worst": worst(hil, h_shared, False),  # [s after the loop's start, us]
        "shared_worst": worst(hil, h_shared, True),
        "bare_only_worst": worst(b, b_shared, False),
    }


# ------------------------------------------------------------ separate processes (--processes)
PROFILE_TOP = 25  # --processes --profile: functions shown per process
ROUTES = ("lo", "host")  # --route: measure_processes's multicast
PROCESS_TIMEOUT_S = 120.0  # beyond the run's duration: the processes' start (imports, numba cache) and stop
_DRIVE_CPU = re.compile(
    r"CPU time per SYNC cycle \(this process, SYNC to next SYNC, (\d+) cycles\): "
    r"p50 ([0-9.]+) us, p99 ([0-9.]+) us, max ([0-9.]+) us"
)


def _drsc(*args: str) -> list[str]:
    return [sys.executable, "-m", "drsc_rt.cli", "hil", *args]


def udp_bus_args() -> list[str]:
    """udp_multicast options of a private bus: a group and a port of its own (one per run; python-can binds
    ("", port), so a port shared with another run on the host would hear it)."""
    group = f"239.74.{random.randint(1, 250)}.{random.randint(1, 250)}"
    return ["-i", "udp_multicast", "-c", group, "--bus-kwargs", f"port={random.randint(20000, 60000)}"]


def _route_dev(group: str) -> str | None:
    """The interface the host's routing sends ``group`` on (``ip route get``), e.g. "dev eth0"; None unknown."""
    ip = shutil.which("ip")
    if ip is None:
        return None
    r = subprocess.run([ip, "route", "get", group], capture_output=True, text=True)
    m = re.search(r"\bdev \S+", r.stdout)
    return m.group(0) if m else None


def drive_cpu_us(stderr: str) -> dict | None:
    """The drive process's CPU time per SYNC cycle from its stderr line (hil.rt.CpuPerCycle.line), or None."""
    m = _DRIVE_CPU.search(stderr)
    if m is None:
        return None
    n, p50, p99, mx = m.groups()
    return {"cycles": int(n), "p50": float(p50), "p99": float(p99), "max": float(mx)}


def measure_processes(
    resolved: dict,
    priority: int,
    bare_exe: str | None,
    rpdo_timeout_ms: int = 100,
    tpdo_timeout_s: float | None = None,
    max_misses: int = 3,
    max_lateness_ms: float = 100.0,
    jump_margin: float = 2.0,
    profile_top: int = 0,
    route: str = "lo",
) -> dict:
    """One configuration with the drives and the controller in separate processes over udp_multicast.

    The bare loop first (when ``bare_exe``), as ``measure``; then ``drsc hil
    drive`` (all the scenario's drives, one process, plant timing 0x1006 as
    run_hil's) and ``drsc hil controller --mode realtime --json`` on a
    private udp_multicast bus (``udp_bus_args``), the scenario written as a
    TOML file. ``priority`` > 0: the controller with ``--rt-priority`` and the
    drive process put under SCHED_FIFO of the same priority (no mlockall).
    The controller's figures are its summary's; the drive process's its
    stderr line (CPU time from one SYNC to the next, ``drive_cpu_us``).
    ``max_lateness_ms``: the controller's overrun limit (0: off); ``jump_margin``: its position-jump check
    (0: off). ``profile_top`` > 0: both processes run under cProfile (``hil.rt.CyclicProfile``: the
    controller's cyclic loop, the drive process from its first SYNC) and the row gets each one's
    ``profile_top`` functions of most own time per cycle (``process_profile``). ``route`` "lo": both
    processes in a private network namespace with multicast over the loopback interface
    (``hil.netns.loopback_multicast``); where that is not permitted, the host's routing, with the reason in
    ``route_error``; "host": the host's routing (the group's route, the NIC on most hosts). Not RT-safe.
    """
    if route not in ROUTES:
        raise HilError(f"route {route!r} is not one of {', '.join(ROUTES)}")
    sc = resolved["scenario"]
    dt_s, duration_s = sc["dt_s"], sc["duration_s"]
    spin_s = hil_spin_s()
    row = _row_head(resolved, "udp_multicast", priority, rpdo_timeout_ms, tpdo_timeout_s, max_misses)
    row.update(processes=True, max_lateness_ms=max_lateness_ms, bare_work_us=0.0, load_before=_load(), bare=None,
               bare_error=None, hil=None, hil_error=None, drive=None, drive_error=None, concurrent=None,
               route=route, route_error=None)  # fmt: skip
    steal0 = _steal_s()
    if bare_exe is not None:
        try:
            row["bare"] = run_bare_loop(bare_exe, dt_s, duration_s, priority, spin_s)
        except BareLoopUnavailable as exc:
            row["bare_error"] = str(exc)
    row["load_between"] = _load()
    steal1 = _steal_s()
    bus = udp_bus_args()
    row["bus"] = " ".join(bus)
    row["route_dev"] = None if row["route"] == "lo" else _route_dev(bus[bus.index("-c") + 1])
    ctl_cmd = [
        "--mode", "realtime", "--json", "--wait-nodes", "60", "--rpdo-timeout-ms", str(rpdo_timeout_ms),
        "--max-misses", str(max_misses), "--max-lateness-ms", f"{max_lateness_ms:g}",
        "--jump-margin", f"{jump_margin:g}",
    ]  # fmt: skip
    if tpdo_timeout_s is not None:
        ctl_cmd += ["--tpdo-timeout-ms", f"{tpdo_timeout_s * 1e3:g}"]
    if priority:
        ctl_cmd += ["--rt-priority", str(priority)]
    netns = contextlib.ExitStack()  # route lo: the processes below start in the private namespace
    if route == "lo":
        try:
            netns.enter_context(loopback_multicast())
        except HilError as exc:
            row["route"], row["route_error"] = "host", str(exc)
    with netns, tempfile.TemporaryDirectory(prefix="drsc_bench_proc_") as tmp:
        toml = str(Path(tmp) / f"{sc['name']}.toml")
        Path(toml).write_text(S.dumps(resolved), encoding="utf-8")
        prof = {who: str(Path(tmp) / f"{who}.prof") for who in ("controller", "drive")} if profile_top else {}
        env = {who: dict(os.environ, **({CyclicProfile.ENV: path} if path else {})) for who, path in prof.items()}
        drive = subprocess.Popen(
            _drsc("drive", toml, *bus, "--idle-timeout", "30"),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env=env.get("drive"),
        )
        try:
            if priority:
                try:
                    os.sched_setscheduler(drive.pid, os.SCHED_FIFO, os.sched_param(priority))
                except OSError as exc:
                    row["drive_error"] = f"SCHED_FIFO {priority} refused for the drive process: {exc}"
            ctl = subprocess.run(
                _drsc("controller", toml, *bus, *ctl_cmd),
                capture_output=True,
                text=True,
                timeout=duration_s + PROCESS_TIMEOUT_S,
                env=env.get("controller"),
            )
        finally:
            if drive.poll() is None:
                drive.send_signal(signal.SIGTERM)
            try:
                _, drive_err = drive.communicate(timeout=PROCESS_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                drive.kill()
                _, drive_err = drive.communicate()
        if profile_top:
            row["profile"] = {who: process_profile(path, profile_top) for who, path in prof.items()}
    row["load_after"] = _load()
    row["steal_ms"] = {"bare": _delta_ms(steal0, steal1), "hil": _delta_ms(steal1, _steal_s())}
    try:
        s = json.loads(ctl.stdout)
    except ValueError:
        last = (ctl.stderr.strip().splitlines() or ["no output"])[-1]
        row["hil_error"] = f"drsc hil controller exited {ctl.returncode} without its JSON: {last}"
        s = None
    if s is not None:
        row["hil"] = {
            "cycles": s["cycles"],
            "cycles_planned": int(round(duration_s / dt_s)),
            "deadline_misses": s["deadline_misses"],
            "frames_lost": s["frames_lost"],
            "tpdo_stale": s["tpdo_stale"],
            "lateness_us": s["lateness_us"],
            "cycle_time_us": s["cycle_time_us"],
            "cycle_cpu_us": s.get("cycle_cpu_us"),
            "bus_load_percent": s["bus_load_percent"],
            "bitrate_nominal": s["bitrate_nominal"],
            "fault": s["fault"],
            "hil_fault": s["hil_fault"],
            "wall_time_s": s["wall_time_s"],
            "exit": ctl.returncode,
        }
    row["drive"] = drive_cpu_us(drive_err)
    row["drive_lines"] = [ln for ln in drive_err.splitlines() if ln.startswith("drive node ")]
    if row["drive"] is None and row["drive_error"] is None:
        row["drive_error"] = f"no CPU time line on the drive process's stderr (exit {drive.returncode})"
    return row


def process_profile(path: str, top: int) -> dict | None:
    """One process's cProfile file (``hil.rt.CyclicProfile``) as per-cycle figures, or None if it has none.

    Cycles = the calls of the cyclic function that runs once a cycle (``wait_until`` in the controller,
    ``CpuPerCycle.mark`` in the drive process). Rows: the ``top`` functions of most own time
    (tottime) per cycle, each with its calls and its inclusive time (cumtime) per cycle, us. Not RT-safe.
    """
    import pstats

    if not os.path.exists(path):
        return None
    stats = pstats.Stats(path).stats
    per = max((nc for (_f, _l, name), (_cc, nc, _tt, _ct, _c) in stats.items() if name in ("wait_until", "mark")),
              default=0)  # fmt: skip
    if not per:
        return None
    rows = sorted(stats.items(), key=lambda kv: -kv[1][2])[:top]
    total = sum(v[2] for v in stats.values())
    return {
        "cycles": per,
        "own_us_per_cycle": total / per * 1e6,
        "rows": [
            {
                "function": f"{Path(f).name}:{line}({name})" if line else name,
                "calls_per_cycle": nc / per,
                "own_us": tt / per * 1e6,
                "inclusive_us": ct / per * 1e6,
            }
            for (f, line, name), (_cc, nc, tt, ct, _callers) in rows
        ],
    }


def format_process_profile(p: dict | None, who: str) -> str:
    if p is None:
        return f"  {who} process: no profile"
    out = [
        f"  {who} process under cProfile: {p['cycles']} cycles, {p['own_us_per_cycle']:.1f} us of profiled time "
        "per cycle (cProfile's cost included: read as shares)",
        f"    {'own us':>8} {'incl us':>8} {'calls':>6}  function (per cycle)",
    ]
    for r in p["rows"]:
        out.append(f"    {r['own_us']:8.2f} {r['inclusive_us']:8.2f} {r['calls_per_cycle']:6.2f}  {r['function']}")
    return "\n".join(out)


def _ratio(v: dict | None, period_us: float) -> str:
    return "-" if v is None else f"{v['p50'] / period_us:.0%} / {v['p99'] / period_us:.0%}"


def format_process_row(r: dict) -> str:
    """One ``measure_processes`` row: the bare loop, the controller process's lateness and work, the drives'."""
    out = format_row(r).splitlines()
    out[0] = out[0].replace(" drives, ", " drives (one process; the controller in another), ", 1)
    d, period = r["drive"], r["period_us"]
    if d is None:
        out.append(f"  drive process: no figure: {r['drive_error']}")
    else:
        note = f"{d['cycles']} cycles" + (f"; {r['drive_error']}" if r["drive_error"] else "")
        out.append(f"  {'drive process CPU/cycle':22} {d['p50']:9.1f} {d['p99']:9.1f} {'':>9} {d['max']:9.1f}  {note}")
    work = r["hil"]["cycle_time_us"] if r["hil"] else None
    cpu = r["hil"].get("cycle_cpu_us") if r["hil"] else None
    if cpu is not None:
        out.append(
            f"  {'controller CPU/cycle':22} {cpu['p50']:9.1f} {cpu['p99']:9.1f} {cpu['p99.9']:9.1f} {cpu['max']:9.1f}"
            "  its own CPU in the cycle work's span (the wait for the drive process not in it)"
        )
    out.append(
        f"  over the period {period:g} us, p50 / p99: controller process work (SYNC to last RPDO, the round trip "
        f"to the drive process included) {_ratio(work, period)}, controller CPU {_ratio(cpu, period)}, "
        f"drive process CPU {_ratio(d, period)}; bus {r['bus']}"
    )
    if r["route"] == "lo":
        out.append("  multicast over lo, both processes in a private network namespace (hil.netns)")
    else:
        why = f" (--route lo: {r['route_error']})" if r["route_error"] else ""
        out.append(f"  multicast on the host's route{why}: {r.get('route_dev') or 'its interface unknown'}")
    for who, p in (r.get("profile") or {}).items():
        out.append(format_process_profile(p, who))
    return "\n".join(out)


# ------------------------------------------------------------ where the cycle's work goes (--profile)
# (owner, attribute, label): wrapped with a perf_counter_ns timer during one run, restored after.
# Inclusive times: a wrapped function's time contains the wrapped functions it calls. The
# controller's step is ControllerNode._step (the kernel's @cfunc bound by Controller.bind).
def _profile_targets():
    import can.interfaces.virtual as virtual

    from hil import codec
    from hil import controller as hc
    from hil.drive import DriveNode
    from hil.inproc import InprocBus
    from plant.model import Plant

    return [
        (hc, "wait_until", "wait_until (sleep + spin; not in the cycle work)"),
        (ControllerNode, "_recv", "master _recv (drives' poll included)"),
        (ControllerNode, "_service_local", "  drives' poll (DriveNode.poll x N)"),
        (DriveNode, "handle", "    DriveNode.handle"),
        (DriveNode, "_on_sync", "      DriveNode._on_sync"),
        (Plant, "advance", "        Plant.advance (numba RK4)"),
        (DriveNode, "_update_position", "        _update_position (Plant.measure, counts)"),
        (DriveNode, "_apply_rpdo", "        _apply_rpdo (setpoint, control word)"),
        (DriveNode, "_on_rpdo", "      DriveNode._on_rpdo"),
        (DriveNode, "tick", "    DriveNode.tick (watchdogs, heartbeat)"),
        (ControllerNode, "_on_frame", "  master _on_frame"),
        (ControllerNode, "_master_heartbeat", "  master _master_heartbeat"),
        (ControllerNode, "_send", "master _send (SYNC, RPDOs)"),
        (ControllerNode, "_account", "  master _account (bits, capture; rx and tx)"),
        (InprocBus, "send", "drsc_inproc InprocBus.send (all nodes)"),
        (InprocBus, "recv", "drsc_inproc InprocBus.recv (all nodes, empty polls included)"),
        (virtual.VirtualBus, "send", "python-can VirtualBus.send (all nodes, -i virtual)"),
        (virtual, "deepcopy", "  deepcopy(Message) per receiver"),
        (can.BusABC, "recv", "python-can BusABC.recv (all nodes with -i virtual; drsc_inproc's waits)"),
        (ControllerNode, "_step", "controller step (drsc_rt kernel through Controller.bind)"),
        (codec, "encode_rpdo1", "codec.encode_rpdo1"),
        (codec, "setpoint_counts", "codec.setpoint_counts"),
        (codec, "decode_tpdo1", "codec.decode_tpdo1"),
    ]


def _timed(fn, acc):
    ns = time.perf_counter_ns

    def wrapper(*a, **k):
        t = ns()
        try:
            return fn(*a, **k)
        finally:
            acc[0] += 1
            acc[1] += ns() - t

    return wrapper


def _wrapper_cost_ns(n: int = 200_000) -> float:
    """The cost of one timed call over a direct one, ns (reported next to the breakdown, not subtracted)."""

    def f(x):
        return x

    g = _timed(f, [0, 0])
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter_ns()
        for i in range(n):
            f(i)
        t1 = time.perf_counter_ns()
        for i in range(n):
            g(i)
        t2 = time.perf_counter_ns()
        best = min(best, ((t2 - t1) - (t1 - t0)) / n)
    return best


def profile(resolved: dict, priority: int = 0, rpdo_timeout_ms: int = 100, interface: str = DEFAULT_INTERFACE) -> dict:
    """One realtime HIL run with a timer around each function of the cyclic path (``_profile_targets``).

    Only the calls inside the cyclic loop (``ControllerNode._loop``) count:
    not the drives' construction and first numba calls, configure or the
    safe stop. Returns per-cycle means (us, inclusive) and calls per cycle, the wrapper's
    own cost per call, and the run's cycle work with the timers in place.
    The timers add that cost to every call they wrap: read the breakdown
    as shares, and the un-timed run of ``measure`` for the totals. Not RT-safe.
    """
    targets = _profile_targets()
    accs, saved = [], []
    for owner, attr, _label in targets:
        acc = [0, 0]
        original = getattr(owner, attr)
        saved.append((owner, attr, original))
        setattr(owner, attr, _timed(original, acc))
        accs.append(acc)
    # only the cyclic loop counts: the timers start at its entry and are read at its exit (the drives'
    # construction, their first numba calls, configure and the safe stop are not the cycle's work)
    in_loop = [[0, 0] for _ in accs]
    loop = ControllerNode._loop

    def counted_loop(node, log, n_cycles):
        for a in accs:
            a[0] = a[1] = 0
        try:
            return loop(node, log, n_cycles)
        finally:
            for a, b in zip(accs, in_loop, strict=True):
                b[0], b[1] = a[0], a[1]

    saved.append((ControllerNode, "_loop", loop))
    ControllerNode._loop = counted_loop
    try:
        result = run_hil(
            resolved,
            parse_bus_spec(interface),
            mode="realtime",
            rt_priority=priority or None,
            settings=SupervisionSettings(rpdo_timeout_ms=rpdo_timeout_ms),
        )
    finally:
        for owner, attr, original in reversed(saved):
            setattr(owner, attr, original)
    s = hil_summary(result)
    cycles = max(1, s["cycles"])
    calls_total = sum(a[0] for (_o, attr, _l), a in zip(targets, in_loop, strict=True) if attr != "wait_until")
    rows = [
        {"function": label, "calls_per_cycle": a[0] / cycles, "us_per_cycle": a[1] / cycles / 1e3}
        for (_o, _a, label), a in zip(targets, in_loop, strict=True)
    ]
    return {
        "cycles": s["cycles"],
        "fault": s["fault"],
        "cycle_time_us": s["cycle_time_us"],
        "cycle_time_mean_us": float(np.mean(result.log.cycle_time_s)) * 1e6 if s["cycles"] else None,
        "wrapper_ns_per_call": _wrapper_cost_ns(),
        "timed_calls_per_cycle": calls_total / cycles,
        "rows": rows,
    }


def format_profile(p: dict) -> str:
    """The table of one ``profile`` result."""
    w = p["wrapper_ns_per_call"]
    ct = p["cycle_time_us"]
    out = [
        f"profile: {p['cycles']} cycles; cycle work with timers p50 {ct['p50']:.1f} us, "
        f"mean {p['cycle_time_mean_us']:.1f} us (the breakdown below is of means); "
        f"{p['timed_calls_per_cycle']:.1f} timed calls per cycle at {w:.0f} ns each "
        f"(~{p['timed_calls_per_cycle'] * w / 1e3:.0f} us per cycle of timer overhead)",
        f"  {'us/cycle':>9} {'calls/cycle':>11}  function (inclusive)",
    ]
    for r in p["rows"]:
        out.append(f"  {r['us_per_cycle']:9.2f} {r['calls_per_cycle']:11.2f}  {r['function']}")
    if p["fault"]:
        out.append(f"  the run ended with a fault: {p['fault']}")
    return "\n".join(out)


def _sched(priority: int, fifo: bool | None = None) -> str:
    if not priority:
        return "SCHED_OTHER"
    return f"SCHED_FIFO {priority}" + ("" if fifo is not False else " (refused: SCHED_OTHER)")


def _stat_line(label: str, v: dict | None, misses="", note="") -> str:
    if v is None:
        return f"  {label:22} {'(none)':>9}"
    return (
        f"  {label:22} {v['p50']:9.1f} {v['p99']:9.1f} {v['p99.9']:9.1f} {v['max']:9.1f} "
        f"{v.get('over_1ms', ''):>6} {v.get('over_period', ''):>7} {v.get('stalls', ''):>6} {misses!s:>6}  {note}"
    )


def _steal(r: dict, which: str) -> str:
    v = (r.get("steal_ms") or {}).get(which)
    return "" if v is None else f", steal {v:.0f} ms"


def format_header(scenario: str, interface: str = DEFAULT_INTERFACE, processes: bool = False) -> str:
    """The table's title and column heads."""
    where = "drives and controller in separate processes" if processes else "drives in-process (one thread)"
    return "\n".join(
        [
            f"{scenario}, {interface} bus, {where}; bare loop = hil/bare_loop.c with the same "
            "period, duration and wait (sleep to deadline - spin, then spin); times in us; stalls = runs of "
            "consecutive cycles > 1 ms late",
            f"  {'':22} {'p50':>9} {'p99':>9} {'p99.9':>9} {'max':>9} {'>1ms':>6} {'>period':>7} {'stalls':>6} "
            f"{'misses':>6}",
        ]
    )


def format_row(r: dict) -> str:
    """One ``measure`` row: the bare loop's lateness, the HIL's lateness and cycle work, the load."""
    bare, hil = r["bare"], r["hil"]
    fifo = bare["sched_fifo"] if bare else None
    load = "/".join("-" if v is None else f"{v:.2f}" for v in (r["load_before"], r["load_between"], r["load_after"]))
    out = [
        f"{r['rate_khz']:g} kHz (period {r['period_us']:g} us, {r['substeps']} RK4 sub-steps), {r['axes']} drives, "
        f"{r['duration_s']:g} s, {_sched(r['priority'], fifo)}, spin {r['spin_us']:g} us; "
        f"load average (1 min) before/between/after: {load}"
    ]
    knobs = []
    if r.get("tpdo_timeout_us") is not None:
        knobs.append(f"TPDO deadline {r['tpdo_timeout_us']:g} us after SYNC")
    if r.get("max_misses", 3) != 3:
        knobs.append(f"max misses {r['max_misses']}")
    if r.get("rpdo_timeout_ms", 100) != 100:
        knobs.append(f"drives' RPDO event timer {r['rpdo_timeout_ms']} ms")
    if r.get("max_lateness_ms", 100.0) != 100.0:
        knobs.append(f"overrun limit {r['max_lateness_ms']:g} ms" if r["max_lateness_ms"] else "no overrun limit")
    if knobs:
        out.append("  HIL settings: " + ", ".join(knobs))
    if bare is not None:
        note = f"{bare['cycles']} cycles, {bare['policy']}"
        if bare["not_permitted"]:
            note += f", not permitted: {bare['not_permitted']}"
        if bare.get("work_us"):
            note += f", {bare['work_us']} us busy per cycle"
        out.append(_stat_line("bare C loop lateness", bare["lateness_us"], "", note + _steal(r, "bare")))
    else:
        out.append(f"  bare C loop: not measured: {r['bare_error']}")
    if hil is None:
        out.append(f"  HIL: not run: {r['hil_error']}")
        return "\n".join(out)
    ran = f"{hil['cycles']}/{hil['cycles_planned']} cycles"
    out.append(_stat_line("HIL SYNC lateness", hil["lateness_us"], hil["deadline_misses"], ran + _steal(r, "hil")))
    bus = f"bus load {hil['bus_load_percent']:.0f} %"
    if hil["bitrate_nominal"]:
        bus += " at a nominal 1 Mbit/s"
    out.append(_stat_line("HIL cycle work", hil["cycle_time_us"], "", bus))
    if hil["fault"]:
        out.append(f"  HIL ended with a fault: {hil['fault']}")
    c = r.get("concurrent")
    if c is not None:
        out.append(
            f"  at the same time (bare loop running alongside): {c['hil_shared']} of the HIL's {c['hil_stalls']} "
            f"stalls also stalled the bare loop, {c['bare_shared']} of its {c['bare_stalls']}; worst "
            f"[s, us] shared {c['shared_worst'][:3]}, HIL only {c['hil_only_worst'][:3]}, "
            f"bare only {c['bare_only_worst'][:3]}; steal {r['steal_ms']['both']:.0f} ms"
        )
    return "\n".join(out)


def _csv(text: str, kind):
    try:
        return [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of numbers") from None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python3 -m hil.bench_realtime",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--rate-khz", type=lambda t: _csv(t, float), default=None, help="rates, kHz (default: the scenario's dt_s)"
    )
    ap.add_argument("--duration", type=float, default=10.0, help="s per run (bare loop and HIL each)")
    ap.add_argument(
        "--priority",
        type=lambda t: _csv(t, int),
        default=[0, 80],
        help="SCHED_FIFO priorities, 0 = SCHED_OTHER (default 0,80)",
    )
    ap.add_argument("--scenario", default="path1")
    ap.add_argument(
        "--axes",
        type=int,
        default=None,
        help="axes (one drive each): the scenario's axes 1 and 2 copied in turn (default: the scenario's)",
    )
    ap.add_argument(
        "--rpdo-timeout-ms", type=int, default=100, help="the drives' RPDO1 event timer 0x1400:05, ms (default 100)"
    )
    ap.add_argument(
        "--tpdo-timeout-us", type=float, default=None, help="the master's TPDO deadline after SYNC, us (default dt/2)"
    )
    ap.add_argument(
        "--max-misses", type=int, default=3, help="consecutive TPDO misses per drive before a fault (default 3)"
    )
    ap.add_argument(
        "--bare-work-us", type=float, default=0.0, help="busy time per cycle of the bare loop, us (default 0: empty)"
    )
    ap.add_argument("--no-bare", action="store_true", help="skip the bare C loop")
    ap.add_argument(
        "--interface",
        choices=IN_PROCESS_INTERFACES,
        default=DEFAULT_INTERFACE,
        help=f"the in-process python-can bus the nodes share (default {DEFAULT_INTERFACE}; virtual: python-can's)",
    )
    ap.add_argument(
        "--concurrent",
        action="store_true",
        help="run the bare loop alongside the HIL (not before it) and match their stalls in time",
    )
    ap.add_argument(
        "--profile",
        action="store_true",
        help="instead: one run per rate and priority with a timer around each function of the cycle "
        "(with --processes: both processes under cProfile, their top functions per cycle)",
    )
    ap.add_argument(
        "--jump-margin",
        type=float,
        default=2.0,
        help="--processes: the controller's position-jump check, x the no-load velocity; 0 = off (default 2)",
    )
    ap.add_argument(
        "--max-lateness-ms",
        type=float,
        default=100.0,
        help="--processes: the controller's overrun limit, a SYNC this late, ms; 0 = off (default 100, the CLI's)",
    )
    ap.add_argument(
        "--processes",
        action="store_true",
        help="instead of in-process: the drives (`drsc hil drive`) and the controller (`drsc hil controller`) "
        "in separate processes over udp_multicast, a private group and port per run",
    )
    ap.add_argument(
        "--route",
        choices=ROUTES,
        help="--processes: the multicast's way; lo: both processes in a private network namespace, multicast over "
        "the loopback interface (needs root; else the host's, with the reason); host: the host's routing (its NIC "
        "on most hosts, every frame also sent on the LAN) (default lo)",
    )
    ap.add_argument("--json", action="store_true", help="machine-readable output")
    args = ap.parse_args(argv)
    if args.processes and (args.concurrent or args.bare_work_us or args.interface != DEFAULT_INTERFACE):
        ap.error("--processes: not with --concurrent, --bare-work-us or --interface (udp_multicast)")
    if args.route is not None and not args.processes:
        ap.error("--route: only with --processes (the in-process bus has no route)")
    if any(p < 0 for p in args.priority):
        ap.error("--priority: 0 (SCHED_OTHER) or a SCHED_FIFO priority")
    rates = args.rate_khz or [None]
    if args.axes is not None:
        try:
            with_axes(S.load(args.scenario), args.axes)
        except HilError as exc:
            ap.error(str(exc))
    if args.profile and not args.processes:
        profiles = []
        for rate in rates:
            resolved = scenario_at_rate(args.scenario, rate, args.duration, args.axes)
            for prio in args.priority:
                load = _load()
                p = profile(resolved, prio, args.rpdo_timeout_ms, args.interface)
                p.update(rate_khz=1e-3 / resolved["scenario"]["dt_s"], priority=prio, load_before=load)
                p["load_after"] = _load()
                profiles.append(p)
                if not args.json:
                    print(
                        f"{args.scenario} {p['rate_khz']:g} kHz, {args.duration:g} s, {_sched(prio)}; "
                        f"load average {load:.2f} -> {p['load_after']:.2f}"
                    )
                    print(format_profile(p), flush=True)
        if args.json:
            print(json.dumps({"scenario": args.scenario, "profiles": profiles}, indent=2))
        return 0
    rows = []
    bare_reason = "--no-bare" if args.no_bare else None
    with tempfile.TemporaryDirectory(prefix="drsc_bare_loop_") as tmp:
        exe = None
        if not args.no_bare:
            try:
                exe = build_bare_loop(tmp)
            except BareLoopUnavailable as exc:
                bare_reason = str(exc)
        for rate in rates:
            if args.processes:
                resolved = resolved_at_rate(args.scenario, rate, args.duration, args.axes)
            else:
                resolved = scenario_at_rate(args.scenario, rate, args.duration, args.axes)
            for prio in args.priority:
                if args.processes:
                    row = measure_processes(
                        resolved,
                        prio,
                        exe,
                        args.rpdo_timeout_ms,
                        None if args.tpdo_timeout_us is None else args.tpdo_timeout_us * 1e-6,
                        args.max_misses,
                        args.max_lateness_ms,
                        args.jump_margin,
                        PROFILE_TOP if args.profile else 0,
                        args.route or "lo",
                    )
                    if exe is None:
                        row["bare_error"] = bare_reason
                    if not args.json:
                        if not rows:
                            print(format_header(args.scenario, "udp_multicast", processes=True))
                        print(format_process_row(row), flush=True)
                    rows.append(row)
                    continue
                row = measure(
                    resolved,
                    prio,
                    exe,
                    args.rpdo_timeout_ms,
                    args.bare_work_us * 1e-6,
                    None if args.tpdo_timeout_us is None else args.tpdo_timeout_us * 1e-6,
                    args.max_misses,
                    args.concurrent,
                    args.interface,
                )
                if exe is None:
                    row["bare_error"] = bare_reason
                if not args.json:
                    if not rows:
                        print(format_header(args.scenario, args.interface))
                    print(format_row(row), flush=True)
                rows.append(row)
    if args.json:
        machine = {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()}
        print(json.dumps({"scenario": args.scenario, "machine": machine, "runs": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
