"""python -m hil.compare_backends SCENARIO BACKEND...: one lockstep HIL run per backend, each against numba's.

    python -m hil.compare_backends path1_commands c:out/cmd st:out/st_cmd [--markdown [--into DOC --block NAME]]

Runs SCENARIO over the in-process CAN bus (hil.run.run_hil, lockstep) once with ``--backend numba`` and
once per BACKEND (drsc_rt.export.backend: c:DIR, st:DIR), and prints per backend: max |x - x_numba| (mm,
the drives' positions), max |y - y_numba| (V, the valve commands), the run's fault, and whether every
logged value (FIELDS) is numba's bit for bit, naming the fields that are not. With ``--markdown`` the
same as a table headed by this command (``--into DOC --block NAME`` writes it between
``<!-- BEGIN hil NAME -->`` and ``<!-- END hil NAME -->``, drsc_rt.export.docblock). Exit 0 when the
runs ran (the verdicts are in what it prints; tests/test_hil_backend.py asserts them), 2 on a bad
scenario or backend (one line). Not RT-safe.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys

import numpy as np

from drsc_rt.export import docblock

__all__ = ["FIELDS", "compare", "markdown", "main"]

#: the per-cycle logs of hil.controller.HilLog compared bit for bit
FIELDS = ("x_mm", "command_v", "x_ref_mm", "tau_s", "l_s", "sync_error_mm", "fault", "status_word")


def _bits(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    return a.view(np.int64) if a.dtype == np.float64 else a


def _fault(result) -> str:
    return "none" if result.fault is None else str(result.fault).splitlines()[0]


def compare(name: str, backends: list[str]) -> list[dict]:
    """Rows per backend, numba's first: max |dx|, max |dy|, fault, differing fields (empty: bit for bit)
    with their largest difference."""
    from drsc_rt import scenario as S
    from drsc_rt.export.backend import parse
    from hil.run import prepare, run_hil

    for b in backends:
        parse(b)
    resolved = prepare(S.resolve(S.load(name)))
    ref = run_hil(resolved)
    rows = []
    for b in ["numba", *backends]:
        run = ref if b == "numba" else run_hil(resolved, backend=b)
        same = run.log.x_mm.shape == ref.log.x_mm.shape
        differ = {}  # field -> max |difference| (nan when the runs' lengths differ)
        for f in FIELDS:
            got, want = getattr(run.log, f), getattr(ref.log, f)
            if not same:
                differ[f] = float("nan")
            elif not np.array_equal(_bits(got), _bits(want)):
                differ[f] = float(np.max(np.abs(got.astype(np.float64) - want.astype(np.float64))))
        rows.append(
            {
                "backend": b,
                "cycles": len(run.log.x_mm),
                "dx_mm": float(np.max(np.abs(run.log.x_mm - ref.log.x_mm))) if same else float("nan"),
                "dy_v": float(np.max(np.abs(run.log.command_v - ref.log.command_v))) if same else float("nan"),
                "fault": _fault(run),
                "differ": differ,
            }
        )
    return rows


def _verdict(row: dict) -> str:
    return "yes" if not row["differ"] else "no: " + ", ".join(f"{f} (max {d:.3g})" for f, d in row["differ"].items())


def _tools() -> str:
    from drsc_rt.export.st_lib import ST_TOOLS

    cc = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout.splitlines()[:1] or ["?"]
    iec2c = subprocess.run(["bash", str(ST_TOOLS), "iec2c"], capture_output=True, text=True).stdout.strip()
    version = subprocess.run([iec2c, "-v"], capture_output=True, text=True).stdout.splitlines()[:1] if iec2c else []
    return f"{cc[0]}; iec2c: {(version or ['?'])[0]}"


def markdown(name: str, rows: list[dict], command: str) -> str:
    lines = [
        f"<!-- written by `{command}`: regenerate, do not edit -->",
        "",
        f"{name}, {rows[0]['cycles']} cycles, lockstep over the in-process CAN bus; {platform.machine()}; {_tools()}:",
        "",
        "| backend | max \\|x - x_numba\\| (mm) | max \\|y - y_numba\\| (V) | fault | bit-identical to numba |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| `{r['backend']}` | {r['dx_mm']:.3g} | {r['dy_v']:.3g} | {r['fault']} | {_verdict(r)} |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from drsc_rt.errors import DrscError

    ap = argparse.ArgumentParser(prog="python -m hil.compare_backends", description=__doc__.splitlines()[0])
    ap.add_argument("scenario", help="a scenario name or file (drsc scenario list)")
    ap.add_argument("backends", nargs="+", metavar="BACKEND", help="c:DIR or st:DIR (drsc hil run --backend)")
    docblock.add_arguments(ap, "hil", "the comparison as a markdown table")
    a = ap.parse_args(argv)
    docblock.check_arguments(ap, a)
    try:
        rows = compare(a.scenario, a.backends)
    except DrscError as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    if a.markdown:
        docblock.write(a, "hil", "python -m hil.compare_backends", argv, lambda cmd: markdown(a.scenario, rows, cmd))
    else:
        print(f"{a.scenario}: {rows[0]['cycles']} cycles, lockstep; per backend against numba's run")
        for r in rows:
            print(
                f"  {r['backend']:<24} max|dx| {r['dx_mm']:.3g} mm  max|dy| {r['dy_v']:.3g} V  fault {r['fault']}  "
                f"bit-identical: {_verdict(r)}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
