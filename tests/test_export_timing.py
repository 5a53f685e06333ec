"""The step's time on a Cortex-M7 stays within the documented bound for any data (issue 23, item 3).

The adversarial timing trace (drsc_rt.export.fault_trace.adversarial_export): every option of
path1_learned on, a 512-point learned table whose cell at l = 0 is 500 cells in (l0 = -2 s: the forward
walk the kernel had took 500 iterations there, 15936 instructions in one step), a reset at rest mid-move
(l and the cell back to 0), fault resets, the fault trace's NaN, inf and huge values, and the commands of
fault_trace.TRACE_COMMANDS (moves, a halt, a buffered pair, a stop and its release, every kind of bad
limit, limits at both ends of the accepted range). Its golden passes bit for bit under qemu (resets and
commands included), and qemu's count of executed instructions per step, every tick, stays within
drsc_rt.export.targets.M7_STEP_NO_PLAN_INSTRUCTIONS_MAX where no command is planned and within
M7_STEP_INSTRUCTIONS_MAX in every step (an instruction count, not a time: deterministic under qemu).
Figures: docs/deploy.md, "Timing".
"""

from __future__ import annotations

import numpy as np
import pytest

from drsc_rt import faults
from drsc_rt.export import fault_trace
from drsc_rt.export import targets as T


@pytest.fixture(scope="module")
def adversarial(tmp_path_factory):
    folder = tmp_path_factory.mktemp("timing") / "c"
    fault_trace.adversarial_export(folder)
    return folder


def _m7() -> T.Target:
    t = T.TARGETS["cortex-m7"]
    missing = T.missing_tools(t)
    if missing:
        pytest.skip(f"cortex-m7: missing {', '.join(missing)} (apt-get install {' '.join(t.packages)})")
    return t


def test_the_trace_is_adversarial(adversarial):
    g = T.read_golden(adversarial)
    params = (adversarial / "drsc_params.c").read_text()
    assert ".ilc_n = INT64_C(512)" in params and f".ilc_l0_s = {(-2.0).hex()}" in params
    assert (0.0 - fault_trace.ADVERSARIAL_L0_S) / fault_trace.ADVERSARIAL_DL_S == 500.0  # the walk's length at l = 0
    assert g.resets.tolist() == [[1200, 1], [2000, 2], [2700, 2]]
    assert g.l[0] == 0.0 and g.l[1200] == 0.0  # l starts at 0 twice: the cell is 500 cells in twice
    assert (g.fault[1200:2300] & faults.FAULT_FOLLOWING_ERROR).any()  # a hold before the bad values
    assert g.fault[-1] & faults.FAULT_NONFINITE_MEASUREMENT and np.isnan(g.x).any()
    # every command of the trace, in order, with the ids numba gave (release_stop: 0)
    assert len(g.commands) == len(fault_trace.TRACE_COMMANDS) and g.commands[:, 2].max() == len(g.commands) - 1
    assert np.isnan(g.command_values).any() and np.isinf(g.command_values).any()


def test_m7_golden_of_the_trace_with_its_resets_passes(adversarial, tmp_path):
    r = T.run_golden(adversarial, _m7(), tmp_path)
    assert r.passed, r.output[-3000:]
    assert "golden: PASS: 3000 ticks" in r.output and "no step raised FE_INVALID" in r.output
    assert f"golden: {len(fault_trace.TRACE_COMMANDS)} motion commands given at their ticks" in r.output


def test_m7_instructions_per_step_stay_within_the_documented_bound(adversarial, tmp_path):
    fig = T.figures(adversarial, _m7(), tmp_path)
    ins = fig["instructions"]
    assert ins["steps"] == 3000, ins
    assert 100 < ins["per_step_min"] < ins["per_step_max"] <= T.M7_STEP_INSTRUCTIONS_MAX, ins
    plan, no_plan = ins["plan"], ins["no_plan"]
    assert plan["steps"] + no_plan["steps"] == 3000
    assert no_plan["max"] <= T.M7_STEP_NO_PLAN_INSTRUCTIONS_MAX, no_plan
    # the steps that plan: one per accepted move or brake of the trace and per buffered move started (a
    # few dozen); a move's plan is far dearer than a step without (the planner's 60 bisection steps)
    assert 5 <= plan["steps"] <= len(fault_trace.TRACE_COMMANDS), plan
    assert plan["max"] > 10 * no_plan["max"] and plan["max"] <= T.M7_STEP_INSTRUCTIONS_MAX, (plan, no_plan)
