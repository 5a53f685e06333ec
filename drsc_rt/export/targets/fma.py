"""python -m drsc_rt.export.targets.fma DIR: which compilers contract a*b+c in drsc_step.c, and in which mode.

    python -m drsc_rt.export.targets.fma out/c [--markdown [--into docs/deploy.md --block fma]]

DIR is what ``drsc export c`` wrote. Each compiler of COMPILERS that is installed compiles DIR/drsc_step.c
to assembly (``-S``) at -O2 three ways: the compiler's default mode (gcc: -std=gnu17), ``-std=c99``, and
``-std=c99 -ffp-contract=off`` (the flag every build of the export uses); the fused multiply-add
instructions in the assembly are counted (FUSED: x86 vfmadd/vfmsub/vfnmadd/vfnmsub, aarch64
fmadd/fmsub/fnmadd/fnmsub/fmla/fmls, ARM VFP vfma/vfms/vfnma/vfnms), and in the last build also ARM's
chained multiply-accumulates (CHAINED: vmla, vmls, vnmla, vnmls, rounded after the multiply and after
the add, the bits of the two separate operations). A fused instruction rounds once where the numba
kernel rounds twice: any count above 0 is a build that cannot be bit for bit with it. With
``--markdown`` a table headed by this command (``--into DOC --block NAME`` writes it between
``<!-- BEGIN fma NAME -->`` and ``<!-- END fma NAME -->``, drsc_rt.export.docblock). Exit 0 when no
build with -ffp-contract=off has a fused instruction, 1 otherwise, 2 on a bad DIR. Not RT-safe.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

from drsc_rt.export import docblock

from . import M7_FLAGS

__all__ = ["COMPILERS", "MODES", "FUSED", "CHAINED", "count", "measure", "markdown", "main"]

#: (row, command): the host's x86-64 with FMA (-march=haswell), the ARM targets of drsc_rt.export.targets
COMPILERS = (
    ("x86-64 (haswell), gcc", ("gcc", "-march=haswell")),
    ("x86-64 (haswell), clang", ("clang", "-march=haswell")),
    ("aarch64, gcc", ("aarch64-linux-gnu-gcc",)),
    ("aarch64, clang", ("clang", "--target=aarch64-linux-gnu")),
    ("armhf, gcc", ("arm-linux-gnueabihf-gcc",)),
    ("cortex-m7, gcc", ("arm-none-eabi-gcc", *M7_FLAGS)),
)
#: (column, flags after -O2)
MODES = (
    ("default", ()),
    ("-std=c99", ("-std=c99",)),
    ("-std=c99 -ffp-contract=off", ("-std=c99", "-ffp-contract=off")),
)
FUSED = re.compile(r"^\s+(?:vfn?m(?:add|sub)\w*|fn?m(?:add|sub)|fml[as]|vfn?m[as]\.f\d+)\s", re.M)
CHAINED = re.compile(r"^\s+vn?ml[as]\.f\d+\s", re.M)


def count(cmd: tuple[str, ...], source: Path) -> tuple[int, int] | str:
    """(fused, chained) instructions in ``cmd``'s assembly of source, or why it did not compile."""
    proc = subprocess.run(
        [*cmd, "-S", "-o", "-", "-I", str(source.parent), str(source)], capture_output=True, text=True
    )
    if proc.returncode != 0:
        return f"did not compile: {(proc.stderr.strip().splitlines() or ['?'])[0][:80]}"
    return len(FUSED.findall(proc.stdout)), len(CHAINED.findall(proc.stdout))


def _version(program: str) -> str:
    out = subprocess.run([program, "--version"], capture_output=True, text=True).stdout.splitlines()
    return out[0] if out else "?"


def measure(source: Path) -> list[dict]:
    """One row per compiler: its version, and per mode the counts (or why not: missing, did not compile)."""
    rows = []
    for name, cmd in COMPILERS:
        row = {"name": name, "program": cmd[0], "cells": {}}
        if shutil.which(cmd[0]) is None:
            row["missing"] = True
        else:
            row["version"] = _version(cmd[0])
            for col, flags in MODES:
                row["cells"][col] = count((cmd[0], "-O2", *flags, *cmd[1:]), source)
        rows.append(row)
    return rows


def _cell(c) -> str:
    return c if isinstance(c, str) else str(c[0])


def markdown(rows: list[dict], command: str) -> str:
    versions = sorted({r["version"] for r in rows if "version" in r})
    lines = [
        f"<!-- written by `{command}`: regenerate, do not edit -->",
        "",
        f"Fused multiply-add instructions in drsc_step.c at -O2; compilers: {'; '.join(versions) or 'none'}:",
        "",
        "| target, compiler | " + " | ".join(f"`{c}`" for c, _ in MODES) + " | chained vmla/vmls (not fused) |",
        "|---" * (len(MODES) + 2) + "|",
    ]
    for r in rows:
        if r.get("missing"):
            lines.append(f"| {r['name']} | " + " | ".join(f"{r['program']} not installed" for _ in MODES) + " | - |")
            continue
        last = r["cells"][MODES[-1][0]]
        chained = "-" if isinstance(last, str) else str(last[1])
        lines.append(f"| {r['name']} | " + " | ".join(_cell(r["cells"][c]) for c, _ in MODES) + f" | {chained} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drsc_rt.export.targets.fma", description=__doc__.splitlines()[0])
    ap.add_argument("dir", metavar="DIR", help="a folder of drsc export c ... --out DIR")
    docblock.add_arguments(ap, "fma", "the counts as a markdown table")
    a = ap.parse_args(argv)
    docblock.check_arguments(ap, a)
    source = Path(a.dir) / "drsc_step.c"
    if not source.is_file():
        print(f"error: {a.dir} has no drsc_step.c (drsc export c SCENARIO --out {a.dir})", file=sys.stderr)
        return 2
    rows = measure(source)
    if a.markdown:
        docblock.write(a, "fma", "python -m drsc_rt.export.targets.fma", argv, lambda cmd: markdown(rows, cmd))
    else:
        for r in rows:
            if r.get("missing"):
                print(f"{r['name']}: {r['program']} not installed")
            else:
                cells = ", ".join(f"{c}: {_cell(r['cells'][c])}" for c, _ in MODES)
                print(f"{r['name']}: fused {cells}")
    off = [r["cells"][MODES[-1][0]] for r in rows if not r.get("missing")]
    return 0 if all(not isinstance(c, str) and c[0] == 0 for c in off) else 1


if __name__ == "__main__":
    sys.exit(main())
