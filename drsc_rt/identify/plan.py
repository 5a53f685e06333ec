"""An excitation run for identifying a rig: ``drsc identify plan SCENARIO --out PLAN.toml`` (issue 24 item 3).

The plan is the scenario itself with its path replaced (the controller,
the plant and everything else are SCENARIO's), so it runs on the rig, in
``drsc simulate`` or in ``drsc hil run`` unchanged. Not RT-safe.

Safe by construction, and checked: every position lies between the lowest and the
highest point of SCENARIO's own path (the range the rig already travels,
inside the stroke; an environment it touches is touched no harder than the
path does), and the fastest move asks SPEEDS' top share of the slowest
axis's nominal valve velocity (the controller's kvy x command_max_v, the
smaller of extending and retracting), which leaves the position loop
headroom before the valve saturates. The plan is then simulated on
SCENARIO's plant, and shrunk towards the start while that run latches a
fault or a warning or saturates a valve (``make_plan``).

What it excites (the default fit works best on it): moves across the whole
range at a slow and a fast speed in both directions (the valve's flow gain
at two pressure drops: flow gain and supply pressure apart; viscous and
Coulomb friction apart), two fast short steps at the far end (the
hydraulic resonance: entrained air), and a dwell after every move
(DWELL_S: the command that holds the axis at rest is the leakage, loaded
where the path presses on an environment).
"""

from __future__ import annotations

import copy

from drsc_rt import scenario
from drsc_rt.errors import ConfigError

__all__ = ["make_plan", "SPEEDS", "DWELL_S", "STEP_FRACTION"]

#: Move speeds as shares of the slowest axis's nominal valve velocity at full command.
SPEEDS = (0.25, 0.6)
#: Rest after every move, s: long enough for the holding command to settle on the leakage.
DWELL_S = 0.5
#: The steps: this share of the range back from the far end and forward again, at the top speed (a triangle).
STEP_FRACTION = 0.2
STEP_DWELL_S = 0.3
ACCEL_FRACTION = 0.25
MIN_RANGE_MM = 2.0
END_MARGIN_S = 0.5  # simulated time after the last dwell (the DRSC delay, the settling)
#: Shares of the path's range tried in turn until the plan runs clean on the scenario's plant.
RANGE_FRACTIONS = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5)
#: A plan whose largest command reaches this share of command_max_v counts as saturating.
SATURATION_SHARE = 0.95


def _move(to_mm: float, distance_mm: float, speed_mm_s: float, dwell_s: float, accel_fraction: float) -> dict:
    # peak velocity of a trapezoid: distance / (duration (1 - accel_fraction))
    duration = abs(distance_mm) / (speed_mm_s * (1.0 - accel_fraction))
    return {"to_mm": float(to_mm), "duration_s": float(duration), "accel_fraction": accel_fraction, "dwell_s": dwell_s}


def make_plan(resolved: dict) -> dict:
    """The excitation scenario of a resolved SCENARIO (resolved again, so it is checked as any scenario).

    Checked on SCENARIO's own plant before it is given: the plan is simulated, and a plan whose run
    latches a fault or warning (a stall the path itself runs into, e.g. path2's axis 2 against its
    environment: the DRSC reference stops) or saturates a valve is shrunk towards the start, the
    far end RANGE_STEP of the range closer at a time, down to RANGE_MIN of it; none clean is a
    ConfigError naming what went wrong.
    """
    from drsc_rt import scenario as S

    why = ""
    for fraction in RANGE_FRACTIONS:
        planned = _plan(resolved, fraction)
        result = S.simulate(planned)
        summary = S.summary(result)
        limit = min(planned["controller"][a]["command_max_v"] for a in planned["controller"] if a.startswith("axis"))
        if summary["fault"] or summary["warning"]:
            why = f"{summary['fault'] or summary['warning']}"
        elif summary["max_abs_command_v"] >= SATURATION_SHARE * limit:
            why = f"a valve command reaches {summary['max_abs_command_v']:.3g} V of {limit:g} V"
        else:
            return planned
    raise ConfigError(
        f"no excitation plan within {int(100 * RANGE_FRACTIONS[-1])} % of the path's range runs clean on the "
        f"scenario's plant: {why}"
    )


def _share(fraction: float) -> str:
    return (
        "" if fraction == 1.0 else f" ({100 * fraction:.0f} % of the path's range: the full range does not run clean)"
    )


def _plan(resolved: dict, fraction: float) -> dict:
    path = resolved["path"]
    start = float(path["start_mm"])
    points = [start] + [float(m["to_mm"]) for m in path["move"]]
    lo, hi = min(points), max(points)
    if hi - lo < MIN_RANGE_MM:
        raise ConfigError(
            f"the scenario's path spans {hi - lo:.3g} mm: the plan moves within the path's range and needs at least "
            f"{MIN_RANGE_MM:g} mm (give a scenario whose path travels the range the rig may move in)"
        )
    far = hi if abs(hi - start) >= abs(lo - start) else lo
    far = start + fraction * (far - start)
    span = far - start
    if abs(span) < MIN_RANGE_MM:
        raise ConfigError(f"the scenario's path moves {abs(span):.3g} mm from its start: at least {MIN_RANGE_MM:g} mm")
    ctrl = resolved["controller"]
    axes = sorted((k for k in ctrl if k.startswith("axis")), key=lambda k: int(k[4:]))
    v_nominal = min(
        min(ctrl[a]["kvy_extend_mm_s_per_v"], ctrl[a]["kvy_retract_mm_s_per_v"]) * ctrl[a]["command_max_v"]
        for a in axes
    )
    slow, fast = (s * v_nominal for s in SPEEDS)
    step_to = far - STEP_FRACTION * span
    moves = [
        _move(far, span, slow, DWELL_S, ACCEL_FRACTION),
        _move(step_to, STEP_FRACTION * span, fast, STEP_DWELL_S, 0.5),
        _move(far, STEP_FRACTION * span, fast, DWELL_S, 0.5),
        _move(start, span, slow, DWELL_S, ACCEL_FRACTION),
        _move(far, span, fast, DWELL_S, ACCEL_FRACTION),
        _move(start, span, fast, DWELL_S, ACCEL_FRACTION),
    ]
    out = copy.deepcopy(resolved)
    out["path"] = {"start_mm": start, "start_delay_s": max(0.1, float(path["start_delay_s"])), "move": moves}
    length = out["path"]["start_delay_s"] + sum(m["duration_s"] + m["dwell_s"] for m in moves)
    name = resolved["scenario"]["name"]
    out["scenario"]["name"] = f"{name}_identify"
    out["scenario"]["description"] = (
        f"Excitation run for `drsc identify fit` on {name}'s rig: {start:g} to {far:g} mm{_share(fraction)} "
        f"at {slow:.3g} and "
        f"{fast:.3g} mm/s both ways, two steps, {DWELL_S:g} s dwells ({length:.2f} s of path)"
    )
    out["scenario"]["duration_s"] = round(length + END_MARGIN_S, 3)
    out.pop("learning", None)
    return scenario.resolve(out)


def plan_summary(plan: dict, base: dict | None = None) -> dict:
    """The plan's figures (``drsc identify plan`` prints them); with ``base``, the share of its path's range used."""
    moves = plan["path"]["move"]
    points = [plan["path"]["start_mm"]] + [m["to_mm"] for m in moves]
    peak = [
        abs(m["to_mm"] - p) / (m["duration_s"] * (1 - m["accel_fraction"]))
        for p, m in zip(points[:-1], moves, strict=True)
    ]
    speeds = sorted({round(v, 6) for v in peak})
    return {
        "scenario": plan["scenario"]["name"],
        "duration_s": plan["scenario"]["duration_s"],
        "moves": len(moves),
        "range_mm": [min(points), max(points)],
        "speeds_mm_s": speeds,
        "dwell_s": DWELL_S,
        "range_share": None if base is None else _range_share(plan, base),
    }


def _range_share(plan: dict, base: dict) -> float:
    start = base["path"]["start_mm"]
    points = [start] + [m["to_mm"] for m in base["path"]["move"]]
    far = max(points, key=lambda x: abs(x - start))
    reached = max((m["to_mm"] for m in plan["path"]["move"]), key=lambda x: abs(x - start))
    return round((reached - start) / (far - start), 6)
