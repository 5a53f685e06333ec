"""Nothing lost (issue 9, item 7): atomic outputs, the summary on every exit Python sees, captures that survive SIGKILL.

- Every output file goes through drsc_rt._atomic.atomic_write. A write that
  fails part-way (ENOSPC injected into the temporary's writes, or a real
  EFBIG from RLIMIT_FSIZE in a subprocess) leaves the previous file
  byte for byte, no temporary behind, one line on stderr naming the file
  and the OS reason, exit 2, no traceback; the summary still appears (stdout
  with --json, summary.json with "output_error").
- SIGINT / SIGTERM stop ``drsc simulate`` and ``drsc reproduce`` with the
  summary written (exit 130 / 143); ``hil`` keeps its own handling
  (tests/test_hil_process.py).
- A controller process killed with SIGKILL leaves a capture with every SYNC
  but at most the bound of hil.bus.Capture (1 for .log, BLF_FLUSH_SYNCS for
  .blf), counted against the SYNCs the drive process answered.
"""

from __future__ import annotations

import errno
import json
import os
import random
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from drsc_rt import _atomic, runs
from drsc_rt._atomic import atomic_write
from drsc_rt._interrupt import Terminated
from drsc_rt.cli import main
from drsc_rt.errors import OutputError
from drsc_rt.output import files as output_files
from drsc_rt.output import run as output_run
from drsc_rt.reproduce import paper as reproduction
from hil import codec as C
from hil.bus import Capture

SIM = ["simulate", "path1", "--duration", "0.05"]
TIMEOUT_S = 120


# --------------------------------------------------------------------------- helpers


class _FullDisk:
    """A file object whose writes stop with ENOSPC after ``budget`` bytes (the first ones do reach the temporary)."""

    def __init__(self, f, budget: int):
        self._f = f
        self._left = budget

    def write(self, data):
        if len(data) > self._left:
            self._f.write(data[: self._left])
            self._left = 0
            self._f.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._left -= len(data)
        return self._f.write(data)

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()
        return False


def _fill_disk(monkeypatch, name: str, budget: int = 100) -> list[Path]:
    """Make the temporary of every file called ``name`` fail with ENOSPC after ``budget`` bytes; returns their temps."""
    real = _atomic._fdopen
    temps = []

    def fdopen(fd, mode, path, **kwargs):
        f = real(fd, mode, path, **kwargs)
        if Path(path).name != name:
            return f
        temps.append(Path(os.readlink(f"/proc/self/fd/{fd}")))
        return _FullDisk(f, budget)

    monkeypatch.setattr(_atomic, "_fdopen", fdopen)
    return temps


def _no_temporaries(folder: Path) -> None:
    left = [p.name for p in folder.iterdir() if p.name.startswith(".") and p.name.endswith(".tmp")]
    assert not left, left


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------- atomic_write


def test_atomic_write_replaces_only_when_complete(tmp_path, monkeypatch):
    path = tmp_path / "a.txt"
    with atomic_write(path) as f:
        f.write("first\n")
    assert path.read_text() == "first\n"
    assert oct(path.stat().st_mode & 0o777) != oct(0o600)  # not mkstemp's private mode
    temps = _fill_disk(monkeypatch, "a.txt", budget=10)
    with pytest.raises(OutputError) as info:
        with atomic_write(path) as f:
            f.write("second, much longer than the disk has room for\n")
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    assert "No space left on device (ENOSPC)" in message and "previous file is left as it was" in message
    assert path.read_text() == "first\n"
    assert len(temps) == 1 and not temps[0].exists()  # the partial temporary (10 bytes reached it) is gone
    _no_temporaries(tmp_path)


def test_atomic_write_new_file_on_a_full_disk_leaves_none(tmp_path, monkeypatch):
    _fill_disk(monkeypatch, "new.bin", budget=0)
    with pytest.raises(OutputError, match="nothing was written"):
        with atomic_write(tmp_path / "new.bin", "wb") as f:
            f.write(b"x" * 100)
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_other_errors_clean_up_and_propagate(tmp_path):
    path = tmp_path / "b.txt"
    path.write_text("old")
    for exc in (ValueError("a bug"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with atomic_write(path) as f:
                f.write("partial")
                raise exc
        assert path.read_text() == "old"
        _no_temporaries(tmp_path)


# --------------------------------------------------------------------------- drsc simulate --out, in process


@pytest.mark.parametrize("name", ["timeseries.csv", "positions.png", "summary.json"])
def test_simulate_full_disk_keeps_the_previous_files_and_still_prints_the_summary(tmp_path, monkeypatch, capsys, name):
    out = tmp_path / "out"
    assert main([*SIM, "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    previous = {p.name: p.read_bytes() for p in out.iterdir()}
    (out / name).write_bytes(b"the previous file\n")  # distinct from what this run would write
    previous[name] = b"the previous file\n"

    _fill_disk(monkeypatch, name)
    assert main([*SIM, "--out", str(out), "--json"]) == 2
    captured = capsys.readouterr()
    line = _one_line(captured.err)
    assert line.startswith("drsc: error: cannot write ") and str(out / name) in line
    assert "No space left on device (ENOSPC)" in line and "previous file is left as it was" in line
    summary = json.loads(captured.out)  # the summary is still printed, with the reason
    assert summary["output_error"] in line and summary["max_sync_error_mm"] is not None
    assert (out / name).read_bytes() == b"the previous file\n"  # untouched, not partial
    _no_temporaries(out)
    if name != "summary.json":  # written last, with the reason
        assert json.loads((out / "summary.json").read_text()) == summary
    if name == "timeseries.csv":  # the first file: nothing after it was touched
        assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != "summary.json"} == {
            k: v for k, v in previous.items() if k != "summary.json"
        }


def test_simulate_text_mode_full_disk(tmp_path, monkeypatch, capsys):
    _fill_disk(monkeypatch, "timeseries.csv")
    assert main([*SIM, "--out", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    assert "max sync error" in captured.out  # the text summary still appears
    assert "cannot write" in _one_line(captured.err)
    assert not (tmp_path / "timeseries.csv").exists()
    assert "output_error" in json.loads((tmp_path / "summary.json").read_text())


# --------------------------------------------------------------------------- a real OS error, through the command


def _drsc(args, limit_bytes=None, **kw):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run(
        [sys.executable, "-m", "drsc_rt", *args],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        preexec_fn=limit if limit_bytes else None,
        **kw,
    )


def test_simulate_file_size_limit_for_real(tmp_path):
    """RLIMIT_FSIZE makes the kernel refuse the write part-way (EFBIG; Python ignores SIGXFSZ): no root needed."""
    out = tmp_path / "out"
    first = _drsc([*SIM, "--out", str(out), "--json"])  # also warms every cache the limited run would write
    assert first.returncode == 0, first.stderr
    (out / "timeseries.csv").write_text("the previous file\n")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert len(before["positions.png"]) > 8192

    done = _drsc([*SIM, "--out", str(out), "--json"], limit_bytes=4096)  # the CSV is ~6.7 kB
    assert done.returncode == 2, done.stderr
    line = _one_line(done.stderr)
    assert str(out / "timeseries.csv") in line and "File too large (EFBIG)" in line
    assert "previous file is left as it was" in line
    summary = json.loads(done.stdout)
    assert summary["output_error"] in line
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after.pop("summary.json") != before.pop("summary.json")  # rewritten with the reason (< 4 kB)
    assert after == before  # the CSV and every figure as they were
    assert json.loads((out / "summary.json").read_text()) == summary
    _no_temporaries(out)


def test_hil_run_out_full_disk(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    _fill_disk(monkeypatch, "commands.png")
    assert main(["hil", "run", "path1", "--duration", "0.05", "--out", str(out), "--json"]) == 2
    captured = capsys.readouterr()
    line = _one_line(captured.err)
    assert str(out / "commands.png") in line and "ENOSPC" in line
    summary = json.loads(captured.out)
    assert summary["output_error"] in line and summary["cycles"] == 50
    assert json.loads((out / "summary.json").read_text()) == summary
    assert not (out / "commands.png").exists()
    _no_temporaries(out)


def test_hil_files_full_disk(tmp_path, monkeypatch, capsys):
    assert main(["hil", "files", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    old = (tmp_path / "drsc_drive.dbc").read_bytes()
    _fill_disk(monkeypatch, "drsc_drive.dbc")
    assert main(["hil", "files", "--out", str(tmp_path), "--node-ids", "3,4"]) == 2
    assert "drsc_drive.dbc" in _one_line(capsys.readouterr().err)
    assert (tmp_path / "drsc_drive.dbc").read_bytes() == old
    _no_temporaries(tmp_path)


# --------------------------------------------------------------------------- interrupted: the summary still appears


@pytest.mark.parametrize("exc, code, name", [(KeyboardInterrupt, 130, "SIGINT"), (Terminated, 143, "SIGTERM")])
def test_simulate_interrupted_during_the_run(tmp_path, monkeypatch, capsys, exc, code, name):
    def stopped(resolved):
        raise exc

    monkeypatch.setattr(runs, "run_case", stopped)
    assert main([*SIM, "--out", str(tmp_path), "--json"]) == code
    captured = capsys.readouterr()
    assert _one_line(captured.err) == f"drsc: stopped by {name}"
    summary = json.loads(captured.out)
    assert summary["scenario"] == "path1" and summary["fault"] == f"stopped by {name} before the run completed"
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


def test_simulate_interrupted_while_writing(tmp_path, monkeypatch, capsys):
    real = output_files.write_timeseries

    def interrupted(result, path):
        real(result, path)
        raise Terminated

    monkeypatch.setattr(output_run, "write_timeseries", interrupted)
    assert main([*SIM, "--out", str(tmp_path), "--json"]) == 143
    summary = json.loads(capsys.readouterr().out)
    assert summary["output_error"] == "interrupted by SIGTERM while writing the outputs"
    assert summary["max_sync_error_mm"] is not None  # the run completed: its numbers are there
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    _no_temporaries(tmp_path)


def test_reproduce_interrupted_between_runs(tmp_path, monkeypatch, capsys):
    real, calls = runs.run_case, []

    def run_case(resolved):  # each case 50 ms long (the test is about the exit, not the runs); Ctrl-C in the 3rd
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        resolved["scenario"]["duration_s"] = 0.05
        return real(resolved)

    monkeypatch.setattr(runs, "run_case", run_case)
    assert main(["reproduce", "--out", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert "drsc: stopped by SIGINT after 2 of 12 runs" in err and "Traceback" not in err
    summaries = json.loads((tmp_path / "summary.json").read_text())
    assert len(summaries) == 3 and all("max_sync_error_mm" in s for s in summaries[:2])
    assert summaries[2]["fault"] == "stopped by SIGINT before this run completed"
    assert summaries[2]["label"] == reproduction.CASES[2].label
    assert not (tmp_path / "report.md").exists()  # it needs every run


def test_reproduce_sigterm_while_drawing_the_figures_for_real(tmp_path):
    """A real SIGTERM once the 12 runs are done (the figures take seconds): summary.json still gets written.

    The signal lands after the last run's progress line: still in the runs' loop (then "before the figures
    and report.md were written") or while drawing ("while writing the outputs").
    """
    proc = subprocess.Popen(
        [sys.executable, "-m", "drsc_rt", "reproduce", "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        lines = []
        for line in proc.stderr:
            lines.append(line)
            if line.startswith("[12/12]"):
                proc.send_signal(signal.SIGTERM)
                break
        _, rest = proc.communicate(timeout=TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    err = "".join(lines) + rest
    if "wrote figures" in err:
        pytest.skip("the figures were done before the signal arrived (a very fast machine)")
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "drsc: stopped by SIGTERM after 12 of 12 runs" in rest
    summaries = json.loads((tmp_path / "summary.json").read_text())
    assert len(summaries) == 12
    assert all(s["output_error"].startswith("interrupted by SIGTERM") for s in summaries)
    _no_temporaries(tmp_path)


# --------------------------------------------------------------------------- captures and SIGKILL


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".trc", ".log.gz"])
def test_capture_is_flushed_at_each_sync(tmp_path, suffix):
    """In process: after each SYNC written, the file on disk (another reader) has every frame up to it."""
    path = tmp_path / f"cap{suffix}"
    cap = Capture(path, channel="x")
    every = Capture.BLF_FLUSH_SYNCS if suffix == ".blf" else 1
    t = 1.0
    for k in range(1, 31):
        cap.write(can.Message(arbitration_id=C.COB_SYNC, data=[k], is_extended_id=False), t, False)
        on_disk = _syncs_on_disk(path)
        assert k - on_disk < every, (k, on_disk)
        for node in (1, 2):
            t += 1e-4
            cap.write(can.Message(arbitration_id=C.COB_TPDO1 + node, data=bytes(8), is_extended_id=False), t, True)
        t += 1e-3
    cap.close()
    assert _syncs_on_disk(path) == 30


def _syncs_on_disk(path: Path) -> int:
    """SYNCs python-can reads back from ``path`` as it is now (a reader of its own, as after a kill)."""
    n = 0
    try:
        for m in can.LogReader(str(path)):
            n += m.arbitration_id == C.COB_SYNC
    except EOFError:  # a .gz without its trailer yet: what came before it was read
        pass
    return n


def _bus() -> list[str]:
    """A private udp_multicast bus: its own group and its own port.

    python-can binds the socket to ("", port), and Linux hands such a socket
    the datagrams of every group joined on the host at that port
    (IP_MULTICAST_ALL): a group alone does not keep apart two runs at once.
    """
    group = f"239.74.{random.randint(1, 250)}.{random.randint(1, 250)}"
    return ["-i", "udp_multicast", "-c", group, "--bus-kwargs", f"port={random.randint(20000, 40000)}"]


@pytest.mark.parametrize("suffix, bound", [(".log", 1), (".blf", Capture.BLF_FLUSH_SYNCS)])
def test_sigkill_loses_at_most_the_bound(tmp_path, suffix, bound):
    """Controller and drive as processes over udp_multicast; SIGKILL the controller mid-run.

    The drive process says how many SYNCs it answered (its last line on
    stderr); the capture must hold all of them but at most ``bound``. The
    drive may miss a datagram, which only makes the check looser, never
    flaky.
    """
    bus = _bus()
    cap = tmp_path / f"cap{suffix}"
    drsc = [sys.executable, "-m", "drsc_rt", "hil"]
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    drive = subprocess.Popen([*drsc, "drive", "path1", *bus], **pipes)
    ctl = subprocess.Popen(
        [*drsc, "controller", "path1", *bus, "--duration", "600", "--log", str(cap), "--wait-nodes", "60"]
        + ["--rpdo-timeout-ms", "100"],
        **pipes,
    )
    try:
        end = time.monotonic() + TIMEOUT_S
        while not (cap.exists() and cap.stat().st_size > 60_000):  # a few hundred cycles on disk
            if ctl.poll() is not None or time.monotonic() > end:
                pytest.fail(f"the controller ended or stalled: {ctl.communicate()[1][-2000:]}")
            time.sleep(0.05)
        time.sleep(random.uniform(0.0, 0.05))  # not in step with the flushes that made the file grow
        ctl.send_signal(signal.SIGKILL)
        ctl.communicate(timeout=TIMEOUT_S)
        time.sleep(0.5)  # the drives' RPDO timers (100 ms) expire; they stay on the bus until signalled
        drive.send_signal(signal.SIGTERM)
        _, drive_err = drive.communicate(timeout=TIMEOUT_S)
    finally:
        for p in (drive, ctl):
            if p.poll() is None:
                p.kill()
                p.communicate()
    answered = [int(v) for v in re.findall(r"drive node \d+: (\d+) SYNC cycles", drive_err)]
    assert len(answered) == 2, drive_err
    sent = max(answered)  # at most the SYNCs the controller sent
    in_file = _syncs_on_disk(cap)
    assert sent > 200, (sent, drive_err)
    print(f"{suffix}: the drive answered {sent} SYNCs, the capture holds {in_file}")  # pytest -s: the measurement
    assert sent - in_file <= bound, f"{suffix}: the drive answered {sent} SYNCs, the capture holds {in_file}"
