"""The ``drsc`` command: simulate a scenario, list or show scenarios, reproduce the paper's figures.

    drsc simulate SCENARIO [--controller independent|master-slave|drsc|cross-coupled] [--k K] [--deadband MM]
                           [--master AXIS] [--duration S] [--out DIR] [--json]
    drsc scenario list
    drsc scenario show NAME
    drsc reproduce [--out DIR] [--no-trade-study] [--trials N] [--no-robust]   (default DIR: ./drsc-results)
    drsc sweep SCENARIO --vary KEY=SPEC ... [--controller MODE,...] [--samples N] [--seed S]
               [--workers N] [--scheduler ADDR] [--out DIR] [--json]
                                        many runs: grids and Monte Carlo (drsc_rt.study)
    drsc tune SCENARIO [--controller MODE] [--params NAME[=LO:HI],...] [--trials N] [--seed S]
              [--robust pct:P] [--workers N] [--scheduler ADDR] [--storage sqlite:///FILE] [--out DIR] [--json]
                                        a Pareto front of sync error and added move time (drsc_rt.study.tune)
    drsc export c SCENARIO --out DIR [--name PREFIX] [--learned FILE] [--json]
                                        the controller as a C99 library (drsc_rt.export.bundle)
    drsc export st SCENARIO --out DIR [--name NAME] [--learned FILE] [--json]
                                        an IEC 61131-3 ST function block (drsc_rt.export.st)
    drsc identify fit LOG --scenario BASE --out RIG.toml [--fit KEY[,KEY...]] [--json] [--workers N]
    drsc identify plan SCENARIO --out PLAN.toml
                                        a grey-box fit of the plant to a logged run (drsc_rt.identify)
    drsc hil ...                        (hil/cli.py)
    drsc --version                      version, bind's fast path, C compiler, extras installed
    python -m drsc_rt ...               the same as drsc

SCENARIO is a built-in name (``drsc scenario list``) or the path of a TOML
file; ``drsc scenario show NAME > my.toml`` writes a complete file to edit.
Axes are numbered from 1. The outputs (CSV columns, figures, report.md) are
described in drsc_rt.output.

Exit status: 0 when every run completed; 1 when a run ended with a latched
controller fault (the summary's ``fault`` names it; the outputs are still
written); 2 for bad input (unknown scenario, malformed TOML, a parameter
unknown or out of range, an output folder that cannot be written, a usage
error, an optional dependency not installed, an output file that cannot be
written), reported as one line ``drsc: error: ...`` on stderr; 130 / 143
when SIGINT / SIGTERM stopped ``simulate`` or ``reproduce`` (the summary is
still printed and summary.json written, ``fault`` or ``output_error`` naming
the signal; drsc_rt._interrupt). The figures need the ``plot`` extra and
``drsc hil`` the ``hil`` extra (drsc_rt._extras); without it the command
says which to install before doing anything.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path

from drsc_rt import _extras, _interrupt
from drsc_rt._argtypes import number, text
from drsc_rt.errors import DrscError, OutputError
from drsc_rt.vocabulary import (
    CONNECT_TIMEOUT_S,
    CONTROLLER_MODES,
    DEFAULT_BATCH,
    DEFAULT_TRADE_TRIALS,
    FORMATS,
    MAX_AXES,
    SAMPLERS,
    SETTLE_TOLERANCE_MM,
)

# The parser is built from drsc_rt.vocabulary's constants alone, so `drsc --help` and every `drsc CMD
# --help` load neither numpy nor numba nor the kernels; each command imports what it runs.

__all__ = ["main", "build_parser", "reproduce_dir", "DEFAULT_REPRODUCE_DIR", "HelpFormatter"]

EXIT_OK = 0
EXIT_FAULT = 1  # a run ended with a latched controller fault
EXIT_ERROR = 2  # bad input; same code as argparse's usage errors
EXIT_PIPE = 141  # stdout's reader closed it (128 + SIGPIPE, what a shell reports for a program SIGPIPE ended)

#: where ``drsc reproduce`` writes without ``--out``: relative to the current folder, never the installed package
DEFAULT_REPRODUCE_DIR = "drsc-results"

EPILOG = """\
exit status:
  0  the run(s) completed
  1  a run ended with a latched controller fault (see the summary's "fault"; outputs are still written)
  2  bad input: unknown scenario, malformed TOML, bad parameter, unwritable output folder, usage error,
     an optional dependency missing (the message names the extra to install); or an output file that
     cannot be written (a full disk): the previous file is left as it was, never a partial one, and
     the summary (--json, summary.json) is still written with "output_error" naming the file
  130  stopped by SIGINT (Ctrl-C), 143 by SIGTERM: the summary is still printed and summary.json written,
       with "fault" (or "output_error", while writing) naming the signal
"""

#: the exit status every command shares, added to each command's table by build_parser
PIPE_EXIT_LINE = (
    "  141  the reader of the output closed it early (`drsc ... | head`): files were written, the print cut"
)

SCENARIO_EPILOG = """\
exit status:
  0  printed
  2  bad input: unknown scenario, malformed TOML, unreadable file, usage error
"""

EXPORT_EPILOG = """\
exit status:
  0  the folder was written
  2  bad input: unknown scenario, malformed TOML, bad parameter, a scenario that cannot be exported
     (too many axes or path segments, a NaN parameter), a bad --name, an unwritable output folder or
     file, usage error
"""

#: for a subcommand registered without an epilog of its own (hil/cli.py's busload and files)
OTHER_EPILOG = """\
exit status:
  0  done
  2  bad input (one line on stderr), an optional dependency missing (the message names the extra)
  3  an internal error (one line on stderr; DRSC_TRACEBACK=1 prints the traceback)
"""


class UsageError(DrscError):
    """A command line argparse rejected."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error raises instead of printing usage and exiting, so ``main`` reports it in one line."""

    def error(self, message: str):
        raise UsageError(message)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The epilogs' own line breaks, and every option's default in its help.

    An option whose ``type`` is one of drsc_rt._argtypes' checks gets
    ``(allowed: RANGE)``, the range that type enforces (issue 9, item 6).
    ``(default: X)`` is appended unless the help already says its default;
    an option without one (None, an empty list) gets ``(default: none)``.
    Flags, required options and python-can's bus options (default
    SUPPRESS: python-can's configuration fills them, see the epilog) get
    nothing.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = self._with_default(action)
        allowed = getattr(action.type, "range_text", None)  # drsc_rt._argtypes: the range the type checks
        return f"{text} (allowed: {allowed})" if allowed else text

    @staticmethod
    def _with_default(action: argparse.Action) -> str:
        text = action.help or ""
        if not action.option_strings or action.nargs == 0 or action.default is argparse.SUPPRESS or action.required:
            return text
        if "default" in text:  # "(default: the scenario's)", "%(default)s", ...
            return text
        if action.default is None or action.default == []:
            return f"{text} (default: none)"
        return f"{text} (default: %(default)s)"


class _VersionAction(argparse.Action):
    """``--version``: the version plus what this install has (drsc_rt._extras.version_text), on stdout."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(_extras.version_text())
        parser.exit()


def _subparsers(parser: argparse.ArgumentParser):
    """``parser`` and every subcommand parser under it, depth first."""
    yield parser
    for action in parser._actions:  # argparse has no public walk over subcommands
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _subparsers(sub)


def _command_of(argv: list[str]) -> str | None:
    """The command word of ``argv`` (its first word not an option), None when there is none."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The whole ``drsc`` parser; given ``argv``, ``drsc hil``'s subcommands only when argv's command is hil
    (their bus options are python-can's, whose import is most of a ``--help``'s time)."""
    fmt = HelpFormatter
    parser = _Parser(
        prog="drsc",
        description="Delayed Reference Synchronization Control (DRSC) for electrohydraulic axes.",
        epilog=EPILOG,
        formatter_class=fmt,
    )
    parser.add_argument(
        "--version",
        action=_VersionAction,
        help="print the version, Controller.bind's fast path, the C compiler found and the extras installed",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("simulate", help="simulate one scenario", epilog=EPILOG, formatter_class=fmt)
    sim.add_argument(
        "scenario", metavar="SCENARIO", type=text("scenario"), help="built-in scenario name or path of a TOML file"
    )
    sim.add_argument(
        "--controller",
        choices=list(CONTROLLER_MODES),
        help="controller mode (default: the scenario's)",
    )
    sim.add_argument(
        "--k",
        type=number(0.0, 1e6, key="controller.k"),
        metavar="K",
        help="DRSC gain k, 1/(mm^2 s) (paper: 0.25, 1, 4; default: the scenario's)",
    )
    sim.add_argument(
        "--deadband-mm",
        type=number(0.0, 1e3, key="controller.deadband_mm"),
        metavar="MM",
        help="dead-band e_w on the tracking error, mm (default: the scenario's)",
    )
    sim.add_argument(
        "--master-axis",
        type=number(1, MAX_AXES, integer=True, key="controller.master_axis"),
        metavar="AXIS",
        help="master axis of master-slave, numbered from 1 (default: the scenario's)",
    )
    _hidden_alias(sim, "--deadband", "deadband_mm", number(0.0, 1e3, key="controller.deadband_mm"))
    _hidden_alias(sim, "--master", "master_axis", number(1, MAX_AXES, integer=True, key="controller.master_axis"))
    sim.add_argument(
        "--duration",
        type=number(0.0, 1e5, lo_open=True, key="scenario.duration_s"),
        metavar="S",
        help="simulated time, s; the logs must fit in memory (default: the scenario's)",
    )
    sim.add_argument(
        "--out",
        metavar="DIR",
        type=text("--out folder"),
        help="write timeseries.csv, summary.json and the plots to DIR (plots need the plot extra; default: no files)",
    )
    sim.add_argument("--format", choices=FORMATS, default="png", help="file format of the --out figures")
    sim.add_argument("--json", action="store_true", help="print the summary as one JSON object, nothing else")
    sim.set_defaults(func=_simulate)

    scen = sub.add_parser(
        "scenario", help="list or show the built-in scenarios", epilog=SCENARIO_EPILOG, formatter_class=fmt
    )
    scen_sub = scen.add_subparsers(dest="action", required=True, metavar="ACTION")
    lst = scen_sub.add_parser(
        "list", help="one line per built-in scenario: name and description", epilog=SCENARIO_EPILOG
    )
    lst.add_argument("--json", action="store_true", help="print a JSON list of {name, description}")
    lst.set_defaults(func=_scenario_list)
    show = scen_sub.add_parser(
        "show", help="print a scenario as a complete TOML file (runs with `drsc simulate`)", epilog=SCENARIO_EPILOG
    )
    show.add_argument(
        "name", metavar="NAME", type=text("scenario"), help="built-in scenario name or path of a TOML file"
    )
    show.set_defaults(func=_scenario_show)

    rep = sub.add_parser(
        "reproduce",
        help="run the paper's cases; write figures, summary.json, report.md",
        epilog=EPILOG,
        formatter_class=fmt,
    )
    rep.add_argument(
        "--out",
        metavar="DIR",
        type=text("--out folder"),
        default=DEFAULT_REPRODUCE_DIR,
        help="output folder (default: ./%(default)s), from the current folder",
    )
    rep.add_argument(
        "--no-trade-study",
        dest="trade_study",
        action="store_false",
        help="skip the trade study (the tuned Pareto fronts of every controller, fig16, trade_study.json) and "
        "the section beyond the paper (fig17, beyond_the_paper.json)",
    )
    rep.add_argument(
        "--trials",
        metavar="N",
        type=number(1, 100_000, integer=True),
        default=None,
        help=f"trade-study trials per controller and path, the same for all (default: {DEFAULT_TRADE_TRIALS})",
    )
    rep.add_argument(
        "--no-robust",
        dest="trade_robust",
        action="store_false",
        help="trade study on the nominal plant only (no +/- 20 %% Monte Carlo set)",
    )
    rep.add_argument(
        "--json", action="store_true", help="print summary.json's runs and the outputs as one JSON object at the end"
    )
    rep.set_defaults(func=_reproduce)

    _add_sweep(sub, fmt)
    _add_tune(sub, fmt)
    _add_export(sub, fmt)

    from drsc_rt.identify.cli import register as register_identify  # argparse only; the fit imports when it runs

    register_identify(sub)
    from hil.cli import register  # `drsc hil run|drive|controller|busload|files` (hil/cli.py)

    register(sub, commands=argv is None or _command_of(argv) == "hil")
    for p in _subparsers(parser):  # one help policy for every command, hil's included
        p.formatter_class = HelpFormatter
        if p.epilog is None:
            p.epilog = OTHER_EPILOG
        if "exit status:" in p.epilog and PIPE_EXIT_LINE not in p.epilog:  # one line, the same in every help
            p.epilog = p.epilog.rstrip("\n") + "\n" + PIPE_EXIT_LINE + "\n"
    return parser


SWEEP_EPILOG = """\
SPEC (one --vary per key; KEY is a dotted key of `drsc scenario show`, e.g. controller.k,
controller.axis1.kp_per_s, plant.axis2.air_fraction_percent, path.move.0.duration_s):
  0.25,1,4          a list              0.1:10:20        a grid, 20 points, both ends included
  log:0.1:10:20     a log-spaced grid   normal:MEAN:SD   uniform:LO:HI   pct:P (+/- P % of the scenario's)
Lists and grids combine as a product; distributions are sampled --samples times together (a Latin
hypercube seeded by --seed), and the grid product is run for each sample. Every run is validated before
the first starts. Only each run's summary is kept, never its logs.

exit status:
  0  every run completed
  1  a run ended with a latched controller fault (counted in the summary; outputs are still written)
  2  bad input: unknown scenario, a bad --vary key or SPEC, a variant out of range, a study that would
     not fit in memory, an unwritable output folder or file, usage error, the study extra missing,
     a --scheduler not reached within --connect-timeout
  130  stopped by SIGINT (Ctrl-C), 143 by SIGTERM: the runs that finished are still summarised and
       written (summary.json with "interrupted": true, "runs" done of "runs_planned")
"""

#: Below this many runs, ``drsc sweep`` without --workers runs in this process: a pool's start (about 1.5 s
#: for two spawned workers importing numba) costs more than it saves on 6-15 ms runs. A pool forked from
#: this process (study.backends.fork_is_safe(): about 0.02 s to start) pays off from a few dozen runs.
SWEEP_SERIAL_BELOW = 200
SWEEP_SERIAL_BELOW_FORK = 50


def _hidden_alias(p: argparse.ArgumentParser, old: str, dest: str, kind) -> None:
    """The old spelling ``old`` of an option renamed to the vocabulary (units in the name, as the scenario's
    keys), kept for scripts that use it and left out of the help."""
    p.add_argument(old, dest=dest, type=kind, help=argparse.SUPPRESS)


def _add_backend_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """--workers and --scheduler of `drsc sweep` and `drsc tune` (``what``: the runs, the trials)."""
    p.add_argument(
        "--workers",
        metavar="N",
        type=number(1, 4096, integer=True),
        help="local processes; 1 = in this process (default: every CPU, or in this process below "
        f"{SWEEP_SERIAL_BELOW_FORK} runs, {SWEEP_SERIAL_BELOW} where the pool cannot fork)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        type=text("--scheduler"),
        help=f"run {what} on the Dask cluster of this scheduler (tcp://host:8786) instead of local processes",
    )
    p.add_argument(
        "--connect-timeout",
        metavar="S",
        type=number(0.1, 3600.0),
        default=CONNECT_TIMEOUT_S,
        help=f"seconds to reach the --scheduler before giving up with exit 2 (default {CONNECT_TIMEOUT_S:g})",
    )


def _study_backend(args: argparse.Namespace, runs: int):
    """The backend of --workers/--scheduler; without either, in this process below SWEEP_SERIAL_BELOW(_FORK) runs."""
    from drsc_rt.study import backends

    if args.scheduler is None and args.workers is None:
        below = SWEEP_SERIAL_BELOW_FORK if backends.fork_is_safe() else SWEEP_SERIAL_BELOW
        if runs < below:
            return backends.SerialBackend()
    return backends.make_backend(
        workers=args.workers, scheduler=args.scheduler, connect_timeout_s=getattr(args, "connect_timeout", None)
    )


def _vary(value: str):
    """``--vary KEY=SPEC``: the syntax checked at parse time (drsc_rt.study.spec; no scipy, no Dask)."""
    from drsc_rt.study.spec import parse_vary

    try:
        return parse_vary(value)
    except DrscError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


_vary.__name__ = "KEY=SPEC"
MODES = CONTROLLER_MODES  # sweep's and tune's --controller


def _modes(value: str) -> list[str]:
    modes = [m.strip() for m in value.split(",")]
    bad = [m for m in modes if m not in MODES]
    if bad:
        shown = bad[0] if len(bad[0]) <= 40 else bad[0][:40] + "..."
        raise argparse.ArgumentTypeError(f"unknown controller {shown!r}; allowed: {', '.join(MODES)} (comma-separated)")
    if len(set(modes)) != len(modes):
        raise argparse.ArgumentTypeError("a controller is given twice")
    return modes


_modes.__name__ = "controller list"


def _add_sweep(sub, fmt) -> None:
    sw = sub.add_parser(
        "sweep",
        help="run a scenario many times: grids of keys, Monte Carlo; a table, summary.json, plots",
        description="Run variants of a scenario (drsc_rt.study) serially, on a process pool or on Dask.",
        epilog=SWEEP_EPILOG,
        formatter_class=fmt,
    )
    sw.add_argument(
        "scenario", metavar="SCENARIO", type=text("scenario"), help="built-in scenario name or path of a TOML file"
    )
    sw.add_argument(
        "--vary",
        metavar="KEY=SPEC",
        type=_vary,
        action="append",
        required=True,
        help="a scenario key and its values (see SPEC below); repeat for more keys",
    )
    sw.add_argument(
        "--controller",
        metavar="MODE[,MODE]",
        type=_modes,
        help="controller mode(s), comma-separated, each run for every variant (default: the scenario's)",
    )
    sw.add_argument(
        "--samples",
        metavar="N",
        type=number(1, 1_000_000, integer=True),
        help="Monte Carlo samples, with a distribution SPEC (default: 100)",
    )
    sw.add_argument(
        "--seed", metavar="S", type=number(0, 2**31 - 1, integer=True), default=0, help="seed of the sampling"
    )
    _add_backend_arguments(sw, "the runs")
    sw.add_argument(
        "--batch-size",
        metavar="N",
        type=number(1, 10_000, integer=True),
        help="runs per task (default: about 4 tasks per worker, at most 50 runs each)",
    )
    sw.add_argument(
        "--settle-tolerance-mm",
        metavar="MM",
        type=number(0.0, 1e3, lo_open=True),
        default=SETTLE_TOLERANCE_MM,
        help="settle band around the final target for settle_time_s and added_time_s, mm",
    )
    _hidden_alias(sw, "--tolerance", "settle_tolerance_mm", number(0.0, 1e3, lo_open=True))
    sw.add_argument(
        "--out",
        metavar="DIR",
        type=text("--out folder"),
        help="write runs.csv (and runs.parquet with pyarrow), summary.json and the plots to DIR",
    )
    sw.add_argument("--format", choices=FORMATS, default="png", help="file format of the --out figures")
    sw.add_argument(
        "--json", action="store_true", help="print summary.json's object (with the rows when there is no --out)"
    )
    sw.set_defaults(func=_sweep)


TUNE_EPILOG = """\
--params NAME[=LO:HI | =log:LO:HI],...: a key of [controller] (k, deadband_mm, chi_filter_s, ...) or
axis.KEY for that key of every axis (axis.kp_per_s). Default ranges (drsc_rt.study.tune.PARAMS):
  k log 0.01:100 1/(mm^2 s)   deadband_mm 0:0.5 mm   chi_filter_s 0:0.1 s   delta_x_forget_s log 0.05:5 s
  axis.kp_per_s log 5:100 1/s   axis.ki_per_s2 0:1000 1/s^2   axis.ka_s 0:0.001 s   axis.kffv 0.8:1.2
  axis.kffa_s 0:0.01 s
beyond the paper (docs/options.md; * drsc only, ** cross-coupled only; switches and zone positions are set
in the scenario): dob_hz 0:20 Hz   valve_gain_memory_s* log 0.02:1 s (any mode with load_feedforward)
  delay_accel_limit_per_s* log 1:1000 1/s   slow_zone_rate* 0.1:1
  cross_coupling_kp_per_s** log 1:200 1/s   cross_coupling_ki_per_s2** 0:2000 1/s^2
Default --params: drsc k,deadband_mm,axis.kp_per_s,axis.ki_per_s2; cross-coupled cross_coupling_kp_per_s,
cross_coupling_ki_per_s2,axis.kp_per_s,axis.ki_per_s2; others axis.kp_per_s,axis.ki_per_s2.
Objectives (minimised): max sync error and added move time; with --robust pct:P their 95th percentile over
the nominal plant and --robust-samples variants (+/- P % air fraction, leakages, supply pressure per axis).
Feasible: no fault, every run settled, no command saturated longer than 10 % of the move.

exit status:
  0  the study ran and has a front
  1  no trial was feasible (the outputs are still written, with an empty front)
  2  bad input: unknown scenario, a bad --params name or range, a bad --robust, --storage, usage error,
     the study extra missing, a --scheduler not reached within --connect-timeout
  130  stopped by SIGINT (Ctrl-C), 143 by SIGTERM: the trials that finished are still summarised and
       written (the front of those, "interrupted": true, "trials" done of "trials_planned")
"""


def _add_tune(sub, fmt) -> None:
    tu = sub.add_parser(
        "tune",
        help="tune controller gains: a Pareto front of sync error and added move time (Optuna)",
        description="A multi-objective study (Optuna) of a scenario's controller on the batch engine.",
        epilog=TUNE_EPILOG,
        formatter_class=fmt,
    )
    tu.add_argument(
        "scenario", metavar="SCENARIO", type=text("scenario"), help="built-in scenario name or path of a TOML file"
    )
    tu.add_argument("--controller", choices=MODES, help="controller mode to tune (default: the scenario's)")
    tu.add_argument(
        "--params",
        metavar="NAME[=LO:HI],...",
        type=text("--params"),
        help="the parameters to tune (default: per controller, see below)",
    )
    tu.add_argument(
        "--trials", metavar="N", type=number(1, 100_000, integer=True), default=100, help="trials of the study"
    )
    tu.add_argument(
        "--batch",
        metavar="N",
        type=number(1, 10_000, integer=True),
        default=DEFAULT_BATCH,
        help="trials asked and run together (fixed, so a seed gives the same study on any backend)",
    )
    tu.add_argument(
        "--seed", metavar="S", type=number(0, 2**31 - 1, integer=True), default=0, help="seed of the sampler"
    )
    tu.add_argument("--sampler", choices=SAMPLERS, default="tpe", help="Optuna's multi-objective TPE or NSGA-II")
    tu.add_argument(
        "--robust", metavar="pct:P", type=text("--robust"), help="optimise over a Monte Carlo set of +/- P %% plants"
    )
    tu.add_argument(
        "--robust-samples",
        metavar="N",
        type=number(1, 10_000, integer=True),
        default=16,
        help="plant variants of --robust besides the nominal one (the same set for every trial)",
    )
    _add_backend_arguments(tu, "the trials")
    tu.add_argument(
        "--storage",
        metavar="sqlite:///FILE",
        type=text("--storage"),
        help="Optuna's storage (default: in memory); a study of the same name there is resumed, and the "
        "outputs cover all of its trials",
    )
    tu.add_argument(
        "--study-name",
        metavar="NAME",
        type=text("--study-name"),
        help="the study's name in --storage (default: drsc-tune-SCENARIO-CONTROLLER-DIGEST, DIGEST a hash of "
        "the scenario's content, the tuned ranges and the --robust set: another rig never resumes this one)",
    )
    tu.add_argument(
        "--out",
        metavar="DIR",
        type=text("--out folder"),
        help="write front.csv, front.json, trials.csv, front.png and front/point_NN.toml to DIR",
    )
    tu.add_argument("--format", choices=FORMATS, default="png", help="file format of the --out figure")
    tu.add_argument("--json", action="store_true", help="print front.json's object")
    tu.set_defaults(func=_tune)


def _tune(args: argparse.Namespace) -> int:
    from drsc_rt import scenario
    from drsc_rt.output.files import prepare_output_dir, to_json
    from drsc_rt.study import tune as study_tune

    if args.scheduler and args.workers:
        raise UsageError("--workers is for local processes; a --scheduler's cluster has its own workers")
    data = _load(args.scenario)
    controller = args.controller or scenario.resolve(_load(args.scenario))["controller"]["mode"]
    robust = study_tune.parse_robust(args.robust)
    tuner = study_tune.Tuner(
        data,
        controller=controller,
        params=study_tune.parse_params(args.params, controller),
        trials=args.trials,
        batch=args.batch,
        seed=args.seed,
        robust_pct=robust,
        robust_samples=args.robust_samples,
        sampler=args.sampler,
        storage=args.storage,
        study_name=args.study_name,
    )
    runs = args.trials * len(tuner.variants)
    backend = _study_backend(args, runs)
    out_dir = prepare_output_dir(args.out) if args.out else None
    bar = None
    stopped = None  # SIGINT / SIGTERM: the finished trials are still written, exit 130 / 143

    def resumed(name: str, n: int) -> None:
        print(f"drsc: resuming study {name!r} in {args.storage}: {n} trials already there", file=sys.stderr)

    try:
        with _interrupt.sigterm_raises(), backend:
            backend.start()  # a --scheduler that cannot be reached says so before any bar is drawn
            if not args.json:
                from tqdm import tqdm

                tqdm.monitor_interval = 0
                bar = tqdm(
                    total=args.trials, unit="trial", file=sys.stderr, desc=f"tune {tuner.base['scenario']['name']}"
                )
            result = tuner.run(backend, progress=bar.update if bar is not None else None, on_resume=resumed)
    except KeyboardInterrupt as exc:
        stopped, result = exc, getattr(exc, "result", None)
    finally:
        if bar is not None:
            bar.close()
    if stopped is not None and not (result and result["trials"]):
        name = _interrupt.signal_name(stopped)
        print(f"drsc: stopped by {name} before any trial finished; nothing written", file=sys.stderr)
        return _interrupt.exit_status(stopped)
    files = []
    summary = {k: v for k, v in result.items() if k != "all_trials"}
    if out_dir is not None:
        try:
            files = study_tune.write_outputs(tuner, result, out_dir, fmt=args.format, command=args.command_line)
        except OutputError:
            if args.json:
                print(to_json(summary))
            raise
        summary = {k: v for k, v in result.items() if k != "all_trials"}  # with each point's toml
    if args.json:
        print(to_json(summary))
    else:
        print(_format_tune(summary, out_dir, files))
    for w in result.get("bound_warnings", []):
        print(
            f"drsc: warning: {w['name']} = {w['value']:.6g} on front point {w['point']:02d} (trial {w['trial']}) is "
            f"within {100 * study_tune.BOUND_WARNING_SHARE:g} % of its {w['bound']} bound {w['bound_value']:g}: "
            f"the optimum may lie outside; widen it with --params {w['name']}=LO:HI",
            file=sys.stderr,
        )
    if stopped is not None:
        kept = f"; they are in {out_dir}/" if out_dir is not None else ""
        print(
            f"drsc: stopped by {_interrupt.signal_name(stopped)} after {result['trials_run']} of "
            f"{args.trials} trials{kept}",
            file=sys.stderr,
        )
        return _interrupt.exit_status(stopped)
    if not result["front"]:
        print(f"drsc: none of the {result['trials']} trials was feasible", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def _format_tune(s: dict, out_dir, files) -> str:
    robust = (
        f", robust +/-{s['robust_pct']:g} % (95th percentile of {s['runs_per_trial']} runs)" if s["robust_pct"] else ""
    )
    lines = [
        f"tune {s['scenario']} {s['controller']}: {s['trials']} trials ({s['sampler']}, seed {s['seed']}"
        f"{robust}) on {s['backend']} in {s['elapsed_s']:.2f} s; {s['feasible_trials']} feasible, "
        f"{len(s['front'])} on the front"
        + (f"; {s['trials_resumed']} of them resumed from the stored study" if s.get("trials_resumed") else "")
        + (
            f"; interrupted after {s['trials_run']} new of {s['trials_planned'] - s['trials_resumed']}"
            if s.get("interrupted")
            else ""
        ),
        "  point  trial  "
        + "  ".join(f"{p['name']:>{max(len(p['name']), 9)}}" for p in s["params"])
        + "  ->  error mm  added s",
    ]
    for i, t in enumerate(s["front"]):  # the point's index is its TOML's: front/point_NN.toml
        values = "  ".join(f"{t['params'][p['name']]:>{max(len(p['name']), 9)}.4g}" for p in s["params"])
        lines.append(f"  {i:02d}     {t['trial']:<5}  {values}  ->  {t['error_mm']:8.4f}  {t['added_time_s']:7.3f}")
    for r in s["references"]:
        lines.append(
            f"  {r['label']:<14} {r['error_mm']:.4f} mm  {r['added_time_s']:.3f} s"
            + ("" if r["feasible"] else "  (infeasible)")
        )
    if out_dir is not None:
        lines.append(
            f"  outputs            {out_dir}/ ({len(files)} files: front.csv, front.json, front/point_NN.toml "
            "for point NN, ...)"
        )
    return "\n".join(lines)


def _add_export(sub, fmt) -> None:
    """``drsc export TARGET``: one subcommand per target language; ``_export_parser`` gives each the common
    arguments (SCENARIO, --out, --json), so a new target adds its parser and its function here."""
    exp = sub.add_parser(
        "export",
        help="write a scenario's controller as source code for a target (a C library)",
        epilog=EXPORT_EPILOG,
        formatter_class=fmt,
    )
    targets = exp.add_subparsers(dest="export_target", required=True, metavar="TARGET")

    c = _export_parser(
        targets,
        "c",
        "a self-contained C99 library: drsc.h, drsc_step.c, the scenario as const data, CMake and make "
        "builds, a POSIX example loop and a bit-exact golden test",
        fmt,
    )
    c.add_argument(
        "--name",
        metavar="PREFIX",
        type=text("--name"),
        default="drsc",
        help="name of the static library (libPREFIX.a) and of the CMake target: a C identifier, at most 32 "
        "characters (the C symbols stay drsc_*)",
    )
    c.set_defaults(func=_export_c)

    st = _export_parser(
        targets,
        "st",
        "an IEC 61131-3 Structured Text function block DRSC_<NAME> (CODESYS, TwinCAT 3, OpenPLC): the kernel, the "
        "scenario's parameters, a PLCopen-style README and the golden run MATIEC's iec2c is tested with",
        fmt,
    )
    st.add_argument(
        "--name",
        metavar="NAME",
        type=text("--name"),
        default=None,
        help="the function block is DRSC_<NAME>: letters, digits, '_', at most 32 characters "
        "(default: the scenario's name)",
    )
    st.set_defaults(func=_export_st)


def _export_parser(targets, name: str, help_text: str, fmt) -> argparse.ArgumentParser:
    """A ``drsc export NAME`` parser with the arguments every target takes."""
    p = targets.add_parser(name, help=help_text, description=help_text, epilog=EXPORT_EPILOG, formatter_class=fmt)
    p.add_argument(
        "scenario", metavar="SCENARIO", type=text("scenario"), help="built-in scenario name or path of a TOML file"
    )
    p.add_argument(
        "--out", metavar="DIR", type=text("--out folder"), required=True, help="output folder (created if missing)"
    )
    p.add_argument(
        "--learned",
        metavar="FILE",
        type=text("--learned file"),
        default=None,
        help="a learned feed-forward table to bake (learned.csv: l_s,u1_mm_s,...; what an export of a learning "
        "scenario writes); a scenario with [learning] repeat > 1 is exported as its learned cycle without it",
    )
    p.add_argument(
        "--json", action="store_true", help="print the summary (files, sizes, golden run) as one JSON object"
    )
    return p


def _learned_line(summary: dict) -> str | None:
    """The export's text line of what it carries of a learning run (None: nothing learned)."""
    learned = summary.get("learned")
    if not learned:
        return None
    if learned["method"] == "ilc":
        what = f"feed-forward table of {learned['table_points']} points over l, in learned.csv"
    else:
        lo, hi, rate = (learned[k] for k in ("slow_zone_from_mm", "slow_zone_to_mm", "slow_zone_rate"))
        what = f"slow zone {lo:g} to {hi:g} mm at dl/dt {rate:.3g}"
    source = f"from {learned['file']}" if learned.get("file") else f"cycle {learned['cycles']} of the learning"
    return f"  learned            {source}: {what}"


def _export_c(args: argparse.Namespace) -> int:
    from drsc_rt import runs
    from drsc_rt.export import bundle
    from drsc_rt.output.files import to_json

    bundle.check_prefix(args.name)  # before the scenario and the run
    resolved = runs.resolve_case(_load(args.scenario))
    summary = bundle.export_c(resolved, args.out, prefix=args.name, learned_file=args.learned)
    if args.json:
        print(to_json(summary))
        return EXIT_OK
    kib = summary["total_bytes"] / 1024
    print(
        f"exported scenario {summary['scenario']} ({summary['n_axes']} axes, {summary['n_segments']} path segments, "
        f"{summary['mode']}) to {summary['out']}/: {len(summary['files'])} files, {kib:.0f} KiB"
    )
    if _learned_line(summary):
        print(_learned_line(summary))
    print(f"  golden test        {summary['golden_ticks']} ticks, fault bits {summary['golden_fault']}")
    print(f"  build and test     {summary['build']}")
    print(f"  without CMake      make -C {summary['out']} test")
    return EXIT_OK


def _export_st(args: argparse.Namespace) -> int:
    from drsc_rt import runs
    from drsc_rt.export import st
    from drsc_rt.output.files import to_json

    name = args.name if args.name is not None else Path(args.scenario).stem
    fb = st.fb_name(name)  # before the scenario and the run
    resolved = runs.resolve_case(_load(args.scenario))
    summary = st.export_st(resolved, args.out, name, learned_file=args.learned)
    if args.json:
        print(to_json(summary))
        return EXIT_OK
    print(
        f"exported {fb} ({summary['n_axes']} axes, {summary['n_segments']} path segments, "
        f"{summary['st_lines']} lines of ST) to {summary['out']}/: {', '.join(summary['files'])}"
    )
    if _learned_line(summary):
        print(_learned_line(summary))
    print(f"  golden test        {summary['golden_ticks']} ticks in {summary['out']}/test/")
    print(f"  compile and run    bash {st.HARNESS_DIR / 'st_tools.sh'} golden {summary['out']}")
    return EXIT_OK


def _needs(args: argparse.Namespace) -> list[tuple[str, str]]:
    """The optional modules this command line needs, as ``(module, what needs it)``; checked before any work."""
    needs = []
    if args.command == "simulate" and args.out:
        needs.append(("matplotlib", "drsc simulate --out"))
    elif args.command == "reproduce":
        needs.append(("matplotlib", "drsc reproduce"))
        if args.trade_study:
            needs.append(("optuna", "drsc reproduce's trade study (--no-trade-study skips it)"))
            if args.trade_robust:
                needs.append(("scipy", "drsc reproduce's robust trade study (--no-robust skips it)"))
    elif args.command == "sweep":
        if any(spec.is_distribution for _, spec in args.vary):
            needs.append(("scipy", "drsc sweep with a distribution SPEC"))  # qmc.LatinHypercube, norm.ppf
        if args.scheduler:
            needs.append(("distributed", "drsc sweep --scheduler"))
        if not args.json:
            needs.append(("tqdm", "drsc sweep (its progress bar; --json has none)"))
        if args.out:
            needs.append(("matplotlib", "drsc sweep --out"))
    elif args.command == "tune":
        needs.append(("optuna", "drsc tune"))
        if args.robust:
            needs.append(("scipy", "drsc tune --robust"))  # the Latin hypercube of the plant variants
        if args.scheduler:
            needs.append(("distributed", "drsc tune --scheduler"))
        if not args.json:
            needs.append(("tqdm", "drsc tune (its progress bar; --json has none)"))
        if args.out:
            needs.append(("matplotlib", "drsc tune --out"))
    elif args.command == "hil" and args.hil_command in ("run", "drive", "controller", "files"):
        what = f"drsc hil {args.hil_command}"
        needs.append(("canopen", what))  # hil.od, hil.drive: the object dictionary and the SDO server
        if args.hil_command == "files":
            needs.append(("cantools", what))  # the DBC
        elif _interface(args) == "udp_multicast":
            needs.append(("msgpack", f"{what} on python-can's udp_multicast interface"))
        if getattr(args, "out", None):
            needs.append(("matplotlib", f"{what} --out"))
    return needs


def _interface(args: argparse.Namespace) -> str | None:
    """The python-can interface the hil command will open (options, environment, config files), or None."""
    from hil.bus import bus_config_from_args

    try:
        return bus_config_from_args(args, allow_virtual_default=True).get("interface")
    except DrscError:  # the command itself reports a bad bus configuration
        return None


def _load(name_or_path: str) -> dict:
    """A scenario's raw data (drsc_rt.scenario.load: a built-in name or a TOML file; ScenarioError)."""
    from drsc_rt import scenario

    return scenario.load(name_or_path)


def _simulate(args: argparse.Namespace) -> int:
    from drsc_rt import runs, scenario
    from drsc_rt.output.files import prepare_output_dir, write_json
    from drsc_rt.output.run import write_run

    resolved = runs.resolve_case(
        _load(args.scenario),
        controller=args.controller,
        k=args.k,
        deadband_mm=args.deadband_mm,
        master=args.master_axis,
        duration_s=args.duration,
    )
    scenario.check_memory(resolved, outputs=bool(args.out))  # the logs must fit: refused before the run
    out_dir = prepare_output_dir(args.out) if args.out else None  # before the run, not after
    summary = None
    try:
        with _interrupt.sigterm_raises():
            result, summary = runs.run_case(resolved)
            if out_dir is not None:
                write_run(result, summary, out_dir, fmt=args.format)  # summary.json last
    except OutputError:
        if summary is not None:
            _print_summary(args, summary, None)  # with "output_error"; main() prints the one line, exit 2
        raise
    except KeyboardInterrupt as exc:  # SIGINT, or SIGTERM as _interrupt.Terminated
        name = _interrupt.signal_name(exc)
        if summary is None:  # during the run: write_run marked and wrote it otherwise
            summary = runs.interrupted_summary(resolved, name)
            if out_dir is not None:
                try:
                    write_json(summary, out_dir / "summary.json")
                except OutputError:
                    pass
        _print_summary(args, summary, None)
        print(f"drsc: stopped by {name}", file=sys.stderr)
        return _interrupt.exit_status(exc)
    _print_summary(args, summary, out_dir)
    if summary["fault"]:
        print(f"drsc: controller fault latched: {summary['fault']}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def _print_summary(args: argparse.Namespace, summary: dict, out_dir) -> None:
    """The summary on stdout: JSON with --json, else the text lines (one for a run that never completed)."""
    from drsc_rt.output.files import to_json
    from drsc_rt.output.text import format_summary

    if args.json:
        print(to_json(summary))
    elif "max_sync_error_mm" not in summary:  # runs.interrupted_summary
        print(f"scenario {summary['scenario']}: {summary['fault']}")
    else:
        print(format_summary(summary))
        if out_dir is not None:
            print(f"  outputs            {out_dir}/")


def _sweep(args: argparse.Namespace) -> int:
    from drsc_rt.output.files import prepare_output_dir, to_json
    from drsc_rt.study import engine, outputs
    from drsc_rt.study import spec as study_spec

    if args.scheduler and args.workers:
        raise UsageError("--workers is for local processes; a --scheduler's cluster has its own workers")
    varies = list(args.vary)
    has_dist = any(s.is_distribution for _, s in varies)
    if args.samples is not None and not has_dist:
        raise UsageError("--samples needs a distribution SPEC (normal:, uniform:, pct:) among the --vary keys")
    if args.controller:
        if any(k == "controller.mode" for k, _ in varies):
            raise UsageError("give the modes either with --controller or with --vary controller.mode=..., not both")
        modes = study_spec.Spec("list", tuple(args.controller), text=",".join(args.controller))
        varies.insert(0, ("controller.mode", modes))
    base = engine.resolve_base(_load(args.scenario))
    runs = study_spec.plan(base, varies, samples=args.samples or 100, seed=args.seed)
    variants = engine.build_variants(base, runs)  # every variant validated before anything starts
    backend = _study_backend(args, len(runs))
    engine.check_study_memory(variants, backend.workers if backend.local else 1)
    out_dir = prepare_output_dir(args.out) if args.out else None
    study = {
        "scenario": base["scenario"]["name"],
        "keys": {k: ("distribution" if s.is_distribution else "grid") for k, s in varies},
        "specs": {k: s.text for k, s in varies},
        "log_keys": [k for k, s in varies if s.log],
        "samples": (args.samples or 100) if has_dist else None,
        "seed": args.seed if has_dist else None,
        "settle_tolerance_mm": args.settle_tolerance_mm,
    }
    bar = None
    stopped = None  # SIGINT / SIGTERM: what finished is still aggregated and written, exit 130 / 143
    start = time.perf_counter()
    try:
        with _interrupt.sigterm_raises(), backend:
            backend.start()  # a --scheduler that cannot be reached says so before any bar is drawn
            if not args.json:
                from tqdm import tqdm

                tqdm.monitor_interval = 0  # no monitor thread: this bar is updated per batch, from here
                bar = tqdm(total=len(runs), unit="run", file=sys.stderr, desc=f"sweep {study['scenario']}")
            rows = engine.run_variants(
                variants,
                runs,
                backend=backend,
                batch_size=args.batch_size,
                settle_tolerance_mm=args.settle_tolerance_mm,
                progress=bar.update if bar is not None else None,
            )
    except KeyboardInterrupt as exc:
        stopped, rows = exc, getattr(exc, "rows", [])
    finally:
        if bar is not None:
            bar.close()
    if stopped is not None and not rows:
        name = _interrupt.signal_name(stopped)
        print(f"drsc: stopped by {name} before any run finished; nothing written", file=sys.stderr)
        return _interrupt.exit_status(stopped)
    elapsed = time.perf_counter() - start
    study.update(backend=backend.describe(), elapsed_s=elapsed, runs_per_s=len(rows) / elapsed if elapsed else None)
    if stopped is not None:
        study.update(interrupted=True, stopped_by=_interrupt.signal_name(stopped), runs_planned=len(runs))
    summary = outputs.aggregate(rows, study)
    files = []
    if out_dir is not None:
        try:
            files = [p.name for p in outputs.write_study(rows, summary, out_dir, fmt=args.format)]
        except OutputError:
            if args.json:
                print(to_json(summary))  # with "output_error"; main() prints the one line, exit 2
            raise
    if args.json:
        print(to_json(summary if out_dir is not None else {**summary, "rows": rows}))
    else:
        print(_format_sweep(summary, out_dir, files))
    if stopped is not None:
        kept = f"; they are in {out_dir}/" if out_dir is not None else ""
        print(
            f"drsc: stopped by {summary['stopped_by']} after {len(rows)} of {len(runs)} runs{kept}",
            file=sys.stderr,
        )
        return _interrupt.exit_status(stopped)
    if summary["faulted"]:
        print(f"drsc: {summary['faulted']} of {summary['runs']} runs ended with a latched fault", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def _format_sweep(s: dict, out_dir, files: list[str]) -> str:
    keys = ", ".join(f"{k}={v}" for k, v in s["specs"].items())
    lines = [
        f"sweep {s['scenario']}: {s['runs']} runs ({keys}) on {s['backend']} in {s['elapsed_s']:.2f} s "
        f"({s['runs_per_s']:.0f} runs/s)"
        + (
            f"; interrupted by {s['stopped_by']} after {s['runs']} of {s['runs_planned']}"
            if s.get("interrupted")
            else ""
        )
    ]
    for mode, c in s["controllers"].items():
        e, a = c["max_sync_error_mm"], c["added_time_s"]
        err = f"{e['min']:.4g} / {e['median']:.4g} / {e['p95']:.4g} / {e['max']:.4g} mm" if e["n"] else "-"
        add = f"{a['min']:.4g} / {a['median']:.4g} / {a['p95']:.4g} / {a['max']:.4g} s" if a["n"] else "-"
        lines.append(f"  {mode:<13} max sync error (min/median/p95/max) {err}")
        lines.append(f"  {'':<13} added move time                    {add}")
        lines.append(f"  {'':<13} faulted {c['faulted']}, not settled {c['not_settled']} of {c['runs']}")
    if out_dir is not None:
        lines.append(f"  outputs            {out_dir}/ ({', '.join(files)})")
    return "\n".join(lines)


def _scenario_list(args: argparse.Namespace) -> int:
    from drsc_rt import scenario

    names = scenario.builtin_names()
    rows = [{"name": n, "description": scenario.load(n).get("scenario", {}).get("description", "")} for n in names]
    if args.json:
        from drsc_rt.output.files import to_json

        print(to_json(rows))
        return EXIT_OK
    width = max(len(n) for n in names)
    for row in rows:
        print(f"{row['name']:<{width}}  {row['description']}")
    return EXIT_OK


def _scenario_show(args: argparse.Namespace) -> int:
    from drsc_rt import scenario

    sys.stdout.write(scenario.dumps(scenario.resolve(_load(args.name))))
    return EXIT_OK


def reproduce_dir(out: str | None) -> Path:
    """The folder ``drsc reproduce --out OUT`` writes to, absolute: OUT (default ./drsc-results) from the cwd."""
    return Path(DEFAULT_REPRODUCE_DIR if out is None else out).absolute()


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 90 else f"{s / 60:.1f} min"


def _eta(took: dict[str, list[float]], names: list[str], index: int) -> str:
    """What is left of ``drsc reproduce`` after step ``index`` of ``names`` (every step, in order): each kind
    of step (the runs, the nominal studies, the robust ones) at its own mean so far. A kind not started yet
    is named, not guessed: a robust study runs every trial on 17 plants and takes several times a nominal one."""
    left, unknown = 0.0, {}
    for name in names[index:]:
        kind = _step_kind(name)
        if took.get(kind):
            left += sum(took[kind]) / len(took[kind])
        else:
            unknown[kind] = unknown.get(kind, 0) + 1
    if not left and not unknown:
        return "done"
    text = f"about {_duration(left)} left"
    if unknown:
        text += " for what is known, then " + ", ".join(f"{n} {k} (not timed yet)" for k, n in unknown.items())
    return text


def _step_kind(name: str) -> str:
    """``run``, or ``nominal studies`` / ``robust studies`` for a step of the trade study."""
    words = name.split()
    return f"{words[2]} studies" if name.startswith("trade study") and len(words) > 2 else "runs"


def _reproduce(args: argparse.Namespace) -> int:
    from drsc_rt.reproduce import paper

    start = time.perf_counter()
    took: dict[str, list[float]] = {}  # each finished step's time, by kind
    names = paper.step_names(trade=getattr(args, "trade_study", True), robust=getattr(args, "trade_robust", True))

    def progress(index: int, total: int, name: str, elapsed_s: float) -> None:
        took.setdefault(_step_kind(name), []).append(elapsed_s)
        print(
            f"[{index:{len(str(total))}d}/{total}] {name}: {elapsed_s:.2f} s; "
            f"{_duration(time.perf_counter() - start)} so far, {_eta(took, names, index)}",
            file=sys.stderr,
            flush=True,
        )

    out_dir = reproduce_dir(args.out)
    summaries: list[dict] = []
    # only the options given are passed: paper.reproduce's defaults are the command's
    options = {"trade": False} if not getattr(args, "trade_study", True) else {}
    if getattr(args, "trials", None) is not None:
        options["trade_trials"] = args.trials
    if not getattr(args, "trade_robust", True):
        options["trade_robust"] = False
    try:
        with _interrupt.sigterm_raises():
            paper.reproduce(out_dir, progress=progress, summaries=summaries, **options)
    except KeyboardInterrupt as exc:  # paper.reproduce wrote summary.json, if it could
        done = sum(1 for s in summaries if "max_sync_error_mm" in s)
        print(
            f"drsc: stopped by {_interrupt.signal_name(exc)} after {done} of {len(paper.CASES)} runs; "
            f"their summaries are in {out_dir / 'summary.json'}",
            file=sys.stderr,
        )
        return _interrupt.exit_status(exc)
    elapsed = time.perf_counter() - start
    print(f"wrote figures, summary.json and report.md to {out_dir}/ in {elapsed:.1f} s", file=sys.stderr)
    faulted = [f"{s['scenario']} {s['label']}" for s in summaries if s["fault"]]
    if args.json:
        from drsc_rt.output.files import to_json

        files = sorted(str(p.relative_to(out_dir)) for p in out_dir.rglob("*") if p.is_file())
        print(
            to_json({"out": str(out_dir), "elapsed_s": elapsed, "runs": summaries, "faulted": faulted, "files": files})
        )
    if faulted:
        print(f"drsc: controller fault latched in: {', '.join(faulted)}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default: sys.argv[1:]); return the exit status."""
    parser = build_parser(sys.argv[1:] if argv is None else argv)
    args = None
    try:
        args = parser.parse_args(argv)
        args.command_line = shlex.join(["drsc", *(sys.argv[1:] if argv is None else argv)])  # for provenance
        for module, what in _needs(args):
            _extras.require(module, what)
        return args.func(args)
    except DrscError as exc:
        message = " ".join(str(exc).splitlines())
        print(f"drsc: error: {message}", file=sys.stderr)
        return EXIT_ERROR
    except ImportError as exc:  # an optional module _needs did not foresee: still one line naming the extra
        message = _extras.missing_extra_message(exc, f"drsc {getattr(args, 'command', '')}".strip())
        if message is None:
            raise
        print(f"drsc: error: {message}", file=sys.stderr)
        return EXIT_ERROR
    except SystemExit as exc:  # --help and --version print, then exit 0
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    except BrokenPipeError:  # `drsc ... | head`: the reader left; what is left to print goes nowhere
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python's own flush at exit would raise again
        return EXIT_PIPE


if __name__ == "__main__":
    sys.exit(main())
