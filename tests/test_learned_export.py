"""Exports carry what was learned (issue 23, item 2).

``drsc export c|st path1_learned`` bakes the table its [learning] run ended with (it wrote
``.ilc_dl_s = 0``, cycle 1's controller, before), the golden run is the learned cycle, and the C and ST
goldens replay it bit for bit; ``--learned FILE`` bakes a given table; what cannot be carried is
refused in one line.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from drsc_rt import runs
from drsc_rt import scenario as S
from drsc_rt.cli import main
from drsc_rt.export import bundle, st
from drsc_rt.export.learned import LEARNED_FILE, read_table, table_csv

TOOLS = st.HARNESS_DIR / "st_tools.sh"


def _cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def learned_run():
    resolved = runs.resolve_case(S.load("path1_learned"))
    found, result = runs.learn(resolved)
    return resolved, found, result


@pytest.fixture(scope="module")
def c_export(tmp_path_factory):
    out = tmp_path_factory.mktemp("learned") / "c"
    rc, text, err = _cli(["export", "c", "path1_learned", "--out", str(out)])
    assert rc == 0, err
    return out, text


def _golden_out(folder):
    rows = (folder / "test" / "golden_out.csv").read_text().splitlines()[1:]
    return np.array([[float.fromhex(v) for v in r.split(",")[1:3]] for r in rows])


def test_the_c_export_bakes_the_learned_table_and_its_golden_is_the_learned_cycle(c_export, learned_run):
    out, text = c_export
    _, found, result = learned_run
    assert found.cycles == 10 and found.table_mm_s is not None and np.abs(found.table_mm_s).max() > 1.0
    params = (out / "drsc_params.c").read_text()
    assert ".ilc_dl_s = 0x0.0p+0" not in params  # what the export wrote before issue 23
    assert f".ilc_dl_s = {found.dl_s.hex()}" in params and f".ilc_l0_s = {found.l0_s.hex()}" in params
    for i in range(2):  # every table value as its exact hex constant, in order
        body = re.findall(r"\.ilc_ff_mm_s = \{([^}]*)\}", params)[i]
        assert [float.fromhex(v) for v in body.split(", ")] == list(found.table_mm_s[i])
    y = _golden_out(out)  # the learned cycle's commands, tick by tick, as the closed loop computed them
    np.testing.assert_array_equal(y, result.command_v[: len(y)])
    assert len(y) == 3000
    assert "learned            cycle 10 of the learning: feed-forward table of 512 points over l" in text
    table, l0, dl = read_table(out / LEARNED_FILE, 2)
    np.testing.assert_array_equal(table, found.table_mm_s)
    assert (l0, dl) == (found.l0_s, found.dl_s)


def test_the_c_golden_of_the_learned_cycle_passes_bit_for_bit(c_export, tmp_path):
    if shutil.which("make") is None or shutil.which("gcc") is None:
        pytest.skip("make and gcc are needed (.ci/toolchains.sh installs them)")
    out = tmp_path / "c"
    shutil.copytree(c_export[0], out)
    proc = subprocess.run(["make", "-C", str(out), "CC=gcc", "test"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "golden: PASS 3000 ticks x 2 axes, bit for bit" in proc.stdout and "path1_learned" in proc.stdout


def test_the_st_export_carries_the_table_and_matiec_runs_the_learned_cycle(tmp_path, learned_run):
    _, found, result = learned_run
    out = tmp_path / "st"
    rc, text, err = _cli(["export", "st", "path1_learned", "--out", str(out)])
    assert rc == 0, err
    assert "learned            cycle 10 of the learning" in text
    fb = (out / "DRSC_PATH1_LEARNED.st").read_text()
    assert f"params.ilc_dl_s := {st.st_real(found.dl_s)};" in fb
    assert len(re.findall(r"ap\[\d\]\.ilc_ff_mm_s\[\d+\] := ", fb)) == int(np.count_nonzero(found.table_mm_s))
    rows = (out / "test" / "golden_out.csv").read_text().splitlines()[1:]
    y = np.array([[float.fromhex(v) for v in r.split(",")[1:3]] for r in rows])
    np.testing.assert_array_equal(y, result.command_v[: len(y)])
    r = subprocess.run(["bash", str(TOOLS), "iec2c"], capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        pytest.skip(f"iec2c cannot be built here: {r.stderr.strip().splitlines()[-1:]}")
    r = subprocess.run(["bash", str(TOOLS), "golden", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "DRSC_PATH1_LEARNED, 3000 ticks x 2 axes: bit for bit" in r.stdout


def test_learned_file_bakes_that_table_exactly(c_export, tmp_path):
    src = c_export[0] / LEARNED_FILE
    rc, text, err = _cli(["export", "c", "path1", "--out", str(tmp_path / "c"), "--learned", str(src), "--json"])
    assert rc == 0, err
    summary = json.loads(text)
    assert summary["learned"]["file"] == str(src) and summary["learned"]["table_points"] == 512
    mine = re.findall(r"\.ilc_\w+ = [^\n]*", (tmp_path / "c" / "drsc_params.c").read_text())
    theirs = re.findall(r"\.ilc_\w+ = [^\n]*", (c_export[0] / "drsc_params.c").read_text())
    assert mine == theirs  # grid, points and every value, bit for bit
    rc, text, err = _cli(["export", "c", "path1", "--out", str(tmp_path / "d"), "--learned", str(src)])
    assert rc == 0 and f"learned            from {src}: feed-forward table of 512 points" in text


def test_a_table_without_the_grid_line_takes_the_l_column(tmp_path):
    table = np.vstack([np.linspace(0, 1, 5), np.linspace(1, 0, 5)])
    path = tmp_path / "t.csv"
    path.write_text("\n".join(table_csv(table, 0.5, 0.25).splitlines()[1:]) + "\n")  # no '# l0_s' line
    got, l0, dl = read_table(path, 2)
    np.testing.assert_array_equal(got, table)
    assert (l0, dl) == (0.5, 0.25)


@pytest.mark.parametrize(
    "text,needle",
    [
        ("l_s,u1_mm_s\n0,1\n1,2\n", "the header must be l_s,u1_mm_s,u2_mm_s"),
        ("l_s,u1_mm_s,u2_mm_s\n0,1,2\n", "1 rows; a table has 2 to 512"),
        ("l_s,u1_mm_s,u2_mm_s\n0,1,2\n1,2,3\n3,4,5\n", "uniform grid"),
        ("l_s,u1_mm_s,u2_mm_s\n0,1,2\n1,nan,3\n", "'nan' is not finite"),
        ("l_s,u1_mm_s,u2_mm_s\n0,1,2\n1,x,3\n", "'x' is not a number"),
        ("l_s,u1_mm_s,u2_mm_s\n0,1\n1,2,3\n", "row 2 has 2 columns"),
        ("l_s,u1_mm_s,u2_mm_s\n0,1,2\n1e-7,2,3\n", "dl_s = 1e-07 must be a finite number of seconds in [1e-06"),
        ("# l0 = 3\nl_s,u1_mm_s,u2_mm_s\n0,1,2\n1,2,3\n", "the first line must be '# l0_s = X, dl_s = Y'"),
    ],
)
def test_bad_learned_files_are_refused_in_one_line(tmp_path, text, needle):
    path = tmp_path / "learned.csv"
    path.write_text(text)
    for fmt in ("c", "st"):
        rc, out, err = _cli(["export", fmt, "path1", "--out", str(tmp_path / fmt), "--learned", str(path)])
        assert rc == 2 and out == ""
        err = err.strip()
        assert err.startswith("drsc: error: --learned") and "\n" not in err and needle in err, err


def test_a_learned_file_for_a_scenario_that_learns_itself_is_refused(c_export, tmp_path):
    src = c_export[0] / LEARNED_FILE
    rc, out, err = _cli(["export", "c", "path1_learned", "--out", str(tmp_path / "c"), "--learned", str(src)])
    assert rc == 2 and "\n" not in err.strip()
    assert "the scenario learns itself ([learning] repeat = 10); give one of the two" in err
    assert not (tmp_path / "c" / "drsc.h").exists()


def test_an_unlearned_scenario_exports_as_before(tmp_path):
    resolved = S.resolve(S.load("path1"))
    summary = bundle.export_c(resolved, tmp_path / "c")
    assert summary["learned"] is None and LEARNED_FILE not in summary["files"]
    assert ".ilc_dl_s = 0x0.0p+0" in (tmp_path / "c" / "drsc_params.c").read_text()
