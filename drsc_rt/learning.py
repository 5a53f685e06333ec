"""Learning over repeated cycles: the laws; drsc_rt.runs.run_cycles runs the cycles. Not RT-safe.

A press or a test rig repeats the same path thousands of times, and between two cycles there is
time to look at the last one. ``[learning] repeat = N`` runs the scenario N times from rest (each
cycle a complete run from the same rest state, as a press restarts its stroke) and, after each
cycle, updates what the controller is given for the next from that cycle's record. Two methods
(``method``):

**ilc** (iterative learning control, the default): a velocity feed-forward per axis over the path
parameter l, u_ff,i(l), in the kernel's table (AXIS_PARAMS.ilc_ff_mm_s, ``Controller.set_feedforward``:
ILC_POINTS points, linear interpolation, indexed by the delayed l so it follows the path in DRSC).
After cycle j, with e_i,j(l) axis i's tracking error x_ref_i - x_i averaged over each cell of the
table (a cell where l stood still averages all its samples):

    u_ff,i,j+1(l) = Q[ u_ff,i,j(l) + ilc_gain_per_s e_i,j(l + ilc_lead_s) ]

Q is a zero-phase moving average over ``ilc_q_s`` of l (forward, then backward), the classic
robustness filter: it keeps the update from learning what the loop cannot follow. Whether a gain
converges depends on the inner loop it learns through (on path1 40 1/s converges with the shipped
kp 25 and diverges with a tuned kp 57), so a guard watches it: a cycle more than DIVERGENCE_RATIO
worse than the best so far is not learned from, and the next cycle runs the best table with half the
gain (each cycle's entry in ``cycles`` says which gain it ran with). |u_ff| is kept
within the axis's integral_limit_mm_s, and a sample at which the axis's valve was saturated in the
direction of its error is not learned from (the iteration-domain anti-windup: more feed-forward
cannot open a valve that is fully open). The table spans the path from its first move to one second
after its end (or the run's end), so the settling into the target is learned too. The errors this
rig repeats, the valve gain under the contact load, are what it removes; the DRSC feedback (or any
other mode) keeps acting on what is not repeatable.

**zone**: the kernel's look-ahead slow zone (``controller.slow_zone_*``, docs/options.md):
*where* the reference slows and *how much*, a delay-rate feed-forward chi_ff(l) = 1 - rate on the
part of the path where x_ref lies in the zone, 0 elsewhere, on top of the DRSC feedback. The
update after cycle j (e_j its max sync error, e* = ``target_error_mm``):

* **where** (x_a, the zone's start in the direction of motion): the reference position at the
  first sample of the move where the sync error exceeded ``onset_fraction`` e*, moved back by
  ``margin_mm`` against the direction of motion; the zone only ever grows
  (x_a,j+1 = min(x_a,j, x_on,j - margin) for a move in +x), so the update cannot oscillate;
* **how much** (the rate dl/dt in the zone): rate_j+1 = clip(rate_j (e* / e_j)^gain, rate_min, 1):
  a cycle above the target slows the zone down, one below it speeds it up (less added time). The
  learning gain ``gain`` is the exponent: 0 learns nothing, 1 corrects the rate in proportion to the
  error ratio (a sync error roughly proportional to the speed at which the axes meet the load).

This is a two-parameter delay-rate profile; the measured error budget (docs/error_budget.md)
puts the reactive law's floor at the braking into the contact, which a zone addresses, but the
error then falls only as fast as the contact is crossed slowly (the added time grows). The first
cycle runs the scenario's own zone (off by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drsc_rt.errors import ConfigError
from drsc_rt.fields import Field, check_value
from drsc_rt.layout import ILC_POINTS

__all__ = ["LEARNING_FIELDS", "METHODS", "Learned", "resolve_learning", "next_zone", "ilc_grid", "next_feedforward"]

METHODS = ("ilc", "zone")
#: ILC: a cycle whose max sync error exceeds the best cycle's by this factor is not learned from; the
#: next cycle runs the best cycle's table with half the learning gain (a guard, not part of the law)
DIVERGENCE_RATIO = 1.2
LEARNING_FIELDS: dict[str, Field | str] = {
    "repeat": Field(1, "1", 1, 10000, "cycles run back to back from rest, learning after each (1 = off)"),
    "method": "ilc | zone: learn a feed-forward per axis over l, or the look-ahead slow zone",
    "ilc_gain_per_s": Field(40.0, "1/s", 0.0, 1e4, "ilc: mm/s of feed-forward learned per mm of tracking error"),
    "ilc_lead_s": Field(0.02, "s", 0.0, 1.0, "ilc: the error at l + lead updates the feed-forward at l"),
    "ilc_q_s": Field(0.01, "s", 0.0, 1.0, "ilc: Q-filter, zero-phase moving average over this much of l"),
    "target_error_mm": Field(0.15, "mm", 0.0, 1e3, "max sync error the learning aims at per cycle", True),
    "gain": Field(0.5, "1", 0.0, 10.0, "learning gain: exponent of (target / error) in the rate update"),
    "margin_mm": Field(2.0, "mm", 0.0, 1e4, "the zone starts this far before where the error set in"),
    "onset_fraction": Field(0.8, "1", 0.0, 1.0, "the error 'sets in' where it exceeds this share of the target", True),
    "rate_min": Field(0.05, "s/s", 0.0, 1.0, "slowest dl/dt the learning may ask for in the zone", True),
}


@dataclass
class Learned:
    """What a cycle of a learning run ran with (drsc_rt.runs.learn: the last one): its scenario (zone
    learning: with the learned slow-zone keys) and, for ILC, its feed-forward table (n_axes, n) over
    l = l0_s + k dl_s; ``file``: the table file it was read from (drsc export --learned)."""

    resolved: dict
    table_mm_s: np.ndarray | None = None
    l0_s: float = 0.0
    dl_s: float = 0.0
    cycles: int = 1
    file: str | None = None

    def configure(self, ctrl) -> None:
        """Load the table into ``ctrl`` (scenario.simulate's ``configure``); nothing for a zone."""
        if self.table_mm_s is not None:
            ctrl.set_feedforward(self.table_mm_s, self.l0_s, self.dl_s)


def resolve_learning(table: dict) -> dict:
    """Validated, complete ``[learning]`` table."""
    if not isinstance(table, dict):
        raise ConfigError(f"[learning] must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(LEARNING_FIELDS))
    if unknown:
        raise ConfigError(f"learning: unknown key {unknown[0]!r}; allowed: {', '.join(LEARNING_FIELDS)}")
    method = table.get("method", "ilc")
    if method not in METHODS:
        raise ConfigError(f"learning.method = {method!r} is not allowed; allowed: {', '.join(METHODS)}")
    out = {
        k: method if k == "method" else check_value("learning", k, table.get(k, f.default), f)
        for k, f in LEARNING_FIELDS.items()
    }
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


def ilc_grid(resolved: dict) -> tuple[float, float]:
    """(l0_s, dl_s) of the feed-forward table: from the first move to 1 s after the path's end (or the run's end)."""
    from drsc_rt.planner import build_segments

    path = resolved["path"]
    seg = build_segments(path["start_mm"], path["start_delay_s"], path["move"])
    l0 = max(0.0, path["start_delay_s"] - 0.05)
    l1 = max(l0 + 0.1, min(resolved["scenario"]["duration_s"], float(seg[-1]["l1_s"]) + 1.0))
    return l0, (l1 - l0) / (ILC_POINTS - 1)


def _moving_average(v: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return v
    kernel = np.ones(width) / width
    pad = width // 2
    out = np.convolve(np.pad(v, pad, mode="edge"), kernel, mode="same")[pad : pad + len(v)]
    return out


def next_feedforward(
    resolved: dict, result, table: np.ndarray, l0_s: float, dl_s: float, gain: float | None = None
) -> np.ndarray:
    """The ILC update (module docstring): the next cycle's table from this cycle's ``result``."""
    learn = resolved["learning"]
    gain = learn["ilc_gain_per_s"] if gain is None else gain
    n_points = table.shape[1]
    cell = np.clip(np.floor((result.l_s - l0_s) / dl_s + 0.5).astype(np.int64), 0, n_points - 1)
    lead = int(round(learn["ilc_lead_s"] / dl_s))
    width = max(1, int(round(learn["ilc_q_s"] / dl_s)))
    out = np.empty_like(table)
    counts = np.bincount(cell, minlength=n_points)
    y_max = result.controller.axis_params["y_max_v"]
    for i in range(table.shape[0]):
        e = result.x_ref_mm[:, i] - result.x_mm[:, i]
        # no learning from a sample whose valve was at its limit pushing the error's way (anti-windup)
        pushing = (np.abs(result.command_v[:, i]) >= y_max[i] - 1e-9) & (np.sign(result.command_v[:, i]) == np.sign(e))
        e = np.where(pushing, 0.0, e)
        mean = np.bincount(cell, weights=e, minlength=n_points) / np.maximum(counts, 1)
        shifted = np.concatenate([mean[lead:], np.repeat(mean[-1:], lead)]) if lead else mean
        upd = table[i] + gain * shifted
        q = _moving_average(_moving_average(upd, width)[::-1], width)[::-1]  # zero phase: forward, backward
        limit = resolved["controller"][f"axis{i + 1}"]["integral_limit_mm_s"]
        out[i] = np.clip(q, -limit, limit)
    return out
