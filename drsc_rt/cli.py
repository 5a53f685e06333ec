"""The ``drsc`` command: simulate a scenario, list or show scenarios, reproduce the paper's figures.

    drsc simulate SCENARIO [--controller independent|master-slave|drsc] [--k K] [--deadband MM]
                           [--master AXIS] [--duration S] [--out DIR] [--json]
    drsc scenario list
    drsc scenario show NAME
    drsc reproduce [--out DIR]

SCENARIO is a built-in name (``drsc scenario list``) or the path of a TOML
file; ``drsc scenario show NAME > my.toml`` writes a complete file to edit.
Axes are numbered from 1. The outputs (CSV columns, figures, report.md) are
described in drsc_rt.report.

Exit status: 0 when every run completed; 1 when a run ended with a latched
controller fault (the summary's ``fault`` names it; the outputs are still
written); 2 for bad input (unknown scenario, malformed TOML, a parameter
unknown or out of range, an output folder that cannot be written, a usage
error), reported as one line ``drsc: error: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import sys
import time

from drsc_rt import __version__, report, scenario
from drsc_rt.errors import DrscError, ScenarioError

__all__ = ["main", "build_parser"]

EXIT_OK = 0
EXIT_FAULT = 1  # a run ended with a latched controller fault
EXIT_ERROR = 2  # bad input; same code as argparse's usage errors

EPILOG = """\
exit status:
  0  the run(s) completed
  1  a run ended with a latched controller fault (see the summary's "fault"; outputs are still written)
  2  bad input: unknown scenario, malformed TOML, bad parameter, unwritable output folder, usage error
"""


class UsageError(DrscError):
    """A command line argparse rejected."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error raises instead of printing usage and exiting, so ``main`` reports it in one line."""

    def error(self, message: str):
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = _Parser(
        prog="drsc",
        description="Delayed Reference Synchronization Control (DRSC) for electrohydraulic axes.",
        epilog=EPILOG,
        formatter_class=fmt,
    )
    parser.add_argument("--version", action="version", version=f"drsc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("simulate", help="simulate one scenario", epilog=EPILOG, formatter_class=fmt)
    sim.add_argument("scenario", metavar="SCENARIO", help="built-in scenario name or path of a TOML file")
    sim.add_argument("--controller", choices=["independent", "master-slave", "drsc"], help="controller mode")
    sim.add_argument("--k", type=float, metavar="K", help="DRSC gain k, 1/(mm^2 s) (paper: 0.25, 1, 4)")
    sim.add_argument("--deadband", type=float, metavar="MM", help="dead-band e_w on the tracking error, mm")
    sim.add_argument("--master", type=int, metavar="AXIS", help="master axis of master-slave, numbered from 1")
    sim.add_argument("--duration", type=float, metavar="S", help="simulated time, s (> 0)")
    sim.add_argument("--out", metavar="DIR", help="write timeseries.csv, summary.json and PNG plots to DIR")
    sim.add_argument("--json", action="store_true", help="print the summary as one JSON object, nothing else")
    sim.set_defaults(func=_simulate)

    scen = sub.add_parser("scenario", help="list or show the built-in scenarios")
    scen_sub = scen.add_subparsers(dest="action", required=True, metavar="ACTION")
    scen_sub.add_parser("list", help="one line per built-in scenario: name and description").set_defaults(
        func=_scenario_list
    )
    show = scen_sub.add_parser("show", help="print a scenario as a complete TOML file (runs with `drsc simulate`)")
    show.add_argument("name", metavar="NAME", help="built-in scenario name or path of a TOML file")
    show.set_defaults(func=_scenario_show)

    rep = sub.add_parser(
        "reproduce",
        help="run the paper's cases; write figures, summary.json, report.md",
        epilog=EPILOG,
        formatter_class=fmt,
    )
    rep.add_argument("--out", metavar="DIR", default="results", help="output folder (default: results)")
    rep.set_defaults(func=_reproduce)

    from hil.cli import register  # `drsc hil run|drive|controller|busload` (hil/cli.py)

    register(sub)
    return parser


def _load(name_or_path: str) -> dict:
    try:
        return scenario.load(name_or_path)
    except UnicodeDecodeError as exc:  # scenario.load reports OSError, not a file that is not text
        raise ScenarioError(f"{name_or_path} is not a UTF-8 text file: {exc.reason}") from None


def _simulate(args: argparse.Namespace) -> int:
    resolved = report.resolve_case(
        _load(args.scenario),
        controller=args.controller,
        k=args.k,
        deadband_mm=args.deadband,
        master=args.master,
        duration_s=args.duration,
    )
    out_dir = report.prepare_output_dir(args.out) if args.out else None  # before the run, not after
    result, summary = report.run_case(resolved)
    if out_dir is not None:
        report.write_run(result, summary, out_dir)
    if args.json:
        print(report.to_json(summary))
    else:
        print(report.format_summary(summary))
        if out_dir is not None:
            print(f"  outputs            {out_dir}/")
    if summary["fault"]:
        print(f"drsc: controller fault latched: {summary['fault']}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def _scenario_list(args: argparse.Namespace) -> int:
    for name in scenario.builtin_names():
        description = scenario.load(name).get("scenario", {}).get("description", "")
        print(f"{name:<10} {description}")
    return EXIT_OK


def _scenario_show(args: argparse.Namespace) -> int:
    sys.stdout.write(scenario.dumps(scenario.resolve(_load(args.name))))
    return EXIT_OK


def _reproduce(args: argparse.Namespace) -> int:
    start = time.perf_counter()

    def progress(index: int, total: int, name: str, elapsed_s: float) -> None:
        print(f"[{index:2d}/{total}] {name}: {elapsed_s:.2f} s", file=sys.stderr, flush=True)

    summaries = report.reproduce(args.out, progress=progress)
    print(
        f"wrote figures, summary.json and report.md to {args.out}/ in {time.perf_counter() - start:.1f} s",
        file=sys.stderr,
    )
    faulted = [f"{s['scenario']} {s['label']}" for s in summaries if s["fault"]]
    if faulted:
        print(f"drsc: controller fault latched in: {', '.join(faulted)}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default: sys.argv[1:]); return the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except DrscError as exc:
        message = " ".join(str(exc).splitlines())
        print(f"drsc: error: {message}", file=sys.stderr)
        return EXIT_ERROR
    except SystemExit as exc:  # --help and --version print, then exit 0
        return exc.code if isinstance(exc.code, int) else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
