"""The ``drsc`` command line and its outputs (drsc_rt.cli, drsc_rt.output).

Runs ``main([...])`` in-process with short simulations; one test runs the
installed ``drsc`` script and ``python -m drsc_rt.cli`` to prove the entry points.
"""

from __future__ import annotations

import copy
import csv
import functools
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from drsc_rt import runs, scenario
from drsc_rt.cli import main
from drsc_rt.output import files as output_files
from drsc_rt.reproduce import paper as reproduction

SHORT = ["--duration", "0.3"]  # s: enough for the move to start at 0.1 s; keeps every run fast

SUMMARY_KEYS = {
    "scenario",
    "controller",
    "k",
    "max_sync_error_mm",
    "final_sync_error_mm",
    "final_delay_s",
    "final_delay_rate",
    "final_positions_mm",
    "target_mm",
    "max_abs_command_v",
    "fault",
}

# The documented timeseries.csv header for two axes (drsc_rt.report docstring), written out by hand.
CSV_HEADER_2_AXES = [
    "t_s",
    *["x1_mm", "x_ref1_mm", "command1_v", "pa1_bar_abs", "pb1_bar_abs", "delta_x1_mm"],
    *["x2_mm", "x_ref2_mm", "command2_v", "pa2_bar_abs", "pb2_bar_abs", "delta_x2_mm"],
    *["x_ref_undelayed_mm", "tau_s", "l_s", "sync_error_mm", "fault"],
]


def run_json(capsys, *argv: str) -> tuple[int, dict]:
    rc = main(["simulate", *argv, "--json"])
    out = capsys.readouterr()
    assert out.err == "" or rc == 1  # stderr only carries the fault line
    return rc, json.loads(out.out)


def write_scenario(tmp_path, edit, name="edited.toml"):
    """A complete copy of path1 with ``edit(resolved)`` applied, as a TOML file."""
    resolved = copy.deepcopy(scenario.resolve(scenario.load("path1")))
    edit(resolved)
    path = tmp_path / name
    path.write_text(scenario.dumps(resolved))
    return path


# --------------------------------------------------------------------------- simulate


def test_json_prints_one_parseable_summary_with_the_documented_keys(capsys):
    rc, summary = run_json(capsys, "path1", *SHORT)
    assert rc == 0
    assert SUMMARY_KEYS <= set(summary)
    assert summary["scenario"] == "path1"
    assert summary["controller"] == "drsc"
    assert summary["duration_s"] == pytest.approx(0.3)
    assert len(summary["final_positions_mm"]) == 2
    assert summary["fault"] is None


def test_overrides_reach_the_run(capsys):
    _, ms = run_json(capsys, "path1", *SHORT, "--controller", "master-slave", "--master", "1")
    assert (ms["controller"], ms["master_axis"], ms["k"]) == ("master-slave", 1, None)
    _, drsc = run_json(capsys, "path1", *SHORT, "--k", "0.25", "--deadband", "0.1")
    assert (drsc["controller"], drsc["k"], drsc["deadband_mm"]) == ("drsc", 0.25, 0.1)
    _, ind = run_json(capsys, "path1", *SHORT, "--controller", "independent")
    assert ind["final_delay_s"] == 0.0  # independent control never delays its reference
    assert drsc["final_delay_s"] > 0.0


def test_without_json_prints_a_short_human_summary(capsys):
    assert main(["simulate", "path1", *SHORT]) == 0
    out = capsys.readouterr().out
    assert "max sync error" in out and "fault" in out
    assert not out.lstrip().startswith("{")
    assert len(out.splitlines()) < 15


def test_out_writes_csv_json_and_plots(tmp_path, capsys):
    out_dir = tmp_path / "new" / "nested"
    assert main(["simulate", "path1", *SHORT, "--out", str(out_dir), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert json.loads((out_dir / "summary.json").read_text()) == printed

    with open(out_dir / "timeseries.csv", newline="") as f:
        header = next(csv.reader(f))
    assert header == CSV_HEADER_2_AXES == output_files.csv_columns(2)
    data = np.loadtxt(out_dir / "timeseries.csv", delimiter=",", skiprows=1)
    col = {name: data[:, i] for i, name in enumerate(header)}
    assert data.shape == (300, len(header))  # 0.3 s at dt = 1 ms
    np.testing.assert_allclose(np.diff(col["t_s"]), 1e-3)
    assert col["x1_mm"][0] == pytest.approx(-55.0)  # path1 starts at rest at -55 mm
    assert col["x_ref_undelayed_mm"][-1] > -55.0  # the move has started
    # pressures are absolute bar: between the floor and supply (100 bar gauge) + 1 bar ambient
    for name in ("pa1_bar_abs", "pb1_bar_abs", "pa2_bar_abs", "pb2_bar_abs"):
        assert 0.0 < col[name].min() and col[name].max() < 102.0
    np.testing.assert_allclose(col["sync_error_mm"], np.abs(col["x1_mm"] - col["x2_mm"]), atol=1e-9)  # 12 digits
    assert printed["max_sync_error_mm"] == pytest.approx(col["sync_error_mm"].max(), rel=1e-9)
    assert set(col["fault"]) == {0.0}

    for name in ("positions", "sync_error", "references", "commands", "tau_l", "delta_x", "pressures"):
        assert (out_dir / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_output_folder_is_checked_before_simulating(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "somefile"
    blocker.write_text("a regular file, so no folder can be made under it\n")

    def must_not_run(resolved):
        raise AssertionError("simulated before checking the output folder")

    monkeypatch.setattr(runs, "run_case", must_not_run)
    assert main(["simulate", "path1", "--out", str(blocker / "out")]) == 2
    assert str(blocker / "out") in capsys.readouterr().err


def test_latched_fault_is_reported_and_exits_1(tmp_path, capsys):
    path = write_scenario(tmp_path, lambda s: s["controller"].update(mode="independent", sync_error_limit_mm=0.001))
    rc, summary = run_json(capsys, str(path), *SHORT)
    assert rc == 1
    assert "synchronisation error" in summary["fault"]


def test_help_documents_the_exit_codes(capsys):
    assert main(["simulate", "--help"]) == 0
    out = capsys.readouterr().out
    assert "latched" in out and "exit status" in out


# --------------------------------------------------------------------------- scenario


def test_scenario_list_names_every_builtin(capsys):
    assert main(["scenario", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == scenario.builtin_names()
    assert all(len(line.split()) > 1 for line in lines)  # each with its description


@pytest.mark.parametrize("name", scenario.builtin_names())
def test_scenario_show_runs_unchanged(name, tmp_path, capsys):
    assert main(["scenario", "show", name]) == 0
    path = tmp_path / f"{name}_shown.toml"
    path.write_text(capsys.readouterr().out)
    _, from_file = run_json(capsys, str(path), *SHORT)
    _, builtin = run_json(capsys, name, *SHORT)
    assert from_file["max_sync_error_mm"] == pytest.approx(builtin["max_sync_error_mm"], abs=1e-12)
    assert from_file.keys() == builtin.keys()
    for key, value in builtin.items():
        if isinstance(value, list) and value and isinstance(value[0], dict):  # the learned cycles
            assert from_file[key] == value, key
        elif isinstance(value, list):
            assert from_file[key] == pytest.approx(value, abs=1e-12), key
        elif isinstance(value, float):
            assert from_file[key] == pytest.approx(value, abs=1e-12), key
        else:
            assert from_file[key] == value, key


# --------------------------------------------------------------------------- bad input


def _bad_cases(tmp_path):
    malformed = tmp_path / "malformed.toml"
    malformed.write_text("[scenario\nname = 'x'\n")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00[plant]")
    wrong_type = tmp_path / "wrong_type.toml"
    wrong_type.write_text("controller = 5\n[plant.axis1]\n[plant.axis2]\n")
    neg_mass = write_scenario(tmp_path, lambda s: s["plant"]["axis1"].update(moving_mass_kg=-18.0), "neg_mass.toml")
    unknown = write_scenario(tmp_path, lambda s: s["controller"].update(bogus_gain=1.0), "unknown.toml")
    blocker = tmp_path / "somefile"
    blocker.write_text("x\n")
    return {
        "unknown scenario": (["simulate", "no_such_scenario"], "no_such_scenario"),
        "malformed TOML": (["simulate", str(malformed)], "not valid TOML"),
        "not a text file": (["simulate", str(binary)], "UTF-8"),
        "table of the wrong type": (["simulate", str(wrong_type)], "wrong type"),
        "negative mass": (["simulate", str(neg_mass)], "moving_mass_kg"),
        "unknown parameter": (["simulate", str(unknown)], "bogus_gain"),
        "negative k": (["simulate", "path1", "--k", "-1"], "controller.k"),
        "k not a number": (["simulate", "path1", "--k", "abc"], "--k"),
        "master beyond the axes": (["simulate", "path1", "--master", "3"], "master_axis"),
        "zero duration": (["simulate", "path1", "--duration", "0"], "duration_s"),
        "duration below one sample": (["simulate", "path1", "--duration", "0.0001"], "duration_s"),
        "output under a file": (["simulate", "path1", *SHORT, "--out", str(blocker / "out")], str(blocker / "out")),
        "output is a file": (["simulate", "path1", *SHORT, "--out", str(blocker)], str(blocker)),
        "reproduce output under a file": (["reproduce", "--out", str(blocker / "r")], str(blocker / "r")),
        "show unknown scenario": (["scenario", "show", "no_such_scenario"], "no_such_scenario"),
        "missing scenario argument": (["simulate"], "SCENARIO"),
        "unknown command": (["frobnicate"], "frobnicate"),
        "unknown controller": (["simulate", "path1", "--controller", "pid"], "pid"),
    }


BAD_CASES = [
    "unknown scenario",
    "malformed TOML",
    "not a text file",
    "table of the wrong type",
    "negative mass",
    "unknown parameter",
    "negative k",
    "k not a number",
    "master beyond the axes",
    "zero duration",
    "duration below one sample",
    "output under a file",
    "output is a file",
    "reproduce output under a file",
    "show unknown scenario",
    "missing scenario argument",
    "unknown command",
    "unknown controller",
]  # the keys of _bad_cases


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input_gives_one_error_line_and_exit_2(case, tmp_path, capsys):
    cases = _bad_cases(tmp_path)
    assert list(cases) == BAD_CASES
    argv, must_mention = cases[case]
    assert main(argv) == 2
    out = capsys.readouterr()
    assert out.out == ""
    lines = out.err.splitlines()
    assert len(lines) == 1, out.err
    assert lines[0].startswith("drsc: error: ")
    assert "Traceback" not in out.err
    assert must_mention in lines[0]


# --------------------------------------------------------------------------- reproduce


def _summary(path, label, **values):
    base = dict.fromkeys(SUMMARY_KEYS - {"scenario", "controller", "k"}, 0.0)
    base.update(scenario=path, label=label, controller=label.split()[0], k=None, fault=None, duration_s=3.0)
    base.update(final_positions_mm=[0.0, 0.0], max_abs_command_v=1.0)
    base.update(values)
    return base


def _passing_summaries():
    """Made-up numbers that meet every target, in both variants."""
    out = [
        _summary("path1", "independent", max_sync_error_mm=1.0),
        _summary("path1", "master-slave", max_sync_error_mm=0.8),
        _summary("path2", "independent", max_sync_error_mm=7.0, final_sync_error_mm=6.0),
        _summary("path2", "master-slave", max_sync_error_mm=5.0),
    ]
    for suffix in ("", reproduction.PAPER_LAW):
        for k, err, tau in ((0.25, 0.3, 0.1), (1.0, 0.2, 0.2), (4.0, 0.05, 0.4)):
            out.append(_summary("path1", f"drsc k={k:g}{suffix}", max_sync_error_mm=err, final_delay_s=tau))
        out.append(_summary("path2", f"drsc k=4{suffix}", max_sync_error_mm=0.12, final_delay_rate=1.0))
    return out


def test_targets_are_computed_from_the_numbers():
    passing = _passing_summaries()
    assert [ok for _, _, ok in reproduction.targets(passing)] == [True] * 6 + [None, True]

    worse = copy.deepcopy(passing)
    for s in worse:
        if (s["scenario"], s["label"]) == ("path1", "drsc k=4" + reproduction.PAPER_LAW):
            s["max_sync_error_mm"] = 0.5  # > 0.1 x independent, and no longer below k=1
    assert [ok for _, _, ok in reproduction.targets(worse)] == [True] * 6 + [None, True]  # default runs unchanged
    verdicts = {name: ok for name, _, ok in reproduction.targets(worse, paper_law=True)}
    assert verdicts["Path1: DRSC k=4 max error <= 0.1 x independent"] is False
    assert verdicts["Path1: error falls and delay grows as k rises (0.25, 1, 4)"] is False
    assert verdicts["Path1: master/slave max error < independent"] is True

    text = reproduction.report_markdown(worse)
    assert text.count("FAIL") == 2
    assert "| Path1 DRSC k=4: max sync error | 0.06 mm | 0.05 mm | 0.5 mm |" in text


def test_paper_law_case_sets_the_raw_law_without_touching_the_input():
    data = scenario.load("path1")
    before = copy.deepcopy(data)
    resolved = runs.resolve_case(data, paper_law=True, controller="drsc", k=1.0)
    assert resolved["controller"]["chi_filter_s"] == 0.0
    assert resolved["controller"]["deadband_mm"] == 0.0
    assert resolved["controller"]["k"] == 1.0
    assert data == before


def test_reproduce_writes_figures_summary_and_report(tmp_path, capsys, monkeypatch):
    # the full 3 s runs take a few seconds; 0.5 s covers the start of every move
    monkeypatch.setattr(reproduction, "reproduce", functools.partial(reproduction.reproduce, duration_s=0.5))
    out_dir = tmp_path / "results"
    assert main(["reproduce", "--out", str(out_dir)]) == 0
    err = capsys.readouterr().err
    n = len(reproduction.CASES)
    assert n == 12
    steps = len(reproduction.step_names())  # the runs, then the trade study's 20 studies, numbered together
    assert steps == 32
    assert sum(line.startswith("[") for line in err.splitlines()) == steps
    assert f"[ 1/{steps}]" in err and f"[{n}/{steps}]" in err and f"[{steps}/{steps}]" in err

    assert sorted(p.name for p in out_dir.glob("*.png")) == sorted(reproduction.FIGURES)
    summaries = json.loads((out_dir / "summary.json").read_text())
    assert [(s["scenario"], s["label"]) for s in summaries] == [(c.scenario, c.label) for c in reproduction.CASES]
    assert "drsc k=4 (paper law, unfiltered)" in {s["label"] for s in summaries}
    assert all(s["duration_s"] == 0.5 for s in summaries)

    text = (out_dir / "report.md").read_text()
    assert "| case | paper | this package (default) | this package (paper law) |" in text
    for case, paper, *_ in reproduction.PAPER_ROWS:
        assert f"| {case} | {paper} |" in text
    for name, _, _ in reproduction.targets(summaries):
        assert f"| {name} |" in text
    assert text.endswith("## Why the numbers differ\n\nSee docs/calibration.md.\n")


# --------------------------------------------------------------------------- entry points


def test_installed_entry_points():
    drsc = shutil.which("drsc")
    if drsc is None:
        pytest.skip("the drsc script is not installed (pip install -e .)")
    env = dict(os.environ)
    done = subprocess.run([drsc, "simulate", "path1", *SHORT, "--json"], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert SUMMARY_KEYS <= set(json.loads(done.stdout))

    bad = subprocess.run([drsc, "simulate", "path1", "--k", "-1"], capture_output=True, text=True, env=env)
    assert bad.returncode == 2
    assert bad.stdout == "" and bad.stderr.startswith("drsc: error: ") and len(bad.stderr.splitlines()) == 1

    module = subprocess.run([sys.executable, "-m", "drsc_rt.cli", "scenario", "list"], capture_output=True, text=True)
    assert module.returncode == 0 and module.stdout.split()[0] == scenario.builtin_names()[0]


# ----------------------------------------------------------------- one vocabulary (issue 18 item 10)


def test_renamed_options_keep_their_old_spelling_hidden(capsys):
    main(["simulate", "--help"])
    help_text = capsys.readouterr().out
    assert "--deadband-mm MM" in help_text and "--master-axis AXIS" in help_text
    assert "--deadband " not in help_text and "--master " not in help_text
    new = main(["simulate", "path1", "--deadband-mm", "0.1", "--master-axis", "1", "--duration", "0.5", "--json"])
    new_out = capsys.readouterr().out
    old = main(["simulate", "path1", "--deadband", "0.1", "--master", "1", "--duration", "0.5", "--json"])
    assert new == old == 0 and capsys.readouterr().out == new_out
    main(["sweep", "--help"])
    assert "--settle-tolerance-mm MM" in capsys.readouterr().out


def test_scenario_list_json_and_busload_short_bitrate(capsys):
    assert main(["scenario", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {"path1", "path2", "path1_learned"} <= {r["name"] for r in rows} and all(r["description"] for r in rows)
    assert main(["hil", "busload", "-b", "500000", "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert main(["hil", "busload", "--bitrate", "500000", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == a and a["bitrate_bit_s"] == 500000 and a["percent"] > 0


@pytest.mark.parametrize(
    "argv,imports_can",
    [(["simulate", "--help"], False), (["--help"], False), (["hil", "run", "--help"], True)],
)
def test_only_drsc_hil_imports_python_can_for_its_parser(argv, imports_can):
    """python-can's import is most of a ``--help``'s time; only ``drsc hil``'s bus options need it."""
    code = (
        "import contextlib, io, sys\nfrom drsc_rt.cli import main\n"
        f"with contextlib.redirect_stdout(io.StringIO()) as out:\n    rc = main({argv!r})\n"
        "print(rc, 'can' in sys.modules, len(out.getvalue()) > 200)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["0", str(imports_can), "True"]
