"""Packaging and CLI habits (issue 13 items 1, 4, 5): extras, one-line errors, --help, --version, where outputs go.

* A missing extra is simulated in-process by making its import fail
  (``sys.modules[name] = None``): the command gives one line naming the
  extra and exit 2, before any work. A subprocess that blocks the extras
  before anything is imported proves ``import drsc_rt.controller`` and
  ``drsc simulate --json`` need only the core.
* ``test_fresh_venv_with_the_core_install_only`` installs the package
  without extras into a new virtual environment (pip, from PyPI or its
  caches; marked slow, skipped when the network is not there) and runs the
  commands there.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

import pytest

import drsc_rt
from drsc_rt import _extras, cli, runs
from drsc_rt.cli import main
from drsc_rt.reproduce import paper as reproduction

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--duration", "0.05"]  # s: a few periods; the kernels are compiled (cached) either way
EXTRA_MODULES = tuple(_extras.EXTRAS)  # matplotlib, canopen, cantools, msgpack


@pytest.fixture(autouse=True)
def no_can_config(monkeypatch, tmp_path):
    """No python-can configuration from the machine running the tests (as tests/test_hil_cli.py)."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))


def hide(monkeypatch, *modules: str) -> None:
    """Make ``import MODULE`` (and its submodules) raise ImportError, as if it were not installed."""
    for module in modules:
        for name in [n for n in sys.modules if n == module or n.startswith(module + ".")]:
            monkeypatch.setitem(sys.modules, name, None)
        monkeypatch.setitem(sys.modules, module, None)


def one_line_error(err: str) -> str:
    assert err.startswith("drsc: error: ") and err.count("\n") == 1, err
    return err


def must_not_run(*args, **kwargs):
    raise AssertionError("the command did work before reporting the missing extra")


# ----------------------------------------------------------------- item 1: extras


def test_extras_in_pyproject_match_the_modules_the_code_asks_for():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = " ".join(meta["dependencies"])
    extras = meta["optional-dependencies"]
    for module, extra in _extras.EXTRAS.items():
        assert module not in core, f"{module} is an extra ({extra}), not a core dependency"
        installs = any(req.startswith(module) or f"[{module}]" in req for req in extras[extra])  # dask[distributed]
        assert installs, f"[{extra}] must install {module}"
    for module in ("numpy", "numba", "python-can", "cffi", "tomlkit"):
        assert module in core
    # SimResult.to_pandas(); drsc sweep's Dask backend, Latin hypercube and progress bar; the tuner's optuna
    assert [req.split(">=")[0] for req in extras["study"]] == ["pandas", "dask[distributed]", "scipy", "tqdm", "optuna"]
    # .ci/run installs .[dev]: it must pull every other extra (so the tests have everything)
    assert extras["dev"][0] == "drsc_rt[plot,hil,study]"
    assert {"plot", "hil", "study", "dev"} == set(extras)


def test_reproduce_without_matplotlib_names_the_plot_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(reproduction, "reproduce", must_not_run)
    hide(monkeypatch, "matplotlib")
    assert main(["reproduce", "--out", str(tmp_path / "out")]) == 2
    err = one_line_error(capsys.readouterr().err)
    assert "drsc reproduce needs matplotlib" in err and "pip install 'drsc_rt[plot]'" in err
    assert not (tmp_path / "out").exists()


def test_simulate_out_without_matplotlib_names_the_plot_extra_before_simulating(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(runs, "run_case", must_not_run)
    hide(monkeypatch, "matplotlib")
    assert main(["simulate", "path1", "--out", str(tmp_path / "out")]) == 2
    err = one_line_error(capsys.readouterr().err)
    assert "drsc simulate --out needs matplotlib" in err and "'drsc_rt[plot]'" in err


def test_simulate_json_needs_no_extra(monkeypatch, capsys):
    hide(monkeypatch, *EXTRA_MODULES)
    assert main(["simulate", "path1", *SHORT, "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["scenario"] == "path1" and err == ""


@pytest.mark.parametrize(
    ("argv", "missing", "named"),
    [
        (["run", "path1"], "canopen", "drsc hil run needs canopen"),
        (["drive", "path1", "-i", "virtual", "-c", "x"], "canopen", "drsc hil drive needs canopen"),
        (["controller", "path1", "-i", "virtual", "-c", "x"], "canopen", "drsc hil controller needs canopen"),
        (["files", "--out", "DIR"], "cantools", "drsc hil files needs cantools"),
        (["run", "path1", "-i", "udp_multicast"], "msgpack", "udp_multicast interface needs msgpack"),
        (["run", "path1", "--out", "DIR"], "matplotlib", "drsc hil run --out needs matplotlib"),
    ],
)
def test_hil_without_its_extra_names_it(argv, missing, named, monkeypatch, tmp_path, capsys):
    hide(monkeypatch, missing)
    argv = [str(tmp_path / "out") if a == "DIR" else a for a in argv]
    assert main(["hil", *argv]) == 2
    err = one_line_error(capsys.readouterr().err)
    extra = _extras.EXTRAS[missing]
    assert named in err and f"pip install 'drsc_rt[{extra}]'" in err
    assert not (tmp_path / "out").exists()


def test_hil_busload_needs_no_extra(monkeypatch, capsys):
    hide(monkeypatch, *EXTRA_MODULES)
    assert main(["hil", "busload"]) == 0
    assert "%" in capsys.readouterr().out


def test_an_unforeseen_import_of_an_extra_still_gives_one_line(monkeypatch, capsys):
    """The net under the checks: an extra's ImportError from inside a command is reported like the checks do."""

    def lazy_import(resolved):
        raise ModuleNotFoundError("No module named 'matplotlib.figure'", name="matplotlib.figure")

    monkeypatch.setattr(runs, "run_case", lazy_import)
    assert main(["simulate", "path1", *SHORT]) == 2
    err = one_line_error(capsys.readouterr().err)
    assert "drsc simulate needs matplotlib" in err and "'drsc_rt[plot]'" in err


def test_an_import_error_of_anything_else_is_not_disguised(monkeypatch):
    def broken(resolved):
        raise ModuleNotFoundError("No module named 'numpy.linalg'", name="numpy.linalg")

    monkeypatch.setattr(runs, "run_case", broken)
    with pytest.raises(ModuleNotFoundError):
        main(["simulate", "path1", *SHORT])


def test_the_package_and_the_cli_import_with_the_core_only(tmp_path):
    """In a fresh interpreter with every extra blocked before the first import: nothing imports one."""
    code = f"""
import sys
sys.modules.update(dict.fromkeys({EXTRA_MODULES!r}))  # None: `import matplotlib` raises ImportError
import drsc_rt, drsc_rt.controller, drsc_rt.simulation, drsc_rt.output.run, drsc_rt.reproduce.paper
import drsc_rt.cli, plant, hil.cli, hil.bus
import drsc_rt.study, drsc_rt.study.engine, drsc_rt.study.backends, drsc_rt.study.spec, drsc_rt.study._worker
from drsc_rt import Controller
assert all(sys.modules[m] is None for m in {EXTRA_MODULES!r}), "an extra was imported"
sys.exit(drsc_rt.cli.main(["simulate", "path1", "--duration", "0.05", "--json"]))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["fault"] is None


@pytest.mark.parametrize(
    ("argv", "missing"),
    [
        (["--vary", "controller.k=1,2"], "tqdm"),
        (["--vary", "controller.k=pct:10", "--json"], "scipy"),
        (["--vary", "controller.k=1,2", "--json", "--scheduler", "tcp://127.0.0.1:1"], "distributed"),
        (["--vary", "controller.k=1,2", "--json", "--out", "DIR"], "matplotlib"),
    ],
)
def test_sweep_without_its_extra_names_it_before_running(argv, missing, monkeypatch, tmp_path, capsys):
    from drsc_rt.study import _worker

    monkeypatch.setattr(_worker, "run_batch", must_not_run)
    hide(monkeypatch, missing)
    argv = [str(tmp_path / "out") if a == "DIR" else a for a in argv]
    assert main(["sweep", "path1", *argv]) == 2
    err = one_line_error(capsys.readouterr().err)
    assert f"needs {missing}" in err and f"pip install 'drsc_rt[{_extras.EXTRAS[missing]}]'" in err
    assert not (tmp_path / "out").exists()


def test_sweep_json_of_a_list_needs_only_the_core(monkeypatch, capsys):
    hide(monkeypatch, *EXTRA_MODULES)
    assert main(["sweep", "path1", "--vary", "scenario.duration_s=0.05,0.06", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["duration_s"] for r in rows] == [0.05, 0.06]


def test_require_raises_an_error_that_is_both_a_drsc_error_and_an_import_error(monkeypatch):
    _extras.require("cantools", "decoding")  # installed here: nothing happens
    hide(monkeypatch, "cantools")
    with pytest.raises(ImportError) as info:  # what a library user who imports lazily would catch
        _extras.require("cantools", "decoding")
    assert isinstance(info.value, drsc_rt.DrscError)
    assert str(info.value) == "decoding needs cantools, which is not installed: pip install 'drsc_rt[hil]'"


# ----------------------------------------------------------------- item 4: CLI habits


def all_parsers():
    return list(cli._subparsers(cli.build_parser()))


def test_every_command_has_a_help_text_and_the_exit_status_epilog():
    parsers = all_parsers()
    assert len(parsers) >= 12  # drsc, simulate, scenario (list, show), reproduce, hil (run, drive, controller, ...)
    for parser in parsers:
        assert parser.epilog and "exit status:" in parser.epilog, parser.prog
        assert parser.formatter_class is cli.HelpFormatter, parser.prog
        for action in parser._actions:
            if hasattr(action, "_choices_actions"):  # a subcommand group: one help line per command
                helps = {a.dest: a.help for a in action._choices_actions}
                assert set(helps) == set(action.choices), parser.prog
                assert all(helps.values()), f"{parser.prog}: a subcommand without help: {helps}"


def test_help_shows_every_default():
    for parser in all_parsers():
        formatter = parser._get_formatter()
        for action in parser._actions:
            if not action.option_strings or action.nargs == 0 or action.default is argparse.SUPPRESS:
                continue  # positionals, flags, python-can's bus options (its configuration fills them)
            if action.required:
                assert "default" not in formatter._get_help_string(action), action.option_strings
                continue
            assert "default" in formatter._get_help_string(action), f"{parser.prog} {action.option_strings}"
        text = parser.format_help()  # and it formats (a stray % in a help would raise here)
        assert "exit status:" in text


@pytest.mark.parametrize(
    ("argv", "shown"),
    [
        (["simulate"], "controller mode (default: the scenario's)"),
        (["reproduce"], "(default: ./drsc-results)"),
        (["hil", "busload"], "control period, s (default: 0.001)"),
        (["hil", "run"], "(default: lockstep)"),
    ],
)
def test_help_text_shows_the_default(argv, shown, capsys):
    assert main([*argv, "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert shown in out and "exit status:" in out


def test_version_names_the_fast_path_and_the_compiler(capsys):
    from drsc_rt import controller
    from drsc_rt.export.build import find_compiler

    assert main(["--version"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"drsc {drsc_rt.__version__} (Python ")
    bind = next(line for line in lines if line.startswith("Controller.bind: "))
    assert ("C extension drsc_rt._bound" in bind) == (controller._bound is not None)
    cc_line = next(line for line in lines if line.startswith("C compiler: "))
    cc = find_compiler()
    assert (cc in cc_line) if cc else ("none found" in cc_line)
    assert any(line.startswith("extras: plot (") for line in lines)


def test_version_without_the_extension_or_a_compiler(monkeypatch, capsys):
    import drsc_rt.export.build as build

    monkeypatch.setitem(sys.modules, "drsc_rt._bound", None)
    monkeypatch.delattr(drsc_rt, "_bound", raising=False)
    monkeypatch.setattr(build, "find_compiler", lambda: None)
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert "Controller.bind: cffi fallback" in out
    assert "C compiler: none found" in out


def test_python_dash_m_drsc_rt_is_drsc(capsys):
    for argv in (["--version"], ["scenario", "list"]):
        done = subprocess.run([sys.executable, "-m", "drsc_rt", *argv], capture_output=True, text=True, timeout=300)
        assert main(argv) == 0
        assert done.returncode == 0 and done.stdout == capsys.readouterr().out, done.stderr
    bad = subprocess.run([sys.executable, "-m", "drsc_rt", "simulate", "nosuch"], capture_output=True, text=True)
    assert bad.returncode == 2 and one_line_error(bad.stderr)


# ----------------------------------------------------------------- item 5: where outputs go


def test_reproduce_writes_to_drsc_results_in_the_current_folder(monkeypatch, tmp_path, capsys):
    assert cli.build_parser().parse_args(["reproduce"]).out == cli.DEFAULT_REPRODUCE_DIR == "drsc-results"
    seen = []

    def fake_reproduce(out_dir, progress=None, summaries=None):
        seen.append(out_dir)
        return []

    monkeypatch.setattr(reproduction, "reproduce", fake_reproduce)
    monkeypatch.chdir(tmp_path)
    assert main(["reproduce"]) == 0
    assert main(["reproduce", "--out", "sub/dir"]) == 0
    assert main(["reproduce", "--out", str(tmp_path / "abs")]) == 0
    assert seen == [tmp_path / "drsc-results", tmp_path / "sub" / "dir", tmp_path / "abs"]
    err = capsys.readouterr().err.splitlines()
    assert [line.split(" to ")[1].split("/ in ")[0] for line in err] == [str(p) for p in seen]  # says where


def _snapshot(folders) -> dict:
    """Every file under ``folders`` but numba's and Python's caches, with its size and modification time."""
    files = {}
    for folder in folders:
        for path in folder.rglob("*"):
            if path.is_file() and "__pycache__" not in path.parts:
                st = path.stat()
                files[path] = (st.st_size, st.st_mtime_ns)
    return files


def test_a_run_never_writes_into_the_installed_package(monkeypatch, tmp_path, capsys):
    import hil
    import plant

    packages = [Path(m.__file__).parent for m in (drsc_rt, plant, hil)]
    before = _snapshot(packages)
    monkeypatch.setattr(reproduction, "reproduce", lambda out_dir, progress=None, summaries=None: [])
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "path1", *SHORT, "--out", "out", "--json"]) == 0
    assert main(["reproduce"]) == 0
    assert main(["hil", "files", "--out", "files"]) == 0
    assert main(["hil", "run", "path1", *SHORT, "--json"]) == 0
    capsys.readouterr()
    assert _snapshot(packages) == before
    assert (tmp_path / "out" / "summary.json").is_file() and (tmp_path / "files" / "drsc_drive.eds").is_file()


# ----------------------------------------------------------------- the core install, for real


def _network_trouble(text: str) -> bool:
    words = ("Could not find a version", "No matching distribution", "Temporary failure", "Max retries", "Network")
    return any(w.lower() in text.lower() for w in words)


@pytest.mark.slow
def test_fresh_venv_with_the_core_install_only(tmp_path):
    """``pip install .`` (no extras) in a new venv; the core works there and every extra is named when missing."""
    src = tmp_path / "src"
    listed = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "--cached", "--others", "--exclude-standard"],
        capture_output=True,
        text=True,
    )
    if listed.returncode != 0:
        pytest.skip(f"not a git checkout, cannot list the package's files: {listed.stderr.strip()}")
    for name in listed.stdout.splitlines():
        if (ROOT / name).is_file() and not name.startswith((".ci/", "docs/", "benchmarks/results/")):
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)

    env_dir = tmp_path / "venv"
    try:
        venv.create(env_dir, with_pip=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.skip(f"cannot create a virtual environment here: {exc}")
    bindir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    python = str(bindir / "python")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHONPATH"))}
    env.update(PIP_DISABLE_PIP_VERSION_CHECK="1", NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    env["PATH"] = f"{bindir}{os.pathsep}{env.get('PATH', '')}"
    pip = subprocess.run(
        [python, "-m", "pip", "install", "-q", str(src)], capture_output=True, text=True, env=env, timeout=900
    )
    if pip.returncode != 0:
        if _network_trouble(pip.stdout + pip.stderr):
            pytest.skip(f"pip could not fetch the core dependencies: {pip.stderr.strip().splitlines()[-1:]}")
        pytest.fail(f"pip install . failed:\n{pip.stderr}")

    def run(*argv, timeout=600):
        return subprocess.run([*argv], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=timeout)

    absent = run(python, "-c", f"import importlib.util as u; print([m for m in {EXTRA_MODULES!r} if u.find_spec(m)])")
    assert absent.stdout.strip() == "[]", "the core install pulled an extra in: " + absent.stdout

    drsc = str(bindir / "drsc")
    sim = run(drsc, "simulate", "path1", "--json")
    assert sim.returncode == 0, sim.stderr
    assert json.loads(sim.stdout)["fault"] is None

    rep = run(drsc, "reproduce", "--out", str(tmp_path / "rep"))
    assert rep.returncode == 2 and "pip install 'drsc_rt[plot]'" in one_line_error(rep.stderr)
    assert not (tmp_path / "rep").exists()

    out = run(drsc, "simulate", "path1", "--out", str(tmp_path / "sim"))
    assert out.returncode == 2 and "pip install 'drsc_rt[plot]'" in one_line_error(out.stderr)

    hil_run = run(drsc, "hil", "run", "path1")
    assert hil_run.returncode == 2 and "pip install 'drsc_rt[hil]'" in one_line_error(hil_run.stderr)

    version = run(python, "-m", "drsc_rt", "--version")
    assert version.returncode == 0 and "extras: plot (missing matplotlib)" in version.stdout
    # `drsc export c` does not exist (the C reference is drsc_rt.export, a library); nothing to run for it


def test_help_imports_neither_numpy_nor_numba():
    """`drsc --help` and every `drsc CMD --help` build their parsers from drsc_rt.vocabulary alone (issue 18 item 7).

    One fresh interpreter prints every command's help (the walk over the parser's subcommands), then reports the
    modules it loaded; the start-up time is a benchmark (benchmarks/test_bench_startup.py), not asserted here.
    """
    code = r"""
import argparse, contextlib, io, json, sys
from drsc_rt.cli import build_parser, main

def walk(parser, prefix):
    yield prefix
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from walk(sub, prefix + [name])

commands = list(walk(build_parser(), []))
codes = []
for argv in commands:
    with contextlib.redirect_stdout(io.StringIO()) as out:
        codes.append(main([*argv, "--help"]))
    assert "usage: drsc" in out.getvalue(), argv
print(json.dumps({"commands": [" ".join(c) for c in commands], "codes": codes, "modules": sorted(sys.modules)}))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    seen = json.loads(proc.stdout)
    assert {"", "simulate", "sweep", "tune", "reproduce", "export c", "hil run", "hil busload"} <= set(seen["commands"])
    assert set(seen["codes"]) == {0}
    heavy = ("numba", "numpy", "llvmlite", "scipy", "matplotlib", "drsc_rt._kernels", "plant", "drsc_rt.scenario")
    loaded = [m for m in seen["modules"] if m.split(".")[0] in heavy or m in heavy]
    assert loaded == []


def test_the_vocabulary_names_the_kernel_modes_in_their_order():
    from drsc_rt import config, layout, vocabulary

    in_code_order = tuple(layout.MODE_NAMES[c] for c in sorted(layout.MODE_NAMES))
    assert vocabulary.CONTROLLER_MODES == tuple(config.MODES) == in_code_order
