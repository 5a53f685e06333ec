"""The golden covers the whole run, for any number of axes and ticks (issue 23, item 5).

Three axes and two moves over 4.8 s: the golden of ``drsc export c`` was cut at 24 000 values (2666 of
4800 ticks), so ctest and the targets never checked the end of the second move. Now every tick is in
the CSVs, ctest replays them, and the Cortex-M7 runs them compiled in; a run too long for a golden is
refused in one line.
"""

from __future__ import annotations

import copy
import shutil
import subprocess

import numpy as np
import pytest

from drsc_rt import scenario as S
from drsc_rt.cli import main
from drsc_rt.export import bundle
from drsc_rt.export import targets as T


def three_axes_two_moves() -> dict:
    r = copy.deepcopy(S.resolve(S.load("path1")))
    for i in (3,):
        r["plant"][f"axis{i}"] = copy.deepcopy(r["plant"]["axis1"])
        r["controller"][f"axis{i}"] = copy.deepcopy(r["controller"]["axis1"])
    first = r["path"]["move"][0]
    back = {**first, "to_mm": r["path"]["start_mm"], "dwell_s": 0.5}
    r["path"]["move"] = [{**first, "dwell_s": 1.0}, back]
    r["scenario"]["duration_s"] = 4.8
    r["scenario"]["name"] = "three_axes"
    return S.resolve(r)


@pytest.fixture(scope="module")
def export3(tmp_path_factory):
    out = tmp_path_factory.mktemp("cover") / "c"
    summary = bundle.export_c(three_axes_two_moves(), out)
    return out, summary


def test_the_golden_has_every_tick_of_the_run(export3):
    out, summary = export3
    assert summary["n_axes"] == 3 and summary["golden_ticks"] == 4800
    g = T.read_golden(out)
    assert g.n_ticks == 4800 and g.n_axes == 3
    # the end of the second move is in it: back at the start, at rest
    assert np.abs(g.x[-1] - (-55.0)).max() < 0.5 and np.abs(g.x[2400] - (-10.0)).max() < 0.5


def test_make_test_replays_all_4800_ticks(export3, tmp_path):
    if shutil.which("make") is None or shutil.which("gcc") is None:
        pytest.skip("make and gcc are needed (.ci/toolchains.sh installs them)")
    out = tmp_path / "c"
    shutil.copytree(export3[0], out)
    proc = subprocess.run(["make", "-C", str(out), "CC=gcc", "test"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "golden: PASS 4800 ticks x 3 axes, bit for bit" in proc.stdout


def test_the_m7_runs_all_4800_ticks_compiled_in(export3, tmp_path):
    t = T.TARGETS["cortex-m7"]
    missing = T.missing_tools(t)
    if missing:
        pytest.skip(f"cortex-m7: missing {', '.join(missing)}")
    r = T.run_golden(export3[0], t, tmp_path)
    assert r.passed, r.output[-2000:]
    assert "golden: PASS: 4800 ticks, 3 axes" in r.output


def test_a_run_too_long_for_a_golden_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "long.toml"
    data = S.load("path1")
    data["scenario"]["duration_s"] = 600.0  # 600 000 ticks x 7 values > GOLDEN_MAX_VALUES
    path.write_text(S.dumps(S.resolve(data)))
    assert main(["export", "c", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("drsc: error: scenario") and "\n" not in err
    assert "600000 ticks x 2 axes = 4200000 values, more than 4000000; shorten [scenario] duration_s" in err
    assert not (tmp_path / "o").exists()
