"""Figures 6 and 7: CLI start-up (cold and warm numba cache, and ``--help``) and the compile time of the kernels.

``drsc --help`` and ``drsc simulate --help`` are timed next to ``python -m
can.logger --help`` in the same run (the goal: at most 2x can.logger's; the
help imports neither numpy nor numba: tests/test_packaging.py checks that).

Each round is a fresh subprocess. "Cold" runs get an empty NUMBA_CACHE_DIR
made for that round; "warm" runs share one folder filled by a priming run.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from benchmarks.workloads import rounds

_COMPILE_SCRIPT = r"""
import json, time
t0 = time.perf_counter()
import drsc_rt.controller  # compiles step and reset eagerly (explicit signatures), and plant.advance
t1 = time.perf_counter()
from drsc_rt import scenario as S
from drsc_rt.simulation import run_closed_loop
resolved = S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.01))
ctrl, plant = S.build(resolved)
t2 = time.perf_counter()
run_closed_loop(ctrl, plant, 0.01, 10)  # first call: compiles (or loads) simulate_loop and its callees
t3 = time.perf_counter()
print(json.dumps({"import_controller_s": t1 - t0, "build_s": t2 - t1, "first_simulate_s": t3 - t2}))
"""


def _drsc_command() -> list[str]:
    exe = shutil.which("drsc", path=str(Path(sys.executable).parent)) or shutil.which("drsc")
    return [exe] if exe else [sys.executable, "-m", "drsc_rt.cli"]


def _run(cmd: list[str], cache_dir: str) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.fixture
def fresh_dirs():
    made = []

    def new() -> str:
        d = tempfile.mkdtemp(prefix="drsc_bench_nbcache_")
        made.append(d)
        return d

    yield new
    for d in made:
        shutil.rmtree(d, ignore_errors=True)


def test_cli_cold(benchmark, fresh_dirs):
    cmd = [*_drsc_command(), "simulate", "path1", "--json"]
    out = benchmark.pedantic(lambda d: _run(cmd, d), setup=lambda: ((fresh_dirs(),), {}), rounds=rounds(3, 1))
    assert json.loads(out)["scenario"] == "path1"
    benchmark.extra_info.update(figure="cli", impl="cold", command=" ".join(cmd[-4:]))


def test_cli_warm(benchmark, fresh_dirs):
    cmd = [*_drsc_command(), "simulate", "path1", "--json"]
    d = fresh_dirs()
    _run(cmd, d)  # prime the cache
    out = benchmark.pedantic(_run, args=(cmd, d), rounds=rounds(7, 3))
    assert json.loads(out)["scenario"] == "path1"
    benchmark.extra_info.update(figure="cli", impl="warm", command=" ".join(cmd[-4:]))


@pytest.mark.parametrize(
    "impl, args",
    [
        ("help", ["--help"]),
        ("simulate_help", ["simulate", "--help"]),
        ("can_logger_help", None),  # python-can's own command: the yardstick of the same run
    ],
)
def test_cli_help(benchmark, fresh_dirs, impl, args):
    cmd = [sys.executable, "-m", "can.logger", "--help"] if args is None else [*_drsc_command(), *args]
    d = fresh_dirs()
    _run(cmd, d)  # the first start after an install compiles the .pyc files
    out = benchmark.pedantic(_run, args=(cmd, d), rounds=rounds(7, 3))
    assert "usage:" in out
    benchmark.extra_info.update(figure="cli", impl=impl, command=" ".join(cmd[-3:]))


def _stages(outputs: list[str]) -> dict:
    rows = [json.loads(o) for o in outputs]
    return {k: sorted(r[k] for r in rows)[len(rows) // 2] for k in rows[0]}  # medians


@pytest.mark.parametrize("cache", ["cold", "warm"])
def test_compile_kernels(benchmark, fresh_dirs, cache):
    cmd = [sys.executable, "-c", _COMPILE_SCRIPT]
    outputs = []

    def target(d):
        outputs.append(_run(cmd, d))

    if cache == "cold":
        benchmark.pedantic(target, setup=lambda: ((fresh_dirs(),), {}), rounds=rounds(3, 1))
    else:
        d = fresh_dirs()
        _run(cmd, d)
        benchmark.pedantic(target, args=(d,), rounds=rounds(5, 3))
    benchmark.extra_info.update(figure="compile", impl=cache, **_stages(outputs))
