"""Real-time helpers: absolute-deadline waits, SCHED_FIFO + mlockall, lateness statistics.

``wait_until`` sleeps to ``spin_s`` before the deadline and spins the rest:
bounded spinning (tens of us per period), never a pure spin, which under
SCHED_FIFO would hit the kernel's RT throttling (stalls of 50 ms each second).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import select
import time

import numpy as np

from hil.errors import RealtimeError

__all__ = ["wait_until", "RealtimeScope", "lateness_stats", "CpuPerCycle", "CyclicProfile", "PROFILE", "frame_waiting"]

MCL_CURRENT = 1
MCL_FUTURE = 2


def wait_until(t_target: float, spin_s: float = 100e-6, clock=time.perf_counter) -> float:
    """Wait until ``clock() >= t_target`` (sleep, then a short spin); return the time reached. RT-safe."""
    remaining = t_target - clock() - spin_s
    if remaining > 0.0:
        time.sleep(remaining)
    now = clock()
    while now < t_target:
        now = clock()
    return now


class RealtimeScope:
    """``with RealtimeScope(priority):`` runs the block under SCHED_FIFO ``priority`` with mlockall; restores after.

    ``priority`` None or 0: does nothing. Raises RealtimeError with what to do
    when the system does not permit it. Not RT-safe.
    """

    def __init__(self, priority: int | None):
        self.priority = priority or 0
        self._old = None
        self._locked = False

    def __enter__(self):
        if not self.priority:
            return self
        if not hasattr(os, "sched_setscheduler"):
            raise RealtimeError("--rt-priority needs Linux (os.sched_setscheduler is missing)")
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if not lo <= self.priority <= hi:
            raise RealtimeError(f"--rt-priority {self.priority} is outside SCHED_FIFO's range {lo}..{hi}")
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            raise RealtimeError(
                f"mlockall failed ({os.strerror(err)}): run as root, or raise the memlock limit "
                "(ulimit -l unlimited / limits.conf 'memlock')"
            )
        self._locked = True
        self._libc = libc
        self._old = (os.sched_getscheduler(0), os.sched_getparam(0))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        except PermissionError:
            self._unlock()
            raise RealtimeError(
                f"SCHED_FIFO priority {self.priority} is not permitted: run as root, grant CAP_SYS_NICE "
                "(setcap cap_sys_nice+ep on the python binary) or set 'rtprio' in /etc/security/limits.conf"
            ) from None
        except OSError as exc:
            self._unlock()
            raise RealtimeError(f"SCHED_FIFO priority {self.priority} failed: {exc.strerror}") from None
        return self

    def _unlock(self):
        if self._locked:
            self._libc.munlockall()
            self._locked = False

    def __exit__(self, *exc):
        if self._old is not None:
            policy, param = self._old
            try:
                os.sched_setscheduler(0, policy, param)
            except OSError:
                pass
            self._old = None
        self._unlock()
        return False


def lateness_stats(lateness_s: np.ndarray, period_s: float) -> dict | None:
    """p50, p99, p99.9 and max of per-cycle times (s) in us, and how many exceed one and two periods; None for none.

    The counts are relative to the loop's period (``over_period``, ``over_2_periods``): a cycle 1.5 ms
    late is a missed period at 1 kHz and within it at 500 Hz.
    """
    if lateness_s is None or len(lateness_s) == 0:
        return None
    s = np.asarray(lateness_s)
    us = s * 1e6
    p50, p99, p999 = np.percentile(us, [50.0, 99.0, 99.9])
    return {
        "p50": float(p50),
        "p99": float(p99),
        "p99.9": float(p999),
        "max": float(us.max()),
        "over_period": int(np.count_nonzero(s > period_s)),
        "over_2_periods": int(np.count_nonzero(s > 2.0 * period_s)),
    }


class CpuPerCycle:
    """The CPU time this process uses from one SYNC to the next: its work per cycle, waits excluded.

    ``mark()`` at each SYNC received stores ``time.process_time_ns()`` minus
    the previous mark's (every thread of the process, recv's decoding and the
    polling included; the time blocked in a wait is not CPU time). For a
    process on a shared bus, where no single call spans the cycle. Storage
    is preallocated (``capacity`` cycles, doubled when full). ``mark`` is
    RT-safe but for that doubling.
    """

    def __init__(self, capacity: int = 1 << 16):
        self._ns = np.zeros(capacity, dtype=np.int64)
        self.n = 0
        self._last = -1

    def mark(self) -> None:
        now = time.process_time_ns()
        if self._last >= 0:
            if self.n == len(self._ns):
                self._ns = np.concatenate([self._ns, np.zeros_like(self._ns)])
            self._ns[self.n] = now - self._last
            self.n += 1
        self._last = now

    def stats_us(self) -> dict | None:
        """p50 / p99 / max in us and the cycles counted; None before two SYNCs. Not RT-safe."""
        if not self.n:
            return None
        us = self._ns[: self.n] * 1e-3
        p50, p99 = np.percentile(us, [50, 99])
        return {"cycles": self.n, "p50": float(p50), "p99": float(p99), "max": float(us.max())}

    def line(self) -> str:
        """One line for stderr (``hil.bench_realtime`` reads it), or the reason there is no figure."""
        s = self.stats_us()
        if s is None:
            return "drsc: hil drive: CPU time per SYNC cycle: fewer than 2 SYNCs received"
        return (
            f"drsc: hil drive: CPU time per SYNC cycle (this process, SYNC to next SYNC, {s['cycles']} cycles): "
            f"p50 {s['p50']:.1f} us, p99 {s['p99']:.1f} us, max {s['max']:.1f} us"
        )


class CyclicProfile:
    """cProfile of a process's cyclic part, off unless the environment names a file (``DRSC_HIL_PROFILE``).

    ``start()`` enables it (the controller before its cyclic loop, ``drsc hil
    drive`` at its first SYNC), ``stop()`` disables it (the controller after
    the loop: the safe stop is not in it); the statistics are written to the
    file at the process's exit (pstats format, ``hil.bench_realtime
    --processes --profile`` reads them). The profiler's clock is this
    process's CPU time, so a wait (select, sleep) counts only what the call
    itself burns. With it on, every Python call costs more: read the profile
    as shares, the un-profiled run for the totals.
    Both are no-ops when off. Not RT-safe (the first start imports cProfile).
    """

    ENV = "DRSC_HIL_PROFILE"

    def __init__(self, path: str | None):
        self.path = path or None
        self._prof = None

    def start(self) -> None:
        if self.path is None:
            return
        if self._prof is None:
            import atexit
            import cProfile

            self._prof = cProfile.Profile(time.process_time_ns, 1e-9)  # CPU time: a wait costs only its call
            atexit.register(self._dump)
        self._prof.enable()

    def stop(self) -> None:
        if self._prof is not None:
            self._prof.disable()

    def _dump(self) -> None:
        self._prof.disable()
        self._prof.dump_stats(self.path)


#: this process's profile of its cyclic part (``CyclicProfile``), on when ``DRSC_HIL_PROFILE`` names a file
PROFILE = CyclicProfile(os.environ.get(CyclicProfile.ENV))


def frame_waiting(bus):
    """A call telling whether ``bus``'s socket has a datagram queued (a zero-timeout poll), or None when the bus
    has no file descriptor to poll. Not RT-safe (RT-safe to call)."""
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError, OSError):
        return None
    if not isinstance(fd, int) or fd < 0:
        return None
    poller = select.poll()
    poller.register(fd, select.POLLIN)
    poll = poller.poll
    return lambda: bool(poll(0))
