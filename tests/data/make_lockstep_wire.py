"""Regenerate tests/data/lockstep_wire.json.gz, the wire of a few lockstep HIL runs, frame by frame.

    NUMBA_CACHE_DIR=/tmp/nbcache_tests python tests/data/make_lockstep_wire.py            # writes the file
    NUMBA_CACHE_DIR=/tmp/nbcache_tests python tests/data/make_lockstep_wire.py --compare  # says what changed

What is in the file: for each case of ``CASES`` (path1 for 0.3 s; the same
with drive faults that take the late-TPDO, lag, mute, short-frame and EMCY
paths; path1_commands), every frame of the run's capture (COB-ID, data,
direction, time after the first frame in us, rounded to the capture's 1 us)
and the run's summary (``hil_summary`` without the channel, the wall times
and the capture's path). tests/test_hil_wire.py compares a run of today's
code with it: the drive's and the master's cyclic paths are rewritten for
speed (issue 25) and must not change one byte on the wire.

When to regenerate: only after an *intended* change of what goes on the
wire or of the figures (the codec, the drive's or the master's behaviour,
the controller's numerics), and after ``--compare`` shows the change is
only the intended one: per case, whether the frames from the first SYNC on
(times relative to it) are the stored ones, SDO and other frames apart, the
frames before it (configure) as a diff, and the summary keys that differ.
It writes nothing and exits 1 when a non-SDO frame from the first SYNC on
differs. Commit the new file with the change that explains it.
"""

from __future__ import annotations

import gzip
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_tests")
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import can  # noqa: E402

from drsc_rt import scenario as S  # noqa: E402
from hil.drive import DriveFaults  # noqa: E402
from hil.run import hil_summary, prepare, run_hil  # noqa: E402
from hil.supervisor import SupervisionSettings  # noqa: E402

PATH = Path(__file__).with_name("lockstep_wire.json.gz")
#: keys of the summary that are not the run's behaviour (wall times, where it ran)
NOT_COMPARED = ("channel", "wall_time_s", "capture", "cycle_time_us", "cycle_cpu_us")

#: name -> (scenario, duration s, drive faults by 0-based axis, the master's TPDO deadline s (None: run_hil's))
#: A TPDO missing in lockstep costs the master its whole deadline of wall time (1 s by default), and its
#: heartbeat watch (0.5 s of wall time) would trip first: the fault case waits 10 ms instead, in which
#: the drives (in the master's thread) have answered all they will.
CASES = {
    "path1": ("path1", 0.3, {}, None),
    "path1_drive_faults": (
        "path1",
        0.3,
        {
            0: DriveFaults(late_at=40, mute_at=120, mute_cycles=2, bad_tpdo_at=200, emcy_at=260),
            1: DriveFaults(offset_at=150, offset_mm=0.002, freeze_at=220),
        },
        0.01,
    ),
    "path1_commands": ("path1_commands", 0.4, {}, None),
}


def run_case(name: str, directory: str) -> dict:
    """One case's frames and summary (the form stored in the file). Not RT-safe."""
    scenario, duration_s, faults, tpdo_timeout_s = CASES[name]
    resolved = prepare(S.resolve(S.apply_overrides(S.load(scenario), duration_s=duration_s)))
    path = str(Path(directory) / f"{name}.log")
    settings = SupervisionSettings(tpdo_timeout_s=tpdo_timeout_s)
    result = run_hil(resolved, capture_path=path, drive_faults=faults, settings=settings)
    frames = list(can.LogReader(path))
    t0 = frames[0].timestamp
    summary = {k: v for k, v in hil_summary(result).items() if k not in NOT_COMPARED}
    for answer in summary.get("stop", {}).get("confirmed", {}).values():
        answer.pop("after_ms", None)  # wall time since the first HOLD: not the wire's
    return {
        "frames": [
            [m.arbitration_id, bytes(m.data).hex(), bool(m.is_rx), round((m.timestamp - t0) * 1e6)] for m in frames
        ],
        "summary": json.loads(json.dumps(summary)),
    }


def _is_sdo(cob: int) -> bool:
    return 0x580 < cob <= 0x5FF or 0x600 < cob <= 0x67F


def _split(frames: list) -> tuple[list, list]:
    """(the frames before the first SYNC without their times, the rest with times relative to that SYNC)."""
    s0 = next((i for i, f in enumerate(frames) if f[0] == 0x80), len(frames))
    t0 = frames[s0][3] if s0 < len(frames) else 0
    return [f[:3] for f in frames[:s0]], [[*f[:3], f[3] - t0] for f in frames[s0:]]


def compare() -> int:
    """Print what today's run changes against the stored file, per case; 1 when a cyclic non-SDO frame differs."""
    import difflib

    with gzip.open(PATH, "rt", encoding="utf-8") as f:
        stored = json.load(f)
    status = 0
    with tempfile.TemporaryDirectory() as tmp:
        for name in CASES:
            old, new = stored.get(name, {"frames": [], "summary": {}}), run_case(name, tmp)
            (opre, orun), (npre, nrun) = _split(old["frames"]), _split(new["frames"])
            same = {kind: [f for f in orun if _is_sdo(f[0]) == sdo] == [f for f in nrun if _is_sdo(f[0]) == sdo]
                    for kind, sdo in (("other", False), ("SDO", True))}  # fmt: skip
            status |= not same["other"]
            print(f"{name}: {len(old['frames'])} -> {len(new['frames'])} frames; from the first SYNC on "
                  f"({len(orun)} -> {len(nrun)}): other frames {'the same' if same['other'] else 'DIFFER'}, "
                  f"SDO frames {'the same' if same['SDO'] else 'differ'}")  # fmt: skip
            line = lambda f: f"  {f[0]:03X} {f[1]:<16} {'rx' if f[2] else 'tx'}"  # noqa: E731
            diff = list(difflib.unified_diff([line(f) for f in opre], [line(f) for f in npre], lineterm="", n=1))
            print(f"  before it ({len(opre)} -> {len(npre)} frames):", "the same" if not diff else "")
            for d in diff[2:]:
                print("   ", d)
            a, b = old["summary"], new["summary"]
            keys = sorted(k for k in {*a, *b} if a.get(k) != b.get(k))
            print("  summary keys that differ:", ", ".join(keys) or "none")
    return status


def main() -> None:
    if "--compare" in sys.argv[1:]:
        raise SystemExit(compare())
    with tempfile.TemporaryDirectory() as tmp:
        data = {name: run_case(name, tmp) for name in CASES}
    with gzip.open(PATH, "wt", encoding="utf-8") as f:
        json.dump(data, f, separators=(",", ":"), sort_keys=True)
    for name, case in data.items():
        print(f"{name}: {len(case['frames'])} frames, fault {case['summary'].get('fault')}")
    print(f"wrote {PATH}")


if __name__ == "__main__":
    main()
