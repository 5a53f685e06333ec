"""Identification time of the default fit of a 5 s two-axis log, serial and on the pool (issue 24, item 5).

    python3 -m benchmarks.bench_identify [--duration 5] [--repeat 1] [--json FILE]

The log: the first ``--duration`` seconds of path1's excitation plan (drsc identify plan) on a hidden
plant (tests/test_identify.py's HIDDEN_A, 5 um sensor noise, 1 um steps, pressures logged), written and
read back as timeseries.csv; the fit: drsc_rt.identify.fit.fit of the default set from the nominal
path1 (both axes Table 1's), once in this process (SerialBackend) and once on a PoolBackend of two
workers (one axis each; the pool's start is included). Reported: both wall times (best of --repeat),
their ratio, the evaluations and the replays of the log (the Jacobian's included) per axis. Not a
test: the machine is shared; the goal is under 60 s.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_bench")

from drsc_rt import scenario as S  # noqa: E402
from drsc_rt.identify import fit as F  # noqa: E402
from drsc_rt.identify import logs, plan  # noqa: E402
from drsc_rt.output.files import write_timeseries  # noqa: E402
from drsc_rt.study import backends  # noqa: E402

HIDDEN = {
    "axis1.viscous_friction_n_s_per_m": 3000.0,
    "axis1.coulomb_friction_n": 150.0,
    "axis1.max_velocity_mm_s": 230.0,
    "axis2.moving_mass_kg": 22.5,
    "axis2.air_fraction_percent": 4.0,
    "axis2.internal_leakage_lpm_per_bar": 0.003,
    "axis2.supply_pressure_bar": 92.0,
}


def workload(duration_s: float, folder: Path) -> tuple[dict, logs.Log]:
    base = S.resolve(S.load("path1"))
    base["plant"]["axis2"] = dict(base["plant"]["axis1"])
    hidden = copy.deepcopy(base)
    for key, value in HIDDEN.items():
        axis, name = key.split(".")
        hidden["plant"][axis][name] = value
    for table in hidden["plant"].values():
        table["sensor_noise_mm"], table["sensor_resolution_mm"] = 0.005, 0.001
    run = plan.make_plan(S.resolve(hidden))
    run["scenario"]["duration_s"] = duration_s
    path = write_timeseries(S.simulate(S.resolve(run)), folder / "timeseries.csv")
    return base, logs.read_csv(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        base, log = workload(args.duration, Path(d))
    keys = F.parse_fit_keys(None, 2)
    F.predict(base, log)  # compile / load the kernel before timing (and before a fork)
    out = {"duration_s": log.duration_s, "samples": len(log.t_s), "keys_per_axis": len(keys) // 2}
    for name, make in (("serial", backends.SerialBackend), ("pool", lambda: backends.PoolBackend(2))):
        best, result = None, None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            with make() as backend:
                result = F.fit(base, log, keys, backend=backend)
            took = time.perf_counter() - t0
            best = took if best is None else min(best, took)
        out[f"{name}_s"] = best
        out[f"{name}_evaluations"] = [a.nfev for a in result.axes]
        out[f"{name}_replays"] = [a.runs for a in result.axes]
        out[f"{name}_converged"] = result.converged
    out["pool_speedup"] = out["serial_s"] / out["pool_s"]
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
