"""``drsc export c`` (issue 10, item 1): the folder it writes, built and run on this machine (x86-64).

The command runs once into a temporary folder (module fixture); then

* the folder: every file, drsc_step.c and drsc_layout.h byte copies of drsc_rt/export/, sizes bounded;
* the golden files are the Python controller's: the positions replayed through a fresh controller
  give golden_out.csv bit for bit (and the closed loop's own command log);
* the const data of drsc_params.c read back from a compiled program equals the controller's numpy
  arrays byte for byte; the convenience instance's edge cases (NULL, NaN, a zeroed instance);
* the golden test (test/test_golden.c) through the Makefile with gcc and clang under
  ``-std=c99 -O2 -Wall -Wextra -Werror -pedantic -ffp-contract=off``, once under
  ``-fsanitize=address,undefined``, and through CMake + ctest; a corrupted golden file fails it;
* path1_commands' golden (its motion commands given at their ticks, test/golden_commands.csv) with gcc
  and clang and through ctest, bit for bit; its reversal's jerk one ulp off fails it;
* drsc.h's prototypes agree with drsc_step.c's definitions (compiled with ``-include drsc.h``);
* the example builds and runs 1 s cleanly (SCHED_FIFO may be refused: it still runs);
* refusals: one line, exit 2.

A compiler or cmake that is missing skips its tests with the reason (.ci/toolchains.sh installs them).
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest

from drsc_rt import scenario as S
from drsc_rt.cli import main
from drsc_rt.export import HEADER_PATH, SOURCE_PATH, bundle

ROOT = Path(__file__).resolve().parents[1]
STRICT = "-std=c99 -O2 -Wall -Wextra -Werror -pedantic -ffp-contract=off"
SANITIZE = "-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer"


def _which(name: str) -> str | None:
    return shutil.which(name)


def _need(tool: str) -> str:
    path = _which(tool)
    if path is None:
        pytest.skip(f"{tool} is not installed here (.ci/toolchains.sh installs it from apt)")
    return path


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("export_c") / "c"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["export", "c", "path1", "--out", str(out), "--json"])
    assert rc == 0
    return out, json.loads(buf.getvalue())


def _run(cmd, cwd=None, timeout=300, env=None):
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


def _copy(exported, tmp_path) -> Path:
    """A private copy of the exported folder (builds write into it)."""
    src, _ = exported
    dst = tmp_path / "c"
    shutil.copytree(src, dst)
    return dst


# ---------------------------------------------------------------- the folder


def test_the_folder_has_every_file_and_the_summary_says_so(exported):
    out, summary = exported
    for rel in bundle.FILES:
        assert (out / rel).is_file(), rel
        assert summary["files"][rel] == (out / rel).stat().st_size, rel
    assert (out / "drsc_step.c").read_bytes() == SOURCE_PATH.read_bytes()  # one source, not a fork
    assert (out / "drsc_layout.h").read_bytes() == HEADER_PATH.read_bytes()
    assert summary["n_axes"] == 2 and summary["golden_ticks"] == 3000 and summary["golden_fault"] == 0
    assert summary["total_bytes"] < 600_000  # the golden files are the bulk: ~0.4 MB for path1's 3 s
    text = (out / "drsc.h").read_text()
    for needle in (
        "#define DRSC_N_AXES 2",
        "#define DRSC_N_SEGMENTS 2",
        '#define DRSC_VERSION "0.1.0"',
        "drsc_instance_init(drsc_instance *c)",
        "int64_t drsc_instance_step(drsc_instance *c, const double *x_mm, double *y_v)",
        '#include "drsc_step.h"',
        "drsc_reset_fault(params, state, ax, n_ax)",
        "DRSC_FAULT_STANDSTILL              64  commanded motion without measured motion",
        "DRSC_REACTION_HOLD",
    ):
        assert needle in text, needle
    protos = (out / "drsc_step.h").read_text()  # generated with drsc_step.c, which includes it
    for needle in ("int64_t drsc_step(", "void drsc_reset(", "void drsc_reset_fault(", "int64_t drsc_run("):
        assert needle in protos, needle
    assert tomllib.loads((out / "scenario.toml").read_text())["scenario"]["name"] == "path1"
    assert "@@" not in "".join((out / rel).read_text() for rel in bundle.FILES)


def test_text_output_names_the_build_commands(tmp_path, capsys):
    assert main(["export", "c", "path1", "--out", str(tmp_path / "c"), "--name", "path1_ctrl"]) == 0
    text = capsys.readouterr().out
    assert "exported scenario path1" in text and "ctest --test-dir" in text
    assert "add_library(path1_ctrl STATIC" in (tmp_path / "c" / "CMakeLists.txt").read_text()
    assert "libpath1_ctrl.a" in (tmp_path / "c" / "Makefile").read_text()


def _read_golden(out: Path):
    def rows(name):
        lines = (out / "test" / name).read_text().splitlines()
        return lines[0].split(","), [line.split(",") for line in lines[1:]]

    head_in, rin = rows("golden_in.csv")
    head_out, rout = rows("golden_out.csv")
    assert head_in == ["tick", "x1_mm", "x2_mm"]
    assert head_out == ["tick", "y1_v", "y2_v", "tau_s", "l_s", "fault"]
    x = np.array([[float.fromhex(v) for v in r[1:]] for r in rin])
    y = np.array([[float.fromhex(v) for v in r[1:3]] for r in rout])
    tau = np.array([float.fromhex(r[3]) for r in rout])
    ell = np.array([float.fromhex(r[4]) for r in rout])
    fault = np.array([int(r[5]) for r in rout])
    assert [int(r[0]) for r in rin] == list(range(len(rin))) == [int(r[0]) for r in rout]
    return x, y, tau, ell, fault


def test_golden_files_are_the_python_controllers_outputs(exported):
    out, _ = exported
    x, y, tau, ell, fault = _read_golden(out)
    resolved = S.resolve(tomllib.loads((out / "scenario.toml").read_text()))
    ctrl, _ = S.build(resolved)  # a fresh controller at the rest state, from the folder's own scenario
    yk = np.zeros(2)
    for k in range(len(x)):
        assert ctrl.step(np.ascontiguousarray(x[k]), yk) == fault[k]
        assert yk.tobytes() == y[k].tobytes(), k
        assert ctrl.state[0]["tau_s"] == tau[k] and ctrl.state[0]["l_s"] == ell[k], k
    # and they are what the closed loop with the plant computed, tick for tick
    closed = S.simulate(resolved)
    assert closed.x_mm.tobytes() == x.tobytes()
    assert closed.command_v.tobytes() == y.tobytes()
    assert tau[-1] > 0.0  # DRSC delayed the reference: the golden run exercises the outer loop


# ---------------------------------------------------------------- compiled on this machine

DUMP_C = r"""
#include <stdio.h>
#include <math.h>
#include "drsc.h"

static void dump(const void *p, size_t n) { fwrite(p, 1, n, stdout); }

int main(void)
{
    static drsc_instance c, zeroed;
    double x[DRSC_N_AXES], y[DRSC_N_AXES];
    int64_t r[8];
    int i;
    dump(&drsc_scenario_params, sizeof drsc_scenario_params);
    dump(drsc_scenario_axis_params, sizeof drsc_scenario_axis_params);
    dump(drsc_scenario_segments, sizeof drsc_scenario_segments);
    dump(drsc_scenario_rest_x_mm, sizeof drsc_scenario_rest_x_mm);
    dump(drsc_scenario_rest_y_v, sizeof drsc_scenario_rest_y_v);
    drsc_instance_init(&c);
    for (i = 0; i < DRSC_N_AXES; i++) x[i] = drsc_scenario_rest_x_mm[i];
    r[0] = drsc_instance_reset(&c, NULL, NULL);
    r[1] = drsc_instance_step(&c, x, y);
    x[0] = NAN;
    r[2] = drsc_instance_reset(&c, x, NULL);  /* refused, nothing changed */
    r[3] = c.state.tick;
    r[4] = drsc_instance_step(&zeroed, drsc_scenario_rest_x_mm, y);
    r[5] = drsc_instance_step(&c, NULL, y);
    r[6] = drsc_instance_step(&c, x, y);  /* NaN measured: latched */
    drsc_instance_reset_fault(&c);
    r[7] = c.state.fault;
    dump(r, sizeof r);
    fprintf(stderr, "%s|%s|%s\n", drsc_fault_text(DRSC_FAULT_SYNC_ERROR),
            drsc_fault_text(3) ? "?" : "null", drsc_fault_text(0) ? "?" : "null");
    return 0;
}
"""


def test_const_data_reads_back_as_the_controllers_arrays_and_the_instance_edges(exported, tmp_path):
    cc = _need("gcc")
    out = _copy(exported, tmp_path)
    (tmp_path / "dump.c").write_text(DUMP_C)
    exe = tmp_path / "dump"
    build = _run(
        [cc, *STRICT.split(), "-I", str(out), str(tmp_path / "dump.c"), str(out / "drsc_params.c"),
         str(out / "drsc_step.c"), "-lm", "-o", str(exe)]
    )  # fmt: skip
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, timeout=60)  # bytes: the arrays' raw memory
    assert run.returncode == 0
    ctrl, plant = S.build(S.resolve(S.load("path1")))
    expected = b"".join(
        [
            ctrl.params.tobytes(),
            ctrl.axis_params.tobytes(),
            ctrl.segments.tobytes(),
            np.full(2, -55.0).tobytes(),
            plant.y_rest.tobytes(),
        ]
    )
    got, tail = run.stdout[: len(expected)], run.stdout[len(expected) :]
    assert got == expected  # every double exact: hex float constants
    r = struct.unpack("<8q", tail)
    assert r[0] == 0 and r[1] == 0  # reset at the rest state, one healthy step
    assert r[2] == 16 and r[3] == 1  # a NaN position refused: BAD_ARGUMENT, state untouched (tick still 1)
    assert r[4] == 16 and r[5] == 16  # a zeroed instance, a NULL array: BAD_ARGUMENT, nothing written
    assert r[6] & 1  # NaN measured: FAULT_NONFINITE_MEASUREMENT latched
    assert r[7] == 0  # cleared by drsc_instance_reset_fault
    assert run.stderr.decode().strip() == "synchronisation error exceeded sync_error_limit_mm|null|null"


def _make_test(folder: Path, cc: str, cflags: str, ldflags: str = "", build: str = "build-make"):
    proc = _run(
        ["make", "-C", str(folder), f"BUILD={build}", f"CC={cc}", f"CFLAGS={cflags}", f"LDFLAGS={ldflags}", "test"]
    )
    return proc


@pytest.mark.parametrize(
    ("compiler", "cflags", "ldflags"),
    [
        ("gcc", STRICT, ""),
        ("clang", STRICT, ""),
        ("gcc", f"{STRICT.replace('-O2', '-O1 -g')} {SANITIZE}", SANITIZE),
    ],
    ids=["gcc", "clang", "gcc-asan-ubsan"],
)
def test_golden_passes_bit_for_bit_through_the_makefile(exported, tmp_path, compiler, cflags, ldflags):
    _need("make")
    cc = _need(compiler)
    out = _copy(exported, tmp_path)
    proc = _make_test(out, cc, cflags, ldflags)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "golden: PASS 3000 ticks x 2 axes, bit for bit" in proc.stdout
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr


def test_clang_strict_on_the_generated_step(tmp_path):
    # the translator writes `if (a == b)`, not `if ((a == b))`, which clang's -Wparentheses-equality refuses
    cc = _need("clang")
    proc = _run(
        [cc, *STRICT.split(), "-I", str(HEADER_PATH.parent), "-c", str(SOURCE_PATH), "-o", str(tmp_path / "s.o")]
    )
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_header_prototypes_agree_with_the_definitions(exported, tmp_path, compiler):
    # drsc_step.c does not include drsc.h; force it in, so a prototype that differs from its definition
    # is a compile error (conflicting types), not a silent ABI mismatch at link time
    cc = _need(compiler)
    out, _ = exported
    flags = STRICT.split()
    proc = _run(
        [cc, *flags, "-I", str(out), "-include", "drsc.h", "-c", str(out / "drsc_step.c"), "-o", str(tmp_path / "s.o")]
    )
    assert proc.returncode == 0, proc.stderr


def test_a_corrupted_golden_value_fails_the_test(exported, tmp_path):
    _need("make")
    cc = _need("gcc")
    out = _copy(exported, tmp_path)
    golden = out / "test" / "golden_out.csv"
    lines = golden.read_text().splitlines()
    row = lines[1500].split(",")
    row[1] = float.hex(np.nextafter(float.fromhex(row[1]), np.inf))  # one ulp on one command
    lines[1500] = ",".join(row)
    golden.write_text("\n".join(lines) + "\n")
    proc = _make_test(out, cc, STRICT)
    assert proc.returncode != 0
    assert "golden: tick 1499 axis 1" in proc.stdout and "golden: FAIL 1 of 15000 values differ" in proc.stdout


def test_cmake_build_and_ctest(exported, tmp_path):
    cmake = _need("cmake")
    ctest = _need("ctest")
    out = _copy(exported, tmp_path)
    build = out / "build"
    for cmd in ([cmake, "-S", str(out), "-B", str(build), "-DDRSC_WERROR=ON"], [cmake, "--build", str(build)]):
        proc = _run(cmd)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = _run([ctest, "--test-dir", str(build), "-V"])  # -V: the verdict line too
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "100% tests passed" in proc.stdout and "golden: PASS" in proc.stdout
    assert (build / "libdrsc.a").is_file() and (build / "example").is_file()


# ---------------------------------------------------------------- commanded motion in the golden (issue 20)


@pytest.fixture(scope="module")
def commanded(tmp_path_factory):
    """``drsc export c path1_commands``: a move, an aborting reversal, a halt, a move, a buffered pair."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("export_c_cmd") / "c"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["export", "c", "path1_commands", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_the_commanded_golden_passes_bit_for_bit_on_x86(commanded, tmp_path, compiler):
    _need("make")
    cc = _need(compiler)
    out = _copy((commanded, None), tmp_path)
    proc = _make_test(out, cc, STRICT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "golden: PASS 6000 ticks x 2 axes, bit for bit" in proc.stdout
    assert "golden: 6 motion commands given at their ticks, every id as the Python controller's" in proc.stdout


def test_the_commanded_golden_through_ctest(commanded, tmp_path):
    cmake = _need("cmake")
    ctest = _need("ctest")
    out = _copy((commanded, None), tmp_path)
    build = out / "build"
    for cmd in ([cmake, "-S", str(out), "-B", str(build), "-DDRSC_WERROR=ON"], [cmake, "--build", str(build)]):
        proc = _run(cmd)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = _run([ctest, "--test-dir", str(build), "-V"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "golden: PASS 6000 ticks" in proc.stdout and "6 motion commands given" in proc.stdout


def test_a_command_one_ulp_off_fails_the_golden(commanded, tmp_path):
    """The reversal's jerk limit one ulp higher: a different profile from its first step, the outputs differ
    after its tick. (One ulp of its target, velocity, acceleration or deceleration gives the same bits:
    the halt aborts it before its cruise ends, and the planner's bisection lands on the same profile.)"""
    _need("make")
    cc = _need("gcc")
    out = _copy((commanded, None), tmp_path)
    path = out / "test" / "golden_commands.csv"
    lines = path.read_text().splitlines()
    row = lines[2].split(",")  # the second command: the aborting reversal at tick 800
    assert row[:3] == ["800", "1", "2"], row
    row[7] = float.hex(np.nextafter(float.fromhex(row[7]), np.inf))  # jerk_mm_s3
    lines[2] = ",".join(row)
    path.write_text("\n".join(lines) + "\n")
    proc = _make_test(out, cc, STRICT)
    assert proc.returncode != 0, proc.stdout + proc.stderr
    first = re.search(r"golden: tick (\d+) axis", proc.stdout)
    assert "golden: FAIL" in proc.stdout and first and 800 <= int(first.group(1)) < 1300, proc.stdout  # before the halt


def test_the_example_builds_and_runs_a_second_cleanly(exported, tmp_path):
    _need("make")
    cc = _need("gcc")
    out = _copy(exported, tmp_path)
    proc = _run(["make", "-C", str(out), f"CC={cc}", f"CFLAGS={STRICT}", "example"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    run = _run([str(out / "build-make" / "example"), "1"], timeout=30)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "SCHED_FIFO" in run.stdout  # granted, or refused with a message: either way it ran
    m = re.search(r"(\d+) periods of 1000 us in ([\d.]+) s", run.stdout)
    assert m and int(m.group(1)) == 1000 and 0.99 < float(m.group(2)) < 2.0, run.stdout
    assert "fault bits 0x0" in run.stdout
    # the toy plant followed the path to its end within a second
    final = [float(v) for v in re.search(r"positions ([-\d. ]+) mm", run.stdout).group(1).split()]
    assert all(abs(v - -10.0) < 0.5 for v in final), run.stdout


def test_the_arm_toolchain_file_builds_the_library(exported, tmp_path):
    cmake = _need("cmake")
    _need("arm-none-eabi-gcc")
    out = _copy(exported, tmp_path)
    build = out / "build-m7"
    configure = [
        cmake,
        "-S",
        str(out),
        "-B",
        str(build),
        f"-DCMAKE_TOOLCHAIN_FILE={out / 'cmake' / 'arm-none-eabi.cmake'}",
    ]
    for cmd in (configure, [cmake, "--build", str(build)]):
        proc = _run(cmd)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (build / "libdrsc.a").is_file() and not (build / "test_golden").exists()


# ---------------------------------------------------------------- refusals and packaging


def _one_line_error(capsys, argv, needle):
    rc = main(argv)
    err = capsys.readouterr()
    lines = err.err.splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("drsc: error: ") and needle in lines[0], err
    assert err.out == ""


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--name", "1abc"], "not a C identifier"),
        (["--name", "a-b"], "not a C identifier"),
        (["--name", "x" * 33], "at most 32"),
    ],
)
def test_bad_name_is_refused(tmp_path, capsys, extra, needle):
    _one_line_error(capsys, ["export", "c", "path1", "--out", str(tmp_path / "c"), *extra], needle)
    assert not (tmp_path / "c").exists()


def test_unknown_scenario_and_unwritable_out_are_refused(tmp_path, capsys):
    _one_line_error(capsys, ["export", "c", "no_such_scenario", "--out", str(tmp_path / "c")], "no_such_scenario")
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    _one_line_error(capsys, ["export", "c", "path1", "--out", str(blocker)], "a_file")
    _one_line_error(capsys, ["export", "c", "path1"], "--out")
    _one_line_error(capsys, ["export"], "TARGET")


def test_a_scenario_beyond_the_static_bounds_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(bundle, "MAX_AXES", 1)
    _one_line_error(capsys, ["export", "c", "path1", "--out", str(tmp_path / "c")], "at most 1")
    monkeypatch.setattr(bundle, "MAX_AXES", 126)
    monkeypatch.setattr(bundle, "MAX_SEGMENTS", 1)
    _one_line_error(capsys, ["export", "c", "path1", "--out", str(tmp_path / "c")], "2 path segments; at most 1")
    assert not (tmp_path / "c").exists()


def test_c_literals_are_exact():
    for v in (0.1, -0.0, 5e-324, 1.7976931348623157e308, -55.0, 1 / 3):
        assert float.fromhex(bundle.c_double(v)) == v and str(v).startswith("-") == bundle.c_double(v).startswith("-")
    assert bundle.c_double(float("inf")) == "HUGE_VAL"
    with pytest.raises(bundle.ExportError):
        bundle.c_double(float("nan"))
    assert bundle._c_string('a"b\\c?\n') == 'a\\"b\\\\c\\?\\012'
    assert "*/" not in bundle._comment_text("x */ y")


def test_templates_are_package_data():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    globs = pyproject["tool"]["setuptools"]["package-data"]["drsc_rt.export"]
    base = ROOT / "drsc_rt" / "export"
    for path in (base / "templates").rglob("*"):
        if path.is_file():
            rel = path.relative_to(base)
            assert any(rel.match(g) and len(rel.parts) == len(Path(g).parts) for g in globs), rel
