"""python -m drsc_rt.export.targets DIR: the golden test of an exported C library on ARM targets (qemu)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from drsc_rt.export import docblock

from . import (
    M7_STEP_INSTRUCTIONS_MAX,
    M7_STEP_NO_PLAN_INSTRUCTIONS_MAX,
    TARGETS,
    VARIANTS,
    figures,
    missing_tools,
    read_golden,
    run_golden,
    standin_export,
)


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


def _tool_version(cmd: list[str]) -> str:
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=30).stdout.strip().splitlines()
    except (OSError, subprocess.SubprocessError):
        return "?"
    return out[0] if out else "?"


def _kind(k: dict) -> str:
    if not k or not k.get("steps"):
        return "none in this run"
    return f"{k['min']} / {k['mean']:.0f} / {k['max']} ({k['steps']} steps)"


def markdown(report: dict, folder: Path, command: str) -> str:
    """The verdicts and figures of ``report`` as a markdown table, one column per target, headed by the
    command that wrote it (docs/deploy.md holds these blocks; regenerate them, never type them)."""
    g = read_golden(folder)
    n_cmd = 0 if g.commands is None else len(g.commands)
    names = [n for n in report if "skipped" not in report[n]]
    lines = [f"<!-- written by `{command}`: regenerate, do not edit -->", ""]
    lines.append(
        f"{g.n_ticks} ticks, {g.n_axes} axes, {n_cmd} motion commands in the golden"
        + (f", {len(g.resets)} resets" if g.resets is not None else "")
        + "; "
        + "; ".join(f"{n}: {_tool_version([TARGETS[n].cc, '--version'])}" for n in names)
        + f"; {_tool_version(['qemu-system-arm', '--version'])}"
    )
    lines += ["", "| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]

    def row(label: str, cell) -> None:
        lines.append(f"| {label} | " + " | ".join(cell(report[n]) for n in names) + " |")

    for variant in VARIANTS:
        if any(variant in report[n] for n in names):
            row(f"golden, {variant}", lambda r, v=variant: ("PASS" if r[v]["passed"] else "FAIL") if v in r else "-")
    if all("figures" in report[n] for n in names):
        row("drsc_step.o, code", lambda r: f"{r['figures']['drsc_step.o']['text']} B")
        row("drsc_params.o, flash (parameters, path, rest state, instance functions)",
            lambda r: f"{r['figures']['drsc_params.o']['flash']} B")  # fmt: skip
        row("the `drsc_instance`, RAM", lambda r: f"{r['figures']['instance_bytes']} B")
        row(
            "golden-test ELF, flash / RAM", lambda r: f"{r['figures']['elf']['flash']} / {r['figures']['elf']['ram']} B"
        )
        row("stack of drsc_instance_step, static bound", lambda r: f"{r['figures']['stack_static']['bytes']} B")
        row("stack of the steps, measured (painted)",
            lambda r: f"{r['figures']['stack_measured']} B" if "stack_measured" in r["figures"] else "-")  # fmt: skip
        row("instructions per step, min / mean / max",
            lambda r: (f"{r['figures']['instructions']['per_step_min']} / "
                       f"{r['figures']['instructions']['per_step_mean']:.0f} / "
                       f"{r['figures']['instructions']['per_step_max']}"))  # fmt: skip
        row("... steps without a new command", lambda r: _kind(r["figures"]["instructions"].get("no_plan")))
        row("... steps that plan a command (a move or a brake)",
            lambda r: _kind(r["figures"]["instructions"].get("plan")))  # fmt: skip
        bound = f"{M7_STEP_NO_PLAN_INSTRUCTIONS_MAX} / {M7_STEP_INSTRUCTIONS_MAX}"
        row("the bound, without a plan / any step (tests/test_export_timing.py)",
            lambda r: bound if r is report.get("cortex-m7") else "-")  # fmt: skip
    return "\n".join(lines) + "\n"


def into(doc: Path, block: str, text: str) -> None:
    """Replace the lines between ``<!-- BEGIN targets BLOCK -->`` and ``<!-- END targets BLOCK -->`` of doc."""
    docblock.into(doc, "targets", block, text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drsc_rt.export.targets", description=__doc__)
    ap.add_argument("dir", nargs="?", help="an exported folder (drsc export c ... --out DIR)")
    ap.add_argument("--target", action="append", choices=sorted(TARGETS), help="default: every target")
    ap.add_argument("--variant", action="append", choices=VARIANTS,
                    help="compiled-in: main_golden.c with the golden as a C array (default); "
                         "files: the export's own test/test_golden.c reading the CSVs")  # fmt: skip
    ap.add_argument("--figures", action="store_true", help="sizes, stack, instructions per step")
    ap.add_argument("--json", action="store_true")
    docblock.add_arguments(ap, "targets", "the verdicts (and --figures) as a markdown table")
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
    docblock.check_arguments(ap, a)
    work = Path(a.work or tempfile.mkdtemp(prefix="drsc_targets_")).resolve()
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
            if not (a.json or a.markdown):
                last = r.output.splitlines()[-1] if r.output else ""
                print(f"{name} ({variant}): {verdict} (exit {r.status}): {last}")
                if not r.passed:
                    print(r.output[-3000:])
        if a.figures:
            fig = figures(a.dir, t, work / name)
            report[name]["figures"] = fig
            if not (a.json or a.markdown):
                print(f"{name}: {_line(fig)}")
    if a.markdown:
        docblock.write(
            a, "targets", "python -m drsc_rt.export.targets", argv, lambda cmd: markdown(report, Path(a.dir), cmd)
        )
    elif a.json:
        json.dump(report, sys.stdout, indent=1, default=str)
        print()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
