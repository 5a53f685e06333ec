"""Hostile command lines (issue 9, item 6): every subcommand, every number, refused before anything runs.

Each case runs ``drsc_rt.cli.main(argv)`` in-process and must give exit 2,
exactly one line on stderr (``drsc: error: ...``, short: a list of ids is
never echoed), nothing on stdout and no traceback. Nothing may actually
run: a case that got past the checks would simulate, open a bus or wait
for drives, and the suite's time limit (a few seconds in all) would show it.
One case runs ``python -m drsc_rt`` as a process, for the real interpreter's
stack with a 10^5-deep TOML array.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from drsc_rt import scenario as S
from drsc_rt.cli import main

LONGEST_LINE = 400  # characters: one line that names the problem, not a dump of the input

NUMBERS = ["nan", "inf", "-inf", "-1", "1e308", "abc", ""]


def _scenario_file(tmp_path, name: str, **changes) -> str:
    """path1 as a complete TOML file with ``[scenario]`` keys (or ``moving_mass_kg`` of every axis) changed."""
    text = S.dumps(S.resolve(S.load("path1")))
    lines = []
    for line in text.splitlines():
        key = line.split("=")[0].strip()
        if key in changes:
            line = f"{key} = {changes[key]!r}"
        lines.append(line)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hostile")
    deep = tmp / "deep.toml"
    deep.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    nested = tmp / "nested.toml"
    nested.write_text("x = " + "[" * 50 + "]" * 50 + "\n")
    malformed = tmp / "malformed.toml"
    malformed.write_text("[scenario\nname = 'x'\n")
    many = tmp / "many_axes.toml"
    many.write_text("".join(f"[plant.axis{i}]\n" for i in range(1, 201)))
    blocker = tmp / "a_file"
    blocker.write_text("x\n")
    folder = tmp / "a_folder"
    folder.mkdir()
    return {
        "deep": str(deep),
        "nested": str(nested),
        "malformed": str(malformed),
        "many": str(many),
        "file": str(blocker),
        "folder": str(folder),
        "missing": str(tmp / "no_such.toml"),
        "dt1": _scenario_file(tmp, "dt1.toml", dt_s=1.0),
        "tiny_mass": _scenario_file(tmp, "tiny_mass.toml", moving_mass_kg=1e-9),
        "slow_loop": _scenario_file(tmp, "slow_loop.toml", dt_s=0.05, substeps=500),
        # 1e5 s at 10 kHz: 1e9 samples, about 144 GB of logs: refused by the memory check on any machine
        "huge_run": _scenario_file(tmp, "huge_run.toml", dt_s=1e-4, duration_s=1e5),
    }


def _number_cases(prefix: list[str], option: str, bad: list[str]) -> list[tuple[list[str], str]]:
    return [([*prefix, option, v], option) for v in bad]


def _cases(f: dict) -> dict[str, tuple[list[str], str]]:
    """name -> (argv, text the error line must contain)."""
    cases: list[tuple[list[str], str]] = []
    sim = ["simulate", "path1"]
    cases += _number_cases(sim, "--duration", [*NUMBERS, "0", "1e6"])
    cases += _number_cases(sim, "--k", NUMBERS)
    cases += _number_cases(sim, "--deadband", NUMBERS)
    cases += _number_cases(sim, "--master", [*NUMBERS, "0", "1.5", "127", "99999999999999999999"])
    cases += [
        ([*sim, "--master", "3"], "master_axis"),
        ([*sim, "--out", ""], "--out"),
        ([*sim, "--out", f["file"]], f["file"]),
        ([*sim, "--format", "bmp"], "--format"),
        (["simulate", ""], "scenario"),
        (["simulate", f["missing"]], "no_such"),
        (["simulate", f["folder"]], "folder"),
        (["simulate", f["deep"]], "nested"),
        (["simulate", f["nested"]], "nested"),
        (["simulate", f["malformed"]], "not valid TOML"),
        (["simulate", f["many"]], "at most 126 axes"),
        (["simulate", f["dt1"]], "RK4 step"),
        (["simulate", f["tiny_mass"]], "moving_mass_kg"),
        (["simulate", f["slow_loop"]], "position loop"),
        (["simulate", f["huge_run"]], "shorten the duration"),
        (["simulate", f["huge_run"], "--out", f["folder"]], "shorten the duration"),
        (["scenario", "show", ""], "scenario"),
        (["scenario", "show", f["missing"]], "no_such"),
        (["scenario", "show", f["folder"]], "folder"),
        (["scenario", "show", f["deep"]], "nested"),
        (["scenario", "show", f["malformed"]], "not valid TOML"),
        (["scenario", "show", f["dt1"]], "RK4 step"),
        (["scenario", "list", "extra"], "extra"),
        (["reproduce", "--out", ""], "--out"),
        (["reproduce", "--out", f["file"]], f["file"]),
    ]
    sweep = ["sweep", "path1", "--vary", "controller.k=1,2"]
    cases += _number_cases(sweep, "--seed", [*NUMBERS, "1.5", "2147483648"])
    cases += _number_cases(sweep, "--workers", [*NUMBERS, "0", "4097"])
    cases += _number_cases(sweep, "--batch-size", [*NUMBERS, "0"])
    cases += _number_cases(sweep, "--tolerance", [*NUMBERS, "0"])
    mc = ["sweep", "path1", "--vary", "controller.k=pct:10"]
    cases += _number_cases(mc, "--samples", [*NUMBERS, "0", "1000001"])
    cases += [
        (["sweep", "path1"], "--vary"),
        (["sweep", "", "--vary", "controller.k=1"], "scenario"),
        (["sweep", f["missing"], "--vary", "controller.k=1"], "no_such"),
        (["sweep", f["dt1"], "--vary", "controller.k=1"], "RK4 step"),
        (["sweep", f["huge_run"], "--vary", "controller.k=1"], "shorten the duration"),
        (["sweep", "path1", "--vary", "controller.k"], "KEY=SPEC"),
        (["sweep", "path1", "--vary", "=1"], "dotted"),
        (["sweep", "path1", "--vary", "x" * 5000 + "=1"], "dotted"),
        (["sweep", "path1", "--vary", "controller.k="], "empty SPEC"),
        (["sweep", "path1", "--vary", "controller.k=1,,2"], "empty list item"),
        (["sweep", "path1", "--vary", "controller.k=log:0:1:3"], "LO > 0"),
        (["sweep", "path1", "--vary", "controller.k=0:1:0"], "number of points"),
        (["sweep", "path1", "--vary", "controller.k=0:1:2.5"], "not an integer"),
        (["sweep", "path1", "--vary", "controller.k=0:nan:3"], "finite"),
        (["sweep", "path1", "--vary", "controller.k=normal:1:-1"], "standard deviation"),
        (["sweep", "path1", "--vary", "controller.k=uniform:2:1"], "LO < HI"),
        (["sweep", "path1", "--vary", "controller.k=pct:500"], "pct:P"),
        (["sweep", "path1", "--vary", "controller.k=beta:1:2"], "not a list"),
        (["sweep", "path1", "--vary", "controller.kk=1,2"], "controller.kk"),
        (["sweep", "path1", "--vary", "plant.axis3.air_fraction_percent=1"], "plant.axis3"),
        (["sweep", "path1", "--vary", "path.move.1.duration_s=1"], "path.move.1"),
        (["sweep", "path1", "--vary", "controller.axis1=1"], "is a table"),
        (["sweep", "path1", "--vary", "controller.k=-1,1"], "controller.k = -1"),
        (["sweep", "path1", "--vary", "controller.k=fast"], "controller.k"),
        (["sweep", "path1", "--vary", "scenario.dt_s=1"], "RK4 step"),
        (["sweep", "path1", "--vary", "controller.k=1", "--vary", "controller.k=2"], "twice"),
        ([*sweep, "--samples", "5"], "--samples"),
        ([*sweep, "--controller", "frob"], "--controller"),
        ([*sweep, "--controller", "drsc,drsc"], "--controller"),
        ([*sweep, "--controller", "drsc", "--vary", "controller.mode=drsc"], "--controller"),
        ([*sweep, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
        ([*sweep, "--scheduler", ""], "--scheduler"),
        ([*sweep, "--out", ""], "--out"),
        ([*sweep, "--out", f["file"]], f["file"]),
        ([*sweep, "--format", "bmp"], "--format"),
        ([*mc[:2], "--vary", "controller.k=0:1:100000", "--vary", "controller.deadband_mm=0:1:1000"], "at most"),
    ]
    cases += _number_cases(["reproduce"], "--trials", [*NUMBERS, "0", "1.5", "100001"])
    tune = ["tune", "path1", "--params", "k"]
    cases += _number_cases(tune, "--trials", [*NUMBERS, "0", "1.5", "100001"])
    cases += _number_cases(tune, "--batch", [*NUMBERS, "0", "10001"])
    cases += _number_cases(tune, "--seed", [*NUMBERS, "1.5", "2147483648"])
    cases += _number_cases(tune, "--workers", [*NUMBERS, "0", "4097"])
    cases += _number_cases(tune, "--robust-samples", [*NUMBERS, "0", "10001"])
    cases += [
        (["tune", "", "--params", "k"], "scenario"),
        (["tune", f["missing"]], "no_such"),
        (["tune", f["dt1"]], "RK4 step"),
        (["tune", f["huge_run"]], "shorten the duration"),
        (["tune", "path1", "--controller", "frob"], "--controller"),
        (["tune", "path1", "--sampler", "cmaes"], "--sampler"),
        (["tune", "path1", "--params", ""], "--params"),
        (["tune", "path1", "--params", "k,k"], "twice"),
        (["tune", "path1", "--params", "k,"], "empty name"),
        (["tune", "path1", "--params", "x" * 5000], "no default range"),
        (["tune", "path1", "--params", "frob"], "no default range"),
        (["tune", "path1", "--params", "frob=0:1"], "not a key"),
        (["tune", "path1", "--params", "mode=0:1"], "not a number"),
        (["tune", "path1", "--params", "k=2:1"], "LO < HI"),
        (["tune", "path1", "--params", "k=log:0:1"], "LO > 0"),
        (["tune", "path1", "--params", "k=0:nan"], "finite"),
        (["tune", "path1", "--params", "k=-1:1"], "controller.k"),
        (["tune", "path1", "--params", "axis.kp_per_s=1:1e9"], "kp_per_s"),
        (["tune", "path1", "--controller", "independent", "--params", "k"], "only in the drsc"),
        ([*tune, "--robust", ""], "--robust"),
        ([*tune, "--robust", "pct:500"], "pct:P"),
        ([*tune, "--robust", "pct:100"], "plant variant"),
        ([*tune, "--robust", "normal:1:2"], "pct:P"),
        ([*tune, "--storage", ""], "--storage"),
        ([*tune, "--storage", "postgres://db"], "sqlite"),
        ([*tune, "--storage", "sqlite:///no/such/dir/x.db"], "does not exist"),
        ([*tune, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
        ([*tune, "--scheduler", ""], "--scheduler"),
        ([*tune, "--out", ""], "--out"),
        ([*tune, "--out", f["file"]], f["file"]),
        ([*tune, "--format", "bmp"], "--format"),
    ]
    exp = ["export", "c", "path1", "--out", f["folder"]]
    cases += [
        (["export", "c", "", "--out", f["folder"]], "scenario"),
        (["export", "c", f["missing"], "--out", f["folder"]], "no_such"),
        (["export", "c", f["deep"], "--out", f["folder"]], "nested"),
        (["export", "c", f["malformed"], "--out", f["folder"]], "not valid TOML"),
        (["export", "c", f["many"], "--out", f["folder"]], "at most 126 axes"),
        (["export", "c", f["dt1"], "--out", f["folder"]], "RK4 step"),
        (["export", "c", "path1"], "--out"),
        (["export", "c", "path1", "--out", ""], "--out"),
        (["export", "c", "path1", "--out", f["file"]], f["file"]),
        (["export", "c", "path1", "--out", f["file"] + "/sub"], f["file"]),
        ([*exp, "--name", ""], "--name"),
        ([*exp, "--name", "1abc"], "C identifier"),
        ([*exp, "--name", "a b"], "C identifier"),
        ([*exp, "--name", "x" * 5000], "C identifier"),
        (["export", "frobnicate"], "frobnicate"),
    ]
    for command in ("run", "controller", "drive"):
        hil = ["hil", command, "path1"]
        cases += _number_cases(hil, "--duration", [*NUMBERS, "0", "1e6"])
        cases += _number_cases(hil, "--heartbeat-ms", [*NUMBERS, "0", "65536", "100000", "1.5"])
        cases += _number_cases(hil, "--node-ids", ["0", "127", "1,1", "1,abc", ",".join(map(str, range(1, 201)))])
        cases += _number_cases(hil, "--bitrate", ["0", "nan", "-1", "1e308", "4999", "1000001"])
        cases += _number_cases(hil, "--data-bitrate", ["0", "nan", "20000001"])
        cases += [
            ([*hil, "--bus", "virtual,bitrate=0"], "bitrate"),
            ([*hil, "-i", "virtual", "--bus-kwargs", "bitrate=nan"], "bitrate"),
            ([*hil, "-i", "no_such_interface"], "--interface"),
            (["hil", command, ""], "scenario"),
            (["hil", command, f["missing"]], "no_such"),
            (["hil", command, f["deep"]], "nested"),
            (["hil", command, f["dt1"]], "RK4 step"),
            (["hil", command, f["many"]], "at most 126 axes"),
        ]
    for command in ("run", "controller"):
        hil = ["hil", command, "path1"]
        cases += _number_cases(hil, "--k", NUMBERS)
        cases += _number_cases(hil, "--rt-priority", [*NUMBERS, "0", "100"])
        cases += _number_cases(hil, "--rpdo-timeout-ms", [*NUMBERS, "65536"])
        cases += _number_cases(hil, "--tpdo-timeout-ms", [*NUMBERS, "0", "1e5"])
        cases += _number_cases(hil, "--state-timeout-ms", [*NUMBERS, "0", "0.5", "3600001"])
        cases += _number_cases(hil, "--max-lateness-ms", [*NUMBERS, "1e5"])
        cases += _number_cases(hil, "--start-tolerance-mm", [*NUMBERS, "1e5"])
        cases += _number_cases(hil, "--max-misses", [*NUMBERS, "1.5", "1000001"])
        cases += _number_cases(hil, "--wait-nodes", [*NUMBERS, "0", "3601"])
        cases += _number_cases(hil, "--stop-timeout-ms", [*NUMBERS, "19", "60001"])
        cases += _number_cases(hil, "--readback-ms", [*NUMBERS, "60001"])
        cases += [
            ([*hil, "--out", ""], "--out"),
            ([*hil, "--log", ""], "--log"),
            ([*hil, "--log", f["folder"]], "--log"),
            ([*hil, "--log", f["folder"] + "/no_such/capture.log"], "does not exist"),
            ([*hil, "-i", "virtual", "--node-ids", "1,2,3"], "--node-ids"),
            (["hil", command, f["huge_run"]], "shorten the duration"),
        ]
    run = ["hil", "run", "path1"]
    cases += _number_cases(run, "--frame-loss", [*NUMBERS, "1.5"])
    cases += [
        ([*run, "--inject", "0:stop=1"], "--inject"),
        ([*run, "--inject", "3:stop=1"], "--inject"),
        ([*run, "--inject", "1:stop=-1"], "--inject"),
        ([*run, "--inject", "1:stop=nan"], "--inject"),
        ([*run, "--inject", "1:offset=1:nan"], "--inject"),
        ([*run, "--inject", "1:offset=1:1e308"], "--inject"),
        ([*run, "--inject", "1:mute=1:-5"], "--inject"),
        ([*run, "--inject", "1:bogus=1"], "--inject"),
    ]
    drive = ["hil", "drive", "path1"]
    cases += _number_cases(drive, "--node", [*NUMBERS, "0", "127"])
    cases += _number_cases(drive, "--idle-timeout", [*NUMBERS, "0", "3601"])
    cases += [(["hil", "drive", "path1", "-i", "udp_multicast", "--node", "5"], "--node 5")]
    busload = ["hil", "busload"]
    cases += _number_cases(busload, "--drives", [*NUMBERS, "0", "127"])
    cases += _number_cases(busload, "--period", [*NUMBERS, "0", "2"])
    cases += _number_cases(busload, "--bitrate", [*NUMBERS, "0", "1e7"])
    files = ["hil", "files"]
    cases += [
        ([*files, "--out", ""], "--out"),
        ([*files], "--out"),
        ([*files, "--out", f["folder"], "--node-ids", "0"], "--node-ids"),
        ([*files, "--out", f["folder"], "--node-ids", "127"], "--node-ids"),
        ([*files, "--out", f["folder"], "--node-ids", ""], "--node-ids"),
        ([*files, "--out", f["folder"], "--node-ids", ",".join(map(str, range(1, 128)))], "--node-ids"),
        ([*files, "--out", f["folder"], "--node-ids", "9" * 5000], "--node-ids"),
        ([*files, "--out", f["file"] + "/sub"], f["file"]),
        (["hil", "frobnicate"], "frobnicate"),
    ]
    named = {}
    for argv, needle in cases:
        key = " ".join(a if len(a) <= 30 else a[:27] + "..." for a in argv).replace(str(f["folder"]), "DIR")
        named.setdefault(key, (argv, needle))
    return named


@pytest.fixture(scope="module")
def cases(files):
    return _cases(files)


@pytest.fixture(autouse=True)
def _no_can_environment(monkeypatch):
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)


def test_every_hostile_command_line_is_refused_in_one_line(cases, capsys):
    failures = []
    for name, (argv, needle) in cases.items():
        rc = main(list(argv))
        out = capsys.readouterr()
        lines = out.err.splitlines()
        problems = []
        if rc != 2:
            problems.append(f"exit {rc}")
        if len(lines) != 1:
            problems.append(f"{len(lines)} lines on stderr")
        elif not lines[0].startswith("drsc: error: ") or len(lines[0]) > LONGEST_LINE:
            problems.append(f"line {lines[0][:100]!r}... ({len(lines[0])} characters)")
        elif needle not in lines[0]:
            problems.append(f"{needle!r} not in {lines[0]!r}")
        if out.out:
            problems.append(f"stdout {out.out[:80]!r}")
        if "Traceback" in out.out + out.err:
            problems.append("a traceback")
        if problems:
            failures.append(f"{name}: {'; '.join(problems)}")
    assert not failures, f"{len(failures)} of {len(cases)} cases:\n" + "\n".join(failures)


def test_every_subcommand_is_covered(cases):
    commands = {
        " ".join(argv[:2]) if argv[0] in ("hil", "scenario", "export") else argv[0] for argv, _ in cases.values()
    }
    expected = {"simulate", "reproduce", "sweep", "tune", "scenario show", "scenario list", "export c"}
    expected |= {f"hil {c}" for c in ("run", "drive", "controller", "busload", "files")}
    assert expected <= commands


def test_every_number_option_documents_and_checks_its_range():
    """Every option taking a number has a drsc_rt._argtypes type, so --help shows what the type refuses."""
    from drsc_rt.cli import _subparsers, build_parser

    unchecked = []
    for parser in _subparsers(build_parser()):
        for action in parser._actions:
            if action.type in (int, float):
                unchecked.append(f"{parser.prog} {'/'.join(action.option_strings)}")
            if getattr(action.type, "range_text", None):
                assert "allowed: " in parser.format_help()
    assert not unchecked, unchecked


def test_busload_bitrates_are_the_bus_ones():
    from hil import bus, cli

    assert (cli.BUSLOAD_BITRATE_MIN, cli.BUSLOAD_BITRATE_MAX) == (bus.BITRATE_MIN, bus.BITRATE_MAX)


def test_shipped_scenarios_pass_the_checks():
    for name in S.builtin_names():
        resolved = S.resolve(S.load(name))
        S.check_memory(resolved, outputs=True)


def test_deep_toml_in_a_real_process(files):
    proc = subprocess.run(
        [sys.executable, "-m", "drsc_rt", "simulate", files["deep"]], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.splitlines()) == 1 and "nested" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_memory_limit_is_named_with_the_way_around(monkeypatch):
    from drsc_rt import simulation
    from drsc_rt.errors import ConfigError

    monkeypatch.setattr(simulation, "memory_limit", lambda: (1_000_000, "a test limit"))
    resolved = S.resolve(S.load("path1"))  # 3 s at 1 kHz: 3000 samples x 144 bytes = 432 kB
    S.check_memory(resolved)
    resolved["scenario"]["duration_s"] = 10.0  # 1.44 MB
    with pytest.raises(ConfigError) as info:
        S.check_memory(resolved)
    text = str(info.value)
    assert "1.4 MB" in text and "1.0 MB (a test limit)" in text and "at most 6.94 s" in text


def test_memory_limit_is_half_of_what_is_available():
    from drsc_rt import simulation

    limit, source = simulation.memory_limit()
    assert limit > 0
    assert "half of" in source or "fixed" in source
