"""The paper's reproduction: its cases, figures 3-15, the targets, report.md; ``reproduce`` writes it all. Not RT-safe.

``reproduce(out_dir)`` runs CASES (drsc_rt.runs, as ``drsc simulate``), then
the trade study (drsc_rt.reproduce.trade), and writes the figures (FIGURES),
report.md and, last, summary.json (drsc_rt.output.files.write_outputs).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

from drsc_rt import runs as case_runs
from drsc_rt import scenario
from drsc_rt._interrupt import signal_name
from drsc_rt.errors import OutputError
from drsc_rt.output.figures import new_figure, plot_commands, plot_positions, plot_references, save
from drsc_rt.output.files import mark_output_error, prepare_output_dir, write_json, write_outputs, write_text
from drsc_rt.output.text import format_number
from drsc_rt.reproduce.trade import (
    BEYOND_FIGURE,
    BEYOND_JSON,
    SHORT_TRADE_TRIALS,
    STUDY_FIGURES,
    TRADE_FIGURE,
    TRADE_JSON,
    beyond_figure,
    beyond_markdown,
    beyond_view,
    has_beyond,
    study_count,
    study_names,
    trade_figure,
    trade_markdown,
    trade_study,
    trade_view,
    write_beyond_points,
)
from drsc_rt.simulation import SimResult
from drsc_rt.vocabulary import DEFAULT_TRADE_TRIALS

__all__ = [
    "step_names",
    "Case",
    "CASES",
    "PAPER_LAW",
    "FIGURES",
    "run_reproduction",
    "reproduction_figures",
    "targets",
    "report_markdown",
    "reproduce",
]

PAPER_LAW = " (paper law, unfiltered)"  # label suffix of the runs with chi_filter_s = 0 and deadband_mm = 0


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
    """Plot ``field`` of each labelled run; DRSC runs also in their paper-law variant (dashed, same colour,
    thin and pale beneath the solid curves: the unfiltered law chatters, and must not hide them)."""
    for label in labels:
        r = runs[(path, label)]
        (line,) = ax.plot(r.t_s, getattr(r, field), label=label, linewidth=1.8, zorder=3)
        paper = runs.get((path, label + PAPER_LAW))
        if paper is not None:
            ax.plot(
                paper.t_s,
                getattr(paper, field),
                "--",
                color=line.get_color(),
                label=label + PAPER_LAW,
                linewidth=0.8,
                alpha=0.45,
                zorder=2,
            )
    ax.set(ylabel=ylabel)


def _sync_error_figure(runs: Runs, path: str, title: str, file: Path) -> Path:
    """Figs. 4 and 12: max |x_i - x_j| of independent / master-slave / DRSC k=4 (paper law beneath), then e_s."""
    labels = ["independent", "master-slave", "drsc k=4"]
    fig, (ax, signed) = new_figure(2)
    _variants(ax, runs, path, labels, "sync_error_mm", "max |x_i - x_j| (mm)")
    ax.set_title(title)
    _signed_sync_error(signed, runs, path, labels)
    return save(fig, file)


def _signed_sync_error(ax, runs: Runs, path: str, labels: list[str]) -> None:
    """The paper's signed e_s = x1 - x2 (eq. 31) of each labelled run (the other panel: max |x_i - x_j|)."""
    for label in labels:
        r = runs[(path, label)]
        ax.plot(r.t_s, r.x_mm[:, 0] - r.x_mm[:, 1], label=label, linewidth=1.5)
    ax.axhline(0.0, color="0.5", linewidth=0.6)
    ax.set(ylabel="e_s = x1 - x2 (mm)")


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

    fig, (a, b) = new_figure(2)
    plot_positions(a, runs[(p1, "independent")], "Fig. 3 (paper): path1 positions, independent control")
    plot_positions(b, runs[(p1, "drsc k=4")], "path1 positions, DRSC k=4")
    paths.append(save(fig, out_dir / "fig03_positions.png"))

    title = "Fig. 4 (paper): path1 synchronisation error, independent / master-slave / DRSC k=4"
    paths.append(_sync_error_figure(runs, p1, title, out_dir / "fig04_sync_error.png"))

    fig, (ax,) = new_figure()
    plot_references(ax, runs[(p1, "drsc k=4")], "Fig. 5 (paper): path1 delayed vs undelayed reference, DRSC k=4")
    paths.append(save(fig, out_dir / "fig05_references.png"))

    fig, (a, b) = new_figure(2)
    _variants(a, runs, p1, ["drsc k=4"], "tau_s", "delay tau (s)")
    a.set_title("Fig. 6 (paper): path1 delay tau and action reference parameter l, DRSC k=4")
    _variants(b, runs, p1, ["drsc k=4"], "l_s", "l (s)")
    paths.append(save(fig, out_dir / "fig06_tau_l.png"))

    fig, (ax,) = new_figure()
    _variants(ax, runs, p1, k_labels, "sync_error_mm", "max |x_i - x_j| (mm)")
    ax.set_title("Fig. 7 (paper): path1 synchronisation error for k = 0.25, 1, 4")
    paths.append(save(fig, out_dir / "fig07_sync_error_k.png"))

    fig, (ax,) = new_figure()
    ax.plot(runs[(p1, "drsc k=4")].t_s, runs[(p1, "drsc k=4")].x_ref_undelayed_mm, "k:", label="x_ref(t), undelayed")
    for label in k_labels:  # every axis tracks the same x_ref(l): show axis 1's
        r = runs[(p1, label)]
        ax.plot(r.t_s, r.x_ref_mm[:, 0], label=f"{label}: x_ref(l)")
    ax.set(ylabel="reference (mm)", title="Fig. 8 (paper): path1 delayed references for k = 0.25, 1, 4")
    paths.append(save(fig, out_dir / "fig08_references_k.png"))

    fig, (ax,) = new_figure()
    _variants(ax, runs, p1, k_labels, "tau_s", "delay tau (s)")
    ax.set_title("Fig. 9 (paper): path1 delay tau for k = 0.25, 1, 4")
    paths.append(save(fig, out_dir / "fig09_tau_k.png"))

    fig, (ax,) = new_figure()
    _variants(ax, runs, p1, k_labels, "l_s", "l (s)")
    ax.set_title("Fig. 10 (paper): path1 action reference parameter l for k = 0.25, 1, 4")
    paths.append(save(fig, out_dir / "fig10_l_k.png"))

    fig, (a, b) = new_figure(2)
    plot_positions(a, runs[(p2, "independent")], "Fig. 11 (paper): path2 positions, independent control")
    plot_positions(b, runs[(p2, "drsc k=4")], "path2 positions, DRSC k=4")
    paths.append(save(fig, out_dir / "fig11_path2_positions.png"))

    title = "Fig. 12 (paper): path2 synchronisation error, independent / master-slave / DRSC k=4"
    paths.append(_sync_error_figure(runs, p2, title, out_dir / "fig12_path2_sync_error.png"))

    fig, (a, b) = new_figure(2)
    plot_commands(a, runs[(p2, "independent")], "Fig. 13 (paper): path2 valve commands, independent control")
    plot_commands(b, runs[(p2, "drsc k=4")], "path2 valve commands, DRSC k=4")
    paths.append(save(fig, out_dir / "fig13_path2_commands.png"))

    fig, (ax,) = new_figure()
    plot_references(ax, runs[(p2, "drsc k=4")], "Fig. 14 (paper): path2 delayed vs undelayed reference, DRSC k=4")
    paths.append(save(fig, out_dir / "fig14_path2_references.png"))

    fig, (a, b) = new_figure(2)
    _variants(a, runs, p2, ["drsc k=4"], "tau_s", "delay tau (s)")
    a.set_title("Fig. 15 (paper): path2 delay tau and action reference parameter l, DRSC k=4")
    _variants(b, runs, p2, ["drsc k=4"], "l_s", "l (s)")
    paths.append(save(fig, out_dir / "fig15_path2_tau_l.png"))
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
    out.append(
        ("Path1: master/slave max error < independent", f"{format_number(ms)} vs {format_number(ind, 'mm')}", ms < ind)
    )
    e025 = get("path1", "drsc k=0.25", "max_sync_error_mm")
    out.append(
        ("Path1: DRSC k=0.25 max error <= 0.4 x independent", f"{format_number(e025 / ind)} x", e025 <= 0.4 * ind)
    )
    tau025 = get("path1", "drsc k=0.25", "final_delay_s")
    out.append(("Path1: final delay at k=0.25 in 0.03 - 0.3 s", format_number(tau025, "s"), 0.03 <= tau025 <= 0.3))
    e4 = get("path1", "drsc k=4", "max_sync_error_mm")
    out.append(("Path1: DRSC k=4 max error <= 0.1 x independent", f"{format_number(e4 / ind)} x", e4 <= 0.1 * ind))
    errs = [get("path1", f"drsc k={k:g}", "max_sync_error_mm") for k in PATH1_K]
    taus = [get("path1", f"drsc k={k:g}", "final_delay_s") for k in PATH1_K]
    monotonic = all(a > b for a, b in pairwise(errs)) and all(a < b for a, b in pairwise(taus))
    text = (
        f"errors {', '.join(format_number(e) for e in errs)} mm; delays {', '.join(format_number(t) for t in taus)} s"
    )
    out.append(("Path1: error falls and delay grows as k rises (0.25, 1, 4)", text, monotonic))
    steady = get("path2", "independent", "final_sync_error_mm")
    out.append(("Path2: independent steady error several mm (>= 2 mm)", format_number(steady, "mm"), steady >= 2.0))
    e2 = get("path2", "drsc k=4", "max_sync_error_mm")
    out.append(("Path2: DRSC k=4 max error (paper: 0.12 mm)", format_number(e2, "mm"), None))
    rate = get("path2", "drsc k=4", "final_delay_rate")
    out.append(("Path2: DRSC k=4 final dtau/dt within 0.05 of 1", format_number(rate), abs(rate - 1.0) <= 0.05))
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
        default = format_number(by[(path, label)][key], unit)
        law = by.get((path, label + PAPER_LAW))
        law_text = format_number(law[key], unit) if law is not None else "- (not a DRSC run)"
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
        cells = " | ".join(format_number(v, digits=4) for v in values)
        lines.append(f"| {s['scenario']} | {s['label']} | {cells} | {s['fault'] or 'none'} |")
    lines += [
        "",
        f"Added move time: the time the last axis enters and stays within +/-{scenario.SETTLE_TOLERANCE_MM:g} mm of",
        "the final target (the settle time) minus the same time for the undelayed reference x_ref(t);",
        '"-" where the axes had not settled by the end of the run (README, "Outputs").',
    ]
    if trade is not None:
        lines += ["", trade_markdown(trade).rstrip("\n")]
        if has_beyond(trade):
            lines += ["", beyond_markdown(trade).rstrip("\n")]
    lines += ["", "## Figures", ""]
    written = FIGURES if trade is None or has_beyond(trade) else tuple(n for n in FIGURES if n != BEYOND_FIGURE)
    lines += [f"- ![{name}]({name})" for name in written if trade is not None or name not in STUDY_FIGURES]
    lines += ["", "## Why the numbers differ", "", "See docs/calibration.md.", ""]
    return "\n".join(lines)


def step_names(trade: bool = True, robust: bool = True) -> list[str]:
    """The name of every step ``reproduce`` reports to its ``progress``, in order (the runs, then the studies)."""
    names = [f"{c.scenario} {c.label}" for c in CASES]
    if trade:
        names += [f"trade study {name}" for name in study_names(robust)]
    return names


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
    BEYOND_JSON, BEYOND_POINTS/ and a section of report.md). ``progress(index, total, name, elapsed_s)``
    is called after each run and each study of the trade study, numbered over all of them (``total``: the
    runs and the studies), ``elapsed_s`` that step's own time.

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
    # the steps numbered over the whole reproduction: the runs, then each study of the trade study
    total = len(CASES) + (study_count(trade_robust) if trade else 0)  # = len(step_names(trade, trade_robust))
    done = [0]

    def step_done(name: str, elapsed_s: float) -> None:
        done[0] += 1
        if progress is not None:
            progress(done[0], total, name, elapsed_s)

    try:
        runs, _ = run_reproduction(duration_s, lambda _i, _n, name, elapsed: step_done(name, elapsed), summaries)
        if trade:
            study = trade_study(
                trade_trials,
                duration_s=duration_s,
                robust=trade_robust,
                backend=trade_backend,
                progress=lambda name, elapsed: step_done(f"trade study {name}", elapsed),
            )
    except KeyboardInterrupt as exc:
        if len(summaries) == len(CASES):  # after the last run, before the outputs
            name = signal_name(exc)
            mark_output_error(summaries, f"interrupted by {name} before the figures and report.md were written")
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
            if has_beyond(study):
                paths.append(beyond_figure(study, folder / BEYOND_FIGURE))
                paths += write_beyond_points(study, folder)
                paths.append(write_json(beyond_view(study), folder / BEYOND_JSON))
        write_text(folder / "report.md", report_markdown(summaries, study))
        return [*paths, folder / "report.md"]

    write_outputs(summaries, folder / "summary.json", others)
    return summaries
