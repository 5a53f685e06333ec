"""What ``drsc simulate --out`` writes for one run: timeseries.csv, its figures, summary.json last. Not RT-safe.

``write_run`` draws the figures the run's mode has (``run_figures``):
positions, sync_error, commands and delta_x always; references for DRSC and
master/slave (independent axes all track x_ref(t), already in positions);
tau_l for DRSC only (the other modes never delay: tau = 0, l = t);
pressures unless every pressure is NaN (a HIL run). Each as PNG, SVG or PDF
(drsc_rt.vocabulary.FORMATS). The columns of timeseries.csv: drsc_rt.output.files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drsc_rt.errors import ConfigError
from drsc_rt.output.figures import new_figure, plot_commands, plot_positions, plot_pressures, plot_references, save
from drsc_rt.output.files import write_outputs, write_timeseries
from drsc_rt.simulation import SimResult
from drsc_rt.vocabulary import FORMATS

__all__ = ["run_figures", "write_run", "run_files"]


def run_figures(result: SimResult, mode: str) -> list[str]:
    """The figures ``write_run`` draws for a run in ``mode`` (names without suffix), in the order written.

    positions, sync_error, commands, delta_x: always. references: DRSC and
    master/slave (with independent axes every x_ref_i is x_ref(t), already in
    positions). tau_l: DRSC only (no other mode delays: tau = 0, l = t).
    pressures: unless every pressure sample is NaN (a HIL run, whose drives
    keep them).
    """
    names = ["positions", "sync_error"]
    if mode != "independent":
        names.append("references")
    names.append("commands")
    if mode == "drsc":
        names.append("tau_l")
    names.append("delta_x")
    if np.isfinite(result.pa_pa).any() or np.isfinite(result.pb_pa).any():
        names.append("pressures")
    return names


def write_run(result: SimResult, summary: dict, out_dir: Path, fmt: str = "png") -> list[Path]:
    """timeseries.csv, the figures of ``run_figures`` as ``fmt`` files, then summary.json; returns the paths written.

    Raises OutputError at the first file that cannot be written, after
    writing summary.json with ``"output_error"`` if it can (``write_outputs``).
    """
    if fmt not in FORMATS:
        raise ConfigError(f"figure format {fmt!r} is unknown; allowed: {', '.join(FORMATS)}")
    out_dir = Path(out_dir)
    return write_outputs(summary, out_dir / "summary.json", lambda: run_files(result, summary, out_dir, fmt))


def run_files(result: SimResult, summary: dict, out_dir: Path, fmt: str = "png") -> list[Path]:
    """What ``write_run`` writes but summary.json: timeseries.csv and the figures; returns their paths."""
    out_dir = Path(out_dir)
    r = result
    mode = summary["controller"]
    name = f"{summary['scenario']} {mode}"
    if mode == "drsc":
        name += f" k={summary['k']:g}"
    if summary.get("interface") is not None:  # a HIL run's summary: say so in every title
        name += f", HIL {summary.get('mode', '')} on {summary['interface']}".replace("  ", " ")
    paths = [write_timeseries(r, out_dir / "timeseries.csv")]

    for figure in run_figures(r, mode):
        if figure == "positions":
            fig, (ax,) = new_figure()
            plot_positions(ax, r, f"{name}: positions")
        elif figure == "sync_error":
            fig, (ax,) = new_figure()
            ax.plot(r.t_s, r.sync_error_mm, label="max |x_i - x_j|")
            ax.set(ylabel="sync error (mm)", title=f"{name}: synchronisation error")
        elif figure == "references":
            fig, (ax,) = new_figure()
            plot_references(ax, r, f"{name}: references")
        elif figure == "commands":
            fig, (ax,) = new_figure()
            plot_commands(ax, r, f"{name}: valve commands")
        elif figure == "tau_l":
            fig, (ax_tau, ax_l) = new_figure(2)
            ax_tau.plot(r.t_s, r.tau_s, label="tau")
            ax_tau.set(ylabel="delay tau (s)", title=f"{name}: delay and action reference parameter")
            ax_l.plot(r.t_s, r.l_s, label="l")
            ax_l.plot(r.t_s, r.t_s, "k:", label="l = t (no delay)")
            ax_l.set(ylabel="l (s)")
        elif figure == "delta_x":
            fig, (ax,) = new_figure()
            for i in range(r.delta_x_mm.shape[1]):
                ax.plot(r.t_s, r.delta_x_mm[:, i], label=f"delta_x{i + 1}")
            ax.set(ylabel="delta_x (mm)", title=f"{name}: tracking-difference estimates delta_x")
        else:  # pressures
            fig, axes = new_figure(r.pa_pa.shape[1], height_in=2.2)
            plot_pressures(axes, r, name)
        paths.append(save(fig, out_dir / f"{figure}.{fmt}"))
    return paths
