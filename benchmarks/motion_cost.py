"""Issue 20 item 7 on the host: the C step with commanded motion against the step without it, and a planning step.

    python -m benchmarks.motion_cost [--base main]     # prints the three figures (best of 7, same run)

Builds benchmarks/motion_cost.c (gcc -O2 -std=c99 -ffp-contract=off) with this tree's drsc_step.c and with
``--base``'s (``git show BASE:drsc_rt/export/drsc_step.c`` and its drsc_layout.h: the step before commanded
motion), and replays path1's closed-loop positions (3000 ticks, 20 times over) through each: no command.
The new structs only append fields, so one set of arrays serves both. Then the same replay with a new
move_absolute before every step (each step plans a profile: the planner's worst case, 60 bisection steps).
Timing is a ratio within one run on a shared machine; the absolute figures vary with the load.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
EXPORT = ROOT / "drsc_rt" / "export"


def _build(out: Path, step_c: Path, header_dir: Path, old: bool) -> Path:
    exe = out / ("old" if old else "new")
    cmd = [
        "gcc",
        "-O2",
        "-std=c99",
        "-ffp-contract=off",
        "-I",
        str(header_dir),
        str(ROOT / "benchmarks" / "motion_cost.c"),
    ]
    cmd += [str(step_c), "-o", str(exe), "-lm"] + (["-DOLD_STEP"] if old else [])
    subprocess.run(cmd, check=True)
    return exe


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="main", help="the git revision whose step is 'before' (default main)")
    args = ap.parse_args(argv)
    from drsc_rt import scenario as S

    resolved = S.resolve(S.load("path1"))
    result = S.simulate(resolved)
    ctrl = result.controller
    x = np.ascontiguousarray(np.tile(result.x_mm, (20, 1)))
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        old_dir = t / "old_src"
        old_dir.mkdir()
        for name in ("drsc_step.c", "drsc_layout.h"):
            text = subprocess.run(
                ["git", "-C", str(ROOT), "show", f"{args.base}:drsc_rt/export/{name}"], check=True, capture_output=True
            ).stdout
            (old_dir / name).write_bytes(text)
        new_dir = t / "new_src"
        new_dir.mkdir()
        for name in ("drsc_step.c", "drsc_layout.h"):
            shutil.copy(EXPORT / name, new_dir / name)
        old = _build(t, old_dir / "drsc_step.c", old_dir, True)
        new = _build(t, new_dir / "drsc_step.c", new_dir, False)
        ctrl.params.tofile(t / "p.bin")
        quiet = ctrl.params.copy()  # the plan run replays positions that do not follow its moves: no supervision
        for f in ("ferr_ticks", "standstill_ticks", "tau_rate_ticks"):
            quiet[0][f] = 0
        quiet[0]["tau_limit_s"] = 0.0
        quiet[0]["sync_error_limit_mm"] = 1e9
        quiet.tofile(t / "p_quiet.bin")
        ctrl.axis_params.tofile(t / "ap.bin")
        ctrl.segments.tofile(t / "seg.bin")
        x.tofile(t / "x.bin")
        common = [str(t / "p.bin"), str(t / "ap.bin"), str(t / "seg.bin"), str(len(ctrl.segments)), str(t / "x.bin")]
        runs = {}
        for label, exe, n, mode in (
            ("old", old, len(x), 0),
            ("new", new, len(x), 0),
            ("old2", old, len(x), 0),
            ("new2", new, len(x), 0),
            ("plan", new, 20000, 1),
        ):
            args_ = [*common, str(n), str(mode)]
            if mode == 1:
                args_[0] = str(t / "p_quiet.bin")
            out = subprocess.run([str(exe), *args_], check=True, capture_output=True, text=True)
            runs[label] = out.stdout.split()
    t_old = min(float(runs["old"][0]), float(runs["old2"][0]))
    t_new = min(float(runs["new"][0]), float(runs["new2"][0]))
    assert runs["old"][1] == runs["new"][1], "the two steps must compute the same commands without a command"
    t_plan = float(runs["plan"][0])
    assert runs["plan"][2] == "0", "the plan run must stay healthy (every command accepted and planned)"
    print(f"step without a command, before ({args.base}): {t_old * 1e9:.1f} ns")
    print(f"step without a command, with commanded motion: {t_new * 1e9:.1f} ns ({(t_new / t_old - 1) * 100:+.1f} %)")
    print(f"step that plans a move (move_absolute + step): {t_plan * 1e9:.0f} ns ({t_plan / t_new:.0f} x a step)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
