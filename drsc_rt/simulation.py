"""Closed-loop simulation: the controller kernel against the numba plant, at a fixed period.

Compiled with drsc_rt._jit.rt_jit: cached, no numba runtime (NRT), so nothing here may allocate.

Each control period k: the plant's sensor gives x_k (mm), ``step`` computes
the commands y_k (V), the logs record sample k, and the plant advances one
period with y_k held (``substeps`` RK4 sub-steps). The whole loop is one
numba function, so a run costs no Python per sample.

``SimResult.as_columns()`` names every series the way timeseries.csv does
(``timeseries_columns``; the README's "Outputs" documents each column), and
``SimResult.to_pandas()`` gives the same table as a pandas DataFrame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drsc_rt import _kernels
from drsc_rt._jit import rt_jit
from drsc_rt.controller import Controller
from plant import _kernels as plant_kernels
from plant.model import Plant

__all__ = ["SimResult", "run_closed_loop", "simulate_loop", "timeseries_columns", "PA_PER_BAR"]

PA_PER_BAR = 1e5


def timeseries_columns(n_axes: int) -> list[str]:
    """Column names of ``SimResult.as_columns()`` and timeseries.csv for ``n_axes`` axes (numbered from 1)."""
    cols = ["t_s"]
    for i in range(1, n_axes + 1):
        cols += [f"x{i}_mm", f"x_ref{i}_mm", f"command{i}_v", f"pa{i}_bar_abs", f"pb{i}_bar_abs", f"delta_x{i}_mm"]
    return cols + ["x_ref_undelayed_mm", "tau_s", "l_s", "sync_error_mm", "fault"]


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
    x_meas,
    y_cmd,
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
    """Run len(log_tau) periods; fill the logs in place. Returns the number of samples run."""
    n = cp[0].n_axes
    dt = cp[0].dt_s
    idx_t = 0
    for k in range(log_tau.shape[0]):
        plant_kernels.measure(pp, ps, x_meas)
        status = _kernels.step(cp, ap, seg, cs, ax, x_meas, y_cmd)
        idx_t, xr_t, _, _ = _kernels.path_eval(seg, cp[0].n_segments, idx_t, k * dt)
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
        plant_kernels.advance(pp, ps, y_cmd, dt, n_sub)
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


def run_closed_loop(ctrl: Controller, plant: Plant, duration_s: float, substeps: int) -> SimResult:
    """Simulate ``duration_s`` from the current states (reset both before). Not RT-safe."""
    n = int(round(duration_s / ctrl.dt_s))
    N = ctrl.n_axes
    logs = {
        "x": np.zeros((n, N)),
        "ref": np.zeros((n, N)),
        "ref_t": np.zeros(n),
        "y": np.zeros((n, N)),
        "pa": np.zeros((n, N)),
        "pb": np.zeros((n, N)),
        "dx": np.zeros((n, N)),
        "tau": np.zeros(n),
        "l": np.zeros(n),
        "sync": np.zeros(n),
        "fault": np.zeros(n, dtype=np.int64),
    }
    x_meas = np.zeros(N)
    y_cmd = ctrl.command
    simulate_loop(*ctrl.arrays, plant.params, plant.state, int(substeps), x_meas, y_cmd, *logs.values())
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
