"""The text summary of a run (``drsc simulate`` without --json), and the number format it uses. Not RT-safe."""

from __future__ import annotations

import math

from drsc_rt.vocabulary import SETTLE_TOLERANCE_MM

__all__ = ["format_summary", "format_number"]


def format_number(v, unit: str = "", digits: int = 3) -> str:
    """``v`` to ``digits`` significant digits with its unit; "-" for None."""
    if v is None:
        return "-"
    if not math.isfinite(v):
        return f"{v}"
    text = f"{v:.{digits}g}"
    return f"{text} {unit}" if unit else text


def _added(s: dict) -> str:
    """``added_time_s`` and ``settle_time_s`` as one text; "not settled" when the axes never settled."""
    if s.get("settle_time_s") is None:
        return f"- (not settled within +/-{SETTLE_TOLERANCE_MM:g} mm of the target by the end)"
    return f"{format_number(s.get('added_time_s'), 's', 4)} (settled at {format_number(s['settle_time_s'], 's', 4)})"


def format_summary(s: dict) -> str:
    """A few human-readable lines for one summary dict."""
    mode = s["controller"]
    if mode == "drsc":
        mode += f" (k = {s['k']:g} 1/(mm^2 s), dead-band {s['deadband_mm']:g} mm)"
    elif mode == "master-slave":
        mode += f" (master axis {s['master_axis']})"
    positions = ", ".join(f"{v:.3f}" for v in s["final_positions_mm"])
    return "\n".join(
        [
            f"scenario {s['scenario']}: {mode}, {s['duration_s']:g} s",
            f"  max sync error     {format_number(s['max_sync_error_mm'], 'mm', 4)}",
            f"  final sync error   {format_number(s['final_sync_error_mm'], 'mm', 4)}",
            f"  final delay tau    {format_number(s['final_delay_s'], 's', 4)} "
            f"(dtau/dt = {format_number(s['final_delay_rate'])})",
            f"  final positions    {positions} mm (target {s['target_mm']:.3f} mm)",
            f"  max |command|      {format_number(s['max_abs_command_v'], 'V')}",
            f"  added move time    {_added(s)}",
            f"  fault              {s['fault'] or 'none'}",
            # a learning run's "cycles" is its list of cycles; a HIL summary's is a count of bus cycles
            *(_cycle_lines(s["cycles"]) if isinstance(s.get("cycles"), list) else []),
        ]
    )


def _cycle_lines(cycles: list[dict]) -> list[str]:
    """One line per learned cycle ([learning] repeat > 1): its error, added time and the zone it ran with."""
    lines = []
    for c in cycles:
        if "max_feedforward_mm_s" in c:
            zone = f"learned feed-forward up to {c['max_feedforward_mm_s']:.1f} mm/s"
        elif c["slow_zone_rate"] >= 1.0:
            zone = "no zone"
        else:
            zone = f"zone from {c['slow_zone_from_mm']:.2f} mm at {c['slow_zone_rate']:.3f}"
        lines.append(
            f"  cycle {c['cycle']:<4}         max sync error {format_number(c['max_sync_error_mm'], 'mm', 4)}, "
            f"added time {format_number(c['added_time_s'], 's', 3)}, {zone}"
        )
    return lines
