"""python -m drsc_rt.export.st_check DIR...: the ST export's proof, with docs/deploy.md's verdict table.

    python -m drsc_rt.export.st_check DIR [DIR ...] [--markdown [--into DOC --block NAME]]

For each DIR of ``drsc export st``: MATIEC's iec2c, the harness and the golden run bit for bit
(drsc_rt/export/st_harness/st_tools.sh golden DIR), and blark's parse of DIR/DRSC_*.st. Prints a line
per check, or with ``--markdown`` the verdicts as a table headed by this command (``--into DOC --block
NAME`` writes it between ``<!-- BEGIN st NAME -->`` and ``<!-- END st NAME -->``, drsc_rt.export.docblock):
the page's verdicts are what ran, never typed. Exit 0 when every check passed, 1 when one failed, 3
when iec2c cannot be had (st_tools.sh says why) or blark is not installed. Not RT-safe.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
from pathlib import Path

from drsc_rt.export import docblock

__all__ = ["golden", "blark_parse", "markdown", "main"]

TOOLS = Path(__file__).parent / "st_harness" / "st_tools.sh"


def golden(folder: Path) -> tuple[int, str]:
    """(exit status, output) of st_tools.sh golden ``folder``: 0 is bit for bit, 3 no iec2c."""
    r = subprocess.run(["bash", str(TOOLS), "golden", str(folder)], capture_output=True, text=True, timeout=900)
    return r.returncode, (r.stdout + r.stderr).strip()


def blark_parse(folder: Path) -> tuple[bool | None, str]:
    """(passed, what): blark's parse of the export's DRSC_*.st; passed None when blark is not installed."""
    try:
        import blark
    except ImportError:
        return None, "blark is not installed (the dev extra)"
    st = sorted(folder.glob("DRSC_*.st"))
    if not st:
        return False, f"no DRSC_*.st in {folder}"
    result = blark.parse_source_code(st[0].read_text(encoding="utf-8"), fn=st[0].name)
    if result.exception is not None:
        return False, f"blark {_version('blark')}: {str(result.exception).splitlines()[0][:200]}"
    return True, f"blark {_version('blark')}: parses"


def _version(package: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(package)
    except PackageNotFoundError:
        return "?"


def _first_line(cmd: list[str]) -> str:
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return "?"
    lines = (out.stdout or out.stderr).strip().splitlines()
    return lines[0] if lines else "?"


def _tools() -> str:
    iec2c = subprocess.run(["bash", str(TOOLS), "iec2c"], capture_output=True, text=True, timeout=900).stdout.strip()
    iec2c_version = _first_line([iec2c, "-v"]) if iec2c else "?"
    return f"{_first_line(['cc', '--version'])}; iec2c: {iec2c_version}; blark {_version('blark')}"


def markdown(report: dict, command: str) -> str:
    """The verdicts of ``report`` (folder -> results) as a markdown table, one column per folder."""
    names = list(report)
    lines = [f"<!-- written by `{command}`: regenerate, do not edit -->", "", f"{platform.machine()}; {_tools()}:", ""]
    lines += ["| check | " + " | ".join(f"`{n}`" for n in names) + " |", "|---" * (len(names) + 1) + "|"]

    def golden_cell(r: dict) -> str:
        first = r["golden_output"].splitlines()[0] if r["golden_output"] else ""
        if r["golden_status"] == 0:
            return first.removeprefix("golden: ").replace("bit for bit", "**bit for bit**")
        return f"FAIL (exit {r['golden_status']}): {first}"

    def fpe_cell(r: dict) -> str:
        line = next((s for s in r["golden_output"].splitlines() if "FE_INVALID" in s), "")
        return line.removeprefix("golden: ") if r["golden_status"] == 0 and line else "-"

    lines.append("| iec2c + harness, golden | " + " | ".join(golden_cell(report[n]) for n in names) + " |")
    lines.append("| the same, traps on | " + " | ".join(fpe_cell(report[n]) for n in names) + " |")
    lines.append(
        "| blark parse | " + " | ".join(("passes" if report[n]["blark_passed"] else "FAILS") for n in names) + " |"
    )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drsc_rt.export.st_check", description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", metavar="DIR", help="a folder of drsc export st ... --out DIR")
    docblock.add_arguments(ap, "st", "the verdicts as a markdown table")
    a = ap.parse_args(argv)
    docblock.check_arguments(ap, a)
    report, status = {}, 0
    for d in a.dirs:
        folder = Path(d)
        if not folder.is_dir():
            print(f"error: {d} is not a folder (drsc export st SCENARIO --out {d})", file=sys.stderr)
            return 2
        rc, out = golden(folder)
        if rc == 3:
            print(f"st_check: {out.splitlines()[-1] if out else 'no iec2c'}", file=sys.stderr)
            return 3
        passed, what = blark_parse(folder)
        if passed is None:
            print(f"st_check: {what}", file=sys.stderr)
            return 3
        report[d] = {"golden_status": rc, "golden_output": out, "blark_passed": passed}
        status = status or (1 if rc != 0 or not passed else 0)
        if not a.markdown:
            print(f"{d}: {'PASS' if rc == 0 else 'FAIL'} (exit {rc}): {out.splitlines()[0] if out else ''}")
            print(f"{d}: {what}")
    if a.markdown:
        docblock.write(a, "st", "python -m drsc_rt.export.st_check", argv, lambda cmd: markdown(report, cmd))
    return status


if __name__ == "__main__":
    sys.exit(main())
