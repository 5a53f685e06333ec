"""Outputs of ``drsc hil run|controller --out DIR``: what ``drsc simulate --out`` writes, plus timing plots.

``write_hil_run`` writes, through drsc_rt.output:

    timeseries.csv     the columns of drsc_rt.output.files (one row per SYNC cycle). ``pa{i}_bar_abs`` and
                       ``pb{i}_bar_abs`` are ``nan``: the pressures stay inside the drives (the TPDO
                       carries status, position and spool only); numpy and pandas read them as NaN.
    summary.json       the summary, identical to what ``--json`` prints
    positions.png, sync_error.png, commands.png, delta_x.png, and by mode references.png
                       (DRSC, master/slave) and tau_l.png (DRSC): the plots of ``drsc simulate``
                       (no pressures.png: there are none to plot)

and in realtime mode two more:

    lateness.png       histogram of how late each SYNC went out after its deadline, us (log counts)
    cycle_time.png     histogram of each cycle's time from the SYNC going out to the last RPDO
                       sent (the wait for the TPDOs included), us (log counts), period marked

Both timing plots carry the note that their tails are set by the host
(scheduler, other load, a VM's vCPU scheduling), not by this program. A run
that faulted before two cycles gets timeseries.csv and summary.json only
(the plots need two samples). Not RT-safe; runs after the run.

Every file is written atomically (drsc_rt._atomic) and summary.json last:
when a file cannot be written, summary.json still gets the summary with
``"output_error"`` naming it and the OS reason (``drsc_rt.output.files.write_outputs``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drsc_rt._atomic import atomic_write
from drsc_rt.output.files import write_outputs, write_timeseries
from drsc_rt.output.run import run_files

__all__ = ["write_hil_run", "HOST_NOTE"]

HOST_NOTE = (
    "The tails are set by the host (kernel scheduling, other load, a VM's vCPUs), not by this program:\n"
    "measure on the target (PREEMPT_RT, isolated cores) before relying on them."
)


def write_hil_run(result, summary: dict, out_dir: str | Path) -> list[Path]:
    """Write the outputs of one HIL run (see the module docstring) to ``out_dir``; return the paths written.

    ``result`` is a hil.run.HilResult, ``summary`` its ``hil_summary`` (plus
    any keys the CLI added, such as ``max_deviation_mm``), ``out_dir`` a
    folder ``drsc_rt.output.files.prepare_output_dir`` made. Raises OutputError (after
    summary.json with ``"output_error"``, if that can be written).
    """
    out_dir = Path(out_dir)
    return write_outputs(summary, out_dir / "summary.json", lambda: _files(result, summary, out_dir))


def _files(result, summary: dict, out_dir: Path) -> list[Path]:
    """Every file of ``write_hil_run`` but summary.json."""
    if len(result.log.tau_s) >= 2:
        paths = run_files(result.sim, summary, out_dir)
    else:  # run_files' plots (and its title's "k") need a core summary of two or more samples
        paths = [write_timeseries(result.sim, out_dir / "timeseries.csv")]
    if result.mode == "realtime":
        dt_us = result.sim.controller.dt_s * 1e6
        paths.append(
            _histogram(
                np.asarray(result.log.lateness_s) * 1e6,
                out_dir / "lateness.png",
                title=f"{_name(summary)}: SYNC lateness after its deadline",
                xlabel="lateness (us)",
                marks={"1 period": dt_us},
            )
        )
        paths.append(
            _histogram(
                np.asarray(result.log.cycle_time_s) * 1e6,
                out_dir / "cycle_time.png",
                title=f"{_name(summary)}: cycle time\nSYNC to the last RPDO (TPDO wait included)",
                xlabel="cycle time (us)",
                marks={"period": dt_us},
            )
        )
    return paths


def _name(summary: dict) -> str:
    name = f"{summary.get('scenario', '')} {summary.get('controller', '')}".strip()
    if summary.get("controller") == "drsc" and summary.get("k") is not None:
        name += f" k={summary['k']:g}"
    return f"{name}, HIL {summary.get('mode', '')}".strip()


def _histogram(values_us: np.ndarray, path: Path, *, title: str, xlabel: str, marks: dict[str, float]) -> Path:
    """A histogram of ``values_us`` with log-scale counts, p50/p99/p99.9/max and ``marks`` as vertical lines."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # Same headless Figure + Agg canvas as drsc_rt.output.figures (no pyplot, no backend switch).
    fig = Figure(figsize=(8.0, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    v = values_us[np.isfinite(values_us)]
    if len(v):
        top = max(float(v.max()), 1e-3)  # all-zero lateness still gets a visible bin
        ax.hist(v, bins=np.linspace(min(0.0, float(v.min())), top, 101), color="C0", label=f"{len(v)} cycles")
        ax.set_yscale("log")
        p50, p99, p999 = np.percentile(v, [50.0, 99.0, 99.9])
        for (label, x), style in zip(
            (("p50", p50), ("p99", p99), ("p99.9", p999), ("max", float(v.max()))),
            ("-", "--", "-.", ":"),
            strict=True,
        ):
            ax.axvline(x, color="C3", linestyle=style, linewidth=1.0, label=f"{label} {x:.1f} us")
        for label, x in marks.items():
            if x <= top:  # a period far right of all the data would squash the histogram
                ax.axvline(x, color="k", linewidth=1.0, label=f"{label} {x:g} us")
        ax.legend(fontsize="small")
    else:
        ax.text(0.5, 0.5, "no cycles ran", ha="center", va="center", transform=ax.transAxes)
    ax.set(xlabel=xlabel, ylabel="cycles (log scale)", title=title)
    ax.grid(True, alpha=0.3)
    fig.supxlabel(HOST_NOTE, fontsize="small")  # a figure label, so the constrained layout makes room for it
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110)
    return path
