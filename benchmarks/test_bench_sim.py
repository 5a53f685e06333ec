"""Figure 4: closed-loop simulation of path1 (simulate_loop), cost against sub-steps, and scipy solve_ivp.

* real-time factor of ``drsc_rt.simulation.simulate_loop`` on path1 (3 s
  simulated) for 1 ... 50 RK4 sub-steps per 1 ms period (10 = default);
* scipy ``solve_ivp`` (LSODA, Radau) on the same plant equations
  (benchmarks/scipy_plant.py, a NumPy RHS vectorised over the axes), one
  solve per control period with the command held and the controller step in
  between, against numba on the same window (the first SCIPY_WINDOW_S of
  path1), at matched accuracy: every run's position error is measured
  against a tight reference (numba RK4 with 200 sub-steps; in the full run
  also checked against Radau rtol 1e-10), and for each scipy method the
  loosest tolerance whose error is no larger than numba's at 10 sub-steps
  is the one timed (the loosest tolerance that matches).
"""

from __future__ import annotations

import functools
import time

import numpy as np
import pytest

from benchmarks.scipy_plant import closed_loop_scipy, default_atol
from benchmarks.workloads import SUBSTEPS, rounds, short_mode
from drsc_rt import scenario as S
from drsc_rt.simulation import simulate_loop

DEFAULT_SUBSTEPS = 10
REFERENCE_SUBSTEPS = 200


def _path1():
    return S.resolve(S.load("path1"))


def _sim_args(resolved, n_periods: int, substeps: int):
    """Fresh controller + plant + logs: the arguments of simulate_loop for one run."""
    ctrl, plant = S.build(resolved)
    N = ctrl.n_axes
    # log_x, log_ref, log_ref_t, log_y, log_pa, log_pb, log_dx, log_tau, log_l, log_sync, log_fault
    logs = [np.zeros((n_periods, N)), np.zeros((n_periods, N)), np.zeros(n_periods)]
    logs += [np.zeros((n_periods, N)) for _ in range(4)] + [np.zeros(n_periods) for _ in range(3)]
    logs.append(np.zeros(n_periods, dtype=np.int64))
    no_frames = (0.0, np.zeros(N), 0, False)  # no fieldbus rounding, every period (as drsc simulate)
    args = (
        *ctrl.arrays,
        plant.params,
        plant.state,
        substeps,
        *no_frames,
        np.zeros(N),
        ctrl.command,
        ctrl.command,
        *logs,
    )
    return args, ctrl


@pytest.mark.parametrize("substeps", SUBSTEPS)
def test_simulate_path1(benchmark, substeps):
    resolved = _path1()
    duration_s = resolved["scenario"]["duration_s"]
    n = int(round(duration_s / resolved["scenario"]["dt_s"]))
    args, _ = _sim_args(resolved, 10, substeps)
    simulate_loop(*args)  # compile or load before timing

    def setup():
        return _sim_args(resolved, n, substeps)[0], {}

    done = benchmark.pedantic(simulate_loop, setup=setup, rounds=rounds(10, 3), warmup_rounds=1)
    assert done == n
    benchmark.extra_info.update(figure="simulate", impl="numba", substeps=substeps, simulated_s=duration_s)


# ------------------------------------------------------------ scipy at matched accuracy

SCIPY_WINDOW_S = 0.4  # rest 0.1 s, then the move up to and past the contact at -30 mm
SCIPY_WINDOW_SHORT_S = 0.3
# numba at 10 sub-steps is within ~1e-6 mm of the reference, so the sweeps must reach tight tolerances
RTOLS = {"LSODA": (1e-4, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10), "Radau": (1e-4, 1e-6, 1e-7, 1e-8, 1e-9)}
RTOLS_SHORT = {"LSODA": (1e-6, 1e-8, 1e-9), "Radau": (1e-7, 1e-8)}


def _window_periods() -> int:
    return int(round((SCIPY_WINDOW_SHORT_S if short_mode() else SCIPY_WINDOW_S) / 1e-3))


def _numba_run(resolved, n_periods: int, substeps: int):
    """Closed loop with simulate_loop; returns (x_mm, p_A) per period."""
    args, _ = _sim_args(resolved, n_periods, substeps)
    simulate_loop(*args)
    logs = args[15:]
    return logs[0].copy(), logs[4].copy()


def _limits_reached(resolved, n_periods: int) -> list[str]:
    """Which hard limits of the RK4 kernel the reference run touches (checked at every period)."""
    ctrl, plant = S.build(resolved)
    p = plant.params
    x = np.zeros(ctrl.n_axes)
    hit = set()
    for _ in range(n_periods):
        plant.measure(x)
        ctrl.step(x)
        plant.advance(ctrl.command, ctrl.dt_s, REFERENCE_SUBSTEPS)
        s = plant.state
        if np.any(np.abs(s["x_m"]) >= 0.5 * p["stroke_m"]):
            hit.add("end stop")
        if np.any(np.abs(s["y_v"]) >= p["valve_y_max_v"]):
            hit.add("spool travel")
        if np.any(np.abs(s["ydot_v_s"]) >= p["valve_rate_max_v_s"]):
            hit.add("spool rate")
        if np.any(s["pa_pa"] <= p["p_min_pa"]) or np.any(s["pb_pa"] <= p["p_min_pa"]):
            hit.add("pressure floor")
    return sorted(hit)


@functools.cache
def accuracy_study() -> dict:
    """Errors against the reference for numba (per sub-steps) and scipy (per method and rtol), timed once."""
    resolved = _path1()
    n = _window_periods()
    x_ref, pa_ref = _numba_run(resolved, n, REFERENCE_SUBSTEPS)

    def err(x, pa):
        return float(np.abs(x - x_ref).max()), float((np.abs(pa - pa_ref) / pa_ref).max())

    out = {"window_s": n * 1e-3, "reference": f"numba RK4, {REFERENCE_SUBSTEPS} sub-steps", "numba": {}, "scipy": {}}
    out["limits_reached_in_reference"] = _limits_reached(resolved, n)
    for sub in (5, DEFAULT_SUBSTEPS, 20):
        out["numba"][sub] = dict(zip(("x_err_mm", "pa_rel_err"), err(*_numba_run(resolved, n, sub)), strict=True))
    for method, rtols in (RTOLS_SHORT if short_mode() else RTOLS).items():
        rows = []
        for rtol in rtols:
            ctrl, plant = S.build(resolved)
            t0 = time.perf_counter()
            x, pa, nfev = closed_loop_scipy(ctrl, plant, n, method, rtol, default_atol(ctrl.n_axes, rtol))
            wall = time.perf_counter() - t0
            xe, pe = err(x, pa)
            rows.append({"rtol": rtol, "x_err_mm": xe, "pa_rel_err": pe, "wall_s": wall, "nfev": nfev})
        out["scipy"][method] = rows
    if not short_mode():  # the reference itself, checked with the tightest scipy solve
        ctrl, plant = S.build(resolved)
        x, pa, _ = closed_loop_scipy(ctrl, plant, n, "Radau", 1e-10, default_atol(ctrl.n_axes, 1e-10))
        out["reference_vs_radau_1e-10"] = dict(zip(("x_err_mm", "pa_rel_err"), err(x, pa), strict=True))
    return out


def _matched(method: str, study: dict) -> dict:
    """The loosest rtol of ``method`` at least as accurate (position) as numba at the default sub-steps.

    The loosest, not the fastest-timed: the sweep runs once each on a noisy
    machine, and a tighter tolerance never costs fewer RHS evaluations here.
    """
    target = study["numba"][DEFAULT_SUBSTEPS]["x_err_mm"]
    rows = study["scipy"][method]
    ok = [r for r in rows if r["x_err_mm"] <= target]
    if ok:
        return dict(max(ok, key=lambda r: r["rtol"]), matched=True)
    return dict(min(rows, key=lambda r: r["x_err_mm"]), matched=False)  # the closest it gets


def test_simulate_window_numba(benchmark):
    study = accuracy_study()
    resolved = _path1()
    n = _window_periods()

    def setup():
        return _sim_args(resolved, n, DEFAULT_SUBSTEPS)[0], {}

    benchmark.pedantic(simulate_loop, setup=setup, rounds=rounds(10, 3), warmup_rounds=1)
    benchmark.extra_info.update(
        figure="scipy_window",
        impl="numba",
        substeps=DEFAULT_SUBSTEPS,
        simulated_s=n * 1e-3,
        study=study,
        **study["numba"][DEFAULT_SUBSTEPS],
    )


@pytest.mark.parametrize("method", ["LSODA", "Radau"])
def test_simulate_window_scipy(benchmark, method):
    study = accuracy_study()
    pick = _matched(method, study)
    resolved = _path1()
    n = _window_periods()

    def setup():
        ctrl, plant = S.build(resolved)
        return (ctrl, plant, n, method, pick["rtol"], default_atol(ctrl.n_axes, pick["rtol"])), {}

    benchmark.pedantic(closed_loop_scipy, setup=setup, rounds=rounds(2, 1), warmup_rounds=0)
    benchmark.extra_info.update(figure="scipy_window", impl=method, simulated_s=n * 1e-3, **pick)
