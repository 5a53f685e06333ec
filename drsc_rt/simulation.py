"""Closed-loop simulation: the controller kernel against the numba plant, at a fixed period.

RT-safety: ``simulate_loop`` (and the frames' rounding it compiles) is RT-safe: compiled with
drsc_rt._jit.rt_jit (cached, no numba runtime, NRT), it allocates nothing and raises nothing.
Everything else here (``run_closed_loop``, which allocates the logs, ``SimResult``, the memory
checks) is not RT-safe and runs before or after the loop.

Each control period k: the plant's sensor gives x_k (mm), ``step`` computes
the commands y_k (V), the logs record sample k, and the plant advances one
period with y_k held (``substeps`` RK4 sub-steps). The whole loop is one
numba function, so a run costs no Python per sample.

``SimResult.as_columns()`` names every series the way timeseries.csv does
(``timeseries_columns``; the README's "Outputs" documents each column), and
``SimResult.to_pandas()`` gives the same table as a pandas DataFrame.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from drsc_rt import _kernels, quantise
from drsc_rt._jit import rt_jit
from drsc_rt.controller import Controller
from drsc_rt.errors import ConfigError
from plant import _kernels as plant_kernels
from plant.model import Plant

__all__ = [
    "SimResult",
    "run_closed_loop",
    "simulate_loop",
    "timeseries_columns",
    "PA_PER_BAR",
    "log_bytes_per_sample",
    "memory_limit",
    "check_log_memory",
]

PA_PER_BAR = 1e5


def timeseries_columns(n_axes: int) -> list[str]:
    """Column names of ``SimResult.as_columns()`` and timeseries.csv for ``n_axes`` axes (numbered from 1)."""
    cols = ["t_s"]
    for i in range(1, n_axes + 1):
        cols += [f"x{i}_mm", f"x_ref{i}_mm", f"command{i}_v", f"pa{i}_bar_abs", f"pb{i}_bar_abs", f"delta_x{i}_mm"]
    return cols + ["x_ref_undelayed_mm", "tau_s", "l_s", "sync_error_mm", "fault"]


_to_counts = rt_jit(quantise.to_counts)  # the frames' rounding, compiled for the loop (one definition)


@rt_jit
def simulate_loop(
    cp,
    ap,
    seg,
    cs,
    ax,
    pp,
    ps,
    n_sub,
    pos_lsb_mm,
    cmd_lsb_v,
    cmd_max_counts,
    stop_on_fault,
    x_meas,
    y_cmd,
    y_applied,
    log_x,
    log_ref,
    log_ref_t,
    log_y,
    log_pa,
    log_pb,
    log_dx,
    log_tau,
    log_l,
    log_sync,
    log_fault,
):
    """Run len(log_tau) periods; fill the logs in place. Returns the number of samples run.

    The frames between controller and plant, where a fieldbus carries them (the reference a
    lockstep HIL run equals, hil.run.simulate_reference): ``pos_lsb_mm`` > 0 rounds each measured
    position to 32-bit counts of that size before ``step`` sees it; ``cmd_lsb_v[i]`` > 0 rounds axis
    i's command to counts of that size within +/- ``cmd_max_counts`` before the plant gets it in
    ``y_applied`` (drsc_rt.quantise.to_counts, as hil.codec). 0 passes the values unchanged (a plain
    simulation: ``y_applied`` may then be ``y_cmd`` itself). The logs hold the command ``step``
    computed. ``stop_on_fault``: return after the sample at which a fault latched (a HIL run's
    safe stop ends its cycles) instead of running every period.
    """
    n = cp[0].n_axes
    dt = cp[0].dt_s
    idx_t = 0
    for k in range(log_tau.shape[0]):
        plant_kernels.measure(pp, ps, x_meas)
        if pos_lsb_mm > 0.0:  # TPDO: position counts, rounded half up, saturated to int32
            for i in range(n):
                c = _to_counts(x_meas[i], pos_lsb_mm, quantise.INT32_MIN, quantise.INT32_MAX, quantise.INT32_MAX)
                x_meas[i] = c * pos_lsb_mm
        status = _kernels.step(cp, ap, seg, cs, ax, x_meas, y_cmd)
        for i in range(n):  # RPDO: the setpoint counts, rounded half up, clamped (or the command itself)
            if cmd_lsb_v[i] > 0.0:
                y_applied[i] = _to_counts(y_cmd[i], cmd_lsb_v[i], -cmd_max_counts, cmd_max_counts, 0) * cmd_lsb_v[i]
            else:
                y_applied[i] = y_cmd[i]
        # the path's x_ref(t) at this sample's time (tick - 1 after the step: k in a run from reset, chunked too)
        idx_t, xr_t, _, _ = _kernels.path_eval(seg, cp[0].n_segments, idx_t, (cs[0].tick - 1) * dt)
        log_ref_t[k] = xr_t
        for i in range(n):
            log_x[k, i] = x_meas[i]
            log_ref[k, i] = ax[i].x_ref_mm
            log_y[k, i] = y_cmd[i]
            log_pa[k, i] = ps[i].pa_pa
            log_pb[k, i] = ps[i].pb_pa
            log_dx[k, i] = ax[i].delta_x_mm
        log_tau[k] = cs[0].tau_s
        log_l[k] = cs[0].l_s
        log_sync[k] = cs[0].sync_error_mm
        log_fault[k] = status
        if stop_on_fault and status != 0:
            return k + 1
        plant_kernels.advance(pp, ps, y_applied, dt, n_sub)
    return log_tau.shape[0]


@dataclass
class SimResult:
    """Time series of one run (one row per sample, n samples, N axes). Units in the names; pressures absolute."""

    t_s: np.ndarray  # sample time, (n,)
    x_mm: np.ndarray  # measured positions, (n, N)
    x_ref_mm: np.ndarray  # reference each inner loop tracked (delayed in DRSC), (n, N)
    x_ref_undelayed_mm: np.ndarray  # x_ref(t), (n,)
    command_v: np.ndarray  # valve commands, (n, N)
    pa_pa: np.ndarray  # chamber A pressures, Pa absolute (NaN where not measured, e.g. a HIL run), (n, N)
    pb_pa: np.ndarray  # chamber B pressures, Pa absolute, (n, N)
    delta_x_mm: np.ndarray  # tracking-difference estimates delta_x, (n, N)
    tau_s: np.ndarray  # delay after the sample's update, (n,)
    l_s: np.ndarray  # action reference parameter used at the sample, (n,)
    sync_error_mm: np.ndarray  # max pairwise |x_i - x_j|, (n,)
    fault: np.ndarray  # step's return value per sample, (n,)
    controller: Controller
    plant: Plant
    meta: dict = field(default_factory=dict)

    def as_columns(self) -> dict[str, np.ndarray]:
        """Every series as one 1-D column by its timeseries.csv name, in that file's order.

        Pressures are converted to bar absolute (``pa{i}_bar_abs``); the other
        columns are views of the result's arrays. Not RT-safe.
        """
        n_axes = self.x_mm.shape[1]
        values = [self.t_s]
        for i in range(n_axes):  # in the order of timeseries_columns
            values += [
                self.x_mm[:, i],
                self.x_ref_mm[:, i],
                self.command_v[:, i],
                self.pa_pa[:, i] / PA_PER_BAR,
                self.pb_pa[:, i] / PA_PER_BAR,
                self.delta_x_mm[:, i],
            ]
        values += [self.x_ref_undelayed_mm, self.tau_s, self.l_s, self.sync_error_mm, self.fault]
        return dict(zip(timeseries_columns(n_axes), values, strict=True))

    def to_pandas(self):
        """The run as a pandas DataFrame with the columns of timeseries.csv (``as_columns``), one row per sample.

        pandas is optional (the ``study`` extra); without it this raises
        MissingExtraError (an ImportError) naming the extra. Not RT-safe.
        """
        from drsc_rt import _extras

        _extras.require("pandas", "SimResult.to_pandas()")
        import pandas as pd

        return pd.DataFrame(self.as_columns())


#: The logs ``run_closed_loop`` fills, in ``simulate_loop``'s argument order: (name, one column per axis, dtype).
_LOGS = (
    ("x", True, np.float64),
    ("ref", True, np.float64),
    ("ref_t", False, np.float64),
    ("y", True, np.float64),
    ("pa", True, np.float64),
    ("pb", True, np.float64),
    ("dx", True, np.float64),
    ("tau", False, np.float64),
    ("l", False, np.float64),
    ("sync", False, np.float64),
    ("fault", False, np.int64),
)


def log_bytes_per_sample(n_axes: int, *, outputs: bool = False) -> int:
    """Bytes per sample a simulation holds: ``run_closed_loop``'s logs and ``t_s``; with ``outputs`` also the
    copies writing timeseries.csv makes (``as_columns``' pressures in bar, ``np.column_stack`` of every column)."""
    per_axis = sum(np.dtype(d).itemsize for _, a, d in _LOGS if a)
    shared = sum(np.dtype(d).itemsize for _, a, d in _LOGS if not a) + 8  # + t_s
    total = per_axis * n_axes + shared
    if outputs:
        total += 2 * 8 * n_axes + 8 * len(timeseries_columns(n_axes))
    return total


#: Memory a run may plan for when /proc/meminfo cannot be read (and the system's page counts neither).
FALLBACK_MEMORY_LIMIT = 2 * 1024**3


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_available() -> int | None:
    """What the cgroup v2 memory limit leaves (a container's), or None without one."""
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as f:
            limit = f.read().strip()
        if limit == "max":
            return None
        with open("/sys/fs/cgroup/memory.current", encoding="ascii") as f:
            current = int(f.read().strip())
        return max(0, int(limit) - current)
    except (OSError, ValueError):
        return None


def memory_limit() -> tuple[int, str]:
    """(bytes, where that comes from): half of the memory available now, the most a run's logs may plan for.

    Half of MemAvailable (/proc/meminfo), or of what a cgroup v2 limit
    leaves if that is less; without either, half of the free pages
    (os.sysconf), else 2 GiB. Half leaves room for the rest of the process
    and for what else runs. Not RT-safe.
    """
    found = [(v, what) for v, what in ((_meminfo_available(), "MemAvailable"), (_cgroup_available(), "the cgroup"))]
    found = [(v, what) for v, what in found if v is not None]
    if not found:
        try:
            found = [(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "the free memory")]
        except (AttributeError, OSError, ValueError):
            return FALLBACK_MEMORY_LIMIT, "a fixed limit (the available memory is unknown)"
    available, what = min(found)
    return available // 2, f"half of {what} {_size(available)}"


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000


def check_log_memory(n_samples: int, n_axes: int, bytes_per_sample: int, dt_s: float, what: str = "the run") -> None:
    """Raise a one-line ConfigError (estimate, limit, the way around) when the logs would not fit ``memory_limit()``."""
    need = n_samples * bytes_per_sample
    limit, source = memory_limit()
    if need <= limit:
        return
    longest = limit // bytes_per_sample * dt_s
    longest_text = f"{longest:.0f} s" if longest >= 10 else f"{longest:.3g} s"
    raise ConfigError(
        f"{what} would need about {_size(need)} for its logs ({n_samples} samples x {n_axes} axes, "
        f"{bytes_per_sample} bytes each) but the limit is {_size(limit)} ({source}): "
        f"shorten the duration (here at most {longest_text}), use fewer axes or a longer dt_s"
    )


def run_closed_loop(
    ctrl: Controller,
    plant: Plant,
    duration_s: float,
    substeps: int,
    script=None,
    *,
    frames: tuple | None = None,
    stop_on_fault: bool = False,
) -> SimResult:
    """Simulate ``duration_s`` from the current states (reset both before). Not RT-safe.

    ``script`` (a drsc_rt.motion.CommandScript): its commands are given before the step of the tick they
    are due at; the loop then runs in chunks from one command to the next (one tick at a time while a
    command waits for the one before it to be done). ``frames``: (pos_lsb_mm, cmd_lsb_v per axis,
    cmd_max_counts), the fieldbus's rounding between controller and plant (``simulate_loop``; None: none).
    ``stop_on_fault``: end after the sample a fault latched at; the result then holds the samples up to it.
    """
    n = int(round(duration_s / ctrl.dt_s))
    N = ctrl.n_axes
    logs = {name: np.zeros((n, N) if per_axis else n, dtype=dtype) for name, per_axis, dtype in _LOGS}
    x_meas = np.zeros(N)
    y_cmd = ctrl.command
    if frames is None:  # positions and commands pass unrounded
        frames = (0.0, np.zeros(N), 0)
        y_applied = y_cmd
    else:
        frames = (float(frames[0]), np.asarray(frames[1], dtype=np.float64), int(frames[2]))
        y_applied = np.zeros(N)
    loop_args = (*ctrl.arrays, plant.params, plant.state, int(substeps), *frames, bool(stop_on_fault))
    k = 0
    while k < n:
        if script is None:
            end = n
        else:
            script.give(ctrl, k)
            due = script.next_tick(k)
            end = n if due is None else min(n, max(due, k + 1))
        chunk = [v[k:end] for v in logs.values()]
        k += simulate_loop(*loop_args, x_meas, y_cmd, y_applied, *chunk)
        if stop_on_fault and logs["fault"][k - 1] != 0:
            n = k
            logs = {name: v[:n] for name, v in logs.items()}
    return SimResult(
        t_s=np.arange(n) * ctrl.dt_s,
        x_mm=logs["x"],
        x_ref_mm=logs["ref"],
        x_ref_undelayed_mm=logs["ref_t"],
        command_v=logs["y"],
        pa_pa=logs["pa"],
        pb_pa=logs["pb"],
        delta_x_mm=logs["dx"],
        tau_s=logs["tau"],
        l_s=logs["l"],
        sync_error_mm=logs["sync"],
        fault=logs["fault"],
        controller=ctrl,
        plant=plant,
    )
