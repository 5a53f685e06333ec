"""The trade study of ``drsc reproduce`` (issue 11, item 5) and its section beyond the paper (issue 12, item 5):
a small one (few trials, short runs, serial) whose tables have a row per path and controller, whose every listed
point is on its front and feasible, and whose DRSC+ points re-simulate to their figures."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("optuna")
pytest.importorskip("matplotlib")

from drsc_rt import runs, scenario  # noqa: E402
from drsc_rt.reproduce import paper as reproduction
from drsc_rt.reproduce import trade as trade_section
from drsc_rt.study import tune  # noqa: E402
from drsc_rt.study.backends import SerialBackend  # noqa: E402

TRIALS = 8
DURATION_S = 1.5  # path1's and path2's moves settle well before (path2's stall aside)


@pytest.fixture(scope="module")
def study():
    return trade_section.trade_study(TRIALS, duration_s=DURATION_S, backend=SerialBackend())


def test_every_set_path_and_controller_is_studied(study):
    assert list(study["sets"]) == ["nominal", "robust"]
    assert study["robust_pct"] == 20.0 and study["robust_samples"] == trade_section.TRADE_ROBUST_SAMPLES
    for set_name, paths in study["sets"].items():
        assert list(paths) == list(trade_section.TRADE_PATHS)
        for controllers in paths.values():
            assert list(controllers) == list(
                trade_section.STUDY_CONTROLLERS
            )  # the trade study's, then beyond the paper's
            for controller, c in controllers.items():
                assert c["trials"] == TRIALS  # the same budget for every controller
                assert c["runs_per_trial"] == (1 if set_name == "nominal" else 1 + trade_section.TRADE_ROBUST_SAMPLES)
                assert c["params"] == list(trade_section.trade_params(controller))
                if controller != trade_section.DRSC_PLUS:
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
                assert set(c["best_within"]) == {f"{lim:g}" for lim in trade_section.TRADE_LIMITS_S}
                for lim in trade_section.TRADE_LIMITS_S:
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
    text = trade_section.trade_markdown(study)
    assert text.startswith("## Trade study: tuned Pareto fronts\n")
    for set_name in ("Nominal plant", "Robust: nominal plant and 8 Monte Carlo variants of +/-20 %"):
        assert f"### {set_name}" in text
    header = "| path | controller | added time <= 0.1 s | added time <= 0.2 s | added time <= 0.5 s |"
    assert text.count(header) == 2
    for paths in trade_section.trade_view(study)["sets"].values():  # the paper's trade study: its three controllers
        for path, controllers in paths.items():
            assert list(controllers) == list(trade_section.TRADE_CONTROLLERS)
            for controller, c in controllers.items():
                cells = [trade_section._cell(c["best_within"][f"{lim:g}"]) for lim in trade_section.TRADE_LIMITS_S]
                assert f"| {path} | {controller} (tuned) | {' | '.join(cells)} | {len(c['front'])} |" in text
            for k in tune.PAPER_GAINS:
                assert f"| {path} | drsc paper k = {k:g} |" in text
    rows = [line for line in text.splitlines() if line.startswith("| path |")]
    assert len(rows) == 2


def test_reproduce_writes_the_figure_the_json_and_the_section(tmp_path, study, monkeypatch):
    monkeypatch.setattr(reproduction, "run_reproduction", _fake_runs(tmp_path))
    monkeypatch.setattr(reproduction, "trade_study", lambda *a, **k: study)
    monkeypatch.setattr(reproduction, "reproduction_figures", lambda runs, folder: [])
    monkeypatch.setattr(reproduction, "report_markdown", lambda s, trade=None: trade_section.trade_markdown(trade))
    reproduction.reproduce(tmp_path / "out", duration_s=0.5)
    out = tmp_path / "out"
    assert (out / trade_section.TRADE_FIGURE).stat().st_size > 0
    trade = json.loads((out / trade_section.TRADE_JSON).read_text())
    assert trade["sets"].keys() == study["sets"].keys()
    assert all(list(cs) == list(trade_section.TRADE_CONTROLLERS) for p in trade["sets"].values() for cs in p.values())
    assert (out / "report.md").read_text() == trade_section.trade_markdown(study)
    # beyond the paper: its figure, its JSON with every controller, a TOML per listed point
    assert (out / trade_section.BEYOND_FIGURE).stat().st_size > 0
    beyond = json.loads((out / trade_section.BEYOND_JSON).read_text())
    assert all(list(cs) == list(trade_section.BEYOND_CONTROLLERS) for p in beyond["sets"].values() for cs in p.values())
    assert beyond["drsc_plus"]["slow_zone"]["path1"]["from_mm"] == -30.0 - trade_section.SLOW_ZONE_MARGIN_MM
    names = sorted(beyond["points"].values())
    assert names and names == sorted(
        str(p.relative_to(out)) for p in (out / trade_section.BEYOND_POINTS).glob("*.toml")
    )


def test_the_beyond_the_paper_table_has_every_controller(study):
    text = trade_section.beyond_markdown(study)
    assert text.startswith("## Beyond the paper: every controller tuned with the same budget\n")
    header = (
        "| path | controller | added time <= 0.1 s | added time <= 0.2 s | added time <= 0.5 s "
        "| front | any trial | feasible trials |"
    )
    assert text.count(header) == 2  # nominal and robust
    for set_name, paths in study["sets"].items():
        for path, controllers in paths.items():
            for controller in trade_section.BEYOND_CONTROLLERS:
                c = controllers[controller]
                cells = " | ".join(
                    trade_section._cell(c["best_within"][f"{lim:g}"]) for lim in trade_section.TRADE_LIMITS_S
                )
                assert f"| {path} | {controller} | {cells} |" in text, (set_name, path, controller)
    rows = [line for line in text.splitlines() if line.startswith("| path |")]
    assert len(rows) == 2
    n_rows = sum(line.startswith("| path1 |") or line.startswith("| path2 |") for line in text.splitlines())
    assert n_rows == 2 * len(trade_section.TRADE_PATHS) * len(trade_section.BEYOND_CONTROLLERS)
    for key in ("sign_aware = true", "environment_contact_mm", *trade_section.DRSC_PLUS_PARAMS):
        assert key in text
    # the paper's trade-study section keeps its three controllers
    trade = trade_section.trade_markdown(study)
    assert "cross-coupled" not in trade and "drsc+" not in trade


def test_a_drsc_plus_front_point_re_simulates_to_its_figures(study, tmp_path, capsys):
    from drsc_rt.cli import main

    # seed 0 and 8 short trials give path1 DRSC+ a feasible point in both sets (a changed kernel may not)
    for set_name in study["sets"]:
        front = study["sets"][set_name]["path1"][trade_section.DRSC_PLUS]["front"]
        assert front, f"{set_name}: no DRSC+ front point on path1"
        point = front[0]
        resolved = trade_section.trade_point_scenario("path1", trade_section.DRSC_PLUS, point["params"], DURATION_S)
        c = resolved["controller"]
        assert c["mode"] == "drsc" and c["sign_aware"] is True
        assert c["slow_zone_from_mm"] == -30.0 - trade_section.SLOW_ZONE_MARGIN_MM  # path1's contact, minus the margin
        for name, value in point["params"].items():
            if name.startswith("axis."):
                assert all(a[name[5:]] == value for k, a in c.items() if k.startswith("axis"))
            else:
                assert c[name] == value
        toml = tmp_path / f"{set_name}.toml"
        toml.write_text(scenario.dumps(resolved))
        capsys.readouterr()
        assert main(["simulate", str(toml), "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
        nominal = point["nominal"]
        assert summary["max_sync_error_mm"] == nominal["max_sync_error_mm"]
        assert summary["added_time_s"] == nominal["added_time_s"]
        assert summary["final_delay_s"] == nominal["final_delay_s"]
        if set_name == "nominal":
            assert (point["error_mm"], point["added_time_s"]) == (nominal["max_sync_error_mm"], nominal["added_time_s"])


def test_drsc_plus_zone_comes_from_the_plant_contact():
    base, fixed = trade_section.trade_base("path1", trade_section.DRSC_PLUS)
    zone = trade_section.contact_zone(base)
    assert zone["contact_mm"] == min(a["environment_contact_mm"] for a in base["plant"].values()) == -30.0
    assert fixed == {
        "controller.mode": "drsc",
        "controller.sign_aware": True,
        "controller.slow_zone_from_mm": zone["from_mm"],
    }
    moved = scenario.load("path1")
    moved["plant"]["axis2"]["environment_contact_mm"] = -40.0  # the first contact of a rising path: the lower one
    assert trade_section.contact_zone(runs.resolve_case(moved))["from_mm"] == -40.0 - trade_section.SLOW_ZONE_MARGIN_MM
    short = scenario.load("path1")
    short["path"]["move"][0]["to_mm"] = -35.0  # never reaches -30 mm: no zone
    assert trade_section.contact_zone(runs.resolve_case(short))["from_mm"] is None
    assert "controller.slow_zone_from_mm" not in trade_section.trade_base("path1", "drsc")[1]


def _fake_runs(tmp_path):
    def run(duration_s, progress, summaries):
        summaries.append({"scenario": "path1", "label": "independent", "fault": None})
        return {}, summaries

    return run


def test_without_the_robust_set_both_sections_have_the_nominal_table_only():
    small = trade_section.trade_study(2, duration_s=DURATION_S, robust=False, backend=SerialBackend())
    assert list(small["sets"]) == ["nominal"] and small["robust_pct"] is None
    for text in (trade_section.trade_markdown(small), trade_section.beyond_markdown(small)):
        assert "### Nominal plant" in text and "### Robust" not in text
