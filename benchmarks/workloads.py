"""Workloads shared by the benchmark files: controllers of N axes, input series, the njit loop.

Not RT-safe (configure-time helpers); ``run_loop`` and ``run_loop_views`` are a user's njit loops.
"""

from __future__ import annotations

import copy
import functools
import os

os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_bench")

import numba  # noqa: E402
import numpy as np  # noqa: E402

from drsc_rt import _kernels  # noqa: E402
from drsc_rt import scenario as S  # noqa: E402
from drsc_rt.simulation import run_closed_loop  # noqa: E402

#: samples per njit / C loop of figures 1 and 3 (the issue's 1e5)
N_LOOP = 100_000
#: axes of figure 3
AXES = (2, 4, 8, 16)
#: sub-steps of the plant swept for the cost-per-sub-step plot (10 = the default fidelity)
SUBSTEPS = (1, 2, 5, 10, 20, 50)


def short_mode() -> bool:
    """CI's short mode (``python3 -m benchmarks --short`` sets DRSC_BENCH_SHORT=1): fewer rounds."""
    return os.environ.get("DRSC_BENCH_SHORT", "") not in ("", "0")


def rounds(full: int, short: int) -> int:
    return short if short_mode() else full


@numba.njit(cache=True)
def run_loop(cp, ap, seg, cs, ax, x_series, y_series):
    """``step`` on every row of x_series (n_ticks, N) inside one njit loop. Returns the OR of the faults.

    Figures 1 and 3. Written the way a user's own ``@njit`` loop is (NRT on,
    numba's defaults), with the I/O of an embedded loop: each sample's
    positions are copied into one x buffer, the step writes one y buffer, and y
    is copied out (as drsc_rt.simulation.simulate_loop does). That is more
    memory work than the C loop, which passes pointers into the series.
    """
    n = x_series.shape[1]
    x = np.empty(n)  # once per call, outside the loop
    y = np.empty(n)
    status = 0
    for k in range(x_series.shape[0]):
        for i in range(n):
            x[i] = x_series[k, i]
        status |= _kernels.step(cp, ap, seg, cs, ax, x, y)
        for i in range(n):
            y_series[k, i] = y[i]
    return status


@numba.njit(cache=True)
def run_loop_views(cp, ap, seg, cs, ax, x_series, y_series):
    """As run_loop, but passing a row view per sample (``x_series[k]``): each view costs the caller an
    NRT incref/decref pair (atomic), about 20 ns per sample here. Figure 1, second row."""
    status = 0
    for k in range(x_series.shape[0]):
        status |= _kernels.step(cp, ap, seg, cs, ax, x_series[k], y_series[k])
    return status


def with_axes(data: dict, n_axes: int) -> dict:
    """Raw path1-like scenario data with n_axes axes: axis k is a copy of axis 1 or 2 (alternating)."""
    out = copy.deepcopy(data)
    for table in ("controller", "plant"):
        for k in range(3, n_axes + 1):
            out[table][f"axis{k}"] = copy.deepcopy(data[table][f"axis{(k - 1) % 2 + 1}"])
    return out


def long_path1(duration_s: float) -> dict:
    """path1's axes and controller, with back-and-forth 45 mm moves (0.4 s each, 0.1 s dwell) for duration_s."""
    data = S.load("path1")
    n_moves = int(duration_s / 0.5) + 1
    data["path"]["move"] = [
        {"to_mm": -10.0 if m % 2 == 0 else -55.0, "duration_s": 0.4, "accel_fraction": 0.25, "dwell_s": 0.1}
        for m in range(n_moves)
    ]
    data["scenario"]["duration_s"] = duration_s
    # A timing workload wants the whole run healthy and every check running: DRSC's delay grows by about
    # 0.7 s per move on this rig (issue 12) and passes the default tau_limit_s (10 s) after 14.7 s of this
    # path, and the N-axis replays below feed positions recorded with 2 axes, which do not follow an
    # N-axis controller's reference (open loop). So the limits are set out of reach, not off: the checks
    # still run (and cost what they cost) every sample.
    data["controller"].update(tau_limit_s=1e9, tau_rate_time_s=1e5, following_error_limit_mm=1e5)
    return data


@functools.cache
def measured_series(n_ticks: int = N_LOOP) -> np.ndarray:
    """(n_ticks, 2) positions (mm) measured in a closed-loop run of long_path1: realistic step inputs."""
    resolved = S.resolve(long_path1(n_ticks * 1e-3))
    ctrl, plant = S.build(resolved)
    res = run_closed_loop(ctrl, plant, n_ticks * 1e-3, resolved["scenario"]["substeps"])
    assert not res.fault.any(), "the input run must be healthy"
    return np.ascontiguousarray(res.x_mm)


class Workload:
    """A controller of n_axes axes (long_path1), its input series, and a way to rewind its state."""

    def __init__(self, n_axes: int, n_ticks: int = N_LOOP):
        resolved = S.resolve(with_axes(long_path1(n_ticks * 1e-3), n_axes))
        self.ctrl, self.plant = S.build(resolved)
        x2 = measured_series(n_ticks)
        # axis k follows the measured axis (k mod 2), a few um apart, so the sync check sees spread
        cols = [x2[:, k % 2] + 1e-3 * (k // 2) for k in range(n_axes)]
        self.x_series = np.ascontiguousarray(np.stack(cols, axis=1))
        self.y_series = np.zeros_like(self.x_series)
        self.n_axes = n_axes
        self.n_ticks = n_ticks
        self._state0 = self.ctrl.state.copy()
        self._axis_state0 = self.ctrl.axis_state.copy()

    @property
    def arrays(self):
        return self.ctrl.arrays

    def rewind(self) -> None:
        """Back to the state right after reset (so every round does the same work)."""
        self.ctrl.state[:] = self._state0
        self.ctrl.axis_state[:] = self._axis_state0
        self.y_series[:] = 0.0
