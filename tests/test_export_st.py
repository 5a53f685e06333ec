"""``drsc export st`` (issue 10, item 3): the ST function block parses (blark), compiles (MATIEC's iec2c)
and runs the golden test bit for bit through a C harness.

iec2c comes from drsc_rt/export/st_harness/st_tools.sh (built once into ~/.cache/drsc/matiec from
../shared/tools/matiec, or $IEC2C); where it cannot be built the compile test is skipped with the
reason. A golden that does not match fails.
"""

from __future__ import annotations

import math
import re
import subprocess

import pytest

from drsc_rt import cli
from drsc_rt import scenario as S
from drsc_rt.export import st

TOOLS = st.HARNESS_DIR / "st_tools.sh"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("st") / "path1"
    summary = st.export_st(S.resolve(S.load("path1")), out, "path1")
    return out, summary


def test_export_writes_the_fb_readme_and_golden(exported):
    out, summary = exported
    assert summary["function_block"] == "DRSC_PATH1"
    text = (out / "DRSC_PATH1.st").read_text()
    assert "FUNCTION_BLOCK DRSC_PATH1" in text and "FUNCTION DRSC_PATH1_LOAD : BOOL" in text
    for name in ("x_mm", "enable", "reset", "y_v", "fault", "tau_s", "l_s"):
        assert re.search(rf"^\s+{name} : ", text, re.M), name
    assert "POINTER" not in text.upper() and "REF_TO" not in text.upper()
    readme = (out / "README.md").read_text()
    for where in ("CODESYS", "TwinCAT", "OpenPLC"):
        assert where in readme
    assert (out / "test" / "golden_in.csv").read_text().count("\n") == summary["golden_ticks"] + 1


def test_parameters_are_exact_literals(exported):
    """Every LREAL the LOAD function writes reads back as the double the controller uses."""
    out, _ = exported
    text = (out / "DRSC_PATH1.st").read_text()
    resolved = S.resolve(S.load("path1"))
    params = st.make_golden(resolved)["arrays"][0][0]
    for field in ("dt_s", "k_drsc", "chi_filter_gain", "delta_x_decay", "path_end_s"):
        m = re.search(rf"^\s+params\.{field} := (\S+);$", text, re.M)
        assert m, field
        assert float(m.group(1)) == float(params[field]), field


@pytest.mark.parametrize(
    "v", [1.0, -0.1, 1e-3, 0.0, -0.0, 1e-300, -1e300, 5e-324, 1.7976931348623157e308, 3.5e38, 1.1e-38]
)
def test_st_real_is_exact_and_within_matiec_range(v):
    text = st.st_real(v)
    parts = re.findall(r"-?\d\.\d+E[+-]\d+|-?\d\.\d", text)
    for p in parts:  # MATIEC reads each literal through strtof: each must be a finite, normal float
        assert float(p) == 0.0 or 1.1754943508222875e-38 <= abs(float(p)) <= 3.4028234663852886e38, p
    back = 1.0
    for p in parts:
        back *= float(p)
    assert back == v and math.copysign(1.0, back) == math.copysign(1.0, v)


def test_st_real_refuses_non_finite():
    with pytest.raises(Exception, match="non-finite"):
        st.st_real(float("nan"), "x")


def test_blark_parses_the_export(exported):
    blark = pytest.importorskip("blark", reason="blark (the TwinCAT ST parser) is in the dev extra")
    out, _ = exported
    result = blark.parse_source_code((out / "DRSC_PATH1.st").read_text(), fn="DRSC_PATH1.st")
    assert result.exception is None, str(result.exception)[:2000]


def _iec2c() -> str:
    r = subprocess.run(["bash", str(TOOLS), "iec2c"], capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        pytest.skip(f"iec2c cannot be built here: {r.stderr.strip().splitlines()[-1:] or r.returncode}")
    return r.stdout.strip()


def test_iec2c_compiles_and_runs_the_golden_bit_for_bit(exported):
    _iec2c()
    out, summary = exported
    r = subprocess.run(["bash", str(TOOLS), "golden", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "bit for bit" in r.stdout
    assert f"{summary['golden_ticks']} ticks x 2 axes" in r.stdout


def test_the_golden_catches_a_sync_check_that_sees_one_axis(tmp_path):
    """The sync check's loop run zero times (what MATIEC's FOR did with 2 axes, docs/matiec.md item 9):
    commands, tau, l and fault bits stay the same on path1 (no trip), so only the golden's
    sync_error_mm column tells; it must, and name it."""
    import shutil

    _iec2c()
    out = tmp_path / "st"
    st.export_st(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.5)), out, "p1")
    (src,) = out.glob("DRSC_*.st")
    loop = "    i := 1;\n    WHILE i < n DO\n        x_hi := SEL("
    text = src.read_text()
    assert text.count(loop) == 1
    good = tmp_path / "good"
    shutil.copytree(out, good)
    src.write_text(text.replace(loop, "    i := n;\n    WHILE i < n DO\n        x_hi := SEL("))
    r = _golden(out)
    assert r.returncode == 1 and "values differ" in r.stdout, r.stdout + r.stderr
    shown = [ln.split()[2] for ln in r.stderr.splitlines() if ln.startswith("tick ")]
    assert shown and set(shown) == {"sync_error_mm"}, r.stderr
    assert _golden(good).returncode == 0  # the same export with the loop as generated: bit for bit


@pytest.mark.parametrize(
    "mode,options",
    [
        ("master-slave", {}),
        ("independent", {}),
        ("cross-coupled", {"cross_coupling_ki_per_s2": 100.0}),
        # the options beyond the paper (docs/options.md), the golden file's option cases
        (
            "drsc",
            {
                "sign_aware": True,
                "valve_gain_memory_s": 0.1,
                "delay_accel_limit_per_s": 20.0,
                "slow_zone_from_mm": -32.0,
                "slow_zone_rate": 0.5,
            },
        ),
        ("drsc", {"valve_gain_memory_s": 0.1, "dob_hz": 5.0, "load_feedforward": True}),
    ],
    ids=["master-slave", "independent", "cross-coupled", "drsc-outer-options", "drsc-inner-options"],
)
def test_iec2c_golden_of_the_other_modes(tmp_path, mode, options):
    # the same proof for the other outer loops and the options (the fixture's export is path1's DRSC)
    _iec2c()
    out = tmp_path / mode
    data = S.apply_overrides(S.load("path1"), controller=mode, duration_s=1.0)
    data["controller"].update(options)
    summary = st.export_st(S.resolve(data), out, "p1")
    r = subprocess.run(["bash", str(TOOLS), "golden", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "bit for bit" in r.stdout and f"{summary['golden_ticks']} ticks x 2 axes" in r.stdout


def test_matiec_c_is_compiled_without_contraction_or_fast_math():
    script = TOOLS.read_text()
    cc_line = next(line for line in script.splitlines() if '"$CC"' in line)
    assert "-ffp-contract=off" in cc_line and "-fno-fast-math" in cc_line


def test_cli_refuses_a_bad_name_in_one_line(tmp_path, capsys):
    assert cli.main(["export", "st", "path1", "--out", str(tmp_path / "o"), "--name", "!!"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("drsc: error:") and "\n" not in err
    assert not (tmp_path / "o").exists()


def _replay_from(resolved, x_meas, x0, y0):
    """The numba controller reset at (x0, y0), fed x_meas: the golden dict of fault_trace.replay."""
    from drsc_rt.export import fault_trace

    ctrl, _ = S.build(resolved)
    ctrl.reset(x0, y0)
    return fault_trace.replay(ctrl, x_meas)


def _start_csv(x0, y0) -> str:
    return "axis,x0_mm,y0_v\n" + "".join(f"{i + 1},{float(a).hex()},{float(b).hex()}\n" for i, (a, b) in
                                         enumerate(zip(x0, y0, strict=True)))  # fmt: skip


def test_the_fb_starts_where_the_axes_are_bumpless(tmp_path):
    # issue 23 item 7: start_here with start_x_mm / start_y_v at the enable edge is C's
    # drsc_instance_reset(x0, y0): the golden of the numba controller reset there, bit for bit
    import numpy as np

    from drsc_rt.export import fault_trace

    _iec2c()
    resolved = S.resolve(S.apply_overrides(S.load("path1"), duration_s=1.0))
    out = tmp_path / "st"
    st.export_st(resolved, out, "p1")
    g0 = st.make_golden(resolved)
    x0 = g0["x0"] + np.array([0.25, -0.4])  # not the path's start: the axes stand elsewhere
    y0 = np.array([0.02, -0.03])
    g = _replay_from(resolved, g0["x"], x0, y0)
    assert np.abs(g["y_v"] - g0["y"]).max() > 1e-3  # the start changes the run
    fault_trace.write_st_golden(out, g, x0, y0)
    (out / "test" / "golden_start.csv").write_text(_start_csv(x0, y0))
    r = subprocess.run(["bash", str(TOOLS), "golden", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1000 ticks x 2 axes: bit for bit" in r.stdout
    # bumpless: reset where the axes stand on the path, the first command is the one given
    ctrl, _ = S.build(resolved)
    ctrl.reset(g0["x0"], y0)
    y = np.zeros(2)
    ctrl.kernel(*ctrl.arrays, np.ascontiguousarray(g0["x0"]), y)
    np.testing.assert_allclose(y, y0, rtol=0, atol=1e-12)
    # and the same run without golden_start.csv fails: the harness really sets the start
    (out / "test" / "golden_start.csv").unlink()
    r = subprocess.run(["bash", str(TOOLS), "golden", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 1 and "values differ" in r.stdout


def test_a_start_that_is_not_finite_is_refused_with_safe_commands(tmp_path):

    _iec2c()
    resolved = S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.2))
    out = tmp_path / "st"
    st.export_st(resolved, out, "p1")
    g0 = st.make_golden(resolved)
    safe = [float(resolved["controller"][f"axis{i}"].get("safe_command_v", 0.0)) for i in (1, 2)]
    rows = ["tick,y1_v,y2_v,tau_s,l_s,fault,sync_error_mm"]
    zero = (0.0).hex()
    rows += [f"{k},{safe[0].hex()},{safe[1].hex()},{zero},{zero},16,{zero}" for k in range(g0["x"].shape[0])]
    (out / "test" / "golden_out.csv").write_text("\n".join(rows) + "\n")
    (out / "test" / "golden_start.csv").write_text(_start_csv(g0["x0"], [float("nan"), 0.0]))
    r = subprocess.run(["bash", str(TOOLS), "golden", str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr  # every tick: safe commands, fault 16, no step


# ----------------------------------------------------------------- commanded motion through the FB (issue 20)


def _golden(out):
    return subprocess.run(["bash", str(TOOLS), "golden", str(out)], capture_output=True, text=True, timeout=600)


def test_path1_commands_exports_and_runs_bit_for_bit(tmp_path):
    """The whole command script, its buffered pair given in one tick included (the FB's second
    DRSC_MoveAbsolute, move2_*), as the FB's inputs: bit for bit against numba, 6000 ticks."""
    _iec2c()
    out = tmp_path / "st"
    summary = st.export_st(S.resolve(S.load("path1_commands")), out, "path1_commands")
    rows = (out / "test" / "golden_commands.csv").read_text().splitlines()
    assert rows[0] == st.COMMAND_COLUMNS
    pair = next(r.split(",") for r in rows[1:] if r.startswith("3500,"))
    cols = st.COMMAND_COLUMNS.split(",")
    assert pair[cols.index("move_execute")] == "1" and pair[cols.index("move2_execute")] == "1"
    assert pair[cols.index("move_buffered")] == "0" and pair[cols.index("move2_buffered")] == "1"
    r = _golden(out)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"{summary['golden_ticks']} ticks x 2 axes: bit for bit" in r.stdout and summary["golden_ticks"] == 6000


def _stop_scenario():
    data = S.load("path1_commands")
    move = {k: v for k, v in data["commands"][0].items() if k != "at_s"}
    data["commands"] = [
        {**move, "at_s": 0.3},
        {"command": "stop", "at_s": 0.5, "deceleration_mm_s2": 400.0, "jerk_mm_s3": 4000.0},
        {**move, "at_s": 0.7, "position_mm": -40.0},  # refused: stopped (error_id 5)
        {"command": "release_stop", "at_s": 1.2},
        {**move, "at_s": 1.3, "position_mm": -45.0},
    ]
    data["scenario"]["duration_s"] = 2.0
    return S.resolve(data)


def test_stop_and_release_through_the_fb_are_mc_stop(tmp_path):
    """DRSC_Stop: its Execute high from the stop to the release_stop; the move between is refused, the one
    after runs: bit for bit against numba's stop and release_stop."""
    from drsc_rt import layout
    from drsc_rt.export import bundle
    from drsc_rt.motion import CommandScript

    _iec2c()
    resolved = _stop_scenario()
    g = st.make_golden(resolved)
    assert [c.refused for c in g["commands"]] == [False, False, True, False, False]
    ctrl, _ = S.build(resolved)
    r = bundle.replay(ctrl, g["x"], CommandScript(resolved["commands"], resolved["scenario"]["dt_s"]))
    assert ctrl.motion.done and ctrl.motion.target_mm == -45.0 and r["fault"].max() == 0
    assert int(ctrl.state[0]["mv_stopped"]) == 0 and layout.MV_ERROR_STOPPED == 5
    out = tmp_path / "st"
    st.export_st(resolved, out, "stops")
    rows = [r.split(",") for r in (out / "test" / "golden_commands.csv").read_text().splitlines()[1:]]
    stop = st.COMMAND_COLUMNS.split(",").index("stop_execute")
    assert [(r[0], r[stop]) for r in rows if r[0] in ("500", "1200")] == [("500", "1"), ("1200", "0")]
    r = _golden(out)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2000 ticks x 2 axes: bit for bit" in r.stdout


def _given(*items):
    from drsc_rt.export.bundle import GivenCommand

    return [GivenCommand(k, {"command": kind, "position_mm": -20.0}, i + 1, ready, False)
            for i, (k, kind, ready) in enumerate(items)]  # fmt: skip


@pytest.mark.parametrize(
    "items,needle",
    [
        ([(5, "move_absolute", True)] * 3, "tick 5 has more commands than the FB gives in a cycle"),
        ([(5, "halt", True), (5, "move_absolute", True)], "the FB calls its moves, then its halt, then its stop"),
        ([(5, "halt", True), (6, "halt", True)], "tick 6 gives halt through halt_execute, whose Execute was high"),
        ([(5, "stop", True), (9, "release_stop", False)], "tick 9 releases a stop that is not done yet"),
        ([(5, "stop", True), (9, "stop", True)], "tick 9 gives stop through stop_execute"),
    ],
    ids=["three-moves", "order", "two-ticks-in-a-row", "release-too-early", "stop-while-held"],
)
def test_a_script_the_fb_cannot_give_is_refused_in_one_line(items, needle):
    from drsc_rt.errors import ConfigError

    with pytest.raises(ConfigError, match=re.escape(needle)) as info:
        st._commands_csv(_given(*items))
    assert "\n" not in str(info.value)


# ----------------------------------------------------------------- docs/deploy.md's verdict table (st_check)


def test_st_check_writes_the_verdicts_and_fails_a_golden_that_does_not_match(tmp_path, capsys):
    """python -m drsc_rt.export.st_check: the table docs/deploy.md holds, from what ran; a golden with one
    command's last bit changed is a FAIL (exit 1) in the table too."""
    pytest.importorskip("blark", reason="blark (the TwinCAT ST parser) is in the dev extra")
    _iec2c()
    from drsc_rt.export import st_check

    good = tmp_path / "good"
    st.export_st(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.2)), good, "path1")
    assert st_check.main([str(good), "--markdown"]) == 0
    text = capsys.readouterr().out
    assert "| iec2c + harness, golden | DRSC_PATH1, 200 ticks x 2 axes: **bit for bit** (commands" in text
    assert "| blark parse | passes |" in text and "; iec2c: " in text
    bad = tmp_path / "bad"
    st.export_st(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.2)), bad, "path1")
    csv = bad / "test" / "golden_out.csv"
    rows = csv.read_text().splitlines()
    cells = rows[5].split(",")
    mantissa, exp = cells[1].split("p")
    cells[1] = mantissa[:-1] + ("1" if mantissa[-1] != "1" else "2") + "p" + exp  # the last hex digit changed
    rows[5] = ",".join(cells)
    csv.write_text("\n".join(rows) + "\n")
    assert st_check.main([str(good), str(bad), "--markdown"]) == 1
    text = capsys.readouterr().out
    assert "| iec2c + harness, golden | DRSC_PATH1, 200 ticks x 2 axes: **bit for bit**" in text
    assert "| FAIL (exit 1): " in text
