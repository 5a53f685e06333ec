"""Trials to reach a front within 5 % of the one found with 10x the trials (issue 11, tuning performance).

    python3 -m benchmarks.bench_tune [--scenario path1] [--params k,deadband_mm] [--trials 500]
                                     [--seeds 0,1,2] [--samplers tpe,nsga2] [--json FILE]

For each sampler and seed, one study of ``--trials`` trials (drsc_rt.study.tune.Tuner on a pool of every
CPU); the hypervolume of the feasible front of its first n trials is computed for n = 16, 32, ... (one
batch at a time: a study of n trials with the same seed asks the same first n trials, the batch size and
TPE's start-up trials do not depend on the budget), against the reference point of the full budget's
front: its worst error and worst added time, each plus 10 % of the front's span (a far reference point
would count the bulk of the dominated area, which any 16 trials cover, and hide the front's shape).
Reported: the hypervolume at 50 trials
(the first batch boundary at or past 50, i.e. 64) and at the full budget, and the fewest trials whose
front has at least 95 % of the full budget's hypervolume. Not a test: it runs for minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_bench")

from drsc_rt.study import backends  # noqa: E402
from drsc_rt.study import tune as T  # noqa: E402


def history(result: dict, batch: int, reference: tuple[float, float]) -> list[tuple[int, float]]:
    trials = sorted(result["all_trials"], key=lambda t: t["trial"])
    out = []
    for n in range(batch, len(trials) + 1, batch):
        ok = [(t["error_mm"], t["added_time_s"]) for t in trials[:n] if t["feasible"]]
        out.append((n, T.hypervolume(ok, reference)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="path1")
    ap.add_argument("--controller", default="drsc")
    ap.add_argument("--params", default="k,deadband_mm")
    ap.add_argument("--trials", type=int, default=500)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--samplers", default="tpe,nsga2")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    params = T.parse_params(args.params, args.controller)
    rows = []
    with backends.PoolBackend() as backend:
        backend.start()
        for sampler in args.samplers.split(","):
            for seed in (int(s) for s in args.seeds.split(",")):
                tuner = T.Tuner(
                    args.scenario,
                    controller=args.controller,
                    params=params,
                    trials=args.trials,
                    seed=seed,
                    sampler=sampler,
                )
                start = time.perf_counter()
                result = tuner.run(backend)
                elapsed = time.perf_counter() - start
                e = [t["error_mm"] for t in result["front"]]
                a = [t["added_time_s"] for t in result["front"]]
                reference = (max(e) + 0.1 * (max(e) - min(e)), max(a) + 0.1 * (max(a) - min(a)))
                hv = history(result, tuner.batch, reference)
                full = hv[-1][1]
                reach = next(n for n, v in hv if v >= 0.95 * full)
                at50 = next(v for n, v in hv if n >= 50)
                rows.append(
                    {
                        "sampler": sampler,
                        "seed": seed,
                        "trials": args.trials,
                        "elapsed_s": elapsed,
                        "hv_50": at50,
                        "hv_full": full,
                        "hv_50_share": at50 / full,
                        "trials_to_95pc": reach,
                        "reference": reference,
                        "history": hv,
                    }
                )
                print(
                    f"{sampler:<6} seed {seed}: {args.trials} trials in {elapsed:6.1f} s; hypervolume at 50 trials "
                    f"{at50:.4f} = {100 * at50 / full:5.1f} % of {full:.4f}; 95 % reached at {reach} trials",
                    flush=True,
                )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"scenario": args.scenario, "params": args.params, "rows": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
