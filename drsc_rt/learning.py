"""Learning over repeated cycles: run-to-run adaptation of the look-ahead slow zone. Not RT-safe.

A press or a test rig repeats the same path thousands of times, and between two cycles there is
time to look at the last one. ``[learning] repeat = N`` runs the scenario N times from rest (each
cycle a complete run from the same rest state, as a press restarts its stroke) and, after each
cycle, updates the kernel's look-ahead slow zone (``controller.slow_zone_*``, docs/options.md)
from that cycle's record. The controller within a cycle is unchanged; what is learned is *where*
the reference slows and *how much*: a delay-rate feed-forward chi_ff(l) = 1 - rate on the part
of the path where x_ref lies in the zone, 0 elsewhere, on top of the DRSC feedback.

The update after cycle j (e_j its max sync error, e* = ``target_error_mm``):

* **where** (x_a, the zone's start in the direction of motion): the reference position at the
  first sample of the move where the sync error exceeded ``onset_fraction`` e*, moved back by
  ``margin_mm`` against the direction of motion; the zone only ever grows
  (x_a,j+1 = min(x_a,j, x_on,j - margin) for a move in +x), so the update cannot oscillate;
* **how much** (the rate dl/dt in the zone): rate_j+1 = clip(rate_j (e* / e_j)^gain, rate_min, 1):
  a cycle above the target slows the zone down, one below it speeds it up (less added time). The
  learning gain ``gain`` is the exponent: 0 learns nothing, 1 corrects the rate in proportion to the
  error ratio (a sync error roughly proportional to the speed at which the axes meet the load).

This is a two-parameter profile, not a free chi_ff(l) table: the kernel holds no per-sample
profile (its memory is fixed records), and the measured error budget (docs/error_budget.md) puts
the floor at the braking into the contact, which a zone with its start and rate addresses. The
first cycle runs the scenario's own zone (off by default).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from drsc_rt.errors import ConfigError
from plant.model import Field, check_value

__all__ = ["LEARNING_FIELDS", "resolve_learning", "run_cycles", "next_zone"]

LEARNING_FIELDS: dict[str, Field] = {
    "repeat": Field(1, "1", 1, 10000, "cycles run back to back from rest, the zone learned after each (1 = off)"),
    "target_error_mm": Field(0.15, "mm", 0.0, 1e3, "max sync error the learning aims at per cycle", True),
    "gain": Field(0.5, "1", 0.0, 10.0, "learning gain: exponent of (target / error) in the rate update"),
    "margin_mm": Field(2.0, "mm", 0.0, 1e4, "the zone starts this far before where the error set in"),
    "onset_fraction": Field(0.8, "1", 0.0, 1.0, "the error 'sets in' where it exceeds this share of the target", True),
    "rate_min": Field(0.05, "s/s", 0.0, 1.0, "slowest dl/dt the learning may ask for in the zone", True),
}


def resolve_learning(table: dict) -> dict:
    """Validated, complete ``[learning]`` table."""
    if not isinstance(table, dict):
        raise ConfigError(f"[learning] must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(LEARNING_FIELDS))
    if unknown:
        raise ConfigError(f"learning: unknown key {unknown[0]!r}; allowed: {', '.join(LEARNING_FIELDS)}")
    out = {k: check_value("learning", k, table.get(k, f.default), f) for k, f in LEARNING_FIELDS.items()}
    if not float(out["repeat"]).is_integer():
        raise ConfigError(f"learning.repeat = {out['repeat']!r} must be an integer")
    out["repeat"] = int(out["repeat"])
    return out


def _direction(resolved: dict) -> float:
    """+1 or -1: the direction of the path's first move (the zone is one-sided in it)."""
    path = resolved["path"]
    for mv in path["move"]:
        if mv["to_mm"] != path["start_mm"]:
            return 1.0 if mv["to_mm"] > path["start_mm"] else -1.0
    return 1.0


def next_zone(resolved: dict, result, summary: dict) -> dict:
    """The [controller] slow-zone keys for the next cycle, from this cycle's ``result`` and ``summary``."""
    ctrl = resolved["controller"]
    learn = resolved["learning"]
    target = learn["target_error_mm"]
    sign = _direction(resolved)
    err = summary["max_sync_error_mm"]
    lo, hi, rate = ctrl["slow_zone_from_mm"], ctrl["slow_zone_to_mm"], ctrl["slow_zone_rate"]
    zone_on = rate < 1.0
    # where the error set in: the reference's position at the first sample above onset_fraction * target
    over = np.flatnonzero(result.sync_error_mm > learn["onset_fraction"] * target)
    if len(over):
        x_on = float(result.x_ref_mm[over[0]].mean())
        start = x_on - sign * learn["margin_mm"]
        if sign > 0:
            lo = min(lo, start) if zone_on else start
            hi = 1e5
        else:
            hi = max(hi, start) if zone_on else start
            lo = -1e5
        zone_on = True
    if zone_on and err > 0.0 and math.isfinite(err):
        rate = min(1.0, max(learn["rate_min"], rate * (target / err) ** learn["gain"]))
        if rate >= 1.0:
            rate = 1.0 - 1e-9  # the zone stays defined (rate 1 would switch the option off)
    return {"slow_zone_from_mm": max(lo, -1e5), "slow_zone_to_mm": min(hi, 1e5), "slow_zone_rate": rate}


def run_cycles(resolved: dict, simulate, summarize) -> tuple[object, dict]:
    """Run ``learning.repeat`` cycles; return the last cycle's result and its summary with ``cycles``.

    ``simulate(resolved) -> result`` and ``summarize(result) -> dict`` are scenario.simulate and
    scenario.summary (passed in, so this module does not import the simulation). ``cycles`` lists per
    cycle: its max sync error, added time, final delay, fault and the zone it ran with.
    """
    n = resolved["learning"]["repeat"]
    current = copy.deepcopy(resolved)
    cycles = []
    for j in range(1, n + 1):
        result = simulate(current)
        s = summarize(result)
        c = current["controller"]
        cycles.append(
            {
                "cycle": j,
                "max_sync_error_mm": s["max_sync_error_mm"],
                "added_time_s": s["added_time_s"],
                "final_delay_s": s["final_delay_s"],
                "fault": s["fault"],
                "slow_zone_from_mm": c["slow_zone_from_mm"],
                "slow_zone_to_mm": c["slow_zone_to_mm"],
                "slow_zone_rate": c["slow_zone_rate"],
            }
        )
        if j < n and not s["fault"]:
            current = copy.deepcopy(current)
            current["controller"].update(next_zone(current, result, s))
        elif s["fault"]:
            break  # a faulted cycle is not learned from: the machine stops
    s["cycles"] = cycles
    return result, s
