"""The tuner (issue 11, item 4): a front that is non-dominated and reproducible, TOMLs that run unchanged,
a robust study on a small Monte Carlo set, bad input refused before any run.

A study here is path1 with 16 trials of 2 parameters (about 0.3 s of runs).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from drsc_rt import scenario as S
from drsc_rt.cli import main
from drsc_rt.errors import ConfigError
from drsc_rt.study import _worker, engine, tune

pytest.importorskip("optuna")

SMALL = ["tune", "path1", "--controller", "drsc", "--params", "k,deadband_mm", "--trials", "16", "--workers", "1"]


def _pairwise_non_dominated(points: list[tuple[float, float]]) -> bool:
    return not any(tune.dominates(a, b) for a in points for b in points if a is not b)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """``drsc tune`` of SMALL with --out: (exit status, front.json, folder)."""
    out = tmp_path_factory.mktemp("tune")
    rc = main([*SMALL, "--out", str(out), "--json"])
    return rc, json.loads((out / "front.json").read_text()), out


def test_the_front_is_non_dominated_and_feasible(study):
    rc, front_json, out = study
    assert rc == 0
    front = front_json["front"]
    assert front and front_json["trials"] == 16
    points = [(t["error_mm"], t["added_time_s"]) for t in front]
    assert _pairwise_non_dominated(points)
    assert all(t["feasible"] and t["max_saturated_time_s"] <= front_json["saturation_limit_s"] for t in front)
    # every feasible trial is dominated by, or equal to, a front point: the front is the whole front
    trials = (out / "trials.csv").read_text().splitlines()[1:]
    assert len(trials) == 16
    for line in trials:
        cells = line.split(",")
        if cells[7] == "True":
            p = (float(cells[3]), float(cells[4]))
            assert any(tune.dominates(f, p) or f == p for f in points)
    labels = [r["label"] for r in front_json["references"]]
    assert labels == ["defaults", "paper k = 0.25", "paper k = 1", "paper k = 4"]
    assert (out / "front.png").stat().st_size > 10_000
    assert (out / "front.csv").read_text().count("\n") == len(front) + 1


def test_every_front_toml_reproduces_its_figures_with_drsc_simulate(study, capsys):
    _, front_json, out = study
    capsys.readouterr()
    for point in front_json["front"]:
        rc = main(["simulate", str(out / point["toml"]), "--json"])
        summary = json.loads(capsys.readouterr().out)
        assert rc == 0
        assert summary["max_sync_error_mm"] == point["error_mm"] == point["nominal"]["max_sync_error_mm"]
        assert summary["added_time_s"] == point["added_time_s"] == point["nominal"]["added_time_s"]
        data = S.load(str(out / point["toml"]))
        assert data["controller"]["k"] == point["params"]["k"]
        assert data["controller"]["deadband_mm"] == point["params"]["deadband_mm"]


def test_the_references_are_the_scenario_and_the_paper(study):
    _, front_json, _ = study
    runs = engine.evaluate("path1", [{}, {"controller.k": 0.25}, {"controller.k": 1.0}, {"controller.k": 4.0}])
    for ref, row in zip(front_json["references"], runs, strict=True):
        assert ref["error_mm"] == row["max_sync_error_mm"] and ref["added_time_s"] == row["added_time_s"]


def test_a_seed_gives_the_same_study_and_another_seed_another():
    params = tune.parse_params("k,deadband_mm", "drsc")

    def front(seed):
        r = tune.Tuner("path1", controller="drsc", params=params, trials=16, seed=seed).run()
        return [(t["params"], t["error_mm"], t["added_time_s"]) for t in r["front"]]

    assert front(3) == front(3)
    assert front(3) != front(4)


def test_pareto_front_and_hypervolume_by_hand():
    points = [(1.0, 5.0), (2.0, 2.0), (3.0, 1.0), (2.5, 2.5), (1.0, 5.0), (4.0, 4.0)]
    assert tune.pareto_front(points) == [0, 1, 2]  # (1,5), (2,2), (3,1); the copy of (1,5) not again
    # against (5, 6): (5-1)(6-5) + (5-2)(5-2) + (5-3)(2-1) = 4 + 9 + 2
    assert tune.hypervolume(points, (5.0, 6.0)) == pytest.approx(15.0)
    assert tune.hypervolume([(6.0, 1.0)], (5.0, 6.0)) == 0.0


def test_saturated_time_is_the_samples_at_the_limit():
    resolved = S.resolve(S.apply_overrides(S.load("path1"), controller="master-slave"))
    result = S.simulate(resolved)
    limit = resolved["controller"]["axis1"]["command_max_v"]
    at = (abs(result.command_v) >= limit).any(axis=1).sum() * resolved["scenario"]["dt_s"]
    assert at > 0  # master-slave path1 saturates briefly (10 ms)
    assert _worker.saturated_time_s(result) == pytest.approx(at)
    rows = engine.evaluate(resolved, [{}], extra=("saturated_time_s",))
    assert rows[0]["saturated_time_s"] == _worker.saturated_time_s(result)
    assert "saturated_time_s" not in engine.evaluate(resolved, [{}])[0]  # a sweep's rows are unchanged


def test_robust_tuning_on_a_small_monte_carlo_set():
    params = tune.parse_params("k", "drsc")
    tuner = tune.Tuner("path1", controller="drsc", params=params, trials=8, seed=1, robust_pct=10, robust_samples=4)
    assert len(tuner.variants) == 5 and tuner.variants[0] == {}
    keys = set(tuner.variants[1])
    assert keys == {f"plant.axis{i}.{k}" for i in (1, 2) for k in tune.ROBUST_PLANT_KEYS}
    nominal = S.resolve(S.load("path1"))
    for v in tuner.variants[1:]:
        for key, value in v.items():
            base = nominal["plant"][key.split(".")[1]][key.split(".")[2]]
            assert abs(value - base) <= 0.1 * abs(base) + 1e-15
    result = tuner.run()
    assert result["runs_per_trial"] == 5 and result["robust_quantile"] == 0.95
    # the objective is the 95th percentile over the set: recompute one trial from its five runs
    t = result["front"][0]
    runs = engine.evaluate(nominal, [tuner._assignment(t["params"], v) for v in tuner.variants])
    errors = [r["max_sync_error_mm"] for r in runs]
    import numpy as np

    assert t["error_mm"] == pytest.approx(float(np.quantile(errors, 0.95)), rel=0, abs=0)
    assert min(errors) <= t["error_mm"] <= max(errors)
    assert t["nominal"]["max_sync_error_mm"] == errors[0]
    assert _pairwise_non_dominated([(p["error_mm"], p["added_time_s"]) for p in result["front"]])
    # the same set for every trial: a second tuner with the same seed draws the same variants
    again = tune.Tuner("path1", controller="drsc", params=params, trials=8, seed=1, robust_pct=10, robust_samples=4)
    assert again.variants == tuner.variants


def test_storage_keeps_the_trials(tmp_path):
    db = f"sqlite:///{tmp_path / 'study.db'}"
    params = tune.parse_params("k", "drsc")
    tuner = tune.Tuner("path1", controller="drsc", params=params, trials=4, storage=db)
    tuner.run()
    import optuna

    loaded = optuna.load_study(study_name=tuner.study_name, storage=db)
    assert len(loaded.trials) == 4


def test_a_resumed_study_says_so_and_its_outputs_cover_every_trial(tmp_path):
    db = f"sqlite:///{tmp_path / 'study.db'}"
    params = tune.parse_params("k", "drsc")
    first = tune.Tuner("path1", controller="drsc", params=params, trials=4, batch=2, storage=db).run()
    seen = []
    second_tuner = tune.Tuner("path1", controller="drsc", params=params, trials=3, batch=2, storage=db)
    second = second_tuner.run(on_resume=lambda name, n: seen.append((name, n)))
    assert seen == [(second_tuner.study_name, 4)]
    assert (second["trials"], second["trials_resumed"], second["trials_run"]) == (7, 4, 3)
    numbers = [t["trial"] for t in second["all_trials"]]
    assert numbers == sorted(set(numbers)) and len(numbers) == 7
    first_points = {t["trial"]: (t["params"], t["error_mm"]) for t in first["all_trials"]}
    assert {t["trial"]: (t["params"], t["error_mm"]) for t in second["all_trials"][:4]} == first_points
    (tmp_path / "out").mkdir()
    files = tune.write_outputs(second_tuner, second, tmp_path / "out")
    assert "trials.csv" in [p.name for p in files]
    assert len((tmp_path / "out" / "trials.csv").read_text().splitlines()) == 1 + 7  # header + every trial


@pytest.mark.parametrize("at_tell", [3, 4])  # the signal while the second batch is told: before / after its first
def test_a_signal_while_a_batch_is_told_keeps_the_whole_batch(tmp_path, monkeypatch, at_tell):
    import optuna

    db = f"sqlite:///{tmp_path / 'study.db'}"
    real_tell, calls = optuna.Study.tell, []

    def tell(self, trial, values=None, state=None, **kw):
        calls.append(state)
        out = real_tell(self, trial, values, state=state, **kw)
        if len(calls) == at_tell:  # Ctrl-C lands here: the evaluation of the batch had finished
            raise KeyboardInterrupt
        return out

    monkeypatch.setattr(optuna.Study, "tell", tell)
    tuner = tune.Tuner("path1", controller="drsc", params=tune.parse_params("k", "drsc"), trials=6, batch=2, storage=db)
    with pytest.raises(KeyboardInterrupt) as info:
        tuner.run()
    result = info.value.result
    assert result["interrupted"] and (result["trials"], result["trials_run"], result["trials_planned"]) == (4, 4, 6)
    assert [t["trial"] for t in result["all_trials"]] == [0, 1, 2, 3]
    monkeypatch.setattr(optuna.Study, "tell", real_tell)
    states = [t.state for t in optuna.load_study(study_name=tuner.study_name, storage=db).trials]
    assert states == [optuna.trial.TrialState.COMPLETE] * 4  # none left RUNNING, none told twice


def test_the_default_study_name_differs_between_rigs_of_the_same_name():
    params = tune.parse_params("k", "drsc")
    base = S.load("path1")
    rig = S.load("path1")
    rig["plant"]["axis2"]["moving_mass_kg"] = 1.25 * 18.0
    a = tune.Tuner(base, controller="drsc", params=params, trials=1)
    b = tune.Tuner(rig, controller="drsc", params=params, trials=1)
    again = tune.Tuner(S.load("path1"), controller="drsc", params=params, trials=7, seed=3)
    assert a.base["scenario"]["name"] == b.base["scenario"]["name"]
    assert a.study_name != b.study_name and a.study_name == again.study_name  # more trials resume, rigs do not
    assert a.study_name.startswith("drsc-tune-path1-drsc-")
    named = tune.Tuner(base, controller="drsc", params=params, trials=1, study_name="press-3")
    assert named.study_name == "press-3"


@pytest.mark.parametrize(
    ("text", "controller", "needle"),
    [
        ("k,k", "drsc", "twice"),
        ("", "drsc", "empty name"),
        ("k,", "drsc", "empty name"),
        ("frob", "drsc", "no default range"),
        ("k=1:0", "drsc", "LO < HI"),
        ("k=log:0:1", "drsc", "LO > 0"),
        ("k=1:x", "drsc", "not a number"),
        ("k=1:nan", "drsc", "finite"),
        ("k=1:2:3", "drsc", "LO:HI"),
        ("k", "master-slave", "only in the drsc"),
        ("a b", "drsc", r"not a \[controller\] key"),
    ],
)
def test_bad_params_are_refused(text, controller, needle):
    with pytest.raises(ConfigError, match=needle):
        tune.parse_params(text, controller)


def test_bad_ranges_and_names_against_the_scenario_are_refused_before_any_run(monkeypatch):
    def no_run(*a, **k):
        raise AssertionError("a run started")

    monkeypatch.setattr(_worker, "run_batch", no_run)
    cases = [
        ("k=-1:1", None, "controller.k"),
        ("axis.kp_per_s=1:1e9", None, "kp_per_s"),
        ("frob=0:1", None, "not a key"),
        ("mode=0:1", None, "not a number"),
        ("axis.gain_schedule=0:1", None, "not a number"),
        ("k", 500, "pct"),
    ]
    for text, robust, needle in cases:
        with pytest.raises(ConfigError, match=needle):
            if robust is not None:
                tune.parse_robust(f"pct:{robust}")
            tune.Tuner("path1", controller="drsc", params=tune.parse_params(text, "drsc"), trials=4)
    with pytest.raises(ConfigError, match="a plant variant"):  # +/- 100 %: a supply of a few bar holds no rest
        tune.Tuner("path1", controller="drsc", params=tune.parse_params("k", "drsc"), trials=4, robust_pct=100)
    with pytest.raises(ConfigError, match="sqlite"):
        tune.Tuner("path1", params=tune.parse_params("k", "drsc"), storage="postgres://x")
    with pytest.raises(ConfigError, match="does not exist"):
        tune.Tuner("path1", params=tune.parse_params("k", "drsc"), storage="sqlite:///no/such/dir/x.db")
    for text in ("normal:1:2", "1,2", "pct:0", "pct:x"):
        with pytest.raises(ConfigError, match="--robust"):
            tune.parse_robust(text)


def test_paper_gains_need_no_k_among_the_params():
    tuner = tune.Tuner("path1", controller="drsc", params=tune.parse_params("axis.ki_per_s2", "drsc"), trials=1)
    refs = dict(tuner.references())
    assert refs["paper k = 1"] == {"axis.ki_per_s2": 80.0, "k": 1.0}
    assert tuner._assignment(refs["paper k = 1"], {})["controller.k"] == 1.0
    assert math.isclose(tuner.move_s, 0.4) and math.isclose(tuner.saturation_limit_s, 0.04)


def test_the_other_controllers_tune_the_inner_loop(tmp_path, capsys):
    rc = main(["tune", "path1", "--controller", "master-slave", "--trials", "4", "--workers", "1", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)
    assert [p["name"] for p in s["params"]] == ["axis.kp_per_s", "axis.ki_per_s2"]
    assert [r["label"] for r in s["references"]] == ["defaults"]
    assert Path(tmp_path).is_dir()


# --------------------------------------------------------------------------- the options beyond the paper (issue 12)

BEYOND = ("dob_hz", "valve_gain_memory_s", "delay_accel_limit_per_s", "slow_zone_rate")
COUPLING = ("cross_coupling_kp_per_s", "cross_coupling_ki_per_s2")


def test_cross_coupled_tunes_its_coupling_and_inner_gains(capsys):
    rc = main(["tune", "path1", "--controller", "cross-coupled", "--trials", "8", "--workers", "1", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)
    assert s["controller"] == "cross-coupled" and s["trials"] == 8
    assert [p["name"] for p in s["params"]] == list(tune.DEFAULT_PARAMS["cross-coupled"])
    assert [p["name"] for p in s["params"]][:2] == list(COUPLING)
    assert [r["label"] for r in s["references"]] == ["defaults"]  # no paper gains outside DRSC
    # the defaults are the scenario's coupling gains: the reference is the shipped scenario in that mode
    row = engine.evaluate("path1", [{"controller.mode": "cross-coupled"}])[0]
    assert s["references"][0]["error_mm"] == row["max_sync_error_mm"]


@pytest.mark.parametrize("name", [*BEYOND, *COUPLING])
def test_each_new_param_has_a_default_range_accepted_by_the_scenario(name):
    p = tune.PARAMS[name]
    assert p.lo < p.hi and (p.lo > 0 or not p.log) and p.reason and p.unit
    mode = p.modes[0] if p.modes else "independent"  # a mode it acts in
    (tp,) = tune.parse_params(name, mode)
    assert (tp.lo, tp.hi, tp.log) == (p.lo, p.hi, p.log)
    tuner = tune.Tuner("path1", controller=mode, params=[tp], trials=1)  # both ends built as variants: no error
    lo, hi = (tuner.scenario_of({name: end})["controller"][name] for end in (p.lo, p.hi))
    assert (lo, hi) == (p.lo, p.hi)


def test_the_new_params_act_only_where_they_act():
    assert tune.PARAMS["dob_hz"].modes is None  # inner loop: every mode
    for name in ("valve_gain_memory_s", "delay_accel_limit_per_s", "slow_zone_rate"):
        assert tune.PARAMS[name].drsc_only
        with pytest.raises(ConfigError, match="only in the drsc"):
            tune.parse_params(name, "cross-coupled") if name != "valve_gain_memory_s" else tune.Tuner(
                "path1", controller="cross-coupled", params=tune.parse_params(name, "cross-coupled"), trials=1
            )
    for name in COUPLING:
        with pytest.raises(ConfigError, match="only in the cross-coupled"):
            tune.parse_params(name, "drsc")
    # the valve-gain estimate also feeds load_feedforward, in every mode: tunable there with the switch on
    data = S.load("path1")
    data["controller"].update(mode="independent", load_feedforward=True, valve_gain_memory_s=0.1)
    tuner = tune.Tuner(data, params=tune.parse_params("valve_gain_memory_s", "independent"), trials=1)
    assert tuner.params[0].name == "valve_gain_memory_s"
    with pytest.raises(ConfigError, match="load_feedforward"):
        tune.Tuner("path1", controller="independent", params=tune.parse_params("valve_gain_memory_s", "independent"))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("dob_hz=0:1e5", "dob_hz"),  # above the field's 1e4 Hz
        ("dob_hz=-1:5", "dob_hz"),
        ("slow_zone_rate=0:1", "slow_zone_rate"),  # 0 is outside (0, 1]: the reference would stop for good
        ("slow_zone_rate=0.5:2", "slow_zone_rate"),
        ("valve_gain_memory_s=log:0.02:1e7", "valve_gain_memory_s"),
        ("delay_accel_limit_per_s=-5:10", "delay_accel_limit_per_s"),
        ("valve_gain_max=0.5:2", "valve_gain_max"),  # below its [1, 10]
    ],
)
def test_new_params_out_of_range_are_refused_before_any_run(text, needle, monkeypatch):
    def no_run(*a, **k):
        raise AssertionError("a run started")

    monkeypatch.setattr(_worker, "run_batch", no_run)
    with pytest.raises(ConfigError, match=f"--params {needle}=.*refused.*{needle}"):
        tune.Tuner("path1", controller="drsc", params=tune.parse_params(text, "drsc"), trials=4)


def test_cross_coupling_ranges_are_refused_out_of_range():
    for text in ("cross_coupling_kp_per_s=-1:10", "cross_coupling_ki_per_s2=0:1e8"):
        with pytest.raises(ConfigError, match="refused"):
            tune.Tuner("path1", controller="cross-coupled", params=tune.parse_params(text, "cross-coupled"))


def test_the_help_lists_every_default_range(capsys):
    assert main(["tune", "--help"]) == 0
    text = capsys.readouterr().out
    for name in tune.PARAMS:
        assert name in text, name
    assert "cross-coupled" in text


# ----------------------------------------------------------------- outputs a user can act on (issue 18 item 11)


def test_the_text_front_names_each_point_and_its_toml_carries_its_provenance(tmp_path, capsys):
    out = tmp_path / "tuned"
    argv = ["tune", "path1", "--params", "k,deadband_mm", "--trials", "8", "--batch", "4", "--workers", "1"]
    assert main([*argv, "--out", str(out)]) in (0, 1)
    text = capsys.readouterr().out
    front = json.loads((out / "front.json").read_text())
    rows = [ln.split() for ln in text.splitlines() if ln.startswith("  ") and "->" in ln and ln.split()[0].isdigit()]
    assert [(int(r[0]), int(r[1])) for r in rows] == [(i, t["trial"]) for i, t in enumerate(front["front"])]
    assert "front/point_NN.toml for point NN" in text
    for i, t in enumerate(front["front"]):
        path = out / f"front/point_{i:02d}.toml"
        head = path.read_text().splitlines()[:5]
        assert head[0].startswith(f"# drsc tune: point {i:02d} of {len(front['front'])} on the front")
        assert f"trial {t['trial']} of study '{front['study_name']}'" in head[0]
        assert f"max sync error {t['error_mm']:.6g} mm" in head[1]
        assert head[2] == f"# tuned: k = {t['params']['k']!r}, deadband_mm = {t['params']['deadband_mm']!r}"
        assert head[3] == "# command: drsc " + " ".join([*argv, "--out", str(out)])
        assert head[4].startswith("# drsc_rt ")
        loaded = S.resolve(S.load(str(path)))  # the header is a comment: the file still runs as a scenario
        assert loaded["controller"]["k"] == t["params"]["k"]


def test_values_piled_at_a_range_bound_are_reported():
    params = tune.parse_params("k=1:100,axis.kp_per_s=log:5:100", "drsc")
    front = [
        {"trial": 3, "params": {"k": 99.5, "axis.kp_per_s": 20.0}},  # k at 99.5 % of its range: upper
        {"trial": 7, "params": {"k": 50.0, "axis.kp_per_s": 5.2}},  # log range: 1.3 % of the way up: lower
        {"trial": 9, "params": {"k": 50.0, "axis.kp_per_s": 20.0}},  # nothing near a bound
    ]
    warned = tune.bound_warnings(params, front)
    assert [(w["point"], w["trial"], w["name"], w["bound"], w["bound_value"]) for w in warned] == [
        (0, 3, "k", "upper", 100.0),
        (1, 7, "axis.kp_per_s", "lower", 5.0),
    ]


def test_paper_reference_points_only_for_the_papers_rigs():
    params = tune.parse_params("k", "drsc")
    labels = [label for label, _ in tune.Tuner("path1", controller="drsc", params=params, trials=1).references()]
    assert labels == ["defaults", "paper k = 0.25", "paper k = 1", "paper k = 4"]
    rig = S.load("path1")
    rig["plant"]["axis2"]["moving_mass_kg"] = 22.5  # a rig of the user's, still named path1
    labels = [label for label, _ in tune.Tuner(rig, controller="drsc", params=params, trials=1).references()]
    assert labels == ["defaults"]
