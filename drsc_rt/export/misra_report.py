"""cppcheck and its MISRA C:2012 addon on the generated C, against the deviation record (issue 23, item 6).

    python -m drsc_rt.export.misra_report [DIR] [--json | --markdown [--into DOC --block NAME]]

Runs ``cppcheck --enable=all --std=c99 --addon=misra`` on DIR/drsc_step.c (with drsc_step.h and
drsc_layout.h beside it; default DIR: the package's drsc_rt/export, the files every export copies) and
counts the findings per file and rule. Every MISRA finding must be a deviation recorded in
``DEVIATIONS`` (docs/misra.md says for each where it is and why it is safe) and no count may exceed
its record; cppcheck's own checks must report no error, warning, performance or portability finding
(``STYLE_ACCEPTED`` lists the style ones the generated code has by design). Exit 0 when so, 1 when not
(the lines say what), 3 when cppcheck is not installed (.ci/toolchains.sh installs it from Debian).
``--markdown`` prints the counts as docs/misra.md's table (``markdown``), ``--into DOC --block NAME``
writes it into DOC's block (drsc_rt.export.docblock): the page's figures are counted, never typed.
Not RT-safe; about 15 s.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

from drsc_rt.export import docblock

__all__ = ["DEVIATIONS", "STYLE_ACCEPTED", "run", "check", "markdown", "main"]

EXPORT_DIR = Path(__file__).parent

#: (file, MISRA C:2012 rule) -> most findings accepted; each is a row of docs/misra.md
DEVIATIONS: dict[tuple[str, str], int] = {
    ("drsc_layout.h", "2.3"): 165,  # the compile-time layout checks: one typedef per size and offset
    ("drsc_layout.h", "13.3"): 165,  # drsc_layout_offsets_fill: out[k++] = offsetof(...), one per field
    ("drsc_layout.h", "2.5"): 4,  # the include guard's macro, commanded-motion constants for callers
    ("drsc_layout.h", "20.10"): 1,  # ## in the static-assert macro
    ("drsc_step.c", "15.5"): 25,  # early returns: the helpers' returns of the kernel, BAD_ARGUMENT, the safe state
    ("drsc_step.c", "15.7"): 5,  # if ... else if without a final else (the kernel's elif chains)
    ("drsc_step.c", "12.1"): 2,  # (i > 0) ? (i - 1) : (n - 1): operands of ?: (cppcheck 2.10 asks for more)
    ("drsc_step.c", "10.8"): 2,  # (double)(k + 1), (double)(n - 1): an int64 sum converted, exact below 2^53
    ("drsc_step.c", "18.4"): 2,  # drsc_run: x_series + k * stride, the row of a caller's 2-D array
    ("drsc_step.c", "17.8"): 14,  # path_eval's idx, advanced in place (a copy: it is passed by value)
    ("drsc_step.c", "10.6"): 1,  # a->saturated = (sat != 0) ? 1 : 0: an int constant into an int64 field
    ("drsc_step.c", "8.7"): 1,  # drsc_step has external linkage and one caller here: it is the API
}

#: cppcheck's style findings the generated code has by design (not MISRA): locals declared at the top
#: of the function (variableScope), initialised there and assigned again before use (unreadVariable),
#: the public API not called in its own file (unusedFunction)
STYLE_ACCEPTED = frozenset({"variableScope", "unreadVariable", "unusedFunction"})

_LINE = re.compile(r"^(?P<file>[^:]+):(?P<line>\d+):(?P<severity>\w+):(?P<id>[\w.-]+)$")


def run(folder: str | Path = EXPORT_DIR) -> list[dict]:
    """cppcheck's findings on folder/drsc_step.c as dicts (file, line, severity, id, rule for MISRA)."""
    exe = shutil.which("cppcheck")
    if exe is None:
        raise FileNotFoundError("cppcheck is not installed (apt-get install cppcheck; .ci/toolchains.sh)")
    folder = Path(folder).resolve()
    with tempfile.TemporaryDirectory() as tmp:  # cppcheck writes .dump files beside what it checks
        for name in ("drsc_step.c", "drsc_step.h", "drsc_layout.h"):
            shutil.copy(folder / name, tmp)
        cmd = [exe, "--enable=all", "--std=c99", "--addon=misra", "--suppress=missingIncludeSystem",
               "--template={file}:{line}:{severity}:{id}", "-I", ".", "drsc_step.c"]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp, timeout=600)
    found = []
    for line in proc.stderr.splitlines():
        m = _LINE.match(line.strip())
        if m:
            d = m.groupdict()
            d["file"] = Path(d["file"]).name
            d["rule"] = d["id"][len("misra-c2012-") :] if d["id"].startswith("misra-c2012-") else None
            found.append(d)
    return found


def check(found: list[dict]) -> tuple[dict, list[str]]:
    """(summary, problems): the counts per (file, rule) and cppcheck id, and what breaks the record."""
    misra = Counter((f["file"], f["rule"]) for f in found if f["rule"])
    other = Counter((f["severity"], f["id"]) for f in found if not f["rule"])
    problems = []
    for key, n in sorted(misra.items()):
        allowed = DEVIATIONS.get(key, 0)
        if n > allowed:
            problems.append(
                f"{key[0]}: MISRA C:2012 rule {key[1]}: {n} findings, the deviation record allows {allowed}"
            )
    for (severity, ident), n in sorted(other.items()):
        if not (severity == "style" and ident in STYLE_ACCEPTED):  # internalError (information) too
            problems.append(f"cppcheck {severity} {ident}: {n} findings")
    summary = {
        "misra_findings": sum(misra.values()),
        "misra_by_rule": {f"{f} {r}": n for (f, r), n in sorted(misra.items())},
        "deviation_record_rows": len(DEVIATIONS),
        "cppcheck_other": {f"{s} {i}": n for (s, i), n in sorted(other.items())},
    }
    return summary, problems


def _cppcheck_version() -> str:
    try:
        out = subprocess.run(["cppcheck", "--version"], capture_output=True, text=True, timeout=60).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "cppcheck ?"
    return out or "cppcheck ?"


def markdown(summary: dict, command: str) -> str:
    """The counts of ``check``'s summary as a markdown table per file (found, and what the record allows),
    headed by the command that wrote it (docs/misra.md holds it; regenerate it, never type it)."""
    files = ("drsc_step.c", "drsc_layout.h")
    found = {f: {} for f in files}
    for key, n in summary["misra_by_rule"].items():
        f, rule = key.split(" ", 1)
        found.setdefault(f, {})[rule] = n
    allowed = {f: sum(n for (g, _), n in DEVIATIONS.items() if g == f) for f in found}

    def cell(f: str) -> str:
        rules = sorted(found[f].items(), key=lambda kv: (-kv[1], [int(p) for p in kv[0].split(".")]))
        n = sum(found[f].values())
        return f"{n}: " + ", ".join(f"{r} x{k}" if k > 1 else r for r, k in rules) if n else "0"

    total = sum(sum(v.values()) for v in found.values())
    lines = [f"<!-- written by `{command}`: regenerate, do not edit -->", ""]
    lines.append(f"{_cppcheck_version()} with its MISRA addon, on the package's {', '.join(files)} and drsc_step.h:")
    head = "| | " + " | ".join(f"findings in {f}" for f in found) + " | in all |"
    lines += ["", head, "|---" * (len(found) + 2) + "|"]
    lines.append("| after (counted now) | " + " | ".join(cell(f) for f in found) + f" | {total} |")
    lines.append(
        "| the deviation record allows | "
        + " | ".join(str(allowed[f]) for f in found)
        + f" | {sum(allowed.values())} |"
    )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drsc_rt.export.misra_report", description=__doc__.splitlines()[0])
    ap.add_argument(
        "dir", nargs="?", default=str(EXPORT_DIR), help="a folder with drsc_step.c (default: the package's)"
    )
    ap.add_argument("--json", action="store_true", help="print the counts as one JSON object")
    docblock.add_arguments(ap, "misra", "print the counts as docs/misra.md's table")
    a = ap.parse_args(argv)
    docblock.check_arguments(ap, a)
    try:
        found = run(a.dir)
    except FileNotFoundError as exc:
        print(f"misra: {exc}", file=sys.stderr)
        return 3
    summary, problems = check(found)
    summary["problems"] = problems
    if a.markdown:
        docblock.write(a, "misra", "python -m drsc_rt.export.misra_report", argv, lambda cmd: markdown(summary, cmd))
        for p in problems:
            print(f"misra: NOT in the record: {p}", file=sys.stderr)
    elif a.json:
        print(json.dumps(summary, indent=1))
    else:
        rules = ", ".join(f"{k} x{n}" for k, n in summary["misra_by_rule"].items())
        print(f"misra: {summary['misra_findings']} MISRA C:2012 findings ({rules})")
        print(f"misra: {'every one a recorded deviation' if not problems else 'NOT in the record:'}"
              f" ({summary['deviation_record_rows']} rows, docs/misra.md)")  # fmt: skip
        for p in problems:
            print(f"  {p}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
