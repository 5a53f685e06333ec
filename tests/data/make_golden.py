"""Regenerate tests/data/golden_path1.npz, the golden traces of the step kernel.

    NUMBA_CACHE_DIR=/tmp/nbcache_tests python tests/data/make_golden.py

What is in the file: for each mode (drsc, master-slave, independent,
cross-coupled) and each case of ``OPTION_CASES`` (DRSC with the options beyond
the paper, docs/options.md) of the built-in scenario path1, 1.2 s at 1 ms, the per-tick inputs of the controller
(the positions measured in a closed-loop run with the plant) and every output
of ``drsc_rt._kernels.step`` when those inputs are replayed open-loop into a
fresh controller (commands, tau, l, chi, x_ref, delta_x, y_hat, integral,
fault). The resolved scenario is stored as TOML text, so the replay does not
depend on later edits of path1.toml, only on the controller code.

When to regenerate: only after an *intended* change of the controller's
numerics (drsc_rt/_kernels.py, the parameter derivation in drsc_rt/config.py
or drsc_rt/planner.py). Look at why test_golden_trace failed first; a
failure nobody expected is what this file is for. Commit the new file with
the change that explains it.
"""

from __future__ import annotations

import os
import sys
import tomllib
from pathlib import Path

os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_tests")

import numpy as np  # noqa: E402

from drsc_rt import scenario as S  # noqa: E402
from drsc_rt.controller import Controller  # noqa: E402

GOLDEN = Path(__file__).with_name("golden_path1.npz")
MODES = ("drsc", "master-slave", "independent", "cross-coupled")
#: DRSC with the options beyond the paper: every option of the kernel has a golden trace of its own numerics
OPTION_CASES = {
    "drsc-outer-options": {
        "sign_aware": True,
        "valve_gain_memory_s": 0.1,
        "delay_accel_limit_per_s": 20.0,
        "slow_zone_from_mm": -32.0,
        "slow_zone_rate": 0.5,
    },
    "drsc-inner-options": {"valve_gain_memory_s": 0.1, "dob_hz": 5.0, "load_feedforward": True},
}
CASES = (*MODES, *OPTION_CASES)
DURATION_S = 1.2
OUTPUTS = ("y_cmd", "tau", "l", "chi", "x_ref", "delta_x", "y_hat", "integral", "fault")


def key(mode: str, name: str) -> str:
    return f"{mode.replace('-', '_')}__{name}"


def controller(resolved: dict, x0: np.ndarray, y0: np.ndarray) -> Controller:
    """A fresh controller of the resolved scenario, reset at rest at x0 with commands y0."""
    ctrl = Controller(
        resolved["controller"], resolved["path"], n_axes=len(resolved["plant"]), dt_s=resolved["scenario"]["dt_s"]
    )
    ctrl.reset(x0, y0)
    return ctrl


def replay(arrays, x_meas: np.ndarray, step) -> dict[str, np.ndarray]:
    """Feed x_meas (n, N) through ``step(*arrays, x, y)``; return every output per tick."""
    params, _, _, state, axis_state = arrays
    n, n_axes = x_meas.shape
    out = {name: np.zeros((n, n_axes)) for name in ("y_cmd", "x_ref", "delta_x", "y_hat", "integral")}
    out.update({name: np.zeros(n) for name in ("tau", "l", "chi")})
    out["fault"] = np.zeros(n, dtype=np.int64)
    y = np.zeros(n_axes)
    for k in range(n):
        x = np.ascontiguousarray(x_meas[k])
        out["fault"][k] = step(*arrays, x, y)
        out["y_cmd"][k] = y
        out["tau"][k] = state[0]["tau_s"]
        out["l"][k] = state[0]["l_s"]
        out["chi"][k] = state[0]["chi"]
        out["x_ref"][k] = axis_state["x_ref_mm"]
        out["delta_x"][k] = axis_state["delta_x_mm"]
        out["y_hat"][k] = axis_state["y_hat_v"]
        out["integral"][k] = axis_state["integral_mm_s"]
    return out


def closed_loop_inputs(case: str) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """(scenario TOML, x0, y0, measured positions per tick) of a closed-loop path1 run of a mode or option case."""
    options = OPTION_CASES.get(case, {})
    data = S.apply_overrides(S.load("path1"), controller="drsc" if options else case, duration_s=DURATION_S)
    data["controller"].update(options)
    resolved = S.resolve(data)
    result = S.simulate(resolved)
    x0 = np.full(len(resolved["plant"]), resolved["path"]["start_mm"])
    return S.dumps(resolved), x0, result.plant.y_rest.copy(), result.x_mm.copy()


def load_resolved(text: str) -> dict:
    return S.resolve(tomllib.loads(text))


def read() -> dict[str, np.ndarray]:
    """Every array of the golden file, by its key."""
    with np.load(GOLDEN, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def case(golden: dict[str, np.ndarray], mode: str) -> dict:
    """One mode's inputs, stored outputs and resolved scenario, from ``read()``."""
    g = {name: golden[key(mode, name)] for name in ("x0", "y0", "x_meas", *OUTPUTS)}
    g["resolved"] = load_resolved(str(golden[key(mode, "scenario")]))
    return g


def main() -> int:
    from drsc_rt import _kernels

    arrays = {}
    for mode in CASES:
        text, x0, y0, x_meas = closed_loop_inputs(mode)
        ctrl = controller(load_resolved(text), x0, y0)
        out = replay(ctrl.arrays, x_meas, _kernels.step)
        arrays[key(mode, "scenario")] = np.array(text)
        arrays[key(mode, "x0")] = x0
        arrays[key(mode, "y0")] = y0
        arrays[key(mode, "x_meas")] = x_meas
        for name in OUTPUTS:
            arrays[key(mode, name)] = out[name]
        print(
            f"{mode}: {len(x_meas)} ticks, final tau {out['tau'][-1]:.6f} s, max |y| {np.abs(out['y_cmd']).max():.4f} V"
        )
    np.savez_compressed(GOLDEN, **arrays)
    print(f"wrote {GOLDEN}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
