"""drsc identify (issue 24): the grey-box fit recovers hidden plants; its limits; the plan; the CLI.

The identifiability checks build hidden plants (several parameters changed at once, 5 um sensor
noise, 1 um quantisation, 0.2 bar pressure noise added to the logged pressures), log the
excitation run of ``drsc identify plan`` through the same timeseries.csv a user gets, fit from the
nominal BASE, and require: every parameter the fit calls identified holds the hidden value inside
its 95 % interval; the parameters the plan is built to excite are identified; and the identified
scenario predicts a *different* run (path1's own path, another controller) of the hidden plant.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from drsc_rt import cli
from drsc_rt import scenario as S
from drsc_rt.errors import ConfigError
from drsc_rt.identify import fit as F
from drsc_rt.identify import logs, plan
from drsc_rt.output.files import write_timeseries

pytest.importorskip("scipy")

PRESSURE_NOISE_BAR = 0.2


def nominal_base() -> dict:
    """path1 as a new user types it: both axes Table 1's (no perturbation known)."""
    base = S.resolve(S.load("path1"))
    base["plant"]["axis2"] = dict(base["plant"]["axis1"])
    return base


def hidden_plant(changes: dict, noise_mm: float = 0.005) -> dict:
    hidden = copy.deepcopy(nominal_base())
    for key, value in changes.items():
        axis, name = key.split(".")
        hidden["plant"][axis][name] = value
    for table in hidden["plant"].values():
        table["sensor_noise_mm"] = noise_mm
        table["sensor_resolution_mm"] = 0.001
    return S.resolve(hidden)


def logged_run(resolved: dict, tmp_path, name: str, *, pressures: bool = True, seed: int = 1) -> logs.Log:
    """Simulate, write timeseries.csv as drsc simulate --out does, read it back; add transducer noise."""
    result = S.simulate(resolved)
    path = write_timeseries(result, tmp_path / f"{name}.csv")
    log = logs.read_csv(path)
    if pressures:
        rng = np.random.default_rng(seed)
        log.pa_bar_abs = log.pa_bar_abs + rng.normal(0.0, PRESSURE_NOISE_BAR, log.pa_bar_abs.shape)
        log.pb_bar_abs = log.pb_bar_abs + rng.normal(0.0, PRESSURE_NOISE_BAR, log.pb_bar_abs.shape)
    else:
        log.pa_bar_abs = log.pb_bar_abs = None
    return log


def true_inside(result: F.FitResult, hidden: dict) -> list[str]:
    """Every identified parameter whose hidden value lies outside its 95 % interval (should be none)."""
    bad = []
    for a in result.axes:
        for k in a.keys:
            lo, hi = a.interval[k]
            true = hidden["plant"][f"axis{a.axis}"][k]
            if a.identified[k] and not lo <= true <= hi:
                bad.append(f"axis{a.axis}.{k}: true {true:g} outside [{lo:g}, {hi:g}]")
    return bad


def prediction_check(identified: dict, hidden: dict) -> dict:
    """Run path1's own path with independent axes on the hidden plant and on the identified scenario."""
    figures = {}
    for label, resolved in (("hidden", hidden), ("identified", identified), ("base", nominal_base())):
        r = copy.deepcopy(resolved)
        r["path"] = copy.deepcopy(S.resolve(S.load("path1"))["path"])
        r["controller"]["mode"] = "independent"
        r["scenario"]["duration_s"] = 3.0
        for table in r["plant"].values():
            table["sensor_noise_mm"] = 0.0
            table["sensor_resolution_mm"] = 0.0
        result = S.simulate(S.resolve(r))
        figures[label] = result
    return figures


HIDDEN_A = {
    "axis1.viscous_friction_n_s_per_m": 3000.0,
    "axis1.coulomb_friction_n": 150.0,
    "axis1.max_velocity_mm_s": 230.0,
    "axis2.moving_mass_kg": 22.5,  # 25 % more moving mass
    "axis2.air_fraction_percent": 4.0,
    "axis2.internal_leakage_lpm_per_bar": 0.003,
    "axis2.supply_pressure_bar": 92.0,
}
MUST_IDENTIFY_A = [
    "axis1.air_fraction_percent",
    "axis1.internal_leakage_lpm_per_bar",
    "axis1.viscous_friction_n_s_per_m",
    "axis1.coulomb_friction_n",
    "axis1.max_velocity_mm_s",
    "axis1.supply_pressure_bar",
    "axis2.air_fraction_percent",
    "axis2.internal_leakage_lpm_per_bar",
    "axis2.max_velocity_mm_s",
    "axis2.supply_pressure_bar",
    "axis2.moving_mass_kg",
]


@pytest.fixture(scope="module")
def fit_a(tmp_path_factory):
    hidden = hidden_plant(HIDDEN_A)
    log = logged_run(plan.make_plan(hidden), tmp_path_factory.mktemp("a"), "plan")
    keys = F.parse_fit_keys("default,plant.axis2.moving_mass_kg", 2)
    return hidden, log, F.fit(nominal_base(), log, keys)


def test_hidden_plant_a_parameters_come_back_within_their_intervals(fit_a):
    hidden, _, result = fit_a
    assert result.converged
    assert true_inside(result, hidden) == []
    identified = {f"axis{a.axis}.{k}" for a in result.axes for k in a.keys if a.identified[k]}
    assert sorted(set(MUST_IDENTIFY_A) - identified) == []
    for a in result.axes:  # the residual is the noise: 5 um and 1 um steps on the position, 0.2 bar
        assert a.rms_after[f"x{a.axis}_mm"] < 1.2 * np.hypot(0.005, 0.001 / np.sqrt(12))
        assert a.rms_after[f"pa{a.axis}_bar_abs"] < 1.2 * PRESSURE_NOISE_BAR
        assert a.cost_after < a.cost_before
    # RIG.toml's values: identified ones fitted, the others BASE's
    for a in result.axes:
        for k in a.keys:
            expected = a.value[k] if a.identified[k] else nominal_base()["plant"][f"axis{a.axis}"][k]
            assert result.resolved["plant"][f"axis{a.axis}"][k] == expected


def test_hidden_plant_a_identified_scenario_predicts_another_run(fit_a):
    hidden, _, result = fit_a
    runs = prediction_check(result.resolved, hidden)
    sync = {k: float(r.sync_error_mm.max()) for k, r in runs.items()}
    assert abs(sync["identified"] - sync["hidden"]) <= 0.15 * sync["hidden"]
    assert abs(sync["base"] - sync["hidden"]) > 0.15 * sync["hidden"]  # BASE alone does not: the test can fail
    rms = np.sqrt(np.mean((runs["identified"].x_mm - runs["hidden"].x_mm) ** 2))
    assert rms < 0.05  # mm, over a 45 mm move of 3 s


HIDDEN_B = {
    "axis1.max_velocity_mm_s": 270.0,
    "axis1.air_fraction_percent": 1.0,
    "axis2.viscous_friction_n_s_per_m": 2600.0,
    "axis2.internal_leakage_lpm_per_bar": 0.0035,
    "axis2.air_fraction_percent": 3.0,
}


def _pairs(result: F.FitResult) -> int:
    return sum(len(a.correlated_pairs()) for a in result.axes)


@pytest.fixture(scope="module")
def fit_b_plan(tmp_path_factory):
    hidden = hidden_plant(HIDDEN_B, noise_mm=0.008)
    log = logged_run(plan.make_plan(hidden), tmp_path_factory.mktemp("b"), "plan", pressures=False)
    return hidden, F.fit(nominal_base(), log, F.parse_fit_keys(None, 2))


def test_hidden_plant_b_positions_only_log(fit_b_plan):
    """A HIL log has no pressures: on the plan's run the fit still recovers the plant from the positions."""
    hidden, result = fit_b_plan
    assert result.converged and not result.pressures_used
    assert true_inside(result, hidden) == []
    identified = {f"axis{a.axis}.{k}" for a in result.axes for k in a.keys if a.identified[k]}
    for axis in ("axis1", "axis2"):
        for key in ("air_fraction_percent", "internal_leakage_lpm_per_bar", "viscous_friction_n_s_per_m",
                    "max_velocity_mm_s", "supply_pressure_bar"):  # fmt: skip
            assert f"{axis}.{key}" in identified
    runs = prediction_check(result.resolved, hidden)
    sync = {k: float(r.sync_error_mm.max()) for k, r in runs.items()}
    assert abs(sync["identified"] - sync["hidden"]) <= 0.15 * sync["hidden"]
    assert abs(sync["base"] - sync["hidden"]) > 0.15 * sync["hidden"]
    assert np.sqrt(np.mean((runs["identified"].x_mm - runs["hidden"].x_mm) ** 2)) < 0.05


def test_one_move_identifies_less_than_the_plan(fit_b_plan, tmp_path):
    """path1's single move (no dwell at the far end, one speed): more parameters it cannot tell apart."""
    hidden, on_plan = fit_b_plan
    log = logged_run(hidden, tmp_path, "path1", pressures=False)
    result = F.fit(nominal_base(), log, F.parse_fit_keys(None, 2))
    assert true_inside(result, hidden) == []
    for a in result.axes:  # what it does not identify is BASE's in the scenario
        for k in a.keys:
            if not a.identified[k]:
                assert result.resolved["plant"][f"axis{a.axis}"][k] == nominal_base()["plant"][f"axis{a.axis}"][k]
    assert _pairs(result) > _pairs(on_plan)


def test_parse_fit_keys():
    assert F.parse_fit_keys(None, 2) == [(i, k) for k in F.DEFAULT_FIT for i in range(2)]
    assert F.parse_fit_keys("plant.axis2.moving_mass_kg", 2) == [(1, "moving_mass_kg")]
    assert F.parse_fit_keys("moving_mass_kg,plant.axis.moving_mass_kg", 3) == [(i, "moving_mass_kg") for i in range(3)]
    for bad, words in (
        ("controller.k", "allowed: default"),
        ("plant.axis3.moving_mass_kg", "axes 1 to 2"),
        ("mass", "unknown plant key 'mass'"),
        ("sensor_noise_mm", "sensor model"),
        ("default,", "empty key"),
    ):
        with pytest.raises(ConfigError, match=words):
            F.parse_fit_keys(bad, 2)


def test_plan_stays_within_the_path_range_and_the_valve():
    base = S.resolve(S.load("path1"))
    p = plan.make_plan(base)
    s = plan.plan_summary(p)
    assert s["range_mm"] == [-55.0, -10.0]  # path1's own points
    v_nominal = 5.0 * base["controller"]["axis1"]["kvy_retract_mm_s_per_v"]
    assert max(s["speeds_mm_s"]) <= 0.6 * v_nominal + 1e-5  # the summary rounds to 1e-6 mm/s
    assert len(s["speeds_mm_s"]) >= 2
    assert p["plant"] == base["plant"] and p["controller"] == base["controller"]
    result = S.simulate(p)
    assert S.summary(result)["fault"] is None
    assert np.abs(result.command_v).max() < base["controller"]["axis1"]["command_max_v"]  # never saturated
    assert s["duration_s"] == pytest.approx(p["scenario"]["duration_s"])


def test_plan_shrinks_where_the_full_range_does_not_run_clean(tmp_path, capsys):
    """path2's axis 2 stalls against its environment: the plan over path2's whole range stops the DRSC
    reference (a supervision trip); the plan given is the largest share that runs clean on path2's plant."""
    base = S.resolve(S.load("path2"))
    full = plan._plan(base, 1.0)
    assert S.summary(S.simulate(full))["fault"] is not None  # the check has something to catch
    p = plan.make_plan(base)
    s = plan.plan_summary(p, base)
    assert s["range_share"] == 0.9 and s["range_mm"] == [-55.0, -10.0]
    assert S.summary(S.simulate(p))["fault"] is None
    assert cli.main(["identify", "plan", "path2", "--out", str(tmp_path / "p2.toml")]) == 0
    assert "  90 % of the path's range: the full range does not run clean on its plant\n" in capsys.readouterr().out


# ------------------------------------------------------------------------- the log's limits


def _csv(tmp_path, name: str, t, x, u) -> str:
    cols = ["t_s", "x1_mm", "command1_v", "x2_mm", "command2_v"]
    data = np.column_stack([t, x[:, 0], u[:, 0], x[:, 1], u[:, 1]])
    path = tmp_path / name
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.12g")
    return str(path)


@pytest.mark.parametrize(
    "case, words",
    [
        ("short", "covers 0.3 s: too short to fit"),
        ("quiet", "axis 1 moves 0 mm: too quiet to identify"),
        ("saturated", "saturated (+/- 5 V) in 100 % of the samples"),
        ("nan", "sample 11 has a non-finite x2_mm (nan)"),
        ("jitter", "the sample time is not uniform"),
    ],
)
def test_bad_logs_are_refused_in_one_line(tmp_path, capsys, case, words):
    n = 300 if case == "short" else 3000
    t = np.arange(n) * 1e-3
    x = np.column_stack([np.linspace(-55, -10, n), np.linspace(-55, -10, n)])
    u = np.full((n, 2), 0.5)
    if case == "quiet":
        x[:, 0] = -55.0
    elif case == "saturated":
        u[:] = 5.0
    elif case == "nan":
        x[10, 1] = np.nan
    elif case == "jitter":
        t[100:] += 0.0005
    path = _csv(tmp_path, "bad.csv", t, x, u)
    code = cli.main(["identify", "fit", path, "--scenario", "path1", "--out", str(tmp_path / "rig.toml")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "rig.toml").exists()


# ------------------------------------------------------------------------- the command line


@pytest.fixture(scope="module")
def plan_run(tmp_path_factory):
    """`drsc identify plan path1` and a simulated run of it (the README's steps)."""
    d = tmp_path_factory.mktemp("cli")
    assert cli.main(["identify", "plan", "path1", "--out", str(d / "plan.toml")]) == 0
    assert cli.main(["simulate", str(d / "plan.toml"), "--out", str(d / "run"), "--json"]) == 0
    return d


def test_plan_default_output_and_json(plan_run, tmp_path, capsys):
    assert cli.main(["identify", "plan", "path1", "--out", str(tmp_path / "p.toml")]) == 0
    text = capsys.readouterr().out
    assert text.startswith("plan path1_identify: 6 moves from -55 to -10 mm at 43.7 and 105 mm/s both ways")
    assert "expected duration 7.629 s" in text and f"written            {tmp_path / 'p.toml'}" in text
    assert (tmp_path / "p.toml").read_text() == (plan_run / "plan.toml").read_text().replace(
        str(plan_run / "plan.toml"), str(tmp_path / "p.toml")
    )
    assert cli.main(["identify", "plan", "path1", "--out", str(tmp_path / "p.toml"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["duration_s"] == 7.629 and s["moves"] == 6 and s["range_mm"] == [-55.0, -10.0]


def test_fit_default_output_writes_a_complete_scenario(plan_run, tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    log = str(plan_run / "run" / "timeseries.csv")
    code = cli.main(["identify", "fit", log, "--scenario", "path1", "--out", str(rig), "--workers", "1"])
    out = capsys.readouterr().out
    assert code == 0
    lines = out.splitlines()
    assert lines[0] == f"identify {log}: 7629 samples, 7.629 s at 1 ms, positions and pressures"
    assert lines[1].startswith("  base path1, horizon 0.5 s, serial (1 worker), ")
    assert lines[2].startswith("axis 1: converged (")
    assert any(line.startswith("  air_fraction_percent                        2 ") for line in lines)
    assert any(line.startswith("  residual RMS  x1_mm ") for line in lines)
    assert lines[-1] == f"  written            {rig}"
    text = rig.read_text()
    assert text.startswith(f"# drsc identify fit: the plant of path1 fitted to {log}\n")
    assert f"# command: drsc identify fit {log} --scenario path1 --out {rig} --workers 1\n" in text
    assert "# plant.axis2.air_fraction_percent = 4" in text
    resolved = S.resolve(S.load(str(rig)))  # complete, runs unchanged
    assert resolved["path"] == S.resolve(S.load("path1"))["path"]
    assert resolved["plant"]["axis2"]["air_fraction_percent"] == pytest.approx(4.0, rel=1e-3)
    # the fit of a noise-free log of path1's own plant stays at path1 (to 1 %)
    for axis, table in S.resolve(S.load("path1"))["plant"].items():
        for key in F.DEFAULT_FIT:
            assert resolved["plant"][axis][key] == pytest.approx(
                table[key], rel=0.01, abs=1.0 if "coulomb" in key else 0
            )
    assert resolved["scenario"]["name"] == "rig"
    assert cli.main(["simulate", str(rig), "--json"]) == 0
    pytest.importorskip("optuna")
    capsys.readouterr()
    assert cli.main(["tune", str(rig), "--trials", "16", "--workers", "1", "--json"]) == 0  # tuning starts from it
    assert json.loads(capsys.readouterr().out)["feasible_trials"] > 0


def test_fit_json_validation_and_pool(plan_run, tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    log = str(plan_run / "run" / "timeseries.csv")
    assert cli.main(["simulate", "path1", "--out", str(tmp_path / "p1"), "--json"]) == 0
    capsys.readouterr()
    argv = ["identify", "fit", log, "--scenario", "path1", "--out", str(rig), "--json", "--workers", "2"]
    argv += ["--validate", str(tmp_path / "p1" / "timeseries.csv"), "--fit", "max_velocity_mm_s,supply_pressure_bar"]
    pytest.importorskip("matplotlib")
    argv += ["--plots", str(tmp_path / "plots")]
    assert cli.main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["plots"] == [str(tmp_path / "plots" / "fit.png"), str(tmp_path / "plots" / "correlation.png")]
    for path in s["plots"]:
        with open(path, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert s["backend"].startswith("pool (2 workers")
    assert s["converged"] and s["pressures_used"] and s["samples"] == 7629
    assert s["fitted_keys"] == [
        "plant.axis1.max_velocity_mm_s",
        "plant.axis2.max_velocity_mm_s",
        "plant.axis1.supply_pressure_bar",
        "plant.axis2.supply_pressure_bar",
    ]
    axis1 = s["axes"][0]
    assert [p["key"] for p in axis1["parameters"]] == [
        "plant.axis1.max_velocity_mm_s",
        "plant.axis1.supply_pressure_bar",
    ]
    for p in axis1["parameters"]:
        lo, hi = p["interval_95"]
        assert lo <= p["value"] <= hi and p["identified"]
    assert set(s["validation"]["rms_fitted"]) == {f"{n}{i}_{u}" for i in (1, 2) for n, u in
                                                   (("x", "mm"), ("pa", "bar_abs"), ("pb", "bar_abs"))}  # fmt: skip
    assert s["validation"]["rms_fitted"]["x1_mm"] < 0.001  # mm: the same plant, another path


def test_fit_that_does_not_converge_exits_1_and_writes(plan_run, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(F, "MAX_NFEV", 0.2)  # fewer evaluations than one Jacobian needs
    rig = tmp_path / "rig.toml"
    log = str(plan_run / "run" / "timeseries.csv")
    code = cli.main(["identify", "fit", log, "--scenario", "path1", "--out", str(rig), "--workers", "1"])
    captured = capsys.readouterr()
    assert code == 1
    assert "NOT converged" in captured.out
    assert captured.err == "drsc: the fit did not converge (RIG.toml holds what it found)\n"
    assert "# cost " in rig.read_text() and "NOT converged" in rig.read_text()


def test_fit_bad_arguments_exit_2(plan_run, tmp_path, capsys):
    log = str(plan_run / "run" / "timeseries.csv")
    for extra, words in (
        (["--fit", "controller.k"], "--fit 'controller.k': allowed: default"),
        (["--scenario", "nope"], "nope"),
        (["--workers", "2", "--scheduler", "tcp://x:1"], "exclude each other"),
    ):
        argv = ["identify", "fit", log, "--scenario", "path1", "--out", str(tmp_path / "r.toml"), *extra]
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err, err
    assert cli.main(["identify", "fit", str(tmp_path / "missing.csv"), "--scenario", "path1", "--out", "r.toml"]) == 2
    assert "cannot read log" in capsys.readouterr().err


# ------------------------------------------------------------------------- a CAN capture with the DBC


def _capture(result, path, dbc_path) -> None:
    """Write ``result`` as the bus carries it (hil/drive.py): SYNC k, each drive's TPDO1 with x_k, then the
    controller's RPDO1 with command k (it acts over [t_k, t_k+1], applied at SYNC k+1)."""
    can = pytest.importorskip("can")
    cantools = pytest.importorskip("cantools")
    db = cantools.database.load_file(str(dbc_path))
    sync = db.get_message_by_name("SYNC")
    n_axes = result.x_mm.shape[1]
    tpdo = [db.get_message_by_name(f"TPDO1_Drive{i}") for i in range(1, n_axes + 1)]
    rpdo = [db.get_message_by_name(f"RPDO1_Drive{i}") for i in range(1, n_axes + 1)]
    status = {s.name: 0 for s in tpdo[0].signals}
    with can.ASCWriter(str(path)) as writer:
        for k, t in enumerate(result.t_s):
            frames = [(sync, {"SyncCounter": k % 240 + 1}, 0.0)]
            for i in range(n_axes):
                values = dict(status, PositionActual=round(result.x_mm[k, i], 4), SpoolActual=0.0)
                frames.append((tpdo[i], values, 1e-4 * (i + 1)))
            for i in range(n_axes):
                pct = result.command_v[k, i] / 5.0 * 100.0
                values = {"SpoolSetpoint": pct, "ControlWord_Bits4to15": 0}
                values.update({s.name: 0 for s in rpdo[i].signals if s.name not in values})
                frames.append((rpdo[i], values, 5e-4 + 1e-4 * i))
            for msg, values, delay in frames:
                data = msg.encode(values, strict=False)
                writer.on_message_received(
                    can.Message(
                        timestamp=float(t) + delay, arbitration_id=msg.frame_id, data=data, is_extended_id=False
                    )
                )


def test_fit_reads_a_python_can_capture_with_the_dbc(plan_run, tmp_path, capsys):
    from pathlib import Path

    dbc = Path(__file__).resolve().parents[1] / "hil" / "drsc_drive.dbc"
    result = S.simulate(plan.make_plan(S.resolve(S.load("path1"))))
    capture = tmp_path / "run.asc"
    _capture(result, capture, dbc)
    log = logs.read_capture(capture, dbc, [5.0, 5.0])
    assert log.pa_bar_abs is None and log.n_axes == 2
    assert len(log.t_s) == len(result.t_s) - 1  # the last cycle has no SYNC after it
    assert np.abs(log.x_mm - result.x_mm[:-1]).max() <= 0.5e-4 + 1e-9  # PositionActual: 0.1 um
    assert np.abs(log.command_v - result.command_v[:-1]).max() <= 0.5 * 5.0 / 16384 + 1e-9  # one count
    rig = tmp_path / "rig.toml"
    argv = ["identify", "fit", str(capture), "--dbc", str(dbc), "--scenario", "path1", "--out", str(rig)]
    assert cli.main([*argv, "--fit", "max_velocity_mm_s,air_fraction_percent", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert not s["pressures_used"] and s["converged"]
    for a in s["axes"]:
        for p in a["parameters"]:
            assert p["identified"] and p["value"] == pytest.approx(p["base"], rel=0.01)


def test_rest_state_is_plant_models_equilibrium_bit_for_bit():
    """The fit's numba rest state (identify._replay.rest_state) gives plant.model.equilibrium's numbers."""
    from drsc_rt.identify._replay import rest_state
    from plant.layout import PLANT_PARAMS
    from plant.model import axis_params, equilibrium

    out = np.zeros(3)
    refused = 0
    no_leak = {k: 0.0 for k in ("internal_leakage_lpm_per_bar", "external_leakage_a_lpm_per_bar",
                                "external_leakage_b_lpm_per_bar")}  # fmt: skip
    for name in ("path1", "path2"):
        for table in S.resolve(S.load(name))["plant"].values():
            for change in ({}, no_leak, {"supply_pressure_bar": 20.0}, {"air_fraction_percent": 0.0}):
                pp = np.array([axis_params("plant.axis1", dict(table, **change))], dtype=PLANT_PARAMS)
                for x_mm in (-55.0, -30.0, -10.0, 0.0, 40.0):
                    try:
                        expected = equilibrium(pp[0], x_mm * 1e-3)
                    except ConfigError:
                        expected = None
                    found = rest_state(pp, x_mm * 1e-3, out)
                    if expected is None:
                        refused += 1
                        assert found == 0
                    else:
                        assert found == 1 and tuple(out) == expected
    assert refused > 0  # the no-rest-state branch is exercised (20 bar cannot hold path2's environment)


def test_a_hil_log_without_pressures_is_read_as_positions_only(tmp_path):
    """drsc hil run --out writes the pressure columns as nan (they stay in the drives): not used, not refused."""
    result = S.simulate(S.resolve(S.load("path1")))
    result.pa_pa[:] = np.nan
    result.pb_pa[:] = np.nan
    log = logs.read_csv(write_timeseries(result, tmp_path / "hil.csv"))
    assert log.pa_bar_abs is None and log.pb_bar_abs is None
    assert np.allclose(log.x_mm, result.x_mm, rtol=1e-11, atol=0)  # the CSV's 12 significant digits
    assert np.allclose(log.command_v, result.command_v, rtol=1e-11, atol=1e-15)
    result.pa_pa[5, 1] = 1e6  # one logged pressure among nan: a non-finite sample, refused
    with pytest.raises(ConfigError, match=r"sample 1 has a non-finite pa1_bar_abs \(nan\)"):
        logs.read_csv(write_timeseries(result, tmp_path / "partial.csv"))
