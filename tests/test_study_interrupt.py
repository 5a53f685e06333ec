"""Interrupted studies keep their work; a Dask scheduler that cannot be reached is one line, exit 2.

``drsc sweep`` and ``drsc tune`` run in a subprocess, as a user runs them, and get SIGINT (Ctrl-C) or
SIGTERM once their progress bar shows finished work: they stop, write what finished (with
``"interrupted": true`` and the counts) and exit 130 / 143. What is asserted are counts and files, never
a time.
"""

from __future__ import annotations

import csv
import json
import re
import signal
import subprocess
import sys
import threading

import pytest

from drsc_rt.cli import main

DRSC = [sys.executable, "-m", "drsc_rt"]
TIMEOUT_S = 180


def _run_until(argv: list[str], pattern: str, at_least: int, signum: int) -> tuple[int, str, str]:
    """Start ``drsc ARGV``, wait until its progress bar (stderr) shows ``at_least`` done, send ``signum``."""
    proc = subprocess.Popen([*DRSC, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    err_chunks: list[bytes] = []
    seen = threading.Event()

    def read_err():
        for chunk in iter(lambda: proc.stderr.read1(4096), b""):
            err_chunks.append(chunk)
            done = [int(m) for m in re.findall(pattern.encode(), b"".join(err_chunks)[-4000:])]
            if done and max(done) >= at_least:
                seen.set()

    reader = threading.Thread(target=read_err, daemon=True)
    reader.start()
    try:
        if not seen.wait(TIMEOUT_S):
            proc.kill()
            pytest.fail(f"no progress of {at_least} in {TIMEOUT_S} s: {b''.join(err_chunks)[-2000:]!r}")
        proc.send_signal(signum)
        out = proc.stdout.read()  # stderr is the reader's: communicate() would take the rest of it
        proc.wait(timeout=TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    reader.join(30)
    proc.stdout.close()
    proc.stderr.close()
    return proc.returncode, out.decode(), b"".join(err_chunks).decode(errors="replace")


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_sweep_writes_the_runs_that_finished(tmp_path, signum, code):
    out = tmp_path / "sweep"
    argv = ["sweep", "path1", "--vary", "controller.k=log:0.1:10:3000", "--workers", "1", "--out", str(out)]
    rc, stdout, stderr = _run_until(argv, r"\| *(\d+)/3000", 20, signum)
    assert rc == code, stderr[-2000:]
    assert "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    name = signal.Signals(signum).name
    assert summary["interrupted"] is True and summary["stopped_by"] == name
    assert summary["runs_planned"] == 3000 and 20 <= summary["runs"] < 3000
    with open(out / "runs.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == summary["runs"]
    assert f"stopped by {name} after {summary['runs']} of 3000 runs" in stderr
    assert "interrupted by" in stdout  # the text summary says so too


@pytest.mark.slow
def test_an_interrupted_tune_writes_the_trials_that_finished(tmp_path):
    out = tmp_path / "tune"
    argv = ["tune", "path1", "--params", "k", "--trials", "400", "--batch", "2", "--workers", "1", "--out", str(out)]
    rc, stdout, stderr = _run_until(argv, r"\| *(\d+)/400", 4, signal.SIGINT)
    assert rc == 130, stderr[-2000:]
    assert "Traceback" not in stderr
    front = json.loads((out / "front.json").read_text())
    assert front["interrupted"] is True and front["trials_planned"] == 400
    assert 4 <= front["trials"] < 400 and front["trials_run"] == front["trials"]
    with open(out / "trials.csv") as f:
        assert len(list(csv.DictReader(f))) == front["trials"]
    assert f"after {front['trials']} of 400 trials" in stderr
    assert re.search(r"\| *\d+/400", stderr) and not re.search(r"\d+\.\d+/400", stderr)  # whole trials


@pytest.mark.parametrize(
    "command", [["sweep", "path1", "--vary", "controller.k=1,2"], ["tune", "path1", "--trials", "2"]]
)
def test_an_unreachable_scheduler_is_one_line_and_exit_2(command, capsys):
    code = main([*command, "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "0.5", "--json"])
    _, err = capsys.readouterr()
    assert code == 2
    assert err.startswith("drsc: error: cannot reach the Dask scheduler at tcp://127.0.0.1:1 within 0.5 s")
    assert err.count("\n") == 1 and "refused" in err


def test_connect_timeout_is_in_the_help(capsys):
    for command in ("sweep", "tune"):
        assert main([command, "--help"]) == 0
        assert "--connect-timeout S" in capsys.readouterr().out
