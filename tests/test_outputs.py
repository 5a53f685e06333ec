"""What ``drsc simulate --out`` writes: CSV columns and their units, ``SimResult.to_pandas()``, figures by mode.

The pressure columns are absolute (``pa{i}_bar_abs``) while a scenario's
pressures are gauge; a test proves the CSV's are absolute from a stalled
axis's chamber pressures against its supply and tank, not from their names.
"""

from __future__ import annotations

import dataclasses
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from drsc_rt import runs, scenario
from drsc_rt.cli import main
from drsc_rt.output import files as output_files
from drsc_rt.output import run as output_run
from drsc_rt.simulation import timeseries_columns
from plant.layout import P_AMBIENT_PA

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--duration", "0.2"]  # s: the move starts at 0.1 s

MAGIC = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-", "svg": b"<?xml"}

ALWAYS = {"positions", "sync_error", "commands", "delta_x", "pressures"}
BY_MODE = {
    "drsc": ALWAYS | {"references", "tau_l"},
    "master-slave": ALWAYS | {"references"},  # the slaves follow the master: their x_ref is not x_ref(t)
    "independent": ALWAYS,  # every x_ref_i is x_ref(t), and tau = 0: no references or tau_l figure
}


@pytest.fixture(scope="module")
def run():
    """A short path1 DRSC run (result, summary)."""
    resolved = runs.resolve_case(scenario.load("path1"), duration_s=0.2)
    return runs.run_case(resolved)


def _templates(n_axes: int = 1) -> list[str]:
    """The CSV column names with the axis number written as {i}: x{i}_mm, ..."""
    return [re.sub(r"^([a-z_]+?)1_", r"\1{i}_", c) for c in timeseries_columns(n_axes)]


# --------------------------------------------------------------------------- CSV columns


def test_every_column_name_carries_its_unit():
    cols = timeseries_columns(3)
    assert len(cols) == 1 + 3 * 6 + 5 and len(set(cols)) == len(cols)
    assert output_files.csv_columns(3) == cols
    for name in cols:
        assert name == "fault" or re.search(r"_(mm|v|s|bar_abs)$", name), name
    assert [c for c in cols if "bar" in c] == [f"p{c}{i}_bar_abs" for i in (1, 2, 3) for c in "ab"]


def test_readme_and_docstring_document_every_column():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    templates = _templates()
    assert "x{i}_mm" in templates and "pa{i}_bar_abs" in templates
    for name in templates:
        assert re.search(rf"^\| `{re.escape(name)}` \|", readme, re.M), f"README's CSV table lacks {name}"
        assert re.search(rf"^    {re.escape(name)} ", output_files.__doc__, re.M), f"report's docstring lacks {name}"
    assert "gauge" in readme and "absolute" in readme


def test_pressures_are_absolute_by_the_stalled_axis(tmp_path):
    """Path 2, independent axes: axis 2 stalls against the environment with its command saturated (5 V).

    Then chamber A is open to the 60 bar gauge supply and holds the stall
    with almost no flow, and chamber B drains to the 0 bar gauge tank: their
    absolute pressures lie just below 61.325 bar and just above 1.01325 bar.
    Gauge values would be 1.325 bar lower and fail both bounds.
    """
    resolved = runs.resolve_case(scenario.load("path2"), controller="independent", duration_s=1.5)
    result, _ = runs.run_case(resolved)
    assert result.command_v[-200:, 1].min() > 4.99  # stalled, saturated (5 V), for the last 0.2 s
    data = np.genfromtxt(output_files.write_timeseries(result, tmp_path / "timeseries.csv"), delimiter=",", names=True)
    table = resolved["plant"]["axis2"]
    ambient_bar = P_AMBIENT_PA / 1e5
    supply_abs = table["supply_pressure_bar"] + ambient_bar
    tank_abs = table["tank_pressure_bar"] + ambient_bar
    pa, pb = data["pa2_bar_abs"][-200:], data["pb2_bar_abs"][-200:]
    assert (pa <= supply_abs).all() and (pa > table["supply_pressure_bar"] + 0.5).all()  # measured 60.99
    assert (pb >= tank_abs).all() and (pb < tank_abs + 0.5).all()  # measured 1.13
    for name in ("pa1_bar_abs", "pb1_bar_abs", "pa2_bar_abs", "pb2_bar_abs"):
        assert data[name].min() >= resolved["plant"]["axis1"]["pressure_floor_bar_abs"]  # the floor is absolute too


def test_csv_holds_what_as_columns_holds(run, tmp_path):
    result, _ = run
    cols = result.as_columns()
    assert list(cols) == output_files.csv_columns(2)
    path = output_files.write_timeseries(result, tmp_path / "timeseries.csv")
    data = np.genfromtxt(path, delimiter=",", names=True)
    for name, values in cols.items():
        np.testing.assert_allclose(data[name], values, rtol=1e-11, atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(cols["pa2_bar_abs"], result.pa_pa[:, 1] / 1e5)


# --------------------------------------------------------------------------- pandas


def test_to_pandas_is_the_csv_table(run, tmp_path):
    pd = pytest.importorskip("pandas")
    result, _ = run
    df = result.to_pandas()
    assert list(df.columns) == output_files.csv_columns(2)
    assert len(df) == len(result.t_s) == 200
    assert df["fault"].dtype == np.int64 and df["x1_mm"].dtype == np.float64
    from_csv = pd.read_csv(output_files.write_timeseries(result, tmp_path / "timeseries.csv"))
    pd.testing.assert_frame_equal(from_csv, df, check_exact=False, rtol=1e-11, atol=1e-12)


def test_to_pandas_without_pandas_names_it_in_one_line(run, monkeypatch):
    result, _ = run
    monkeypatch.setitem(sys.modules, "pandas", None)  # makes `import pandas` raise ImportError
    with pytest.raises(ImportError) as info:
        result.to_pandas()
    message = str(info.value)
    assert "pandas" in message and "drsc_rt[study]" in message and "\n" not in message
    assert info.value.__cause__ is None and info.value.__suppress_context__


# --------------------------------------------------------------------------- figures


def _figures(folder: Path, fmt: str) -> set[str]:
    return {p.stem for p in folder.glob(f"*.{fmt}")}


@pytest.mark.parametrize("mode", list(BY_MODE))
def test_figures_by_mode(mode, tmp_path, capsys):
    out = tmp_path / mode
    assert main(["simulate", "path1", *SHORT, "--controller", mode, "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    assert _figures(out, "png") == BY_MODE[mode]
    assert {p.name for p in out.iterdir()} == {f"{n}.png" for n in BY_MODE[mode]} | {"timeseries.csv", "summary.json"}


@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_format_option_writes_that_format(fmt, tmp_path, capsys):
    out = tmp_path / fmt
    assert main(["simulate", "path1", *SHORT, "--out", str(out), "--format", fmt, "--json"]) == 0
    capsys.readouterr()
    assert _figures(out, fmt) == BY_MODE["drsc"]
    others = {p.name for p in out.iterdir()} - {f"{n}.{fmt}" for n in BY_MODE["drsc"]}
    assert others == {"timeseries.csv", "summary.json"}  # no figure in another format
    for name in BY_MODE["drsc"]:
        head = (out / f"{name}.{fmt}").read_bytes()[:400]
        assert head.startswith(MAGIC[fmt]), name
        if fmt == "svg":
            assert b"<svg" in head


def test_unknown_format_is_refused_before_any_work(tmp_path, capsys):
    assert main(["simulate", "path1", *SHORT, "--out", str(tmp_path / "a"), "--format", "jpg"]) == 2
    assert "jpg" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() or not any((tmp_path / "a").iterdir())


def test_svg_and_pdf_bytes_depend_on_the_run_only(run, tmp_path):
    result, summary = run
    for fmt in ("svg", "pdf"):
        a, b = tmp_path / f"{fmt}_a", tmp_path / f"{fmt}_b"
        a.mkdir()
        b.mkdir()
        output_run.write_run(result, summary, a, fmt=fmt)
        output_run.write_run(result, summary, b, fmt=fmt)
        assert (a / f"tau_l.{fmt}").read_bytes() == (b / f"tau_l.{fmt}").read_bytes(), fmt


def test_no_pressure_figure_when_the_pressures_are_unknown(run, tmp_path):
    result, summary = run
    nan = np.full_like(result.pa_pa, np.nan)  # as in a HIL run: the pressures stay in the drives
    blind = dataclasses.replace(result, pa_pa=nan, pb_pa=nan.copy())
    assert "pressures" not in output_run.run_figures(blind, "drsc")
    paths = output_run.write_run(blind, summary, tmp_path)
    assert not (tmp_path / "pressures.png").exists()
    assert {p.stem for p in paths if p.suffix == ".png"} == BY_MODE["drsc"] - {"pressures"}
    data = np.genfromtxt(tmp_path / "timeseries.csv", delimiter=",", names=True)
    assert np.isnan(data["pa1_bar_abs"]).all()
