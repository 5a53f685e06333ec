"""python -m drsc_rt.export.targets DIR: the golden test of an exported C library on ARM targets (qemu)."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from . import TARGETS, VARIANTS, figures, missing_tools, run_golden, standin_export


def _line(fig: dict) -> str:
    e, s, ins = fig["elf"], fig["stack_static"], fig.get("instructions", {})
    parts = [f"ELF flash {e['flash']} B RAM {e['ram']} B",
             f"drsc_step.o {fig['drsc_step.o']['text']} B text, drsc_params.o {fig['drsc_params.o']['flash']} B",
             f"stack of drsc_instance_step {s['bytes']} B static ({' > '.join(s['path'])})"]  # fmt: skip
    if "stack_measured" in fig:
        parts.append(f"{fig['stack_measured']} B measured")
    if "per_step_mean" in ins:
        parts.append(f"instructions/step {ins['per_step_mean']:.1f} mean, {ins['per_step_max']} max")
    return "; ".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drsc_rt.export.targets", description=__doc__)
    ap.add_argument("dir", nargs="?", help="an exported folder (drsc export c ... --out DIR)")
    ap.add_argument("--target", action="append", choices=sorted(TARGETS), help="default: every target")
    ap.add_argument("--variant", action="append", choices=VARIANTS,
                    help="compiled-in: main_golden.c with the golden as a C array (default); "
                         "files: the export's own test/test_golden.c reading the CSVs")  # fmt: skip
    ap.add_argument("--figures", action="store_true", help="sizes, stack, instructions per step")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--standin", metavar="SCENARIO", help="write a stand-in export of SCENARIO into --out first")
    ap.add_argument("--out", help="with --standin: the folder to write")
    ap.add_argument("--work", help="build folder (default: a temporary one)")
    a = ap.parse_args(argv)
    if a.standin:
        if not a.out:
            ap.error("--standin needs --out")
        a.dir = str(standin_export(a.out, a.standin))
    if not a.dir:
        ap.error("give an exported folder (or --standin SCENARIO --out DIR)")
    if not Path(a.dir).is_dir():
        print(f"error: {a.dir} is not a folder", file=sys.stderr)
        return 2
    work = Path(a.work or tempfile.mkdtemp(prefix="drsc_targets_"))
    report, failed = {}, False
    for name in a.target or list(TARGETS):
        t = TARGETS[name]
        missing = missing_tools(t)
        if missing:
            report[name] = {"skipped": f"missing {', '.join(missing)} (apt: {' '.join(t.packages)})"}
            print(f"{name}: SKIPPED: {report[name]['skipped']}", file=sys.stderr)
            continue
        report[name] = {}
        for variant in a.variant or ["compiled-in"]:
            r = run_golden(a.dir, t, work / name, variant=variant)
            verdict = "PASS" if r.passed else "FAIL"
            failed |= not r.passed
            report[name][variant] = {"passed": r.passed, "status": r.status, "command": " ".join(r.command),
                                     "output": r.output[-2000:]}  # fmt: skip
            if not a.json:
                last = r.output.splitlines()[-1] if r.output else ""
                print(f"{name} ({variant}): {verdict} (exit {r.status}): {last}")
                if not r.passed:
                    print(r.output[-3000:])
        if a.figures:
            fig = figures(a.dir, t, work / name)
            report[name]["figures"] = fig
            if not a.json:
                print(f"{name}: {_line(fig)}")
    if a.json:
        json.dump(report, sys.stdout, indent=1, default=str)
        print()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
