"""Running a case: a scenario -> its result and summary, one run or ``[learning]``'s cycles. Not RT-safe.

    resolved = resolve_case(scenario.load("path1_learned"), duration_s=2.0)
    result, summary = run_case(resolved)

The one path every caller takes to run a scenario as ``drsc simulate`` does:
``drsc simulate``, ``drsc reproduce``, the HIL's reference run and each
worker of a study (``drsc sweep``, ``drsc tune``: drsc_rt.study._worker).
A scenario with ``[learning] repeat = N > 1`` runs its N cycles here
(``run_cycles``, the laws in drsc_rt.learning); any other runs once
(``scenario.simulate``). The summary is drsc_rt.scenario.summary's, and a
learning run's has ``cycles``: one entry per cycle it ran.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from drsc_rt import learning, scenario
from drsc_rt.errors import ConfigError
from drsc_rt.layout import ILC_POINTS
from drsc_rt.simulation import SimResult

__all__ = ["resolve_case", "run_case", "run_cycles", "interrupted_summary"]


def resolve_case(data: dict, *, paper_law: bool = False, **overrides) -> dict:
    """Apply CLI-style overrides (see ``scenario.apply_overrides``) to raw scenario data and resolve it.

    ``paper_law=True`` also sets ``controller.chi_filter_s = 0`` and
    ``controller.deadband_mm = 0``: the paper's DRSC law without the
    package's smoothing of dtau/dt and without the dead-band.
    """
    try:
        data = scenario.apply_overrides(data, **overrides)
        if paper_law:
            data["controller"]["chi_filter_s"] = 0.0
            data["controller"]["deadband_mm"] = 0.0
        return scenario.resolve(data)
    except TypeError as exc:
        # scenario.resolve assumes the right TOML types where it expects a table (e.g. `controller = 5`
        # or `mode = [1]` raise TypeError); report that as the input error it is, not as a crash.
        raise ConfigError(
            f"the scenario has a value of the wrong type (a number where a table belongs?): {exc}"
        ) from None


def run_case(
    resolved: dict,
    *,
    memory_checked: bool = False,
    settle_tolerance_mm: float = scenario.SETTLE_TOLERANCE_MM,
) -> tuple[SimResult, dict]:
    """Simulate a resolved scenario, its learning cycles included; return the (last) result and its summary.

    ``memory_checked``: the caller has run ``scenario.check_memory`` for this
    run (a study's worker checks once per batch). ``settle_tolerance_mm``:
    the settling band of the summary (and of each cycle's entry).
    """
    sc = resolved["scenario"]
    if int(round(sc["duration_s"] / sc["dt_s"])) < 1:
        raise ConfigError(
            f"scenario.duration_s = {sc['duration_s']!r} s is shorter than one sample period dt_s = {sc['dt_s']!r} s"
        )
    if resolved.get("learning", {}).get("repeat", 1) > 1:
        return run_cycles(resolved, memory_checked=memory_checked, settle_tolerance_mm=settle_tolerance_mm)
    result = scenario.simulate(resolved, memory_checked=memory_checked)
    return result, scenario.summary(result, settle_tolerance_mm=settle_tolerance_mm)


def learn(resolved: dict) -> tuple[learning.Learned, SimResult]:
    """Run the learning cycles; return what the last cycle ran with and its result (what an export
    carries: the learned cycle, reproduced by a fresh controller configured with it)."""
    result, _, learned = _cycles(resolved)
    return learned, result


def run_cycles(
    resolved: dict,
    *,
    memory_checked: bool = False,
    settle_tolerance_mm: float = scenario.SETTLE_TOLERANCE_MM,
) -> tuple[SimResult, dict]:
    """Run ``learning.repeat`` cycles; return the last cycle's result and its summary with ``cycles``.

    Each cycle is a complete run from the same rest state; after each, the
    method's law (drsc_rt.learning: ``next_feedforward`` with its divergence
    guard, or ``next_zone``) sets what the next cycle runs with. A faulted
    cycle ends the learning. ``cycles`` lists per cycle: its max sync error,
    added time, final delay, fault, and what it ran with (the zone, or the
    largest |u_ff| of the table and the learning gain).
    """
    result, s, _ = _cycles(resolved, memory_checked=memory_checked, settle_tolerance_mm=settle_tolerance_mm)
    return result, s


def _cycles(
    resolved: dict, *, memory_checked: bool = False, settle_tolerance_mm: float = scenario.SETTLE_TOLERANCE_MM
) -> tuple[SimResult, dict, learning.Learned]:
    n = resolved["learning"]["repeat"]
    ilc = resolved["learning"]["method"] == "ilc"
    n_axes = len(resolved["plant"])
    l0, dl = learning.ilc_grid(resolved)
    table = np.zeros((n_axes, ILC_POINTS))
    gain = resolved["learning"]["ilc_gain_per_s"]
    best = (math.inf, table)  # (max sync error, table) of the best cycle so far
    current = copy.deepcopy(resolved)
    cycles = []
    for j in range(1, n + 1):
        ran = learning.Learned(current, table if ilc else None, l0, dl, j)
        result = scenario.simulate(current, memory_checked=memory_checked, configure=ran.configure if ilc else None)
        s = scenario.summary(result, settle_tolerance_mm=settle_tolerance_mm)
        c = current["controller"]
        entry = {
            "cycle": j,
            "max_sync_error_mm": s["max_sync_error_mm"],
            "added_time_s": s["added_time_s"],
            "final_delay_s": s["final_delay_s"],
            "fault": s["fault"],
        }
        if ilc:
            entry["max_feedforward_mm_s"] = float(np.abs(table).max())
            entry["ilc_gain_per_s"] = gain
        else:
            entry.update({k: c[k] for k in ("slow_zone_from_mm", "slow_zone_to_mm", "slow_zone_rate")})
        cycles.append(entry)
        if s["fault"]:
            break  # a faulted cycle is not learned from: the machine stops
        if j < n:
            if ilc:
                err = s["max_sync_error_mm"]
                if err > learning.DIVERGENCE_RATIO * best[0]:  # diverging: back to the best table, half the gain
                    table = best[1]
                    gain *= 0.5
                else:
                    if err < best[0]:
                        best = (err, table)
                    table = learning.next_feedforward(current, result, table, l0, dl, gain)
            else:
                current = copy.deepcopy(current)
                current["controller"].update(learning.next_zone(current, result, s))
    s["cycles"] = cycles
    return result, s, ran


def interrupted_summary(resolved: dict, signame: str) -> dict:
    """The summary of a run stopped by ``signame`` before it completed: what it was, and ``fault`` saying so."""
    mode = resolved["controller"]["mode"]
    return {
        "scenario": resolved["scenario"]["name"],
        "controller": mode,
        "k": resolved["controller"]["k"] if mode == "drsc" else None,
        "duration_s": resolved["scenario"]["duration_s"],
        "fault": f"stopped by {signame} before the run completed",
    }
