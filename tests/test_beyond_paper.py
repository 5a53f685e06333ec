"""Issue 12: the options beyond the paper, the cross-coupled baseline and learning, against the targets.

Every figure here comes from a closed-loop run of the shipped scenarios with only [controller] /
[learning] keys changed (never the plant nor the reproduction scenario). The issue's targets that
this implementation does not reach are strict xfails with the measured figure in the reason;
docs/options.md explains each option, docs/error_budget.md why the floor is where it is.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from drsc_rt import learning, runs
from drsc_rt import scenario as S
from drsc_rt.errors import ConfigError

#: the improved DRSC of docs/options.md: sign-aware law, valve-gain estimate, disturbance observer
IMPROVED = {"sign_aware": True, "valve_gain_memory_s": 0.1, "dob_hz": 10.0}
#: ... with the look-ahead at the known contact (the environment at -30 mm) and a smooth delay rate
LOOK_AHEAD = {
    **IMPROVED,
    "dob_hz": 5.0,
    "slow_zone_from_mm": -32.0,
    "slow_zone_rate": 0.3,
    "delay_accel_limit_per_s": 10.0,
}


def run(name: str, ctrl: dict | None = None, *, swap: bool = False, n_axes: int = 2, learn: dict | None = None):
    r = copy.deepcopy(S.resolve(S.load(name)))
    for key, value in (ctrl or {}).items():
        if isinstance(value, dict):  # an axis table: only the keys given change
            r["controller"][key].update(value)
        else:
            r["controller"][key] = value
    if swap:  # the perturbation on axis 1 instead of axis 2
        r["plant"]["axis1"], r["plant"]["axis2"] = r["plant"]["axis2"], r["plant"]["axis1"]
    for i in range(3, n_axes + 1):  # more axes: copies of axis 1
        r["plant"][f"axis{i}"] = copy.deepcopy(r["plant"]["axis1"])
        r["controller"][f"axis{i}"] = copy.deepcopy(r["controller"]["axis1"])
    r["learning"].update(learn or {})
    return runs.run_case(S.resolve(r))


@pytest.fixture(scope="module")
def independent_error():
    return {name: run(name, {"mode": "independent"})[1]["max_sync_error_mm"] for name in ("path1", "path2")}


# ------------------------------------------------------------------ path1


def test_improved_drsc_cuts_the_error_and_most_of_the_delay(independent_error):
    _, paper = run("path1")
    _, s = run("path1", IMPROVED)
    assert s["fault"] is None
    assert s["max_sync_error_mm"] <= 0.3 * independent_error["path1"]  # measured 0.258x
    assert s["max_sync_error_mm"] < paper["max_sync_error_mm"]  # 0.325 against the paper's law's 0.430 mm
    assert s["final_delay_s"] <= 0.35  # 0.27 s against 1.50 s
    assert s["added_time_s"] < 0.5 * paper["added_time_s"]  # 0.61 s against 2.27 s


#: DRSC+ as `drsc reproduce`'s beyond-the-paper tuning found it (path1 nominal front, 64 trials, seed 0;
#: beyond_the_paper.json), rounded to 4 digits: the point of that front at the least added time within 0.35 s
TUNED = {
    "sign_aware": True,
    "slow_zone_from_mm": -32.0,
    "k": 16.57,
    "dob_hz": 5.722,
    "valve_gain_memory_s": 0.1368,
    "delay_accel_limit_per_s": 145.5,
    "slow_zone_rate": 0.9901,
}
TUNED_AXES = {"kp_per_s": 57.34, "ki_per_s2": 587.3}


def tuned(n_axes: int = 2) -> dict:
    return {**TUNED, **{f"axis{i}": TUNED_AXES for i in range(1, n_axes + 1)}}


def test_target_path1_quarter_error_within_035s(independent_error):
    # issue 12: the best DRSC configuration at most 0.25x the independent error with at most 0.35 s added
    _, s = run("path1", tuned())
    assert s["fault"] is None
    assert s["max_sync_error_mm"] <= 0.25 * independent_error["path1"]  # measured 0.2615 mm, 0.21x
    assert s["added_time_s"] <= 0.35  # 0.346 s


def test_tuned_drsc_holds_l_on_path2_too():
    _, s = run("path2", tuned())
    assert s["fault"] is None
    assert 1.0 - s["final_delay_rate"] <= 0.01 and s["max_sync_error_mm"] <= 0.5  # 0.372 mm


def test_look_ahead_reaches_below_the_reactive_floor(independent_error):
    # docs/error_budget.md: a purely reactive law stays at about 0.16 mm or more on this rig
    _, s = run("path1", LOOK_AHEAD)
    assert s["fault"] is None
    assert s["max_sync_error_mm"] <= 0.15 * independent_error["path1"]  # measured 0.148 mm, 0.12x
    assert s["final_delay_s"] < 1.0


@pytest.fixture(scope="module")
def learned_zone():
    # start from the improved DRSC with a smooth delay rate and no zone: the learning finds the contact
    ctrl = {**IMPROVED, "delay_accel_limit_per_s": 10.0}
    return run("path1", ctrl, learn={"repeat": 10, "method": "zone"})[1]


def test_zone_learning_finds_the_contact_and_reaches_015x_within_10_cycles(learned_zone, independent_error):
    cycles = learned_zone["cycles"]
    assert len(cycles) == 10 and all(c["fault"] is None for c in cycles)
    assert cycles[0]["slow_zone_rate"] == 1.0  # cycle 1 runs without a zone
    # the zone learned starts just before the contact at -30 mm (where the error sets in)
    assert -35.0 < cycles[-1]["slow_zone_from_mm"] < -30.0
    assert cycles[-1]["max_sync_error_mm"] <= 0.15 * independent_error["path1"]  # measured 0.149 mm
    assert cycles[-1]["max_sync_error_mm"] < 0.5 * cycles[0]["max_sync_error_mm"]
    assert learned_zone["max_sync_error_mm"] == cycles[-1]["max_sync_error_mm"]  # the summary is the last cycle's
    assert cycles[-1]["added_time_s"] > 0.5  # what it costs: the contact crossed slowly (0.73 s)


@pytest.fixture(scope="module")
def learned_ilc():
    return run("path1", IMPROVED, learn={"repeat": 10})[1]  # the default method: ilc


def test_ilc_removes_most_of_the_added_time_and_part_of_the_error(learned_ilc, independent_error):
    cycles = learned_ilc["cycles"]
    assert len(cycles) == 10 and all(c["fault"] is None for c in cycles)
    assert cycles[0]["max_feedforward_mm_s"] == 0.0 and cycles[-1]["max_feedforward_mm_s"] > 1.0
    last = cycles[-1]
    assert last["added_time_s"] <= 0.1  # measured 0.035 s (cycle 1: 0.61 s)
    assert last["final_delay_s"] < 0.25 * cycles[0]["final_delay_s"]  # 0.034 s against 0.27 s
    assert last["max_sync_error_mm"] <= 0.2 * independent_error["path1"]  # 0.228 mm, 0.18x (cycle 1: 0.325)


#: the learning configuration of the target: the improved DRSC with a 5 Hz observer and a mild look-ahead at the
#: known contact (dl/dt <= 0.8 from -32 mm, 10/s), then ILC at its defaults. Chosen from a 12-point hand grid
#: (zone rate 0.6/0.8/0.9 x delay-acceleration limit 10/30 1/s x observer 5/10 Hz, docs/options.md): the only
#: point of it that meets both figures; its neighbours reach 0.156x at 0.037 s (rate 0.9) and 0.17x at 0.06 s.
LEARNED = {
    **IMPROVED,
    "dob_hz": 5.0,
    "slow_zone_from_mm": -32.0,
    "slow_zone_rate": 0.8,
    "delay_accel_limit_per_s": 10.0,
}


def test_target_path1_learning_015x_within_01s(independent_error):
    # issue 12: at most 0.15x the independent error with learning after at most 10 cycles, <= 0.1 s added
    _, s = run("path1", LEARNED, learn={"repeat": 10})
    first, last = s["cycles"][0], s["cycles"][-1]
    assert all(c["fault"] is None for c in s["cycles"])
    assert last["max_sync_error_mm"] <= 0.15 * independent_error["path1"]  # measured 0.167 mm, 0.133x
    assert last["added_time_s"] <= 0.1  # 0.062 s
    assert first["max_sync_error_mm"] > 0.3 and first["added_time_s"] > 0.5  # cycle 1: 0.410 mm, 0.72 s


def test_ilc_does_not_help_independent_axes_when_one_valve_saturates():
    # measured, and kept as a warning: better tracking of axis 1 while axis 2 is at its valve's limit
    # widens the gap (the mechanism of a stiffer kp, docs/error_budget.md): 1.26 -> 2.3 mm in 10 cycles
    _, s = run("path1", {"mode": "independent"}, learn={"repeat": 4})
    assert s["cycles"][-1]["max_sync_error_mm"] > s["cycles"][0]["max_sync_error_mm"]


def test_cross_coupled_baseline_beats_independent_axes_without_delay(independent_error):
    _, s = run("path1", {"mode": "cross-coupled", "cross_coupling_kp_per_s": 50.0})
    assert s["fault"] is None and s["final_delay_s"] == 0.0
    assert s["max_sync_error_mm"] < 0.5 * independent_error["path1"]  # 0.45 against 1.26 mm


# ------------------------------------------------------------------ path2


def test_path2_holds_l_at_the_reachable_bound_within_05mm():
    _, s = run("path2", LOOK_AHEAD)
    assert s["fault"] is None
    assert 1.0 - s["final_delay_rate"] <= 0.01  # dl/dt: l constant at the bound
    assert s["max_sync_error_mm"] <= 0.5  # measured 0.405 mm


def test_path2_reaches_the_bound_without_pushing_longer_than_the_stall():
    # the reachable bound: where axis 2 stalls on its own (independent axes, its supply pressure)
    stall, _ = run("path2", {"mode": "independent"})
    res, _ = run("path2", LOOK_AHEAD)
    bound = stall.x_mm[-1, 1]  # -11.31 mm
    assert np.abs(res.x_mm[-1] - bound).max() < 0.1  # both axes at the bound (-11.25, -11.31 mm)

    def saturated_s(r):
        return (np.abs(r.command_v) >= r.controller.axis_params["y_max_v"] - 1e-9).sum(axis=0) * r.controller.dt_s

    assert saturated_s(res).max() <= saturated_s(stall)[1]  # 1.65 s against the stall's 2.51 s


def test_path2_paper_law_does_not_hold_l():
    # the reproduction, for contrast: the paper's law lets l creep (dl/dt 0.033 at the end)
    _, s = run("path2")
    assert 1.0 - s["final_delay_rate"] > 0.01


# ------------------------------------------------------------------ symmetry and more axes


@pytest.mark.parametrize(
    "name,ctrl", [("path1", IMPROVED), ("path1", LOOK_AHEAD), ("path2", LOOK_AHEAD), ("path1", tuned())]
)
def test_perturbation_on_axis1_gives_the_same_figures(name, ctrl):
    _, a = run(name, ctrl)
    _, b = run(name, ctrl, swap=True)
    assert b["max_sync_error_mm"] == pytest.approx(a["max_sync_error_mm"], rel=0.1)
    assert b["final_delay_s"] == pytest.approx(a["final_delay_s"], rel=0.1)


@pytest.mark.parametrize("n_axes", [3, 4])
@pytest.mark.parametrize(
    "ctrl,share",
    [
        (IMPROVED, 0.3),  # measured 0.315 / 0.306 mm (N = 3 / 4)
        (LOOK_AHEAD, 0.15),  # 0.141 / 0.138 mm
        (tuned(), 0.3),
        ({"mode": "cross-coupled"}, 0.7),  # kp 25, relative: 0.66 / 0.77 / 0.82 mm (N = 2 / 3 / 4)
        ({"mode": "cross-coupled", "cross_coupling": "adjacent"}, 1.0),  # 0.91 mm at N = 3: a ring couples less
    ],
)
def test_every_option_works_with_more_axes(n_axes, ctrl, share, independent_error):
    res, s = run("path1", ctrl, n_axes=n_axes)
    assert s["fault"] is None
    assert abs(res.x_mm[-1] + 10.0).max() < 0.1  # every axis reached the target
    assert s["max_sync_error_mm"] < share * independent_error["path1"]


# ------------------------------------------------------------------ configuration


def test_load_feedforward_needs_the_valve_gain_estimate():
    data = S.load("path1")
    data["controller"]["load_feedforward"] = True
    with pytest.raises(ConfigError, match="valve_gain_memory_s"):
        S.resolve(data)


def test_slow_zone_must_be_ordered():
    data = S.load("path1")
    data["controller"].update(slow_zone_from_mm=0.0, slow_zone_to_mm=-10.0)
    with pytest.raises(ConfigError, match="slow_zone_from_mm"):
        S.resolve(data)


@pytest.mark.parametrize(
    "table,what",
    [
        ({"repeat": 0}, "repeat"),
        ({"repeat": 2.5}, "integer"),
        ({"gain": -1}, "gain"),
        ({"cycles": 3}, "unknown"),
        ({"method": "magic"}, "method"),
        ({"ilc_q_s": 2.0}, "ilc_q_s"),
    ],
)
def test_bad_learning_tables_are_refused(table, what):
    with pytest.raises(ConfigError, match=what):
        learning.resolve_learning(table)


def test_learning_table_round_trips_through_the_scenario_file():
    data = S.load("path1")
    data["learning"] = {"repeat": 4, "target_error_mm": 0.2, "method": "zone"}
    resolved = S.resolve(data)
    import tomllib

    again = S.resolve(tomllib.loads(S.dumps(resolved)))
    assert again["learning"] == resolved["learning"] and again["learning"]["repeat"] == 4
    assert again["learning"]["method"] == "zone"


def test_zone_update_only_grows_and_the_rate_follows_the_error():
    res, s = run("path1", {**IMPROVED, "slow_zone_from_mm": -31.0, "slow_zone_rate": 0.5})
    r = copy.deepcopy(res.meta)
    above = learning.next_zone(r, res, {**s, "max_sync_error_mm": 2 * r["learning"]["target_error_mm"]})
    below = learning.next_zone(r, res, {**s, "max_sync_error_mm": 0.5 * r["learning"]["target_error_mm"]})
    assert above["slow_zone_rate"] < 0.5 < below["slow_zone_rate"]
    assert above["slow_zone_from_mm"] <= -31.0 and below["slow_zone_from_mm"] <= -31.0


def test_drsc_simulate_runs_the_learning_cycles_from_a_scenario_file(tmp_path):
    import json
    import subprocess
    import sys

    r = S.resolve(S.load("path1"))
    r["controller"].update(IMPROVED)
    r["learning"]["repeat"] = 3
    path = tmp_path / "learn.toml"
    path.write_text(S.dumps(r))
    out = subprocess.run(
        [sys.executable, "-m", "drsc_rt", "simulate", str(path), "--json"], capture_output=True, text=True, check=True
    )
    s = json.loads(out.stdout)
    assert [c["cycle"] for c in s["cycles"]] == [1, 2, 3]
    assert s["max_sync_error_mm"] == s["cycles"][-1]["max_sync_error_mm"]
    text = subprocess.run(
        [sys.executable, "-m", "drsc_rt", "simulate", str(path)], capture_output=True, text=True, check=True
    ).stdout
    assert text.count("  cycle ") == 3


def test_ilc_guard_stops_a_diverging_learning():
    # the ILC gain that converges through the shipped inner loop diverges through the tuned, stiffer one
    # (without the guard: 0.26 -> 1.28 mm in 10 cycles); the guard falls back to the best table, halving the gain
    _, s = run("path1", tuned(), learn={"repeat": 10})
    cycles = s["cycles"]
    assert any(c["ilc_gain_per_s"] < cycles[0]["ilc_gain_per_s"] for c in cycles)
    assert max(c["max_sync_error_mm"] for c in cycles) < 1.6 * cycles[0]["max_sync_error_mm"]
    assert min(c["max_sync_error_mm"] for c in cycles) < cycles[0]["max_sync_error_mm"]


def test_the_shipped_learned_scenario_is_the_learned_configuration():
    # drsc_rt/scenarios/path1_learned.toml: `drsc simulate path1_learned` is the learning target's run
    r = S.resolve(S.load("path1_learned"))
    base = S.resolve(S.load("path1"))
    assert all(r["controller"][k] == v for k, v in LEARNED.items())
    assert r["learning"]["repeat"] == 10 and r["learning"]["method"] == "ilc"
    assert r["plant"] == base["plant"] and r["path"] == base["path"]  # the paper's rig, unchanged


@pytest.mark.parametrize("method", ["ilc", "zone"])
def test_a_faulted_cycle_ends_the_learning_with_the_valves_safe(method):
    # a sync limit the first cycle exceeds: the machine stops, nothing is learned from the faulted cycle
    res, s = run("path1", {**IMPROVED, "sync_error_limit_mm": 0.1}, learn={"repeat": 5, "method": method})
    assert len(s["cycles"]) == 1 and s["cycles"][0]["fault"] and s["fault"]
    k = int(np.flatnonzero(res.fault)[0])
    assert np.all(res.command_v[k:] == res.controller.axis_params["safe_command_v"])
