"""Outputs of ``drsc simulate --out`` and ``drsc reproduce``: CSV, JSON, figures and report.md.

Nothing here is RT-safe; it runs after (or around) the simulations.

``timeseries.csv`` has one row per control sample, a header row, comma
separators, no index column and 12 significant digits; the README's
"Outputs" documents it too. Columns, in order (N axes, numbered from 1;
``drsc_rt.simulation.timeseries_columns``, and ``SimResult.to_pandas()``
gives the same table):

    t_s                  s        sample time
    then for i = 1 .. N, grouped per axis:
    x{i}_mm              mm       measured position of axis i (mid-stroke = 0)
    x_ref{i}_mm          mm       reference axis i's inner loop tracked: x_ref(l), delayed in DRSC
    command{i}_v         V        valve command of axis i
    pa{i}_bar_abs        bar abs  chamber A pressure of axis i, absolute (gauge + 1.01325); nan in a HIL run
    pb{i}_bar_abs        bar abs  chamber B pressure of axis i, absolute; nan in a HIL run
    delta_x{i}_mm        mm       DRSC tracking-difference estimate delta_x of axis i
    then
    x_ref_undelayed_mm   mm       the planned reference x_ref(t), without delay
    tau_s                s        delay tau after the sample's update
    l_s                  s        action reference parameter l used at the sample
    sync_error_mm        mm       max pairwise |x_i - x_j|
    fault                1        latched fault bits returned by step (0 = healthy; see drsc_rt.faults)

The pressures are absolute while a scenario's supply and tank pressures are
gauge (``bar gauge``): hence the ``_abs`` in their names.

``write_run`` draws the figures the run's mode has (``run_figures``):
positions, sync_error, commands and delta_x always; references for DRSC and
master/slave (independent axes all track x_ref(t), already in positions);
tau_l for DRSC only (the other modes never delay: tau = 0, l = t);
pressures unless every pressure is NaN (a HIL run). Each as PNG, SVG or PDF
(``FORMATS``).

``summary.json`` holds the dict of ``drsc_rt.scenario.summary`` (for
``reproduce``, a list of them, each with an extra ``label``). Non-finite
numbers are written as ``null`` so the file is strict JSON.

Every file is written atomically (``drsc_rt._atomic.atomic_write``: a
temporary name in the same folder, fsync, ``os.replace``): a full disk or a
refused write leaves the previous file, or none, never a partial one, and
raises a one-line OutputError naming the file and the OS reason.
``summary.json`` is written last; when an earlier file failed, the summary
gets ``"output_error"`` (that line) and is still written if it can be
(``write_outputs``), so a reader of summary.json or of ``--json`` sees why
the other files are missing or old. ``"output_error"`` is absent when every
file was written.

The figures are drawn on ``matplotlib.figure.Figure`` objects with an
explicit Agg canvas rather than through pyplot after ``matplotlib.use("Agg")``:
the result is the same headless rendering, but importing this module
never switches the backend of a user's own pyplot session, and no figure is
left open in pyplot's global registry.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np

from drsc_rt import runs as case_runs
from drsc_rt import scenario
from drsc_rt._atomic import atomic_write
from drsc_rt._interrupt import signal_name
from drsc_rt.errors import ConfigError, OutputError
from drsc_rt.simulation import PA_PER_BAR, SimResult, timeseries_columns
from drsc_rt.vocabulary import DEFAULT_TRADE_TRIALS, FORMATS
from plant.layout import P_AMBIENT_PA

__all__ = [
    "csv_columns",
    "write_timeseries",
    "write_json",
    "write_outputs",
    "prepare_output_dir",
    "format_summary",
    "write_run",
    "run_figures",
    "FORMATS",
    "Case",
    "CASES",
    "PAPER_LAW",
    "run_reproduction",
    "reproduction_figures",
    "report_markdown",
    "reproduce",
]

PAPER_LAW = " (paper law, unfiltered)"  # label suffix of the runs with chi_filter_s = 0 and deadband_mm = 0


# --------------------------------------------------------------------------- files


def csv_columns(n_axes: int) -> list[str]:
    """Header of timeseries.csv for ``n_axes`` axes (see the module docstring)."""
    return timeseries_columns(n_axes)


def write_timeseries(result: SimResult, path: Path) -> Path:
    """Write the run's samples as timeseries.csv (columns: ``csv_columns``)."""
    columns = result.as_columns()
    cols = list(columns.values())
    fmt = ["%.12g"] * (len(cols) - 1) + ["%d"]  # 12 significant digits: 1e-10 mm at 100 mm
    with atomic_write(path) as f:
        np.savetxt(f, np.column_stack(cols), fmt=fmt, delimiter=",", header=",".join(columns), comments="")
    return path


def _strict_json(obj):
    """``obj`` with every non-finite float replaced by None (JSON has no NaN or inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict_json(v) for v in obj]
    return obj


def to_json(obj) -> str:
    """Strict JSON text of a summary (or a list of them), indented."""
    return json.dumps(_strict_json(obj), indent=2, allow_nan=False)


def write_json(obj, path: Path) -> Path:
    _write_text(path, to_json(obj) + "\n")
    return path


def _write_text(path: Path, text: str) -> None:
    with atomic_write(path) as f:
        f.write(text)


def write_outputs(summary, summary_path: Path, write_others: Callable[[], list[Path]]) -> list[Path]:
    """``write_others()`` (the other files of a run), then ``summary`` as ``summary_path``, last; returns the paths.

    When ``write_others`` raises OutputError, or is interrupted (SIGINT,
    SIGTERM: see drsc_rt._interrupt), ``summary`` (a dict, or a list of
    dicts: each) gets ``"output_error"`` saying so, summary.json is still
    tried, and the exception is re-raised; when only summary.json fails,
    ``summary`` gets that error. So the caller can still print the summary
    with the reason. ``summary`` is changed in place only then.
    """
    try:
        paths = list(write_others())
    except BaseException as exc:
        name = signal_name(exc)  # SIGINT, SIGTERM (an exception with a signame, such as hil.cli's)
        if name is None and not isinstance(exc, OutputError):
            raise  # a bug: not an output's failure
        _mark_output_error(summary, str(exc) if name is None else f"interrupted by {name} while writing the outputs")
        try:
            write_json(summary, summary_path)
        except OutputError:
            pass  # the first error is the one reported
        raise
    try:
        paths.append(write_json(summary, summary_path))
    except OutputError as exc:
        _mark_output_error(summary, str(exc))
        raise
    return paths


def _mark_output_error(summary, message: str) -> None:
    for s in summary if isinstance(summary, list) else [summary]:
        s["output_error"] = message


def prepare_output_dir(path: str | Path) -> Path:
    """Create the output folder (parents too) and prove it is writable; raise OutputError naming it."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        # os.access is not enough: it says yes to root and knows nothing of read-only mounts.
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise OutputError(f"output folder {str(folder)!r} is not writable: {exc.strerror or exc}") from None
    return folder


# --------------------------------------------------------------------------- the text summary


def _num(v, unit: str = "", digits: int = 3) -> str:
    if v is None:
        return "-"
    if not math.isfinite(v):
        return f"{v}"
    text = f"{v:.{digits}g}"
    return f"{text} {unit}" if unit else text


def _added(s: dict) -> str:
    """``added_time_s`` and ``settle_time_s`` as one text; "not settled" when the axes never settled."""
    if s.get("settle_time_s") is None:
        return f"- (not settled within +/-{scenario.SETTLE_TOLERANCE_MM:g} mm of the target by the end)"
    return f"{_num(s.get('added_time_s'), 's', 4)} (settled at {_num(s['settle_time_s'], 's', 4)})"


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
            f"  max sync error     {_num(s['max_sync_error_mm'], 'mm', 4)}",
            f"  final sync error   {_num(s['final_sync_error_mm'], 'mm', 4)}",
            f"  final delay tau    {_num(s['final_delay_s'], 's', 4)} (dtau/dt = {_num(s['final_delay_rate'])})",
            f"  final positions    {positions} mm (target {s['target_mm']:.3f} mm)",
            f"  max |command|      {_num(s['max_abs_command_v'], 'V')}",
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
            f"  cycle {c['cycle']:<4}         max sync error {_num(c['max_sync_error_mm'], 'mm', 4)}, "
            f"added time {_num(c['added_time_s'], 's', 3)}, {zone}"
        )
    return lines


# --------------------------------------------------------------------------- figures


def _figure(nrows: int = 1, height_in: float = 3.0):
    """A headless figure with ``nrows`` stacked axes sharing the time axis."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 1.0 + height_in * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


# savefig metadata without the creation date, and a fixed salt for the SVG's element ids: the same
# run gives the same SVG or PDF bytes (a figure under version control changes only when the run does)
_NO_DATE = {"png": None, "svg": {"Date": None}, "pdf": {"CreationDate": None}}
_SVG_SALT = {"svg.hashsalt": "drsc_rt"}


def _save(fig, path: Path) -> Path:
    """Finish and write ``fig``; the format is the suffix of ``path`` (one of ``FORMATS``)."""
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
    fig.axes[-1].set_xlabel("t (s)")
    fmt = path.suffix[1:]
    from matplotlib import rc_context

    with atomic_write(path, "wb") as f, rc_context(_SVG_SALT):
        fig.savefig(f, format=fmt, dpi=110, metadata=_NO_DATE[fmt])
    return path


def _positions(ax, r: SimResult, title: str) -> None:
    for i in range(r.x_mm.shape[1]):
        ax.plot(r.t_s, r.x_mm[:, i], label=f"x{i + 1}")
    ax.plot(r.t_s, r.x_ref_undelayed_mm, "k:", label="x_ref(t)")
    ax.set(ylabel="position (mm)", title=title)


def _references(ax, r: SimResult, title: str) -> None:
    ax.plot(r.t_s, r.x_ref_undelayed_mm, "k:", label="x_ref(t), undelayed")
    for i in range(r.x_ref_mm.shape[1]):
        ax.plot(r.t_s, r.x_ref_mm[:, i], label=f"x_ref{i + 1}, delayed (used)")
    ax.set(ylabel="reference (mm)", title=title)


def _commands(ax, r: SimResult, title: str) -> None:
    for i in range(r.command_v.shape[1]):
        ax.plot(r.t_s, r.command_v[:, i], label=f"y{i + 1}")
    ax.set(ylabel="command (V)", title=title)


def _pressures(axes, r: SimResult, name: str) -> None:
    """One axes per cylinder: both chamber pressures in bar abs, with its supply and tank (absolute) if known."""
    plant = r.meta.get("plant", {})  # the resolved scenario; a HIL run's result may carry none
    ambient_bar = P_AMBIENT_PA / PA_PER_BAR
    for i, ax in enumerate(axes):
        ax.plot(r.t_s, r.pa_pa[:, i] / PA_PER_BAR, label=f"pa{i + 1}_bar_abs (chamber A)")
        ax.plot(r.t_s, r.pb_pa[:, i] / PA_PER_BAR, label=f"pb{i + 1}_bar_abs (chamber B)")
        table = plant.get(f"axis{i + 1}")
        if table is not None:  # the scenario's pressures are gauge: add the ambient
            ax.axhline(table["supply_pressure_bar"] + ambient_bar, color="k", ls=":", lw=0.8, label="supply")
            ax.axhline(table["tank_pressure_bar"] + ambient_bar, color="k", ls="--", lw=0.8, label="tank")
        ax.set(ylabel=f"axis {i + 1} pressure (bar abs)")
    axes[0].set_title(f"{name}: chamber pressures, absolute (gauge + {ambient_bar:g} bar)")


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
    paths = [write_timeseries(r, out_dir / "timeseries.csv")]

    for figure in run_figures(r, mode):
        if figure == "positions":
            fig, (ax,) = _figure()
            _positions(ax, r, f"{name}: positions")
        elif figure == "sync_error":
            fig, (ax,) = _figure()
            ax.plot(r.t_s, r.sync_error_mm, label="max |x_i - x_j|")
            ax.set(ylabel="sync error (mm)", title=f"{name}: synchronisation error")
        elif figure == "references":
            fig, (ax,) = _figure()
            _references(ax, r, f"{name}: references")
        elif figure == "commands":
            fig, (ax,) = _figure()
            _commands(ax, r, f"{name}: valve commands")
        elif figure == "tau_l":
            fig, (ax_tau, ax_l) = _figure(2)
            ax_tau.plot(r.t_s, r.tau_s, label="tau")
            ax_tau.set(ylabel="delay tau (s)", title=f"{name}: delay and action reference parameter")
            ax_l.plot(r.t_s, r.l_s, label="l")
            ax_l.plot(r.t_s, r.t_s, "k:", label="l = t (no delay)")
            ax_l.set(ylabel="l (s)")
        elif figure == "delta_x":
            fig, (ax,) = _figure()
            for i in range(r.delta_x_mm.shape[1]):
                ax.plot(r.t_s, r.delta_x_mm[:, i], label=f"delta_x{i + 1}")
            ax.set(ylabel="delta_x (mm)", title=f"{name}: tracking-difference estimates delta_x")
        else:  # pressures
            fig, axes = _figure(r.pa_pa.shape[1], height_in=2.2)
            _pressures(axes, r, name)
        paths.append(_save(fig, out_dir / f"{figure}.{fmt}"))
    return paths


# --------------------------------------------------------------------------- reproduction


@dataclass(frozen=True)
class Case:
    """One run of the reproduction: a built-in scenario with CLI-style overrides."""

    scenario: str
    controller: str
    k: float | None = None
    master: int | None = None
    paper_law: bool = False  # chi_filter_s = 0 and deadband_mm = 0: the paper's raw law

    @property
    def label(self) -> str:
        if self.controller != "drsc":
            return self.controller
        return f"drsc k={self.k:g}" + (PAPER_LAW if self.paper_law else "")


PATH1_K = (0.25, 1.0, 4.0)  # 1/(mm^2 s): the gains of the paper's Figs. 7-10

CASES: tuple[Case, ...] = (
    Case("path1", "independent"),
    Case("path1", "master-slave", master=2),
    *(Case("path1", "drsc", k=k) for k in PATH1_K),
    *(Case("path1", "drsc", k=k, paper_law=True) for k in PATH1_K),
    Case("path2", "independent"),
    Case("path2", "master-slave", master=2),
    Case("path2", "drsc", k=4.0),
    Case("path2", "drsc", k=4.0, paper_law=True),
)

Runs = dict[tuple[str, str], SimResult]  # (scenario, label) -> result


def run_reproduction(
    duration_s: float | None = None,
    progress: Callable[[int, int, str, float], None] | None = None,
    summaries: list[dict] | None = None,
) -> tuple[Runs, list[dict]]:
    """Run every case of ``CASES``; returns the results by (scenario, label) and the summaries.

    ``duration_s`` overrides every scenario's duration (None = the scenario's
    own). ``progress(index, total, name, elapsed_s)`` is called after each run.
    ``summaries``: a list to append each run's summary to as it completes
    (so an interrupted caller keeps those); default a new one.
    """
    runs: Runs = {}
    summaries = [] if summaries is None else summaries
    for index, case in enumerate(CASES, start=1):
        start = time.perf_counter()
        resolved = case_runs.resolve_case(
            scenario.load(case.scenario),
            paper_law=case.paper_law,
            controller=case.controller,
            k=case.k,
            master=case.master,
            duration_s=duration_s,
        )
        result, summary = case_runs.run_case(resolved)
        runs[(case.scenario, case.label)] = result
        summaries.append({"label": case.label, **summary})
        if progress is not None:
            progress(index, len(CASES), f"{case.scenario} {case.label}", time.perf_counter() - start)
    return runs, summaries


def _variants(ax, runs: Runs, path: str, labels: list[str], field: str, ylabel: str) -> None:
    """Plot ``field`` of each labelled run; DRSC runs also in their paper-law variant (dashed, same colour)."""
    for label in labels:
        r = runs[(path, label)]
        (line,) = ax.plot(r.t_s, getattr(r, field), label=label)
        paper = runs.get((path, label + PAPER_LAW))
        if paper is not None:
            ax.plot(paper.t_s, getattr(paper, field), "--", color=line.get_color(), label=label + PAPER_LAW)
    ax.set(ylabel=ylabel)


# The files reproduction_figures writes, in the paper's order, and last the trade study's and the beyond-the-paper
# section's (TRADE_FIGURE, BEYOND_FIGURE: written unless the trade study is off; tests/test_cli.py checks they agree).
FIGURES = (
    "fig03_positions.png",
    "fig04_sync_error.png",
    "fig05_references.png",
    "fig06_tau_l.png",
    "fig07_sync_error_k.png",
    "fig08_references_k.png",
    "fig09_tau_k.png",
    "fig10_l_k.png",
    "fig11_path2_positions.png",
    "fig12_path2_sync_error.png",
    "fig13_path2_commands.png",
    "fig14_path2_references.png",
    "fig15_path2_tau_l.png",
    "fig16_trade_study.png",
    "fig17_beyond_the_paper.png",
)


def reproduction_figures(runs: Runs, out_dir: Path) -> list[Path]:
    """The counterparts of the paper's Figs. 3-15 (package default solid, paper law dashed where shown)."""
    out_dir = Path(out_dir)
    k_labels = [f"drsc k={k:g}" for k in PATH1_K]
    p1, p2 = "path1", "path2"
    paths = []

    fig, (a, b) = _figure(2)
    _positions(a, runs[(p1, "independent")], "Fig. 3 (paper): path1 positions, independent control")
    _positions(b, runs[(p1, "drsc k=4")], "path1 positions, DRSC k=4")
    paths.append(_save(fig, out_dir / "fig03_positions.png"))

    fig, (ax,) = _figure()
    _variants(ax, runs, p1, ["independent", "master-slave", "drsc k=4"], "sync_error_mm", "sync error (mm)")
    ax.set_title("Fig. 4 (paper): path1 synchronisation error, independent / master-slave / DRSC k=4")
    paths.append(_save(fig, out_dir / "fig04_sync_error.png"))

    fig, (ax,) = _figure()
    _references(ax, runs[(p1, "drsc k=4")], "Fig. 5 (paper): path1 delayed vs undelayed reference, DRSC k=4")
    paths.append(_save(fig, out_dir / "fig05_references.png"))

    fig, (a, b) = _figure(2)
    _variants(a, runs, p1, ["drsc k=4"], "tau_s", "delay tau (s)")
    a.set_title("Fig. 6 (paper): path1 delay tau and action reference parameter l, DRSC k=4")
    _variants(b, runs, p1, ["drsc k=4"], "l_s", "l (s)")
    paths.append(_save(fig, out_dir / "fig06_tau_l.png"))

    fig, (ax,) = _figure()
    _variants(ax, runs, p1, k_labels, "sync_error_mm", "sync error (mm)")
    ax.set_title("Fig. 7 (paper): path1 synchronisation error for k = 0.25, 1, 4")
    paths.append(_save(fig, out_dir / "fig07_sync_error_k.png"))

    fig, (ax,) = _figure()
    ax.plot(runs[(p1, "drsc k=4")].t_s, runs[(p1, "drsc k=4")].x_ref_undelayed_mm, "k:", label="x_ref(t), undelayed")
    for label in k_labels:  # every axis tracks the same x_ref(l): show axis 1's
        r = runs[(p1, label)]
        ax.plot(r.t_s, r.x_ref_mm[:, 0], label=f"{label}: x_ref(l)")
    ax.set(ylabel="reference (mm)", title="Fig. 8 (paper): path1 delayed references for k = 0.25, 1, 4")
    paths.append(_save(fig, out_dir / "fig08_references_k.png"))

    fig, (ax,) = _figure()
    _variants(ax, runs, p1, k_labels, "tau_s", "delay tau (s)")
    ax.set_title("Fig. 9 (paper): path1 delay tau for k = 0.25, 1, 4")
    paths.append(_save(fig, out_dir / "fig09_tau_k.png"))

    fig, (ax,) = _figure()
    _variants(ax, runs, p1, k_labels, "l_s", "l (s)")
    ax.set_title("Fig. 10 (paper): path1 action reference parameter l for k = 0.25, 1, 4")
    paths.append(_save(fig, out_dir / "fig10_l_k.png"))

    fig, (a, b) = _figure(2)
    _positions(a, runs[(p2, "independent")], "Fig. 11 (paper): path2 positions, independent control")
    _positions(b, runs[(p2, "drsc k=4")], "path2 positions, DRSC k=4")
    paths.append(_save(fig, out_dir / "fig11_path2_positions.png"))

    fig, (ax,) = _figure()
    _variants(ax, runs, p2, ["independent", "master-slave", "drsc k=4"], "sync_error_mm", "sync error (mm)")
    ax.set_title("Fig. 12 (paper): path2 synchronisation error, independent / master-slave / DRSC k=4")
    paths.append(_save(fig, out_dir / "fig12_path2_sync_error.png"))

    fig, (a, b) = _figure(2)
    _commands(a, runs[(p2, "independent")], "Fig. 13 (paper): path2 valve commands, independent control")
    _commands(b, runs[(p2, "drsc k=4")], "path2 valve commands, DRSC k=4")
    paths.append(_save(fig, out_dir / "fig13_path2_commands.png"))

    fig, (ax,) = _figure()
    _references(ax, runs[(p2, "drsc k=4")], "Fig. 14 (paper): path2 delayed vs undelayed reference, DRSC k=4")
    paths.append(_save(fig, out_dir / "fig14_path2_references.png"))

    fig, (a, b) = _figure(2)
    _variants(a, runs, p2, ["drsc k=4"], "tau_s", "delay tau (s)")
    a.set_title("Fig. 15 (paper): path2 delay tau and action reference parameter l, DRSC k=4")
    _variants(b, runs, p2, ["drsc k=4"], "l_s", "l (s)")
    paths.append(_save(fig, out_dir / "fig15_path2_tau_l.png"))
    return paths


# (case, paper value, scenario, label, summary key, unit): the numbers the paper reports
PAPER_ROWS = (
    ("Path1 independent: max sync error", "1.26 mm", "path1", "independent", "max_sync_error_mm", "mm"),
    ("Path1 master/slave: max sync error", "0.75 mm", "path1", "master-slave", "max_sync_error_mm", "mm"),
    ("Path1 DRSC k=4: max sync error", "0.06 mm", "path1", "drsc k=4", "max_sync_error_mm", "mm"),
    ("Path1 DRSC k=0.25: max sync error", "0.31 mm", "path1", "drsc k=0.25", "max_sync_error_mm", "mm"),
    ("Path1 DRSC k=0.25: final delay tau", "0.105 s", "path1", "drsc k=0.25", "final_delay_s", "s"),
    ("Path2 independent: steady sync error", "6.55 mm", "path2", "independent", "final_sync_error_mm", "mm"),
    ("Path2 DRSC k=4: max sync error", "0.12 mm", "path2", "drsc k=4", "max_sync_error_mm", "mm"),
    ("Path2 DRSC k=4: final dtau/dt", "1", "path2", "drsc k=4", "final_delay_rate", ""),
)


def _lookup(summaries: list[dict]) -> dict[tuple[str, str], dict]:
    return {(s["scenario"], s["label"]): s for s in summaries}


def targets(summaries: list[dict], paper_law: bool = False) -> list[tuple[str, str, bool | None]]:
    """The ratio targets as (target, value text, passed); passed is None for a value only reported.

    ``paper_law`` picks the DRSC runs with the paper's unfiltered law; the
    independent and master/slave runs are the same in both variants.
    """
    by = _lookup(summaries)

    def get(path: str, label: str, key: str) -> float:
        if label.startswith("drsc") and paper_law:
            label += PAPER_LAW
        v = by[(path, label)][key]
        return math.nan if v is None else v

    out = []
    ind = get("path1", "independent", "max_sync_error_mm")
    ms = get("path1", "master-slave", "max_sync_error_mm")
    out.append(("Path1: master/slave max error < independent", f"{_num(ms)} vs {_num(ind, 'mm')}", ms < ind))
    e025 = get("path1", "drsc k=0.25", "max_sync_error_mm")
    out.append(("Path1: DRSC k=0.25 max error <= 0.4 x independent", f"{_num(e025 / ind)} x", e025 <= 0.4 * ind))
    tau025 = get("path1", "drsc k=0.25", "final_delay_s")
    out.append(("Path1: final delay at k=0.25 in 0.03 - 0.3 s", _num(tau025, "s"), 0.03 <= tau025 <= 0.3))
    e4 = get("path1", "drsc k=4", "max_sync_error_mm")
    out.append(("Path1: DRSC k=4 max error <= 0.1 x independent", f"{_num(e4 / ind)} x", e4 <= 0.1 * ind))
    errs = [get("path1", f"drsc k={k:g}", "max_sync_error_mm") for k in PATH1_K]
    taus = [get("path1", f"drsc k={k:g}", "final_delay_s") for k in PATH1_K]
    monotonic = all(a > b for a, b in pairwise(errs)) and all(a < b for a, b in pairwise(taus))
    text = f"errors {', '.join(_num(e) for e in errs)} mm; delays {', '.join(_num(t) for t in taus)} s"
    out.append(("Path1: error falls and delay grows as k rises (0.25, 1, 4)", text, monotonic))
    steady = get("path2", "independent", "final_sync_error_mm")
    out.append(("Path2: independent steady error several mm (>= 2 mm)", _num(steady, "mm"), steady >= 2.0))
    e2 = get("path2", "drsc k=4", "max_sync_error_mm")
    out.append(("Path2: DRSC k=4 max error (paper: 0.12 mm)", _num(e2, "mm"), None))
    rate = get("path2", "drsc k=4", "final_delay_rate")
    out.append(("Path2: DRSC k=4 final dtau/dt within 0.05 of 1", _num(rate), abs(rate - 1.0) <= 0.05))
    return out


def _verdict(passed: bool | None) -> str:
    return "reported" if passed is None else ("PASS" if passed else "FAIL")


def report_markdown(summaries: list[dict], trade: dict | None = None) -> str:
    """report.md of a reproduction from its summaries (each with ``scenario`` and ``label``) and, when given,
    the trade study's section (``trade_study``'s result)."""
    by = _lookup(summaries)
    durations = sorted({s["duration_s"] for s in summaries})
    lines = [
        "# DRSC reproduction: paper vs this package",
        "",
        "Generated by `drsc reproduce`. Every number below is computed from the runs in `summary.json`;",
        f"simulated time per run: {', '.join(f'{d:g}' for d in durations)} s.",
        '"Default" is the package\'s scenario as shipped (dtau/dt smoothed by `chi_filter_s`, dead-band',
        '`deadband_mm`); "paper law" is the same DRSC run with `chi_filter_s = 0` and `deadband_mm = 0`',
        "(every other setting, e.g. the leaky delta_x of `delta_x_forget_s`, as in the scenario).",
        "Independent and master/slave runs do not use either setting, so they have one column.",
        "",
        "## Paper vs this package",
        "",
        "| case | paper | this package (default) | this package (paper law) |",
        "|---|---|---|---|",
    ]
    for case, paper, path, label, key, unit in PAPER_ROWS:
        default = _num(by[(path, label)][key], unit)
        law = by.get((path, label + PAPER_LAW))
        law_text = _num(law[key], unit) if law is not None else "- (not a DRSC run)"
        lines.append(f"| {case} | {paper} | {default} | {law_text} |")
    lines += [
        "",
        "## Targets",
        "",
        "| target | default | | paper law | |",
        "|---|---|---|---|---|",
    ]
    for (name, v_def, ok_def), (_, v_law, ok_law) in zip(
        targets(summaries), targets(summaries, paper_law=True), strict=True
    ):
        lines.append(f"| {name} | {v_def} | {_verdict(ok_def)} | {v_law} | {_verdict(ok_law)} |")
    lines += [
        "",
        "## All runs",
        "",
        "| scenario | run | max sync error (mm) | final sync error (mm) | final tau (s) | final dtau/dt "
        "| max abs command (V) | added move time (s) | settle time (s) | fault |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        values = [s[k] for k in ("max_sync_error_mm", "final_sync_error_mm", "final_delay_s", "final_delay_rate")]
        values += [s["max_abs_command_v"], s.get("added_time_s"), s.get("settle_time_s")]
        cells = " | ".join(_num(v, digits=4) for v in values)
        lines.append(f"| {s['scenario']} | {s['label']} | {cells} | {s['fault'] or 'none'} |")
    lines += [
        "",
        f"Added move time: the time the last axis enters and stays within +/-{scenario.SETTLE_TOLERANCE_MM:g} mm of",
        "the final target (the settle time) minus the same time for the undelayed reference x_ref(t);",
        '"-" where the axes had not settled by the end of the run (README, "Outputs").',
    ]
    if trade is not None:
        lines += ["", trade_markdown(trade).rstrip("\n")]
        if _has_beyond(trade):
            lines += ["", beyond_markdown(trade).rstrip("\n")]
    lines += ["", "## Figures", ""]
    written = FIGURES if trade is None or _has_beyond(trade) else tuple(n for n in FIGURES if n != BEYOND_FIGURE)
    lines += [f"- ![{name}]({name})" for name in written if trade is not None or name not in STUDY_FIGURES]
    lines += ["", "## Why the numbers differ", "", "See docs/calibration.md.", ""]
    return "\n".join(lines)


def reproduce(
    out_dir: str | Path,
    duration_s: float | None = None,
    progress: Callable[[int, int, str, float], None] | None = None,
    summaries: list[dict] | None = None,
    *,
    trade: bool = True,
    trade_trials: int | None = None,
    trade_robust: bool = True,
    trade_backend=None,
) -> list[dict]:
    """Run the reproduction and write the figures, report.md and, last, summary.json to ``out_dir``.

    ``trade``: after the runs, the trade study (``trade_study``: every controller's tuned Pareto front on
    path1 and path2, nominal and, with ``trade_robust``, on the +/- 20 % Monte Carlo set) of ``trade_trials``
    trials per controller and path (None: DEFAULT_TRADE_TRIALS, or SHORT_TRADE_TRIALS when ``duration_s``
    shortens the runs), on ``trade_backend`` (None: a process pool, serial when ``duration_s`` is given); it
    adds TRADE_FIGURE, TRADE_JSON (the
    fronts: summary.json stays the list of the runs' summaries) and a section of report.md, and from the
    same studies the section "beyond the paper" (every controller of BEYOND_CONTROLLERS: BEYOND_FIGURE,
    BEYOND_JSON, BEYOND_POINTS/ and a section of report.md). ``progress`` is
    also called after each of its studies, with ``index = total = 0`` and ``elapsed_s`` that study's.

    Returns the summaries (also appended to ``summaries`` as the runs
    complete, when given). Interrupted during the runs (KeyboardInterrupt,
    drsc_rt._interrupt.Terminated): summary.json gets the runs completed and
    an entry for the one interrupted, whose ``fault`` names the signal (no
    figures, no report.md: they need every run), then the exception goes on.
    A file that cannot be written: see ``write_outputs``.
    """
    folder = prepare_output_dir(out_dir)  # fail before minutes of work, not after
    summaries = [] if summaries is None else summaries
    if trade_trials is None:
        trade_trials = DEFAULT_TRADE_TRIALS if duration_s is None else SHORT_TRADE_TRIALS
    if trade_backend is None and duration_s is not None:  # the smoke study of a shortened run: no pool to start
        from drsc_rt.study.backends import SerialBackend

        trade_backend = SerialBackend()
    study = None
    try:
        runs, _ = run_reproduction(duration_s, progress, summaries)
        if trade:
            study = trade_study(
                trade_trials,
                duration_s=duration_s,
                robust=trade_robust,
                backend=trade_backend,
                progress=(lambda name, elapsed: progress(0, 0, f"trade study {name}", elapsed)) if progress else None,
            )
    except KeyboardInterrupt as exc:
        if len(summaries) == len(CASES):  # after the last run, before the outputs
            name = signal_name(exc)
            _mark_output_error(summaries, f"interrupted by {name} before the figures and report.md were written")
        else:
            case = CASES[len(summaries)]
            summaries.append(
                {
                    "label": case.label,
                    "scenario": case.scenario,
                    "controller": case.controller,
                    "fault": f"stopped by {signal_name(exc)} before this run completed",
                }
            )
        try:
            write_json(summaries, folder / "summary.json")
        except OutputError:
            pass  # nowhere to write: the interruption is still what is reported
        raise

    def others() -> list[Path]:
        paths = reproduction_figures(runs, folder)
        if study is not None:
            paths.append(trade_figure(study, folder / TRADE_FIGURE))
            paths.append(write_json(trade_view(study), folder / TRADE_JSON))
            if _has_beyond(study):
                paths.append(beyond_figure(study, folder / BEYOND_FIGURE))
                paths += write_beyond_points(study, folder)
                paths.append(write_json(beyond_view(study), folder / BEYOND_JSON))
        _write_text(folder / "report.md", report_markdown(summaries, study))
        return [*paths, folder / "report.md"]

    write_outputs(summaries, folder / "summary.json", others)
    return summaries


# --------------------------------------------------------------------------- the trade study (issue 11, item 5)

TRADE_PATHS = ("path1", "path2")
TRADE_CONTROLLERS = ("drsc", "master-slave", "independent")  # the trade study's section, TRADE_FIGURE and JSON
TRADE_LIMITS_S = (0.1, 0.2, 0.5)  # s: the added move times of the table's columns
#: A shortened reproduction (``duration_s`` given, as in the tests) runs SHORT_TRADE_TRIALS, a smoke test
#: of the outputs rather than a study (DEFAULT_TRADE_TRIALS otherwise: drsc_rt.vocabulary).
SHORT_TRADE_TRIALS = 4
TRADE_ROBUST_PCT = 20.0  # +/- % on every axis's air fraction, leakages and supply pressure
TRADE_ROBUST_SAMPLES = 8  # plant variants besides the nominal one
TRADE_SEED = 0
TRADE_FIGURE = "fig16_trade_study.png"
TRADE_JSON = "trade_study.json"

# ---- beyond the paper (issue 12, item 5): the same studies, two more controllers
#: DRSC+: mode drsc with sign_aware on, the look-ahead slow zone from the plant's contact minus
#: SLOW_ZONE_MARGIN_MM, and these tuned (the paper's k, the inner gains and the options beyond the paper).
DRSC_PLUS = "drsc+"
DRSC_PLUS_PARAMS = (
    "k",
    "axis.kp_per_s",
    "axis.ki_per_s2",
    "dob_hz",
    "valve_gain_memory_s",
    "delay_accel_limit_per_s",
    "slow_zone_rate",
)
#: mm before the contact where the slow zone starts: issue 12's hand-measured setting (-32 mm on path1, whose
#: contact is at -30 mm), not tuned. The reference x_ref leads the axes by their following error, so the zone
#: on x_ref is entered before the axes touch; the look-ahead (slow_zone_lead_s) has dl/dt down at the zone.
SLOW_ZONE_MARGIN_MM = 2.0
#: The section's controllers, in its table's order; STUDY_CONTROLLERS: every one trade_study tunes.
BEYOND_CONTROLLERS = ("independent", "master-slave", "cross-coupled", "drsc", DRSC_PLUS)
STUDY_CONTROLLERS = (*TRADE_CONTROLLERS, "cross-coupled", DRSC_PLUS)
BEYOND_FIGURE = "fig17_beyond_the_paper.png"
BEYOND_JSON = "beyond_the_paper.json"
BEYOND_POINTS = "beyond_the_paper"  # folder: each point of the section's table as a scenario TOML
STUDY_FIGURES = (TRADE_FIGURE, BEYOND_FIGURE)


def _trade_point(t: dict) -> dict:
    """A front point or reference as trade_study.json holds it (the tuner's dict without its bookkeeping)."""
    return {k: t[k] for k in ("params", "error_mm", "added_time_s", "feasible", "nominal") if k in t} | (
        {"label": t["label"]} if "label" in t else {"trial": t.get("trial")}
    )


def contact_zone(resolved: dict) -> dict:
    """DRSC+'s slow zone from a resolved scenario: the plant's environment contact x* (eq. 30: the environment
    pushes back where x >= x*, plant.axisN.environment_contact_mm; the first one a rising path meets, the least
    over the axes) minus SLOW_ZONE_MARGIN_MM, and that contact; ``from_mm`` None when the path never reaches it
    (no zone: slow_zone_rate then does nothing)."""
    contact = min(a["environment_contact_mm"] for a in resolved["plant"].values())
    top = max([resolved["path"]["start_mm"], *(m["to_mm"] for m in resolved["path"]["move"])])
    reached = top >= contact
    return {
        "contact_mm": contact,
        "margin_mm": SLOW_ZONE_MARGIN_MM,
        "from_mm": contact - SLOW_ZONE_MARGIN_MM if reached else None,
        "source": "plant.axisN.environment_contact_mm (least over the axes)",
    }


def trade_base(path: str, controller: str, duration_s: float | None = None) -> tuple[dict, dict]:
    """The resolved scenario a trade study of ``controller`` (a name of STUDY_CONTROLLERS) on ``path`` starts from,
    and the [controller] keys it sets on top of the shipped scenario (dotted: value)."""
    mode = "drsc" if controller == DRSC_PLUS else controller
    master = 2 if mode == "master-slave" else None
    base = case_runs.resolve_case(scenario.load(path), controller=mode, master=master, duration_s=duration_s)
    fixed: dict = {"controller.mode": mode}
    if master is not None:
        fixed["controller.master_axis"] = master
    if controller == DRSC_PLUS:
        fixed["controller.sign_aware"] = True
        zone = contact_zone(base)
        if zone["from_mm"] is not None:
            fixed["controller.slow_zone_from_mm"] = zone["from_mm"]
        for key, value in fixed.items():
            base["controller"][key.split(".", 1)[1]] = value
        base = scenario.resolve(base)
    return base, fixed


def trade_params(controller: str) -> tuple[str, ...]:
    """The names a trade study of ``controller`` tunes: DRSC_PLUS_PARAMS for DRSC+, else the tuner's defaults."""
    from drsc_rt.study import tune

    return DRSC_PLUS_PARAMS if controller == DRSC_PLUS else tune.DEFAULT_PARAMS[controller]


def trade_point_scenario(path: str, controller: str, params: dict, duration_s: float | None = None) -> dict:
    """The resolved nominal scenario of a point (``params``: {name: value}) of a trade study: what its TOML holds."""
    from drsc_rt.study import engine, tune

    base, _ = trade_base(path, controller, duration_s)
    n_axes = len(base["plant"])
    assignment = {k: float(v) for name, v in params.items() for k in tune.TuneParam(name, 0.0, 1.0, False).keys(n_axes)}
    return engine.build_variants(engine.resolve_base(base), [assignment])[0]


def trade_study(
    trials: int = DEFAULT_TRADE_TRIALS,
    *,
    duration_s: float | None = None,
    robust: bool = True,
    backend=None,
    progress: Callable[[str, float], None] | None = None,
    seed: int = TRADE_SEED,
    controllers: tuple[str, ...] = STUDY_CONTROLLERS,
) -> dict:
    """The tuned Pareto fronts of every controller of ``controllers`` on path1 and path2
    (drsc_rt.study.tune.Tuner: ``trade_base``'s scenario, ``trade_params``' names, ``trials`` each), nominal
    and, with ``robust``, on +/- TRADE_ROBUST_PCT % plant variants (95th percentile); per set, path and
    controller: the front, the references (the untuned defaults and, for DRSC, the paper's k = 0.25, 1, 4 of
    the shipped scenario), the best point at each added time of TRADE_LIMITS_S and the trial of least error
    without a fault (feasible or not). ``backend``: a drsc_rt.study backend (default: a process pool of every
    CPU). ``progress(name, elapsed_s)`` after each study. ``trade_view`` and ``beyond_view`` are the two
    sections' parts of the result.
    """
    from drsc_rt.study import tune
    from drsc_rt.study.backends import PoolBackend

    unknown = [c for c in controllers if c not in STUDY_CONTROLLERS]
    if unknown:
        raise ConfigError(f"trade study: unknown controller {unknown[0]!r}; allowed: {', '.join(STUDY_CONTROLLERS)}")
    sets = [("nominal", None)] + ([("robust", TRADE_ROBUST_PCT)] if robust else [])
    tuners = []
    fixed: dict = {p: {} for p in TRADE_PATHS}
    zones = {}
    for set_name, pct in sets:
        for path in TRADE_PATHS:
            for controller in controllers:
                base, fixed[path][controller] = trade_base(path, controller, duration_s)
                if controller == DRSC_PLUS:
                    zones[path] = contact_zone(base)
                tuner = tune.Tuner(
                    base,
                    params=tune.parse_params(",".join(trade_params(controller)), base["controller"]["mode"]),
                    trials=trials,
                    seed=seed,
                    robust_pct=pct,
                    robust_samples=TRADE_ROBUST_SAMPLES,
                    paper_references=controller != DRSC_PLUS,
                )
                tuners.append((set_name, path, controller, tuner))  # every study checked before any runs
    own = backend is None
    backend = PoolBackend() if own else backend
    out: dict = {
        "trials": int(trials),
        "seed": int(seed),
        "duration_s": duration_s,
        "limits_s": list(TRADE_LIMITS_S),
        "robust_pct": TRADE_ROBUST_PCT if robust else None,
        "robust_samples": TRADE_ROBUST_SAMPLES if robust else 0,
        "robust_quantile": tune.ROBUST_QUANTILE if robust else None,
        "saturation_share": tune.SATURATION_SHARE,
        "controllers": list(controllers),
        "fixed": fixed,
        "slow_zone": zones,
        "sets": {name: {p: {} for p in TRADE_PATHS} for name, _ in sets},
    }
    try:
        if own:
            backend.start()
        for set_name, path, controller, tuner in tuners:
            start = time.perf_counter()
            r = tuner.run(backend)
            refs = [_trade_point(x) for x in r["references"]]
            front = [_trade_point(x) for x in r["front"]]
            clean = [t for t in r["all_trials"] if t["faulted_runs"] == 0]
            least = min(clean, key=lambda t: t["error_mm"]) if clean else None
            out["sets"][set_name][path][controller] = {
                "mode": tuner.controller,
                "params": [p["name"] for p in r["params"]],
                "trials": r["trials"],
                "feasible_trials": r["feasible_trials"],
                "runs_per_trial": r["runs_per_trial"],
                "hypervolume": r["hypervolume"],
                "front": front,
                "references": refs,
                "best_within": tune.best_within(front, TRADE_LIMITS_S),
                "references_best_within": {
                    x["label"]: tune.best_within([x] if x["feasible"] else [], TRADE_LIMITS_S) for x in refs
                },
                "least_error_trial": None
                if least is None
                else _trade_point(least)
                | {k: least[k] for k in ("unsettled_runs", "faulted_runs", "max_saturated_time_s")},
            }
            if progress is not None:
                progress(f"{set_name} {path} {controller}", time.perf_counter() - start)
    finally:
        if own:
            backend.close()
    return out


def _subset(study: dict, controllers: tuple[str, ...]) -> dict:
    """``study`` with its sets holding only ``controllers`` (in that order, those it has)."""
    sets = {
        name: {p: {c: cs[c] for c in controllers if c in cs} for p, cs in paths.items()}
        for name, paths in study["sets"].items()
    }
    studied = study.get("controllers", controllers)
    return {**study, "controllers": [c for c in controllers if c in studied], "sets": sets}


def trade_view(study: dict) -> dict:
    """The trade study's part of ``trade_study``'s result (TRADE_CONTROLLERS; TRADE_JSON, TRADE_FIGURE)."""
    out = _subset(study, TRADE_CONTROLLERS)
    for key in ("fixed", "slow_zone"):
        out.pop(key, None)
    return out


def _has_beyond(study: dict) -> bool:
    return all(c in cs for paths in study["sets"].values() for cs in paths.values() for c in BEYOND_CONTROLLERS)


def beyond_view(study: dict) -> dict:
    """The section beyond the paper's part of ``trade_study``'s result (BEYOND_CONTROLLERS; BEYOND_JSON), with
    DRSC+'s definition and each listed point's TOML name (``beyond_points``)."""
    out = _subset(study, BEYOND_CONTROLLERS)
    out["fixed"] = {p: {c: f for c, f in cs.items() if c in BEYOND_CONTROLLERS} for p, cs in study["fixed"].items()}
    out["drsc_plus"] = {
        "mode": "drsc",
        "params": list(DRSC_PLUS_PARAMS),
        "slow_zone": study["slow_zone"],
        "note": "sign_aware on, the slow zone from the plant's contact minus the margin (to the scenario's "
        "slow_zone_to_mm), every other key the shipped scenario's",
    }
    out["points"] = {f"{s}/{p}/{c}/{t}": name for (s, p, c, t), name in beyond_points(study).items()}
    return out


def _file_name(controller: str) -> str:
    return controller.replace("+", "-plus")


def beyond_points(study: dict) -> dict[tuple[str, str, str, int], str]:
    """(set, path, controller, trial) -> the TOML name (under BEYOND_POINTS/) of each point the section's table
    lists: the best at each added time and the front's least error."""
    out = {}
    for set_name, paths in study["sets"].items():
        for path, cs in paths.items():
            for controller in BEYOND_CONTROLLERS:
                c = cs.get(controller)
                if c is None:
                    continue
                listed = [p for p in c["best_within"].values() if p is not None] + c["front"][:1]
                for p in listed:
                    key = (set_name, path, controller, p["trial"])
                    out[key] = f"{BEYOND_POINTS}/{set_name}_{path}_{_file_name(controller)}_trial{p['trial']:03d}.toml"
    return out


def write_beyond_points(study: dict, folder: Path) -> list[Path]:
    """Each point of beyond_points as a scenario TOML (its nominal scenario: runs unchanged with drsc simulate)."""
    folder = Path(folder)
    points = beyond_points(study)
    if points:
        (folder / BEYOND_POINTS).mkdir(exist_ok=True)
    paths = []
    for (set_name, path, controller, trial), name in points.items():
        c = study["sets"][set_name][path][controller]
        params = next(p["params"] for p in c["front"] if p["trial"] == trial)
        text = scenario.dumps(trade_point_scenario(path, controller, params, study["duration_s"]))
        _write_text(folder / name, text)
        paths.append(folder / name)
    return paths


def _cell(p: dict | None) -> str:
    return "-" if p is None else f"{_num(p['error_mm'], 'mm')} at {_num(p['added_time_s'], 's')}"


def trade_markdown(study: dict) -> str:
    """The trade-study section of report.md: per set, the best point per controller within each added time."""
    study = trade_view(study)
    limits = study["limits_s"]
    lines = [
        "## Trade study: tuned Pareto fronts",
        "",
        f"`drsc tune` (drsc_rt/study/tune.py) of every controller on path1 and path2, {study['trials']} trials each",
        f"(seed {study['seed']}), over its default parameters (drsc: k, deadband_mm, axis.kp_per_s, axis.ki_per_s2;",
        "master-slave and independent: axis.kp_per_s, axis.ki_per_s2); objectives max sync error and added move",
        "time, feasible when no run faulted, every run settled and no command sat at its limit longer than",
        f"{study['saturation_share']:.0%} of the move. Each cell: the least max sync error among the front's points",
        "with an added move time at most the column's, and that point's added time; '-' where no feasible point",
        "has. The rows 'paper k = ...' are the shipped DRSC scenario at the paper's three gains (untuned).",
        f"Fronts: `{TRADE_FIGURE}` and `{TRADE_JSON}`.",
    ]
    titles = _set_titles(study)
    for set_name, paths in study["sets"].items():
        lines += ["", f"### {titles[set_name]}", ""]
        limit_columns = " | ".join(f"added time <= {lim:g} s" for lim in limits)
        lines.append(f"| path | controller | {limit_columns} | front points (paper k: its own point) |")
        lines.append("|---|---|" + "---|" * len(limits) + "---|")
        for path, controllers in paths.items():
            for controller, c in controllers.items():
                cells = " | ".join(_cell(c["best_within"][f"{lim:g}"]) for lim in limits)
                lines.append(f"| {path} | {controller} (tuned) | {cells} | {len(c['front'])} |")
            drsc = controllers.get("drsc")
            for label, best in (drsc or {}).get("references_best_within", {}).items():
                if label.startswith("paper"):
                    cells = " | ".join(_cell(best[f"{lim:g}"]) for lim in limits)
                    ref = next(r for r in drsc["references"] if r["label"] == label)
                    at = f"{_num(ref['error_mm'], 'mm')} at {_num(ref['added_time_s'], 's')}"
                    lines.append(
                        f"| {path} | drsc {label} | {cells} | ({at}{'' if ref['feasible'] else ', infeasible'}) |"
                    )
    return "\n".join(lines) + "\n"


def _set_titles(study: dict) -> dict:
    """The heading of each set (with --no-robust there is no robust set, and no robust_pct to format)."""
    out = {"nominal": "Nominal plant"}
    if study["robust_pct"] is not None:
        out["robust"] = (
            f"Robust: nominal plant and {study['robust_samples']} Monte Carlo variants of "
            f"+/-{study['robust_pct']:g} % on every axis's air fraction, leakages and supply pressure "
            f"(Latin hypercube); both objectives the {study['robust_quantile'] * 100:g}th percentile over the set"
        )
    return out


def _least_cell(t: dict | None, runs: int) -> str:
    """The trial of least error without a fault: its error, added time, and why it is off the front."""
    if t is None:
        return "- (every trial faulted)"
    if t["unsettled_runs"]:
        why = "not settled" if runs == 1 else f"not settled in {t['unsettled_runs']} of {runs} runs"
        return f"{_num(t['error_mm'], 'mm')} ({why})"
    text = _cell(t)
    return text if t["feasible"] else f"{text} (saturated {_num(t['max_saturated_time_s'], 's')})"


BEYOND_LABELS = {
    "independent": "independent axes",
    "master-slave": "master-slave (master axis 2)",
    "cross-coupled": "cross-coupled (Koren)",
    "drsc": "DRSC, the paper's law",
    DRSC_PLUS: "DRSC+",
}


def beyond_markdown(study: dict) -> str:
    """The section "beyond the paper" of report.md: per set, the best point per controller of BEYOND_CONTROLLERS
    within each added time, the front's least error and the least error of any trial without a fault."""
    view = beyond_view(study)
    limits = view["limits_s"]
    points = view["points"]
    zone = view["drsc_plus"]["slow_zone"]
    zone_text = "; ".join(
        f"{p}: contact {z['contact_mm']:g} mm, zone from {_num(z['from_mm'])} mm" for p, z in zone.items()
    )
    any_set = next(iter(view["sets"].values()))
    tuned = {c: ", ".join(any_set[TRADE_PATHS[0]][c]["params"]) for c in BEYOND_CONTROLLERS}
    lines = [
        "## Beyond the paper: every controller tuned with the same budget",
        "",
        "The trade study's tuner again, with the same trial budget for every controller "
        f"({view['trials']} trials, seed {view['seed']}, the same objectives and feasibility), and two controllers",
        "the paper does not have (issue 12; docs/options.md explains each option):",
        "",
    ]
    for c in BEYOND_CONTROLLERS:
        lines.append(f"- **{BEYOND_LABELS[c]}** (`{c}`): tuned {tuned[c]}.")
    lines += [
        "",
        "DRSC+ is mode drsc with `sign_aware = true` and the look-ahead slow zone (`slow_zone_from_mm`) starting",
        f"{SLOW_ZONE_MARGIN_MM:g} mm before the environment's contact, which comes from the plant table",
        "(`plant.axisN.environment_contact_mm`, eq. 30: the environment pushes back where x >= x*; the least over",
        f"the axes), i.e. a contact the rig knows; {zone_text}. The zone runs to the scenario's",
        "`slow_zone_to_mm`; the Monte Carlo set does not move the contact. Every other key is the shipped",
        "scenario's (`deadband_mm`, `chi_filter_s`, no `load_feedforward`). 'DRSC, the paper's law' is the trade",
        "study's drsc (the shipped scenario's law, tuned). The disturbance observer (`dob_hz`) is tuned for",
        "DRSC+ only; the other controllers tune their own defaults.",
        "",
        "Cells as in the trade study (the least max sync error among the front's points with an added move time",
        "at most the column's); 'front' is the front's least error at any added time; 'any trial' the least",
        "error among all trials without a fault, feasible or not, with the reason it is off the front (path2's",
        "stalled axis never reaches the target, so no run there settles and every front is empty). Each listed",
        f"point's scenario is a TOML in `{BEYOND_POINTS}/` (the nominal plant: `drsc simulate` gives its nominal",
        f"figures). Fronts: `{BEYOND_FIGURE}`; everything: `{BEYOND_JSON}`.",
    ]
    titles = _set_titles(view)
    for set_name, paths in view["sets"].items():
        lines += ["", f"### {titles[set_name]}", ""]
        limit_columns = " | ".join(f"added time <= {lim:g} s" for lim in limits)
        lines.append(f"| path | controller | {limit_columns} | front | any trial | feasible trials |")
        lines.append("|---|---|" + "---|" * len(limits) + "---|---|---|")
        for path, controllers in paths.items():
            for controller, c in controllers.items():
                cells = " | ".join(_cell(c["best_within"][f"{lim:g}"]) for lim in limits)
                front = _cell(c["front"][0]) if c["front"] else "-"
                least = _least_cell(c["least_error_trial"], c["runs_per_trial"])
                lines.append(
                    f"| {path} | {controller} | {cells} | {front} | {least} | {c['feasible_trials']}/{c['trials']} |"
                )
    if points:
        lines += ["", f"Listed points: {len(points)} TOMLs in `{BEYOND_POINTS}/`."]
    return "\n".join(lines) + "\n"


def trade_figure(study: dict, path: Path) -> Path:
    """One panel per path: each controller's front (nominal solid, robust dashed), the paper's k marked."""
    from drsc_rt.study import outputs

    study = trade_view(study)
    fig, axes = _figure(len(TRADE_PATHS), height_in=4.0)
    colours = dict(zip(TRADE_CONTROLLERS, ("C3", "C0", "C2"), strict=True))
    marks = iter(("v", "s", "^"))
    k_marks = {}
    for ax, p in zip(axes, TRADE_PATHS, strict=True):
        top = []
        for set_name, paths in study["sets"].items():
            style = "-o" if set_name == "nominal" else "--."
            for controller, c in paths[p].items():
                front = c["front"]
                if front:
                    ax.step(
                        [t["added_time_s"] for t in front],
                        [t["error_mm"] for t in front],
                        style,
                        where="post",
                        color=colours[controller],
                        ms=4,
                        label=f"{controller} ({set_name}, {len(front)} points)",
                    )
                    top += [t["error_mm"] for t in front]
                for r in c["references"]:
                    if not r["label"].startswith("paper"):
                        continue
                    if r["label"] not in k_marks:
                        k_marks[r["label"]] = next(marks)
                    m = k_marks[r["label"]]
                    ax.plot(
                        [r["added_time_s"]],
                        [r["error_mm"]],
                        m,
                        color="k" if set_name == "nominal" else "0.5",
                        ms=7,
                        mfc="k" if set_name == "nominal" and r["feasible"] else "none",
                        label=f"{r['label']} ({set_name}{'' if r['feasible'] else ', infeasible'})",
                    )
                    top.append(r["error_mm"])
        for lim in study["limits_s"]:
            ax.axvline(lim, color="0.7", lw=0.8, ls=":")
        if top:
            ax.set_ylim(0.0, 1.1 * max(top))
        ax.set(
            ylabel="max sync error (mm)",
            title=f"{p}: tuned Pareto fronts, {study['trials']} trials per controller",
        )
    return outputs._save(fig, path, "added move time (s)")


def beyond_figure(study: dict, path: Path) -> Path:
    """One panel per path: each controller of BEYOND_CONTROLLERS, its front (nominal solid, robust dashed) and,
    where its front is empty, its least-error trial without a fault (hollow, infeasible); log error axis."""
    from drsc_rt.study import outputs

    view = beyond_view(study)
    fig, axes = _figure(len(TRADE_PATHS), height_in=4.5)
    colours = dict(zip(BEYOND_CONTROLLERS, ("C2", "C0", "C1", "C3", "C4"), strict=True))
    for ax, p in zip(axes, TRADE_PATHS, strict=True):
        for set_name, paths in view["sets"].items():
            nominal = set_name == "nominal"
            for controller, c in paths[p].items():
                front = c["front"]
                if front:
                    ax.step(
                        [t["added_time_s"] for t in front],
                        [t["error_mm"] for t in front],
                        "-o" if nominal else "--.",
                        where="post",
                        color=colours[controller],
                        ms=4,
                        lw=1.6 if controller == DRSC_PLUS else 1.0,
                        label=f"{controller} ({set_name}, {len(front)} points)",
                    )
                elif c["least_error_trial"] is not None:
                    t = c["least_error_trial"]
                    ax.plot(
                        [t["added_time_s"]],
                        [t["error_mm"]],
                        "o" if nominal else "s",
                        color=colours[controller],
                        mfc="none",
                        ms=7,
                        label=f"{controller} ({set_name}): none feasible, least error",
                    )
        for lim in view["limits_s"]:
            ax.axvline(lim, color="0.7", lw=0.8, ls=":")
        ax.set_yscale("log")
        ax.set(
            ylabel="max sync error (mm)",
            title=f"{p}: beyond the paper, tuned fronts, {view['trials']} trials per controller",
        )
        if any(not paths[p][c]["front"] for paths in view["sets"].values() for c in paths[p]):
            ax.text(  # where a hollow marker's added time comes from
                0.01,
                0.01,
                "hollow: no feasible trial; the least error of a trial without a fault, at its added time "
                "(the run's duration where it never settled)",
                transform=ax.transAxes,
                fontsize="x-small",
                color="0.3",
            )
    return outputs._save(fig, path, "added move time (s)")
