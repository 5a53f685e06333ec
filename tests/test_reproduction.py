"""The paper's section 4 (Path 1, Path 2) through the scenario API: what holds here, and what does not.

Three kinds of assertion (docs/calibration.md explains the calibration):

* calibration targets: the two things fitted to the paper (entrained air for
  Path 1 independent, axis 2's supply pressure for Path 2 independent). These
  must hold.
* predictions that hold in this package (orderings, the delay's behaviour):
  asserted plainly.
* the paper's numbers that this package does not reproduce: xfail(strict),
  with the measured value in the reason, so the suite notices if a change
  ever makes them pass (then move them up).
"""

from __future__ import annotations

import pytest

from drsc_rt import scenario as S

RUNS = {
    ("path1", "independent", None),
    ("path1", "master-slave", None),
    ("path1", "drsc", 0.25),
    ("path1", "drsc", 1.0),
    ("path1", "drsc", 4.0),
    ("path2", "independent", None),
    ("path2", "drsc", 4.0),
}
PAPER_REL = 0.20  # "reproduces the paper": within 20 % of the paper's figure


@pytest.fixture(scope="module")
def runs():
    """(scenario, mode, k) -> (summary, SimResult) of the built-in 3 s scenarios."""
    out = {}
    for name, mode, k in sorted(RUNS, key=str):
        resolved = S.resolve(S.apply_overrides(S.load(name), controller=mode, k=k))
        result = S.simulate(resolved)
        out[name, mode, k] = (S.summary(result), result)
    return out


def summary(runs, name, mode, k=None):
    return runs[name, mode, k][0]


def test_print_the_reproduction_table(runs):
    # for the record (pytest -s): every number the assertions below use
    for (name, mode, k), (s, _) in sorted(runs.items(), key=str):
        label = f"{name} {mode}" + (f" k={k:g}" if k is not None else "")
        print(
            f"{label:24s} max sync {s['max_sync_error_mm']:.4f} mm  final sync {s['final_sync_error_mm']:.4f} mm  "
            f"delay {s['final_delay_s']:.4f} s  rate {s['final_delay_rate']:.4f}  "
            f"x_end {[round(v, 4) for v in s['final_positions_mm']]}  max|y| {s['max_abs_command_v']:.3f} V"
        )
    assert all(s["fault"] is None for s, _ in runs.values())


# ------------------------------------------------------- calibration targets


def test_path1_independent_max_sync_error_is_calibrated(runs):
    s = summary(runs, "path1", "independent")
    assert s["max_sync_error_mm"] == pytest.approx(1.26, rel=0.10)  # measured 1.263


def test_path2_independent_axis2_stalls(runs):
    s = summary(runs, "path2", "independent")
    _, result = runs["path2", "independent", None]
    x1, x2 = s["final_positions_mm"]
    assert x1 == pytest.approx(-5.0, abs=0.1)  # axis 1 completes (measured -5.0001)
    assert s["final_sync_error_mm"] > 3.0  # axis 2 several mm short (measured 6.31)
    assert s["final_sync_error_mm"] == pytest.approx(6.55, rel=0.10)  # the paper's steady-state error
    assert x2 < x1 - 3.0
    assert result.command_v[-1, 1] == 5.0  # axis 2 saturated at its 5 V limit
    assert result.command_v[-100:, 1].min() == 5.0


# ---------------------------------------------------- predictions that hold


def test_path1_master_slave_beats_independent(runs):
    assert (
        summary(runs, "path1", "master-slave")["max_sync_error_mm"]
        < summary(runs, "path1", "independent")["max_sync_error_mm"]
    )


@pytest.mark.parametrize("k", [0.25, 1.0, 4.0])
def test_path1_drsc_beats_independent_and_master_slave(runs, k):
    drsc = summary(runs, "path1", "drsc", k)["max_sync_error_mm"]
    assert drsc < summary(runs, "path1", "master-slave")["max_sync_error_mm"]
    assert drsc < 0.5 * summary(runs, "path1", "independent")["max_sync_error_mm"]


def test_path1_higher_gain_smaller_error_larger_delay(runs):
    # the paper's Fig. 7-10 ordering: k trades synchronisation against delay
    s = [summary(runs, "path1", "drsc", k) for k in (0.25, 1.0, 4.0)]
    errors = [r["max_sync_error_mm"] for r in s]
    delays = [r["final_delay_s"] for r in s]
    assert errors[0] > errors[1] > errors[2]
    assert delays[0] < delays[1] < delays[2]


@pytest.mark.parametrize("k", [0.25, 1.0, 4.0])
def test_path1_drsc_delay_settles_and_axes_arrive(runs, k):
    # "When both actuators reach the final position, the time delay tends to a constant value"
    s = summary(runs, "path1", "drsc", k)
    assert s["final_delay_rate"] < 0.01
    assert s["final_delay_s"] > 0.0
    for x in s["final_positions_mm"]:
        assert x == pytest.approx(s["target_mm"], abs=0.05)


def test_path2_drsc_beats_independent(runs):
    drsc = summary(runs, "path2", "drsc", 4.0)
    ind = summary(runs, "path2", "independent")
    assert drsc["max_sync_error_mm"] < 0.2 * ind["max_sync_error_mm"]
    assert drsc["final_sync_error_mm"] < 0.5  # measured 0.09 mm, independent 6.31 mm


def test_path2_drsc_holds_the_reference_at_the_stall(runs):
    # at the stall the delay grows at the rate of time, dtau/dt -> 1, so l stops
    s = summary(runs, "path2", "drsc", 4.0)
    _, result = runs["path2", "drsc", 4.0]
    assert s["final_delay_rate"] == pytest.approx(1.0, abs=0.05)  # measured 0.967
    n = int(round(0.1 / result.controller.dt_s))
    assert result.l_s[-1] - result.l_s[-1 - n] < 0.005  # l advanced < 5 ms in the last 100 ms (measured 3.3)
    assert result.l_s[-1] < result.controller.params[0]["path_end_s"]  # the path is not finished


# ---------------------------------------- the paper's numbers not reproduced


def near_paper(value: float, target: float) -> bool:
    return abs(value - target) <= PAPER_REL * abs(target)


@pytest.mark.xfail(
    strict=True, reason="path1 master/slave max sync error 1.162 mm vs paper 0.75 mm; see docs/calibration.md"
)
def test_paper_path1_master_slave(runs):
    assert near_paper(summary(runs, "path1", "master-slave")["max_sync_error_mm"], 0.75)


@pytest.mark.xfail(
    strict=True, reason="path1 DRSC k=4 max sync error 0.428 mm vs paper 0.06 mm; see docs/calibration.md"
)
def test_paper_path1_drsc_k4(runs):
    assert near_paper(summary(runs, "path1", "drsc", 4.0)["max_sync_error_mm"], 0.06)


@pytest.mark.xfail(
    strict=True, reason="path1 DRSC k=0.25 max sync error 0.551 mm vs paper 0.31 mm; see docs/calibration.md"
)
def test_paper_path1_drsc_k025_error(runs):
    assert near_paper(summary(runs, "path1", "drsc", 0.25)["max_sync_error_mm"], 0.31)


@pytest.mark.xfail(
    strict=True, reason="path1 DRSC k=0.25 final delay 0.578 s vs paper 0.105 s; see docs/calibration.md"
)
def test_paper_path1_drsc_k025_delay(runs):
    assert near_paper(summary(runs, "path1", "drsc", 0.25)["final_delay_s"], 0.105)


@pytest.mark.xfail(
    strict=True, reason="path2 DRSC k=4 max sync error 0.635 mm vs paper 0.12 mm; see docs/calibration.md"
)
def test_paper_path2_drsc_max_error(runs):
    assert near_paper(summary(runs, "path2", "drsc", 4.0)["max_sync_error_mm"], 0.12)


@pytest.mark.xfail(
    strict=True,
    reason="path2 DRSC k=4: at 3 s both axes are still at -14.2 mm, creeping (l still advances 3.3 ms per 100 ms), "
    "while axis 2 can reach -11.3 mm (its stall with independent axes); the paper holds the reference at the "
    "highest position both can reach; see docs/calibration.md",
)
def test_paper_path2_drsc_reference_at_the_reachable_bound(runs):
    reachable = summary(runs, "path2", "independent")["final_positions_mm"][1]
    for x in summary(runs, "path2", "drsc", 4.0)["final_positions_mm"]:
        assert x == pytest.approx(reachable, abs=0.5)
