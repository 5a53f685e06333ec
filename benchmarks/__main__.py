"""Run every benchmark, write the JSON, print the table of figures, check the ratio guards.

    python3 -m benchmarks                 # full run (a few minutes)
    python3 -m benchmarks --short         # CI: a few rounds each (about a minute and a half)
    python3 -m benchmarks --plot docs/img/benchmarks.png --markdown table.md

Writes benchmarks/results/latest.json (the figures, the machine, the guards)
and benchmarks/results/pytest-benchmark.json (every raw timing). Exit status:
0 when every benchmark ran and every guard holds, 1 otherwise. The guards
are ratios measured in this run, never absolute times (see report.GUARDS).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python3 -m benchmarks", description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="few rounds per benchmark (CI)")
    parser.add_argument("--out", default=str(HERE / "results" / "latest.json"), help="summary JSON to write")
    parser.add_argument("--plot", metavar="PNG", help="also draw cost against axes and sub-steps")
    parser.add_argument("--markdown", metavar="FILE", help="also write the table as Markdown")
    parser.add_argument("-k", metavar="EXPR", help="only the benchmarks matching EXPR (pytest -k)")
    args = parser.parse_args(argv)

    os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_bench")
    if args.short:
        os.environ["DRSC_BENCH_SHORT"] = "1"
    out = Path(args.out)
    raw = out.with_name("pytest-benchmark.json")
    out.parent.mkdir(parents=True, exist_ok=True)

    import pytest

    from benchmarks import report

    pytest_args = [
        str(HERE),
        "-q",
        "-p",
        "no:cacheprovider",
        f"--rootdir={HERE.parent}",
        f"--benchmark-json={raw}",
        "--benchmark-columns=min,median,rounds",
        "--benchmark-sort=name",
    ]
    if args.k:
        pytest_args += ["-k", args.k]
    start = time.perf_counter()
    status = pytest.main(pytest_args)
    elapsed = time.perf_counter() - start
    if not raw.exists():
        print("benchmarks: pytest-benchmark wrote no JSON", file=sys.stderr)
        return 1
    command = "python3 -m benchmarks" + (" --short" if args.short else "")
    data = report.summary(json.loads(raw.read_text(encoding="utf-8")), command, args.short)
    data["elapsed_s"] = elapsed
    report.write(data, out)
    print()
    print(f"figures ({data['machine']['cpu']}, {data['machine']['cpus']} CPUs; {data['timing']}):")
    print(report.format_table(data["figures"]))
    if args.markdown:
        Path(args.markdown).write_text(report.format_table(data["figures"], markdown=True) + "\n", encoding="utf-8")
    if args.plot:
        report.plot(data["figures"], Path(args.plot))
        print(f"plot: {args.plot}")
    print(f"wrote {out} ({elapsed:.0f} s)")
    for message in data["guard_warnings"] + data["guard_failures"]:
        print(message, file=sys.stderr)
    if status != 0:
        print(f"benchmarks: pytest exited with status {int(status)}", file=sys.stderr)
    return 0 if status == 0 and not data["guard_failures"] else 1


if __name__ == "__main__":
    sys.exit(main())
