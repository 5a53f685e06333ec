"""``drsc identify fit|plan`` (registered by drsc_rt.cli; the fit's modules are imported when it runs).

    drsc identify fit LOG --scenario BASE --out RIG.toml [--fit KEY[,KEY...]] [--dbc FILE]
                      [--validate LOG2] [--horizon S] [--workers N] [--scheduler ADDR] [--plots DIR] [--json]
    drsc identify plan SCENARIO --out PLAN.toml [--json]

docs/identify.md describes both.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path

from drsc_rt._argtypes import number, text

__all__ = ["register", "FIT_EPILOG", "PLAN_EPILOG"]

EXIT_OK = 0
EXIT_NOT_CONVERGED = 1

FIT_EPILOG = """\
--fit KEY[,KEY...]: default (the default set on every axis: air_fraction_percent,
internal_leakage_lpm_per_bar, external_leakage_a/b_lpm_per_bar, viscous_friction_n_s_per_m,
coulomb_friction_n, max_velocity_mm_s, supply_pressure_bar), KEY or plant.axis.KEY (that [plant.axisN]
key on every axis), plant.axisN.KEY (one axis); e.g. --fit default,plant.axis2.moving_mass_kg.
Everything not fitted is BASE's. A parameter the log does not identify (95 % interval wider than a
factor 1.5) is kept at BASE's and said so; pairs correlated above 0.9 are named.

exit status:
  0  the fit converged; RIG.toml written
  1  the fit did not converge: RIG.toml is still written with what it found, and the figures say so
  2  bad input: a log too short, too quiet (an axis that does not move), saturated most of the time,
     with a non-finite sample or a non-uniform period; unknown scenario, a bad --fit key, an
     unwritable output, usage error, the study extra missing (scipy)
"""

PLAN_EPILOG = """\
The plan is SCENARIO with its path replaced: moves over the path's own range at two speeds both ways,
two fast steps, dwells for the leakage (drsc_rt.identify.plan). Run it on the rig, with `drsc hil run`,
or `drsc simulate PLAN.toml --out DIR`, then `drsc identify fit DIR/timeseries.csv --scenario SCENARIO`.

exit status:
  0  PLAN.toml written
  2  bad input: unknown scenario, a path too short to plan in, an unwritable output, usage error
"""


def register(sub) -> None:
    """Add ``drsc identify fit|plan`` to the ``drsc`` subparsers ``sub``."""
    fmt = argparse.RawDescriptionHelpFormatter
    ident = sub.add_parser(
        "identify",
        help="identify the rig's plant from a logged run (a grey-box fit), or plan a run that does",
        epilog=FIT_EPILOG,
        formatter_class=fmt,
    )
    isub = ident.add_subparsers(dest="identify_command", required=True, metavar="ACTION")
    f = isub.add_parser(
        "fit",
        help="fit BASE's plant tables to a logged run; write RIG.toml",
        description="Fit the plant of BASE to LOG (the logged commands drive the model; positions and "
        "pressures are predicted over a horizon); write BASE with the fitted values as RIG.toml.",
        epilog=FIT_EPILOG,
        formatter_class=fmt,
    )
    f.add_argument(
        "log", metavar="LOG", type=text("LOG"), help="timeseries.csv (drsc simulate/hil run --out), or a CAN capture"
    )
    f.add_argument(
        "--scenario", metavar="BASE", type=text("scenario"), required=True, help="the scenario the fit starts from"
    )
    f.add_argument("--out", metavar="RIG.toml", type=text("--out file"), required=True, help="the fitted scenario")
    f.add_argument("--fit", metavar="KEY[,KEY...]", type=text("--fit"), help="what to fit (default: default)")
    f.add_argument(
        "--dbc",
        metavar="FILE",
        type=text("--dbc"),
        help="LOG is a python-can capture (.asc, .blf, .log, ...): decode it with this DBC (hil/drsc_drive.dbc)",
    )
    f.add_argument(
        "--validate",
        metavar="LOG2",
        type=text("--validate"),
        help="a second log (same format) not used in the fit: its prediction error before and after",
    )
    f.add_argument(
        "--horizon",
        metavar="S",
        type=number(1e-3, 1e3),
        default=None,
        help="prediction horizon: the position is re-initialised from the log every S seconds (default: 0.5)",
    )
    f.add_argument(
        "--workers",
        metavar="N",
        type=number(1, 4096, integer=True),
        help="local processes fitting the axes in parallel; 1 = in this process (default: every CPU)",
    )
    f.add_argument(
        "--scheduler", metavar="ADDR", type=text("--scheduler"), help="fit the axes on this Dask scheduler's cluster"
    )
    f.add_argument(
        "--plots",
        metavar="DIR",
        type=text("--plots folder"),
        help="write fit.png (measured vs predicted, residuals) and correlation.png to DIR (the plot extra)",
    )
    f.add_argument("--json", action="store_true", help="print the fit's figures as one JSON object")
    f.set_defaults(func=_fit)

    p = isub.add_parser(
        "plan",
        help="write an excitation run for the rig (a scenario) that the default fit works best on",
        epilog=PLAN_EPILOG,
        formatter_class=fmt,
    )
    p.add_argument(
        "scenario", metavar="SCENARIO", type=text("scenario"), help="built-in scenario name or path of a TOML file"
    )
    p.add_argument("--out", metavar="PLAN.toml", type=text("--out file"), required=True, help="the plan's scenario")
    p.add_argument("--json", action="store_true", help="print the plan's figures as one JSON object")
    p.set_defaults(func=_plan)


def _write_text(path: str, body: str) -> None:
    from drsc_rt._atomic import atomic_write
    from drsc_rt.errors import OutputError

    target = Path(path)
    if target.is_dir():
        raise OutputError(f"--out {path} is a folder: give a file name (RIG.toml)")
    if not target.parent.is_dir():
        raise OutputError(f"--out {path}: the folder {target.parent} does not exist")
    with atomic_write(target) as f:
        f.write(body)


def _plan(args: argparse.Namespace) -> int:
    from drsc_rt import scenario
    from drsc_rt.identify import plan
    from drsc_rt.output.files import to_json

    resolved = scenario.resolve(scenario.load(args.scenario))
    planned = plan.make_plan(resolved)
    header = (
        f"# drsc identify plan {args.scenario}: an excitation run for `drsc identify fit` ({plan.__name__})\n"
        f"# run it: drsc simulate {args.out} --out DIR (or on the rig / drsc hil run), then\n"
        f"#         drsc identify fit DIR/timeseries.csv --scenario {args.scenario} --out RIG.toml\n"
    )
    _write_text(args.out, header + scenario.dumps(planned))
    s = plan.plan_summary(planned, resolved)
    s["out"] = args.out
    if args.json:
        print(to_json(s))
    else:
        lo, hi = s["range_mm"]
        speeds = " and ".join(f"{v:.3g}" for v in s["speeds_mm_s"])
        print(f"plan {s['scenario']}: {s['moves']} moves from {lo:g} to {hi:g} mm at {speeds} mm/s both ways,")
        print(f"  two steps, {s['dwell_s']:g} s dwells; expected duration {s['duration_s']:g} s")
        if s["range_share"] != 1.0:
            print(
                f"  {100 * s['range_share']:.0f} % of the path's range: the full range does not run clean on its plant"
            )
        print(f"  written            {args.out}")
    return EXIT_OK


def _fmt(v: float, digits: int = 4) -> str:
    if not math.isfinite(v):
        return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
    return f"{v:.{digits}g}"


def _digits(value: float, lo: float, hi: float) -> int:
    """Significant digits that show an interval's width next to its value (4 at least, 9 at most)."""
    width = hi - lo
    if not (math.isfinite(width) and width > 0.0 and math.isfinite(value) and value != 0.0):
        return 4
    return int(min(9, max(4, math.ceil(math.log10(abs(value) / width)) + 2)))


def _read(path: str, dbc: str | None, resolved: dict):
    from drsc_rt.identify import logs

    if dbc is None:
        return logs.read_csv(path)
    from drsc_rt import _extras

    _extras.require("cantools", "drsc identify fit --dbc")
    n = len(resolved["plant"])
    return logs.read_capture(path, dbc, [resolved["controller"][f"axis{i}"]["command_max_v"] for i in range(1, n + 1)])


def _fit(args: argparse.Namespace) -> int:
    from drsc_rt import _extras

    _extras.require("scipy", "drsc identify fit")
    if args.plots:
        _extras.require("matplotlib", "drsc identify fit --plots")
    if args.scheduler and args.workers:
        from drsc_rt.errors import ConfigError

        raise ConfigError("--workers and --scheduler exclude each other (the cluster has its own workers)")
    from drsc_rt import scenario
    from drsc_rt.identify import fit as F
    from drsc_rt.identify import logs
    from drsc_rt.output.files import to_json
    from drsc_rt.study import backends

    base = scenario.resolve(scenario.load(args.scenario))
    n = len(base["plant"])
    horizon = F.DEFAULT_HORIZON_S if args.horizon is None else args.horizon
    limits = [base["plant"][f"axis{i}"]["command_max_v"] for i in range(1, n + 1)]
    log = _read(args.log, args.dbc, base)
    logs.check(log, n_axes=n, command_max_v=limits, horizon_s=horizon)
    validation = None
    if args.validate:
        log2 = _read(args.validate, args.dbc, base)
        logs.check(log2, n_axes=n, command_max_v=limits, horizon_s=horizon)
    keys = F.parse_fit_keys(args.fit, n)
    F.predict(base, log, horizon_s=horizon)  # BASE must run on this log (and the kernel is compiled before a fork)
    if args.scheduler is None and args.workers is None:
        backend = backends.make_backend(workers=min(n, backends.cpu_count()) if n > 1 else 1)
    else:
        backend = backends.make_backend(workers=args.workers, scheduler=args.scheduler)
    with backend:
        result = F.fit(base, log, keys, horizon_s=horizon, backend=backend)
    if args.validate:
        validation = {
            "log": args.validate,
            "rms_base": F.predict(base, log2, horizon_s=horizon),
            "rms_fitted": F.predict(result.resolved, log2, horizon_s=horizon),
        }
    command = _command(args)
    summary = _summary(args, result, log, keys, validation, backend.describe())
    rig = dict(result.resolved)
    rig["scenario"] = dict(rig["scenario"])
    rig["scenario"]["name"] = Path(args.out).stem or base["scenario"]["name"]
    rig["scenario"]["description"] = (
        f"{base['scenario']['name']}'s scenario with the plant identified from {args.log} (drsc identify fit)"
    )
    rig = scenario.resolve(rig)
    _write_text(args.out, _header(command, summary) + scenario.dumps(rig))
    if args.plots:
        from drsc_rt.identify import figures

        summary["plots"] = [str(p) for p in figures.write(args.plots, base, result, log, horizon)]
    if args.json:
        print(to_json(summary))
    else:
        print(format_fit(summary))
    if not result.converged:
        print("drsc: the fit did not converge (RIG.toml holds what it found)", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    return EXIT_OK


def _command(args: argparse.Namespace) -> str:
    """The command line of this fit, for RIG.toml's header (the options given, in a fixed order)."""
    words = ["drsc", "identify", "fit", args.log, "--scenario", args.scenario, "--out", args.out]
    for option in ("fit", "dbc", "validate", "horizon", "workers", "scheduler", "plots"):
        value = getattr(args, option)
        if value is not None:
            words += [f"--{option}", str(value)]
    return " ".join(shlex.quote(w) for w in words)


def _summary(args, result, log, keys, validation, backend: str) -> dict:
    return {
        "log": args.log,
        "scenario": args.scenario,
        "out": args.out,
        "samples": len(log.t_s),
        "duration_s": log.duration_s,
        "dt_s": log.dt_s,
        "pressures_used": result.pressures_used,
        "horizon_s": result.horizon_s,
        "fitted_keys": [f"plant.axis{a + 1}.{k}" for a, k in keys],
        "converged": result.converged,
        "cost_before": result.cost_before,
        "cost_after": result.cost_after,
        "axes": [a.as_dict() for a in result.axes],
        "validation": validation,
        "backend": backend,
        "seconds": result.seconds,
    }


def _header(command: str, s: dict) -> str:
    lines = [
        f"drsc identify fit: the plant of {s['scenario']} fitted to {s['log']}",
        f"command: {command}",
        f"log: {s['samples']} samples, {s['duration_s']:.4g} s at {s['dt_s'] * 1e3:.4g} ms, "
        f"{'positions and pressures' if s['pressures_used'] else 'positions (no pressures)'}; "
        f"horizon {s['horizon_s']:g} s",
        f"cost {_fmt(s['cost_before'])} -> {_fmt(s['cost_after'])}; "
        f"{'converged' if s['converged'] else 'NOT converged'}",
    ]
    for a in s["axes"]:
        for p in a["parameters"]:
            lo, hi = p["interval_95"]
            d = _digits(p["value"] if p["identified"] else p["estimate"], lo, hi)
            what = (
                f"{_fmt(p['value'], d)} (95 % {_fmt(lo, d)} to {_fmt(hi, d)})"
                if p["identified"]
                else f"{_fmt(p['value'])} = BASE's: not identified (estimate {_fmt(p['estimate'], d)}, 95 % "
                f"{_fmt(lo, d)} to {_fmt(hi, d)})"
            )
            lines.append(f"{p['key']} = {what}")
        rms = ", ".join(f"{k} {_fmt(a['rms_before'][k])} -> {_fmt(a['rms_after'][k])}" for k in a["rms_after"])
        lines.append(f"axis {a['axis']} residual RMS: {rms}")
    return "".join(f"# {line}\n" for line in lines)


def format_fit(s: dict) -> str:
    """The text ``drsc identify fit`` prints (the same figures as --json)."""
    what = "positions and pressures" if s["pressures_used"] else "positions only (no pressures logged)"
    out = [
        f"identify {s['log']}: {s['samples']} samples, {s['duration_s']:.4g} s at {s['dt_s'] * 1e3:.4g} ms, {what}",
        f"  base {s['scenario']}, horizon {s['horizon_s']:g} s, {s['backend']}, {s['seconds']:.1f} s",
    ]
    for a in s["axes"]:
        state = "converged" if a["converged"] else f"NOT converged: {a['message']}"
        runs = f"{a['evaluations']} evaluations, {a['replays']} replays of the log, {a['seconds']:.1f} s"
        out.append(f"axis {a['axis']}: {state} ({runs})")
        out.append(f"  {'key':34s} {'base':>10s} {'fitted':>10s}  95 % interval")
        for p in a["parameters"]:
            key = p["key"].split(".")[-1]
            lo, hi = p["interval_95"]
            note = "" if p["identified"] else "  not identified: kept at BASE's"
            if p["at_bound"]:
                note += " (estimate at its bound)"
            shown = p["value"] if p["identified"] else p["estimate"]
            d = _digits(shown, lo, hi)
            interval = f"[{_fmt(lo, d)}, {_fmt(hi, d)}]"
            out.append(f"  {key:34s} {_fmt(p['base']):>10s} {_fmt(shown, d):>10s}  {interval}{note}")
        for pair in a["correlated_pairs"]:
            k1, k2 = (k.split(".")[-1] for k in pair["keys"])
            out.append(f"  correlated {pair['correlation']:+.2f}: {k1} and {k2} cannot be told apart from this log")
        rms = "   ".join(f"{k} {_fmt(a['rms_before'][k])} -> {_fmt(a['rms_after'][k])}" for k in a["rms_after"])
        out.append(f"  residual RMS  {rms}")
    out.append(f"cost {_fmt(s['cost_before'])} -> {_fmt(s['cost_after'])}")
    v = s.get("validation")
    if v:
        rms = "   ".join(f"{k} {_fmt(v['rms_base'][k])} -> {_fmt(v['rms_fitted'][k])}" for k in v["rms_fitted"])
        out.append(f"validation on {v['log']} (not fitted): RMS BASE -> fitted  {rms}")
    for p in s.get("plots", []):
        out.append(f"  plot               {p}")
    out.append(f"  written            {s['out']}")
    return "\n".join(out)
