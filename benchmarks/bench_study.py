"""Figure 6 (issue 11): runs per second of the batch engine, serial, on the process pool, on Dask.

    python3 -m benchmarks.bench_study [--runs 1000] [--json FILE]

All in one run, as ratios: the single-run rate (one path1 run after
another in this process, ``scenario.simulate`` + ``summary``) is measured
first and again last (the machine is shared: the two bracket the others),
then the engine's rate serially, on a PoolBackend of every CPU (its default
start method) and on a Dask LocalCluster of 2 workers, each on ``--runs``
runs of a controller.k grid of path1 (workers started and warmed before the
clock; their start-up is reported apart). The pool and both sweeps are
timed ``--repeat`` times and the best is kept (the single-run rate: the
better of before and after), all of them in the JSON. Goals: pool >= 0.85
x cores x single-run rate, Dask >= 0.7 x, the 1000-run sweep under 5 s on
this 2-core machine, the pool's start-up included. The sweep is timed two
ways: in this process (a fresh PoolBackend and ``engine.evaluate``, the
goal's figure as figure 6 has always measured it; before any Dask thread
exists, as in a fresh process) and as a user runs it, ``python -m drsc_rt
sweep path1 --vary controller.k=log:0.1:10:RUNS --json`` in a new process,
the interpreter's start and the imports (numba, the cached kernels) on
top. Every backend's rows, and the command's, are checked equal to the
serial ones. Prints one table and writes the JSON. Not a pytest benchmark:
each figure is one long timed call, not rounds.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_bench")

from drsc_rt import scenario as S  # noqa: E402
from drsc_rt.study import backends, engine, spec  # noqa: E402


def single_run_rate(base: dict, n: int) -> float:
    """Runs per second of simulate + summary, one after another, nothing else."""
    S.summary(S.simulate(base))  # warm
    start = time.perf_counter()
    for _ in range(n):
        S.summary(S.simulate(base))
    return n / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python3 -m benchmarks.bench_study", description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000, help="runs per backend (default 1000)")
    parser.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    parser.add_argument(
        "--repeat", type=int, default=3, help="times the pool and both sweeps are timed, the best kept (default 3)"
    )
    args = parser.parse_args(argv)

    base = S.resolve(S.load("path1"))
    runs = spec.plan(base, [spec.parse_vary(f"controller.k=log:0.1:10:{args.runs}")])
    cores = backends.cpu_count()
    load = os.getloadavg()[0]
    single_before = single_run_rate(base, 100)
    out: dict = {"runs": args.runs, "cores": cores, "load_average_1min_before": load}

    def timed(backend, label, repeat=1):
        t0 = time.perf_counter()
        backend.start()
        started = time.perf_counter() - t0
        walls = []
        for _ in range(repeat):
            t1 = time.perf_counter()
            rows = engine.evaluate(base, runs, backend=backend)
            walls.append(time.perf_counter() - t1)
            assert len(rows) == args.runs
        wall = min(walls)
        out[label] = {
            "backend": backend.describe(),
            "start_s": started,
            "wall_s": wall,
            "walls_s": walls,
            "runs_per_s": args.runs / wall,
        }
        return rows

    with backends.SerialBackend() as b:
        ref = timed(b, "serial")
    with backends.PoolBackend() as b:
        assert timed(b, "pool", args.repeat) == ref
    sweeps = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()  # the sweep in this process: a fresh pool's start-up included
        with backends.PoolBackend() as b:
            assert engine.evaluate(base, runs, backend=b) == ref
            out["sweep_backend"] = b.describe()
        sweeps.append(time.perf_counter() - t0)
    out.update(sweep_with_startup_s=min(sweeps), sweeps_with_startup_s=sweeps)
    command = [sys.executable, "-m", "drsc_rt", "sweep", "path1", "--vary", f"controller.k=log:0.1:10:{args.runs}"]
    clis = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()  # the sweep as a user runs it: a new process, interpreter and imports included
        done = subprocess.run([*command, "--json"], capture_output=True, text=True, check=False)
        clis.append(time.perf_counter() - t0)
        assert done.returncode == 0, done.stderr
        cli = json.loads(done.stdout)
        assert cli["rows"] == json.loads(json.dumps(ref)), "drsc sweep's rows differ from the serial engine's"
    out.update(cli_sweep_s=min(clis), cli_sweeps_s=clis)
    out.update(cli_command=" ".join(["python", *command[1:], "--json"]), cli_backend=cli["backend"])
    with backends.DaskBackend(workers=2) as b:
        assert timed(b, "dask") == ref
    single_after = single_run_rate(base, 100)
    single = max(single_before, single_after)
    out.update(single_run_per_s_before=single_before, single_run_per_s_after=single_after, single_run_per_s=single)
    out["load_average_1min_after"] = os.getloadavg()[0]
    goals = [
        ("pool >= 0.85 x cores x single", out["pool"]["runs_per_s"] / (cores * single), 0.85),
        ("dask (2 workers) >= 0.7 x 2 x single", out["dask"]["runs_per_s"] / (2 * single), 0.7),
    ]
    print(f"path1 closed loops, {args.runs} runs of a controller.k grid, {cores} CPUs, load {load:.2f}")
    print(f"  single run, in a loop   {single:7.1f} runs/s (before {single_before:.1f}, after {single_after:.1f})")
    for label in ("serial", "pool", "dask"):
        r = out[label]
        print(
            f"  {r['backend']:<34} {r['runs_per_s']:7.1f} runs/s  {r['runs_per_s'] / single:5.2f} x single"
            f"  (start {r['start_s']:.2f} s, runs {r['wall_s']:.2f} s)"
        )
    for text, ratio, goal in goals:
        print(f"  {text:<40} {ratio:5.2f}: {'met' if ratio >= goal else 'NOT met'}")
        out.setdefault("goals", {})[text] = {"ratio": ratio, "met": ratio >= goal}
    met = out["sweep_with_startup_s"] < 5.0 if args.runs == 1000 else None
    print(
        f"  {args.runs}-run sweep, this process, {out['sweep_backend']}, start-up included  "
        f"{out['sweep_with_startup_s']:.2f} s (goal < 5 s for 1000: "
        f"{'met' if met else 'NOT met' if met is not None else 'n/a'})"
    )
    print(
        f"  {args.runs}-run sweep, a new process: {out['cli_command']} ({out['cli_backend']})  "
        f"{out['cli_sweep_s']:.2f} s (< 5 s: {'yes' if out['cli_sweep_s'] < 5.0 else 'no'})"
    )
    out.setdefault("goals", {})["1000-run sweep < 5 s"] = {"s": out["sweep_with_startup_s"], "met": met}
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
