"""The trade study and the section beyond the paper of ``drsc reproduce``. Not RT-safe.

The trade study (TRADE_CONTROLLERS: fig16, trade_study.json, its section of
report.md) and beyond the paper (BEYOND_CONTROLLERS with cross-coupled and
DRSC+: fig17, beyond_the_paper.json, a TOML per listed point) come from the
same tuned studies (``trade_study``: drsc_rt.study.tune.Tuner per path,
controller and plant set), so they live together.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from drsc_rt import runs as case_runs
from drsc_rt import scenario
from drsc_rt.errors import ConfigError
from drsc_rt.output.figures import new_figure, save
from drsc_rt.output.files import write_text
from drsc_rt.output.text import format_number
from drsc_rt.vocabulary import DEFAULT_TRADE_TRIALS

__all__ = [
    "study_names",
    "trade_study",
    "trade_base",
    "trade_params",
    "trade_point_scenario",
    "contact_zone",
    "trade_view",
    "beyond_view",
    "has_beyond",
    "beyond_points",
    "write_beyond_points",
    "trade_markdown",
    "beyond_markdown",
    "trade_figure",
    "beyond_figure",
]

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


def study_names(robust: bool = True, controllers: tuple[str, ...] = STUDY_CONTROLLERS) -> list[str]:
    """The tuning studies ``trade_study`` runs, in order, as its ``progress`` names them: "SET PATH CONTROLLER"."""
    sets = ("nominal", "robust") if robust else ("nominal",)
    return [f"{s} {path} {c}" for s in sets for path in TRADE_PATHS for c in controllers]


def study_count(robust: bool = True, controllers: tuple[str, ...] = STUDY_CONTROLLERS) -> int:
    """How many tuning studies ``trade_study`` runs: per set (nominal, and robust), path and controller."""
    return len(study_names(robust, controllers))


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


def has_beyond(study: dict) -> bool:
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
        write_text(folder / name, text)
        paths.append(folder / name)
    return paths


def _cell(p: dict | None) -> str:
    return "-" if p is None else f"{format_number(p['error_mm'], 'mm')} at {format_number(p['added_time_s'], 's')}"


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
                    at = f"{format_number(ref['error_mm'], 'mm')} at {format_number(ref['added_time_s'], 's')}"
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
        return f"{format_number(t['error_mm'], 'mm')} ({why})"
    text = _cell(t)
    return text if t["feasible"] else f"{text} (saturated {format_number(t['max_saturated_time_s'], 's')})"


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
        f"{p}: contact {z['contact_mm']:g} mm, zone from {format_number(z['from_mm'])} mm" for p, z in zone.items()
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


def _mark_limits(ax, limits_s) -> None:
    """The added-time budgets of the tables as dotted lines, each labelled at the top of the panel."""
    for lim in limits_s:
        ax.axvline(lim, color="0.6", lw=0.8, ls=":")
        ax.text(
            lim,
            1.0,
            f"budget {lim:g} s ",
            transform=ax.get_xaxis_transform(),
            rotation=90,
            va="top",
            ha="right",
            fontsize="x-small",
            color="0.35",
        )


def _note_stack(ax, xs: list[float]) -> None:
    """Say so where every point of a panel sits at one added time (runs that never settled are plotted at the
    run's duration, so they stack there)."""
    if len(xs) > 1 and max(xs) == min(xs):
        ax.text(
            0.5,
            0.5,
            f"every point at {xs[0]:g} s: no run settled before the run ended\n(plotted at the run's "
            "duration; compare them by their error only)",
            transform=ax.transAxes,
            ha="center",
            va="center",
            fontsize="small",
            color="0.3",
        )


def _plain_log_ticks(ax) -> None:
    """A log error axis labelled 0.3, 0.4, 1, 2 (mm), not 3x10^-1 and 2x10^0."""
    from matplotlib.ticker import FuncFormatter

    plain = FuncFormatter(lambda v, _pos: f"{v:g}")
    ax.yaxis.set_major_formatter(plain)
    ax.yaxis.set_minor_formatter(plain)


def trade_figure(study: dict, path: Path) -> Path:
    """One panel per path: each controller's front (nominal solid, robust dashed), the paper's k marked."""

    study = trade_view(study)
    fig, axes = new_figure(len(TRADE_PATHS), height_in=4.0, width_in=11.0)
    colours = dict(zip(TRADE_CONTROLLERS, ("C3", "C0", "C2"), strict=True))
    marks = iter(("v", "s", "^"))
    k_marks = {}
    for ax, p in zip(axes, TRADE_PATHS, strict=True):
        top, xs = [], []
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
                    xs += [t["added_time_s"] for t in front]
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
                    xs.append(r["added_time_s"])
        _mark_limits(ax, study["limits_s"])
        _note_stack(ax, xs)
        if top:
            ax.set_ylim(0.0, 1.1 * max(top))
        ax.set(
            ylabel="max sync error (mm)",
            title=f"{p}: tuned Pareto fronts, {study['trials']} trials per controller",
        )
    return save(fig, path, "added move time (s)", legend_outside=True)


def beyond_figure(study: dict, path: Path) -> Path:
    """One panel per path: each controller of BEYOND_CONTROLLERS, its front (nominal solid, robust dashed) and,
    where its front is empty, its least-error trial without a fault (hollow, infeasible); log error axis."""

    view = beyond_view(study)
    fig, axes = new_figure(len(TRADE_PATHS), height_in=4.5, width_in=11.5)
    colours = dict(zip(BEYOND_CONTROLLERS, ("C2", "C0", "C1", "C3", "C4"), strict=True))
    for ax, p in zip(axes, TRADE_PATHS, strict=True):
        xs = []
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
                    xs += [t["added_time_s"] for t in front]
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
                    xs.append(t["added_time_s"])
        _mark_limits(ax, view["limits_s"])
        _note_stack(ax, xs)
        ax.set_yscale("log")
        _plain_log_ticks(ax)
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
    return save(fig, path, "added move time (s)", legend_outside=True)
