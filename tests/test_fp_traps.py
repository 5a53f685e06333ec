"""No floating-point exception for any input, in every face (issue 23, item 1).

The golden harnesses of the C library (test/test_golden.c, on x86 with gcc and clang, and
drsc_rt/export/targets/main_golden.c on aarch64, armhf and a Cortex-M7 under qemu) and of the ST
function block (MATIEC's iec2c, drsc_rt/export/st_harness/harness.c) replay a fault trace: path1's
closed-loop positions, then subnormals and signed zeros, then NaN, +/-inf and the largest doubles
(drsc_rt.export.fault_trace). Each step is checked for FE_INVALID, FE_DIVBYZERO and FE_OVERFLOW
(test/drsc_fpe.h: trapped with feenableexcept on x86, their flags read on the ARM targets, where qemu
has no FP traps, the M7 through its FPSCR), and every output must still be the numba kernel's, bit
for bit. The trace also gives motion commands (fault_trace.TRACE_COMMANDS: NaN, inf, zero, negative,
subnormal and huge limits and targets, and valid moves, brakes and a stop between them). The negative
controls put the old checks back (x - x: inf - inf signals invalid; a command's limit only checked
finite and > 0, which lets a subnormal or huge limit into the planner) and must fail, so a PASS is not
a harness that cannot see an exception.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from drsc_rt import faults
from drsc_rt import scenario as S
from drsc_rt.export import bundle, fault_trace, st
from drsc_rt.export import targets as T

STRICT = "-std=c99 -O2 -Wall -Wextra -Werror -pedantic -ffp-contract=off"
TOOLS = st.HARNESS_DIR / "st_tools.sh"
NO_FPE = "no step raised FE_INVALID, FE_DIVBYZERO or FE_OVERFLOW"


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.skip(f"{tool} is not installed here (.ci/toolchains.sh installs it from apt)")
    return path


def _run(cmd, timeout=600, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


@pytest.fixture(scope="module")
def trace():
    """path1's closed loop with the trace's commands (fault_trace.TRACE_COMMANDS: moves, a halt, a buffered
    pair, a stop and its release, every kind of bad limit and target, limits at both ends of the accepted
    range), then the fault trace's bad positions from tick 1500 on (the commands after them refused)."""
    resolved = S.resolve(S.load("path1"))
    ticks = bundle.golden_ticks(resolved)
    x = fault_trace.fault_positions(fault_trace.commanded_positions(resolved, ticks), ticks // 2)
    ctrl, _ = S.build(resolved)
    return resolved, fault_trace.replay(ctrl, x, fault_trace.command_events(ticks))


@pytest.fixture(scope="module")
def c_export(tmp_path_factory, trace):
    resolved, g = trace
    out = tmp_path_factory.mktemp("fpe") / "c"
    bundle.export_c(resolved, out)
    fault_trace.write_c_golden(out, g)
    return out


def _bad_copy(src, dst):
    """A copy of the C export whose drsc_step.c checks finiteness with x - x == 0 (inf - inf: invalid)."""
    shutil.copytree(src, dst)
    step = dst / "drsc_step.c"
    text, n = re.subn(r"isfinite\(([^()]*)\)", r"(((\1) - (\1)) == 0.0)", step.read_text())
    assert n >= 3
    step.write_text(text)
    return dst


def test_the_trace_has_every_kind_of_bad_value_and_latches_the_fault(trace):
    _, g = trace
    x = g["x_mm"]
    for v in (*fault_trace.TINY_VALUES, *fault_trace.BAD_VALUES):
        if math.isnan(v):
            assert np.isnan(x).any()
        else:
            assert ((x == v) & (np.signbit(x) == (math.copysign(1.0, v) < 0))).any(), v
    assert (np.abs(x[np.isfinite(x)]) < 1e-300).sum() >= 16  # the subnormals and zeros, before the fault
    assert g["fault"][-1] & faults.FAULT_NONFINITE_MEASUREMENT
    assert np.isfinite(g["y_v"]).all() and np.isfinite(g["tau_s"]).all() and np.isfinite(g["l_s"]).all()
    limits = [c.command.get(f, 1.0) for c in g["commands"] for f in ("velocity_mm_s", "jerk_mm_s3")]
    assert any(math.isnan(v) for v in limits) and 5e-324 in [c.command.get("velocity_mm_s") for c in g["commands"]]
    assert sum(c.refused for c in g["commands"]) >= 15 and sum(not c.refused for c in g["commands"]) >= 10
    assert len(g["commands"]) == len(fault_trace.TRACE_COMMANDS)  # all given (3000 ticks)


@pytest.mark.skipif(sys.platform != "linux", reason="feenableexcept is glibc's")
@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_c_golden_of_the_fault_trace_traps_nothing_on_x86(c_export, tmp_path, compiler):
    _need("make")
    cc = _need(compiler)
    out = tmp_path / "c"
    shutil.copytree(c_export, out)
    proc = _run(["make", "-C", str(out), f"CC={cc}", f"CFLAGS={STRICT} -DDRSC_FPE_TRAP", "test"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "golden: PASS 3000 ticks x 2 axes, bit for bit" in proc.stdout
    assert f"{NO_FPE} (fenv flags, trapped)" in proc.stdout


@pytest.mark.skipif(sys.platform != "linux", reason="feenableexcept is glibc's")
def test_negative_control_the_old_check_traps_and_fails_on_x86(c_export, tmp_path):
    _need("make")
    cc = _need("gcc")
    bad = _bad_copy(c_export, tmp_path / "bad")
    trapped = _run(["make", "-C", str(bad), f"CC={cc}", f"CFLAGS={STRICT} -DDRSC_FPE_TRAP", "test"])
    assert trapped.returncode != 0 and "Floating point exception" in trapped.stderr, trapped.stdout
    assert "golden: PASS" not in trapped.stdout
    flags = _run(["make", "-C", str(bad), "BUILD=build-flags", f"CC={cc}", f"CFLAGS={STRICT}", "test"])
    assert flags.returncode != 0
    assert "the step raised FE_INVALID" in flags.stdout and "golden: FAIL 0 of 15000 values differ" in flags.stdout


#: the command-limit check before the range [MV_LIMIT_MIN, MV_LIMIT_MAX]: finite and positive only
_LIMIT_OK_C = "return (isfinite(v) && (v >= 1e-06) && (v <= 1000000000000.0));"


@pytest.mark.skipif(sys.platform != "linux", reason="feenableexcept is glibc's")
def test_negative_control_the_old_limit_check_traps_on_the_commands(c_export, tmp_path):
    """The trace's commands reach the planner: with limits only checked finite and > 0, its subnormal
    velocity (tick 260) raises FE_INVALID and its largest doubles (tick 950) FE_OVERFLOW."""
    _need("make")
    cc = _need("gcc")
    bad = tmp_path / "bad"
    shutil.copytree(c_export, bad)
    step = bad / "drsc_step.c"
    assert step.read_text().count(_LIMIT_OK_C) == 1
    step.write_text(step.read_text().replace(_LIMIT_OK_C, "return (isfinite(v) && (v > 0.0));"))
    trapped = _run(["make", "-C", str(bad), f"CC={cc}", f"CFLAGS={STRICT} -DDRSC_FPE_TRAP", "test"])
    assert trapped.returncode != 0 and "Floating point exception" in trapped.stderr, trapped.stdout
    flags = _run(["make", "-C", str(bad), "BUILD=build-flags", f"CC={cc}", f"CFLAGS={STRICT}", "test"])
    assert flags.returncode != 0
    assert "golden: tick 260: the step raised FE_INVALID" in flags.stdout, flags.stdout[-2000:]
    assert "golden: tick 950: the step raised FE_OVERFLOW" in flags.stdout, flags.stdout[-2000:]


def _target(name: str) -> T.Target:
    t = T.TARGETS[name]
    missing = T.missing_tools(t)
    if missing:
        pytest.skip(f"{name}: missing {', '.join(missing)} (apt-get install {' '.join(t.packages)})")
    return t


@pytest.mark.parametrize("name", sorted(T.TARGETS))
def test_c_golden_of_the_fault_trace_on_targets(c_export, tmp_path, name):
    target = _target(name)
    r = T.run_golden(c_export, target, tmp_path)
    assert r.passed, f"{name} exit {r.status}:\n{r.output[-3000:]}"
    how = "FPSCR flags" if target.bare_metal else "fenv flags"
    assert "golden: PASS: 3000 ticks" in r.output and f"{NO_FPE} ({how})" in r.output


@pytest.mark.parametrize("name", sorted(T.TARGETS))
def test_negative_control_on_targets(c_export, tmp_path, name):
    target = _target(name)
    bad = _bad_copy(c_export, tmp_path / "bad")
    r = T.run_golden(bad, target, tmp_path / "work")
    assert not r.passed and r.status == 1, r.output[-2000:]
    assert "the step raised FE_INVALID" in r.output and "raised a floating-point exception" in r.output


def _iec2c():
    r = _run(["bash", str(TOOLS), "iec2c"], timeout=900)
    if r.returncode != 0:
        pytest.skip(f"iec2c cannot be built here: {r.stderr.strip().splitlines()[-1:] or r.returncode}")


@pytest.fixture(scope="module")
def st_export(tmp_path_factory, trace):
    resolved, g = trace
    out = tmp_path_factory.mktemp("fpe_st") / "st"
    st.export_st(resolved, out, "path1")
    x0 = np.full(g["x_mm"].shape[1], float(resolved["path"]["start_mm"]))
    y0 = st.make_golden(resolved)["y0"]
    fault_trace.write_st_golden(out, g, x0, y0)
    return out


@pytest.mark.skipif(sys.platform != "linux", reason="feenableexcept is glibc's")
def test_st_golden_of_the_fault_trace_traps_nothing(st_export):
    _iec2c()
    r = _run(["bash", str(TOOLS), "golden", str(st_export)])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3000 ticks x 2 axes: bit for bit" in r.stdout
    assert "no call raised FE_INVALID, FE_DIVBYZERO or FE_OVERFLOW (fenv flags, trapped)" in r.stdout


@pytest.mark.skipif(sys.platform != "linux", reason="feenableexcept is glibc's")
def test_negative_control_the_old_st_isfinite_stops_the_fb(st_export, tmp_path):
    _iec2c()
    bad = tmp_path / "st"
    shutil.copytree(st_export, bad)
    fb = bad / "DRSC_PATH1.st"
    text = fb.read_text()
    start = text.index("    DRSC_ISFINITE := FALSE;")
    end = text.index("END_FUNCTION", start)
    fb.write_text(text[:start] + "    DRSC_ISFINITE := (x - x) = 0.0;\n" + text[end:])  # the code before issue 23
    r = _run(["bash", str(TOOLS), "golden", str(bad)])
    assert r.returncode == 136, r.stdout + r.stderr
    assert "SIGFPE: a call of the FB raised a trapped floating-point exception" in r.stderr


@pytest.mark.skipif(sys.platform != "linux", reason="feenableexcept is glibc's")
def test_negative_control_the_old_st_limit_check_stops_the_fb(st_export, tmp_path):
    """The same through the FB's command inputs under MATIEC: a limit only checked finite and > 0 lets the
    trace's subnormal velocity into the planner, and the trapped harness stops at it."""
    _iec2c()
    bad = tmp_path / "st"
    shutil.copytree(st_export, bad)
    fb = bad / "DRSC_PATH1.st"
    text = fb.read_text()
    old = re.compile(
        r"DRSC_MV_LIMIT_OK := \(v >= [0-9.E+-]+\);\n(\s+)IF DRSC_MV_LIMIT_OK THEN\n"
        r"\s+DRSC_MV_LIMIT_OK := \(v <= [0-9.E+-]+\);"
    )
    new, n = old.subn(
        r"DRSC_MV_LIMIT_OK := (v > 0.0);\n\1IF DRSC_MV_LIMIT_OK THEN\n\1    DRSC_MV_LIMIT_OK := TRUE;", text
    )
    assert n == 1
    fb.write_text(new)
    r = _run(["bash", str(TOOLS), "golden", str(bad)])
    assert r.returncode == 136, r.stdout + r.stderr
    assert "SIGFPE: a call of the FB raised a trapped floating-point exception" in r.stderr


def range_ends() -> dict:
    """path1 with the controller's parameters at the ends of their allowed ranges (drsc_rt.config) that
    the scenario's own checks accept (kp is bounded by dt_s: kp x 2 x dt < 1): the largest gains,
    limits and feed-forwards, no dead-band."""
    import copy

    r = copy.deepcopy(S.resolve(S.load("path1")))
    c = r["controller"]
    c.update({"k": 1e6, "sync_error_limit_mm": 1e5, "delta_x_limit_mm": 1e6, "following_error_limit_mm": 1e5,
              "tau_limit_s": 1e9, "deadband_mm": 0.0})  # fmt: skip
    for axis in ("axis1", "axis2"):
        c[axis].update({"kp_per_s": 400.0, "ki_per_s2": 1e7, "ka_s": 10.0, "kffv": 10.0, "kffa_s": 10.0,
                        "integral_limit_mm_s": 1e5, "stroke_margin_mm": 1e4})  # fmt: skip
    return S.resolve(r)


@pytest.mark.skipif(sys.platform != "linux", reason="feenableexcept is glibc's")
def test_parameters_at_the_ends_of_their_ranges_trap_nothing_either(tmp_path):
    # the extreme parameters a scenario may hold, with the fault trace: still no exception, bit for bit
    _need("make")
    cc = _need("gcc")
    resolved = range_ends()
    out = tmp_path / "c"
    summary = bundle.export_c(resolved, out)
    x = bundle.golden_run(resolved, summary["golden_ticks"])["x_mm"]
    ctrl, _ = S.build(resolved)
    fault_trace.write_c_golden(out, fault_trace.replay(ctrl, fault_trace.fault_positions(x, 1500)))
    proc = _run(["make", "-C", str(out), f"CC={cc}", f"CFLAGS={STRICT} -DDRSC_FPE_TRAP", "test"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"{NO_FPE} (fenv flags, trapped)" in proc.stdout
