"""The trade study of ``drsc reproduce`` (issue 11, item 5): a small one (few trials, short runs, serial)
whose table has a row per path and controller, and whose every listed point is on its front and feasible."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("optuna")
pytest.importorskip("matplotlib")

from drsc_rt import report  # noqa: E402
from drsc_rt.study import tune  # noqa: E402
from drsc_rt.study.backends import SerialBackend  # noqa: E402

TRIALS = 8
DURATION_S = 1.5  # path1's and path2's moves settle well before (path2's stall aside)


@pytest.fixture(scope="module")
def study():
    return report.trade_study(TRIALS, duration_s=DURATION_S, backend=SerialBackend())


def test_every_set_path_and_controller_is_studied(study):
    assert list(study["sets"]) == ["nominal", "robust"]
    assert study["robust_pct"] == 20.0 and study["robust_samples"] == report.TRADE_ROBUST_SAMPLES
    for set_name, paths in study["sets"].items():
        assert list(paths) == list(report.TRADE_PATHS)
        for controllers in paths.values():
            assert list(controllers) == list(report.TRADE_CONTROLLERS)
            for controller, c in controllers.items():
                assert c["trials"] == TRIALS
                assert c["runs_per_trial"] == (1 if set_name == "nominal" else 1 + report.TRADE_ROBUST_SAMPLES)
                assert c["params"] == list(tune.DEFAULT_PARAMS[controller])
                labels = [r["label"] for r in c["references"]]
                assert labels == (["defaults"] + [f"paper k = {k:g}" for k in tune.PAPER_GAINS]) * (
                    controller == "drsc"
                ) or labels == ["defaults"]


def test_each_listed_point_is_on_its_front_feasible_and_within_its_limit(study):
    listed = fronts = 0
    for paths in study["sets"].values():
        for controllers in paths.values():
            for c in controllers.values():
                front = c["front"]
                fronts += bool(front)
                pairs = [(p["error_mm"], p["added_time_s"]) for p in front]
                assert all(p["feasible"] for p in front)
                assert sorted(tune.pareto_front(pairs)) == list(range(len(front)))  # non-dominated
                assert set(c["best_within"]) == {f"{lim:g}" for lim in report.TRADE_LIMITS_S}
                for lim in report.TRADE_LIMITS_S:
                    best = c["best_within"][f"{lim:g}"]
                    ok = [p for p in front if p["added_time_s"] <= lim + 1e-12]
                    if best is None:
                        assert not ok
                        continue
                    listed += 1
                    assert best in front and best["feasible"] and best["added_time_s"] <= lim + 1e-12
                    assert best["error_mm"] == min(p["error_mm"] for p in ok)
    # 8 short trials seldom reach an added time of 0.5 s: the table may be all '-', the fronts are not empty
    assert fronts > 0, "no feasible point in any study"
    print(f"{listed} points listed, {fronts} fronts")


def test_the_table_has_a_row_per_path_and_controller_and_the_paper_gains(study):
    text = report.trade_markdown(study)
    assert text.startswith("## Trade study: tuned Pareto fronts\n")
    for set_name in ("Nominal plant", "Robust: nominal plant and 8 Monte Carlo variants of +/-20 %"):
        assert f"### {set_name}" in text
    header = "| path | controller | added time <= 0.1 s | added time <= 0.2 s | added time <= 0.5 s |"
    assert text.count(header) == 2
    for paths in study["sets"].values():
        for path, controllers in paths.items():
            for controller, c in controllers.items():
                cells = [report._cell(c["best_within"][f"{lim:g}"]) for lim in report.TRADE_LIMITS_S]
                assert f"| {path} | {controller} (tuned) | {' | '.join(cells)} | {len(c['front'])} |" in text
            for k in tune.PAPER_GAINS:
                assert f"| {path} | drsc paper k = {k:g} |" in text
    rows = [line for line in text.splitlines() if line.startswith("| path |")]
    assert len(rows) == 2


def test_reproduce_writes_the_figure_the_json_and_the_section(tmp_path, study, monkeypatch):
    monkeypatch.setattr(report, "run_reproduction", _fake_runs(tmp_path))
    monkeypatch.setattr(report, "trade_study", lambda *a, **k: study)
    monkeypatch.setattr(report, "reproduction_figures", lambda runs, folder: [])
    monkeypatch.setattr(report, "report_markdown", lambda s, trade=None: report.trade_markdown(trade))
    report.reproduce(tmp_path / "out", duration_s=0.5)
    out = tmp_path / "out"
    assert (out / report.TRADE_FIGURE).stat().st_size > 0
    assert json.loads((out / report.TRADE_JSON).read_text())["sets"].keys() == study["sets"].keys()
    assert (out / "report.md").read_text() == report.trade_markdown(study)


def _fake_runs(tmp_path):
    def run(duration_s, progress, summaries):
        summaries.append({"scenario": "path1", "label": "independent", "fault": None})
        return {}, summaries

    return run
