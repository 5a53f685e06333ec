"""The C reference, the @cfunc and the plain-Python step against the numba kernel's golden trace.

* drsc_rt/export/drsc_step.c (compiled here with the machine's C compiler,
  -O2 -std=c99 -fno-fast-math, into a temporary folder) called through ctypes;
* drsc_rt._cfunc.step_cfunc (the numba kernel behind a C function pointer)
  called through ctypes with the arrays' buffers;
* benchmarks/plain_python.py (floats, dicts, math), the benchmarks'
  plain-Python alternative;

each replays the stored inputs of tests/data/golden_path1.npz and must give
every output on every tick within 1e-12 relative (in practice: bit for bit),
and the same fault bits. The struct layout of the C header is checked
against the numpy dtypes both as text (it is generated from them) and as
compiled (offsetof read back from the library). No timing here: that is
benchmarks/ (``python3 -m benchmarks``).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from drsc_rt import _kernels as K
from drsc_rt import layout
from drsc_rt.errors import ConfigError
from drsc_rt.export import build, header
from drsc_rt.faults import (
    FAULT_BAD_ARGUMENT,
    FAULT_NONFINITE_MEASUREMENT,
    FAULT_OUT_OF_STROKE,
    FAULT_SYNC_ERROR,
)

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
RTOL = 1e-12


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make_golden = _load("make_golden", DATA / "make_golden.py")
plain_python = _load("plain_python", ROOT / "benchmarks" / "plain_python.py")


@pytest.fixture(scope="module")
def golden():
    return make_golden.read()


def golden_case(golden, mode):
    return make_golden.case(golden, mode)


def assert_matches_golden(out, g, mode, who):
    np.testing.assert_array_equal(out["fault"], g["fault"], err_msg=f"{who} {mode}: fault")
    for name in make_golden.OUTPUTS:
        np.testing.assert_allclose(out[name], g[name], rtol=RTOL, atol=0.0, err_msg=f"{who} {mode}: {name}")


@pytest.fixture(scope="module")
def clib(tmp_path_factory):
    if build.find_compiler() is None:
        pytest.skip("no C compiler found (set CC or install gcc/clang): the C reference cannot be built")
    return build.load(tmp_path_factory.mktemp("drsc_export"))


def c_step(lib):
    def step(params, ap, seg, state, ax, x, y):
        return build.step_ctypes(lib, (params, ap, seg, state, ax), x, y)

    return step


def cfunc_step():
    from drsc_rt._cfunc import step_cfunc

    fn = build.STEP_PROTOTYPE(step_cfunc.address)  # a C host's view: a bare function pointer

    def step(params, ap, seg, state, ax, x, y):
        return fn(*build.step_args((params, ap, seg, state, ax), x, y))

    return step


def plain_step_factory():
    """A step(*arrays, x, y) that runs the plain-Python controller and mirrors its state into the arrays."""
    holder = {}

    def step(params, ap, seg, state, ax, x, y):
        pc = holder.get("pc")
        if pc is None:
            pc = holder["pc"] = plain_python.PlainController.from_arrays(params, ap, seg, state, ax)
        ylist = [0.0] * len(y)
        fault = pc.step(x.tolist(), ylist)
        y[:] = ylist
        for name in state.dtype.names:
            state[0][name] = pc.state[name]
        for i, a in enumerate(pc.axes):
            for name in ax.dtype.names:
                ax[i][name] = a[name]
        return fault

    return step


# ---------------------------------------------------------------- layout


def test_c_reference_is_generated_from_the_kernel():
    # regenerate with `python3 -m drsc_rt.export.translate` after changing drsc_rt/_kernels.py: a kernel
    # change without the matching C fails here (and the golden replays below check the translation)
    from drsc_rt.export import translate

    assert translate.C_PATH.read_text(encoding="utf-8") == translate.to_c()
    assert translate.H_PATH.read_text(encoding="utf-8") == translate.to_h()


@pytest.mark.parametrize("compiler", ["gcc", "clang"])
def test_the_step_includes_its_prototypes_and_is_missing_prototypes_clean(tmp_path, compiler):
    # issue 23 item 6: drsc_step.c includes drsc_step.h (generated with it), so every public definition
    # has its prototype in view: -Wmissing-prototypes is clean, and a prototype that differs is an error
    import shutil
    import subprocess

    from drsc_rt.export import translate

    cc = shutil.which(compiler)
    if cc is None:
        pytest.skip(f"{compiler} is not installed here")
    assert '#include "drsc_step.h"' in translate.C_PATH.read_text()
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wmissing-prototypes"]
    src = translate.C_PATH
    r = subprocess.run([cc, *flags, "-c", str(src), "-o", str(tmp_path / "s.o")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for name in ("drsc_step.c", "drsc_layout.h"):
        shutil.copy(src.parent / name, tmp_path / name)
    h = translate.H_PATH.read_text().replace("int64_t n_y);", "int64_t n_y, int extra);")  # a prototype that differs
    (tmp_path / "drsc_step.h").write_text(h)
    r = subprocess.run([cc, *flags, "-c", str(tmp_path / "drsc_step.c"), "-o", str(tmp_path / "t.o")],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode != 0 and "drsc_step" in r.stderr


@pytest.mark.parametrize(
    ("source", "what"),
    [
        ("def step(params, ap, seg, state, ax, x_meas, y_cmd):\n    return [v for v in x_meas]\n", "ListComp"),
        ("def step(params, ap, seg, state, ax, x_meas, y_cmd):\n    x = 'a'\n    return 0\n", "constant 'a'"),
        ("def step(params, ap, seg, state, ax, x_meas, y_cmd):\n    x = 1.0\n    x = params\n    return 0\n", "both"),
        (
            "def step(params, ap, seg, state, ax, x_meas, y_cmd):\n    for v in x_meas:\n        pass\n    return 0\n",
            "range",
        ),
        ("def step(params, ap, seg, state, ax, x_meas, y_cmd):\n    return params[0].no_such_field\n", "no field"),
    ],
)
def test_translator_refuses_what_is_outside_its_subset(source, what):
    import ast

    from drsc_rt.export import translate

    tree = ast.parse(source).body[0]
    with pytest.raises(translate.TranslationError, match=what) as err:
        translate._Function(tree, translate.SIGNATURES["step"], {}).c()
    assert "line " in str(err.value)


def test_header_is_generated_from_the_dtypes():
    # regenerate with `python3 -m drsc_rt.export.header` after changing drsc_rt/layout.py
    assert header.HEADER_PATH.read_text(encoding="utf-8") == header.generate_header()


def test_compiled_layout_matches_the_dtypes(clib):
    out = np.zeros(512, dtype=np.int64)
    n = clib.drsc_layout_offsets(out.ctypes.data)
    assert list(out[:n]) == header.layout_offsets()


def test_compile_flags_keep_ieee_rounding():
    assert "-fno-fast-math" in build.CFLAGS and "-O2" in build.CFLAGS and "-std=c99" in build.CFLAGS
    assert not any(f.startswith(("-ffast-math", "-mfma", "-Ofast", "-march")) for f in build.CFLAGS)


# ---------------------------------------------------------------- golden traces


@pytest.mark.parametrize("mode", make_golden.CASES)
def test_c_reference_matches_the_golden_trace(golden, clib, mode):
    g = golden_case(golden, mode)
    ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    out = make_golden.replay(ctrl.arrays, g["x_meas"], c_step(clib))
    assert_matches_golden(out, g, mode, "C")
    # and every state field ends where the numba kernel's does
    ref = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    make_golden.replay(ref.arrays, g["x_meas"], K.step)
    np.testing.assert_array_equal(ctrl.state, ref.state)
    np.testing.assert_array_equal(ctrl.axis_state, ref.axis_state)


@pytest.mark.parametrize("mode", make_golden.MODES)
@pytest.mark.parametrize(("impl", "make_step"), [("cfunc", cfunc_step), ("plain Python", plain_step_factory)])
def test_implementation_matches_the_golden_trace(golden, mode, impl, make_step):
    g = golden_case(golden, mode)
    ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    out = make_golden.replay(ctrl.arrays, g["x_meas"], make_step())
    assert_matches_golden(out, g, mode, impl)


def test_c_run_loop_equals_step_by_step(golden, clib):
    g = golden_case(golden, "drsc")
    a = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    b = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    xs = np.ascontiguousarray(g["x_meas"])
    ys = np.zeros_like(xs)
    assert build.run_ctypes(clib, a.arrays, xs, ys) == 0
    out = make_golden.replay(b.arrays, xs, K.step)
    np.testing.assert_array_equal(ys, out["y_cmd"])
    np.testing.assert_array_equal(a.state, b.state)


def test_c_reset_matches_the_kernel_reset(golden, clib):
    g = golden_case(golden, "drsc")
    a = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    b = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    for ctrl in (a, b):  # move away from the reset state first
        make_golden.replay(ctrl.arrays, g["x_meas"][:300], K.step)
    x0 = np.array([-50.0, -51.0])
    y0 = np.array([0.3, -0.2])
    build.reset_ctypes(clib, a.arrays, x0, y0)
    K.reset(*b.arrays, x0, y0)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.axis_state, b.axis_state)


# ---------------------------------------------------------------- faults agree


def _fault_inputs():
    healthy = [-55.0, -55.0]
    return (
        [healthy] * 5 + [[math.nan, -55.0], healthy, healthy],
        [healthy] * 5 + [[-55.0, 120.0], healthy],
        [healthy] * 3 + [[-55.0, -20.0], healthy],
    )


@pytest.mark.parametrize("case", range(3), ids=["nan", "out_of_stroke", "sync_error"])
def test_fault_paths_agree(golden, clib, case):
    # the kernel's fault handling (latch, safe commands, estimators still running) in all three versions
    g = golden_case(golden, "drsc")
    xs = np.array(_fault_inputs()[case], dtype=np.float64)
    outs = {}
    for who, step in (("numba", K.step), ("C", c_step(clib)), ("cfunc", cfunc_step()), ("plain", plain_step_factory())):
        ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
        out = make_golden.replay(ctrl.arrays, xs, step)
        outs[who] = (out, ctrl.state.copy(), ctrl.axis_state.copy())
    expected = {0: FAULT_NONFINITE_MEASUREMENT, 1: FAULT_OUT_OF_STROKE, 2: FAULT_SYNC_ERROR}[case]
    ref, ref_state, ref_axes = outs["numba"]
    assert ref["fault"][-1] == expected
    for who in ("C", "cfunc", "plain"):
        out, state, axes = outs[who]
        for name in make_golden.OUTPUTS:
            np.testing.assert_array_equal(out[name], ref[name], err_msg=f"{who}: {name}")
        np.testing.assert_array_equal(state, ref_state, err_msg=who)
        np.testing.assert_array_equal(axes, ref_axes, err_msg=who)


#: every option of the kernel, one variant each (the golden file holds the shipped settings of each mode)
OPTION_VARIANTS = {
    "drsc-unfiltered": ("drsc", {"chi_filter_s": 0.0}),
    "drsc-no-deadband": ("drsc", {"deadband_mm": 0.0}),
    "drsc-pure-integral": ("drsc", {"delta_x_forget_s": 0.0}),
    "drsc-k-0.25": ("drsc", {"k": 0.25}),
    "drsc-no-schedule": ("drsc", {"axis1": {"gain_schedule": False}, "axis2": {"gain_schedule": False}}),
    "master-slave-master-1": ("master-slave", {"master_axis": 1}),
    "drsc-status-only": ("drsc", {"following_error_limit_mm": 0.5, "following_error_reaction": "status"}),
    "drsc-ferr-fault": ("drsc", {"following_error_limit_mm": 0.5, "following_error_reaction": "fault"}),
    "drsc-tau-hold": ("drsc", {"tau_limit_s": 0.02}),
    "drsc-tau-rate": ("drsc", {"tau_rate_limit": 0.2, "tau_rate_time_s": 0.005, "tau_rate_reaction": "fault"}),
    "independent-standstill": ("independent", {"standstill_time_s": 0.01, "standstill_motion_mm": 10.0}),
    # the options beyond the paper (docs/options.md), one at a time
    "drsc-sign-aware": ("drsc", {"sign_aware": True}),
    "drsc-valve-gain": ("drsc", {"valve_gain_memory_s": 0.1, "valve_gain_min": 0.8}),
    "drsc-delay-accel": ("drsc", {"delay_accel_limit_per_s": 10.0}),
    "drsc-slow-zone": ("drsc", {"slow_zone_from_mm": -31.0, "slow_zone_rate": 0.3}),
    "drsc-dob": ("drsc", {"dob_hz": 5.0}),
    "drsc-load-feedforward": ("drsc", {"valve_gain_memory_s": 0.05, "load_feedforward": True}),
    "cross-coupled-integral": ("cross-coupled", {"cross_coupling_ki_per_s2": 100.0}),
    "cross-coupled-adjacent": ("cross-coupled", {"cross_coupling": "adjacent"}),
    "independent-dob": ("independent", {"dob_hz": 10.0}),
}
BEYOND_THE_PAPER = (
    "drsc-sign-aware",
    "drsc-valve-gain",
    "drsc-delay-accel",
    "drsc-slow-zone",
    "drsc-dob",
    "drsc-load-feedforward",
    "cross-coupled-integral",
    "independent-dob",
)


@pytest.mark.parametrize("variant", list(OPTION_VARIANTS))
def test_c_and_plain_python_match_numba_for_every_option(golden, clib, variant):
    # the golden inputs of a mode through a controller with one option changed: C, the @cfunc and the
    # plain-Python step must give numba's every output, every tick, bit for bit
    mode, change = OPTION_VARIANTS[variant]
    g = golden_case(golden, mode)
    resolved = {**g["resolved"], "controller": {**g["resolved"]["controller"]}}
    for key, value in change.items():
        if isinstance(value, dict):
            resolved["controller"][key] = {**resolved["controller"][key], **value}
        else:
            resolved["controller"][key] = value
    outs = {}
    for who, step in (("numba", K.step), ("C", c_step(clib)), ("cfunc", cfunc_step()), ("plain", plain_step_factory())):
        ctrl = make_golden.controller(resolved, g["x0"], g["y0"])
        out = make_golden.replay(ctrl.arrays, g["x_meas"], step)
        outs[who] = (out, ctrl.state.copy(), ctrl.axis_state.copy())
    ref, ref_state, ref_axes = outs["numba"]
    for who in ("C", "cfunc", "plain"):
        out, state, axes = outs[who]
        for name in make_golden.OUTPUTS:
            np.testing.assert_array_equal(out[name], ref[name], err_msg=f"{variant} {who}: {name}")
        np.testing.assert_array_equal(state, ref_state, err_msg=f"{variant} {who}")
        np.testing.assert_array_equal(axes, ref_axes, err_msg=f"{variant} {who}")


def test_the_learned_feedforward_table_is_bit_exact_everywhere(golden, clib):
    # the table of drsc_rt.learning (Controller.set_feedforward): a shape with every slope, a grid that
    # ends inside the replay (the last value then holds), in DRSC (indexed by the delayed l)
    g = golden_case(golden, "drsc")
    n_pts = 300
    k = np.arange(n_pts)
    table = np.vstack([8.0 * np.sin(k / 17.0), -5.0 * np.cos(k / 11.0) + 0.01 * k])
    outs = {}
    for who, step in (("numba", K.step), ("C", c_step(clib)), ("cfunc", cfunc_step()), ("plain", plain_step_factory())):
        ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
        ctrl.set_feedforward(table, 0.08, 0.0002)
        ctrl.reset(g["x0"], g["y0"])
        out = make_golden.replay(ctrl.arrays, g["x_meas"], step)
        outs[who] = (out, ctrl.state.copy(), ctrl.axis_state.copy())
    ref, ref_state, ref_axes = outs["numba"]
    assert np.abs(ref["y_cmd"] - g["y_cmd"]).max() > 0.01  # the table acts
    assert ref_state[0]["ilc_idx"] == n_pts - 2  # and l ran past its end
    for who in ("C", "cfunc", "plain"):
        out, state, axes = outs[who]
        for name in make_golden.OUTPUTS:
            np.testing.assert_array_equal(out[name], ref[name], err_msg=f"{who}: {name}")
        np.testing.assert_array_equal(state, ref_state, err_msg=who)
        np.testing.assert_array_equal(axes, ref_axes, err_msg=who)


def _walk(idx: int, l_s: float, l0: float, dl: float, n: int) -> int:
    """The table cell of the forward walk the kernel had before issue 23 (benchmarks/plain_python.py's)."""
    while idx < n - 2 and l_s >= l0 + (idx + 1) * dl:
        idx += 1
    return idx


@pytest.mark.parametrize(
    "n,l0,dl",
    [(512, -2.0, 0.0059), (512, 0.0, 0.001), (2, 0.5, 0.25), (3, -0.1, 0.1), (512, 1e6, 1e-6), (512, -1e6, 1e-6),
     (300, 0.08, 0.0002), (512, 123.456, 0.1 / 3.0)],
)  # fmt: skip
def test_the_table_cell_is_computed_from_l_and_is_the_forward_walks(golden, clib, n, l0, dl):
    # adversarial l: on every grid point and one ulp either side, far before and after the table, jumps
    # forward across hundreds of cells in one tick, and backwards (the cell never goes back); each face
    # (numba, C, plain Python with the walk) must answer the walk's cell and the same command, bit for bit
    g = golden_case(golden, "independent")
    pts = [l0 + k * dl for k in range(n)]
    ls = [l0 - 5.0, l0 - dl / 3.0]
    for k in (1, 2, n // 3, n // 2, n - 3, n - 2, n - 1):
        if 0 < k < n:
            t = pts[k]
            ls += [np.nextafter(t, -np.inf), t, np.nextafter(t, np.inf)]
    ls += [pts[0], pts[n // 2] - 1e-3 * dl, pts[-1] + 7.0, pts[1], pts[-1] + 1e9]  # backwards, then far out
    rng = np.random.default_rng(23)
    ls += list(np.sort(rng.uniform(l0 - dl, pts[-1] + dl, 60)))
    table = np.vstack([np.sin(np.arange(n) / 7.0), np.cos(np.arange(n) / 5.0)])
    x = np.ascontiguousarray(g["x_meas"][0])
    answers = {}
    for who, make_step in (("numba", lambda: K.step), ("C", lambda: c_step(clib)), ("plain", plain_step_factory)):
        ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
        ctrl.set_feedforward(table, l0, dl)
        ctrl.reset(g["x0"], g["y0"])
        params, ap, seg, state, ax = ctrl.arrays
        params[0]["ferr_ticks"] = params[0]["standstill_ticks"] = 0  # the reference jumps: no supervision
        got, idx = [], 0
        for l_s in ls:
            step = make_step()  # plain Python reads the state from the arrays on its first call
            state[0]["tick"] = 0
            state[0]["tau_s"] = -l_s  # l = t - tau - hold = 0 - (-l) - 0 = l exactly
            state[0]["hold_s"] = 0.0
            y = np.zeros(2)
            assert step(params, ap, seg, state, ax, x, y) == 0
            assert state[0]["l_s"] == l_s
            idx = _walk(idx, l_s, l0, dl, n)
            assert state[0]["ilc_idx"] == idx, (who, l_s)
            got.append(y.copy())
            for a in ax:  # the same starting point for every l: no memory but the table cell
                a["integral_mm_s"] = 0.0
        answers[who] = np.array(got)
    np.testing.assert_array_equal(answers["C"], answers["numba"])
    np.testing.assert_array_equal(answers["plain"], answers["numba"])


@pytest.mark.parametrize("l0,dl", [(0.0, 0.99e-6), (1.01e6, 0.01), (-1.01e6, 0.01)])
def test_a_grid_outside_the_bounds_is_a_bad_argument(golden, clib, l0, dl):
    # dl >= layout.ILC_DL_MIN_S and |l0| <= ILC_L0_MAX_S: what set_feedforward refuses, a C caller can write
    g = golden_case(golden, "drsc")
    assert (layout.ILC_DL_MIN_S, layout.ILC_L0_MAX_S) == (1e-6, 1e6)  # the kernel's literals
    for step in (K.step, c_step(clib)):
        ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
        ctrl.set_feedforward(np.zeros((2, 4)), 0.0, 0.01)
        ctrl.params[0]["ilc_l0_s"] = l0
        ctrl.params[0]["ilc_dl_s"] = dl
        y = np.zeros(2)
        assert step(*ctrl.arrays, np.ascontiguousarray(g["x_meas"][0]), y) & FAULT_BAD_ARGUMENT
        with pytest.raises(ConfigError, match="l0_s" if dl > 1e-6 else "dl_s"):
            ctrl.set_feedforward(np.zeros((2, 4)), l0, dl)


def test_a_table_longer_than_its_storage_is_a_bad_argument(golden):
    g = golden_case(golden, "drsc")
    ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    ctrl.set_feedforward(np.zeros((2, 4)), 0.0, 0.01)
    ctrl.params[0]["ilc_n"] = layout.ILC_POINTS + 1  # what a C caller could write
    y = np.zeros(2)
    assert K.step(*ctrl.arrays, np.ascontiguousarray(g["x_meas"][0]), y) & FAULT_BAD_ARGUMENT


@pytest.mark.parametrize(
    "table,l0,dl,what",
    [
        (np.zeros((3, 10)), 0.0, 0.01, "table"),
        (np.zeros((2, 1)), 0.0, 0.01, "table"),
        (np.full((2, 10), np.nan), 0.0, 0.01, "finite"),
        (np.zeros((2, 10)), 0.0, 0.0, "dl_s"),
        (np.zeros((2, 10)), float("inf"), 0.01, "l0_s"),
    ],
)
def test_set_feedforward_refuses_bad_tables(golden, table, l0, dl, what):
    g = golden_case(golden, "drsc")
    ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
    with pytest.raises(ConfigError, match=what):
        ctrl.set_feedforward(table, l0, dl)


@pytest.mark.parametrize("variant", BEYOND_THE_PAPER)
def test_each_option_changes_the_outputs(golden, variant):
    # an option variant that computed the same as its base would test nothing of the option's code
    mode, change = OPTION_VARIANTS[variant]
    g = golden_case(golden, mode)
    resolved = {**g["resolved"], "controller": {**g["resolved"]["controller"], **change}}
    ctrl = make_golden.controller(resolved, g["x0"], g["y0"])
    out = make_golden.replay(ctrl.arrays, g["x_meas"], K.step)
    # (an open-loop replay: the recorded positions do not answer the changed commands, so a later
    # following-error hold may come; the difference must show before any trip)
    healthy = out["fault"] == 0
    assert healthy[:300].all(), variant
    assert np.abs(out["y_cmd"][healthy] - g["y_cmd"][healthy]).max() > 1e-3, variant


def test_the_option_variants_take_their_paths():
    # each supervision variant above must actually trip (else it tests nothing new)
    g = make_golden.read()
    for variant in ("drsc-status-only", "drsc-ferr-fault", "drsc-tau-hold", "drsc-tau-rate", "independent-standstill"):
        mode, change = OPTION_VARIANTS[variant]
        c = golden_case(g, mode)
        resolved = {**c["resolved"], "controller": {**c["resolved"]["controller"], **change}}
        ctrl = make_golden.controller(resolved, c["x0"], c["y0"])
        make_golden.replay(ctrl.arrays, c["x_meas"], K.step)
        assert ctrl.fault != 0 or ctrl.warning != 0, variant


def test_short_arrays_are_a_bad_argument_fault(golden, clib):
    g = golden_case(golden, "drsc")
    for step in (K.step, c_step(clib), cfunc_step()):
        ctrl = make_golden.controller(g["resolved"], g["x0"], g["y0"])
        before = ctrl.axis_state.copy()
        y = np.full(1, 7.0)
        assert step(*ctrl.arrays, np.full(1, -55.0), y) == FAULT_BAD_ARGUMENT
        assert y[0] == 7.0  # nothing written
        np.testing.assert_array_equal(ctrl.axis_state, before)


# ---------------------------------------------------------------- scipy's plant


def test_numpy_rhs_of_the_benchmarks_is_the_plant_rhs(scenarios):
    # benchmarks/scipy_plant.py rewrites plant._kernels.rhs in NumPy for solve_ivp: same model, same numbers
    pytest.importorskip("scipy")
    scipy_plant = _load("scipy_plant", ROOT / "benchmarks" / "scipy_plant.py")
    from plant import _kernels as PK

    _, plant, _ = scenarios.build("path1", plant_axis={"coulomb_friction_n": 50.0})
    model = scipy_plant.NumpyPlant(plant.params)
    rng = np.random.default_rng(1)
    for _ in range(200):
        z = np.concatenate(
            [
                rng.uniform(-0.09, 0.09, 2),  # x, m (both sides of the contact at -30 mm)
                rng.uniform(-0.3, 0.3, 2),  # v, m/s
                rng.uniform(1e3, 1.1e7, 2),  # p_A, Pa abs (also below the floor's neighbourhood)
                rng.uniform(1e3, 1.1e7, 2),  # p_B
                rng.uniform(-5.0, 5.0, 2),  # y, V
                rng.uniform(-2e3, 2e3, 2),  # dy/dt, V/s
            ]
        )
        model.u = rng.uniform(-5.0, 5.0, 2)
        d = model.rhs(0.0, z)
        for i in range(2):
            expected = PK.rhs(plant.params[i], *z[i::2], model.u[i])
            np.testing.assert_allclose(d[i::2], expected, rtol=1e-13, atol=0.0)


@pytest.fixture(params=["extension", "cffi"])
def bind_backend(request, monkeypatch):
    """Controller.bind through drsc_rt._bound, and through the cffi fallback used where it was not built."""
    from drsc_rt import controller

    if request.param == "cffi":
        monkeypatch.setattr(controller, "_bound", None)
    elif controller._bound is None:
        pytest.skip("drsc_rt._bound was not built (no C compiler at install)")
    _, ctrl = _two_controllers()
    made = type(ctrl.bind(np.zeros(2), np.zeros(2))).__name__
    assert made == ("BoundStep" if request.param == "extension" else "_CffiBoundStep")
    return request.param


def test_fast_bind_is_built_where_there_is_a_compiler():
    # the extension is optional at install; where a compiler is, a silent build failure is a defect
    from drsc_rt import controller

    if build.find_compiler() is None:
        pytest.skip("no C compiler here")
    assert controller._bound is not None, "drsc_rt._bound did not build: pip install -e . -v shows why"


def _two_controllers():
    from drsc_rt import Controller

    path = {"start_mm": -55.0, "move": [{"to_mm": -10.0, "duration_s": 0.4}]}
    return Controller({"mode": "drsc", "k": 4.0}, path), Controller({"mode": "drsc", "k": 4.0}, path)


def test_bound_step_matches_the_kernel(bind_backend):
    a, b = _two_controllers()
    xb, yb = np.zeros(2), np.zeros(2)
    step = b.bind(xb, yb)
    ya = np.zeros(2)
    for k in range(600):
        x = np.array([-55.0 + 0.05 * k, -55.0 + 0.049 * k])
        if k % 2:
            xb[:] = x
            status = step()
        else:
            status = step(float(x[0]), float(x[1]))  # the positions as arguments
            assert np.array_equal(xb, x)
        assert a.step(x, ya) == status
        assert np.array_equal(ya, yb)
    assert a.state.tobytes() == b.state.tobytes()
    assert a.axis_state.tobytes() == b.axis_state.tobytes()
    assert b.state[0]["tau_s"] > 0.0  # the outer loop acted


def test_bound_step_reports_faults_and_refuses_bad_positions(bind_backend):
    import gc
    import weakref

    from drsc_rt.faults import FAULT_NONFINITE_MEASUREMENT

    _, ctrl = _two_controllers()
    xb, yb = np.full(2, -55.0), np.zeros(2)
    step = ctrl.bind(xb, yb)
    alive = weakref.ref(ctrl)
    del ctrl, xb
    gc.collect()
    assert alive() is not None, "the bound step must keep its controller (its state arrays) alive"
    assert step() == 0
    x = step.keepalive[-2]
    x_before = x.copy()
    with pytest.raises(TypeError, match="no arguments or the 2 positions"):
        step(1.0)
    with pytest.raises(TypeError, match="position 1 must be a real number, got str"):
        step(-50.0, "a")
    with pytest.raises(OverflowError):  # not rewritten as a TypeError
        step(-50.0, 10**400)
    assert np.array_equal(x, x_before), "a refused call wrote into x"
    status = step(-55.0, float("nan"))
    assert status & FAULT_NONFINITE_MEASUREMENT
    assert np.array_equal(yb, np.zeros(2))  # the valves' safe state (0 V by default)
    assert step(-55.0, -55.0) == status  # latched


class _Reenters:
    """A position whose conversion calls the bound step again."""

    step = None

    def __float__(self):
        self.step(-40.0, -40.0)
        return -50.0


class _Interrupts:
    def __float__(self):
        raise KeyboardInterrupt


# what a position may be: the same outcome (value or exception type and message) on both backends
_POSITIONS = {
    "float": -50.0,
    "int": -50,
    "numpy float64": np.float64(-50.0),
    "numpy float32": np.float32(-50.0),
    "numpy int64": np.int64(-50),
    "numpy bool": np.True_,
    "bool": True,
    "0-d array": np.array(-50.0),
    "huge int": 10**400,
    "str": "-50",
    "None": None,
    "complex": 1j,
    "list": [-50.0],
    "interrupt": _Interrupts(),
    "reenters": _Reenters(),
}


def _outcome(step, value):
    """(x after the call, the exception's type and message or None) of step(-55.0, value)."""
    x = step.keepalive[-2]
    x[:] = -55.0
    if isinstance(value, _Reenters):
        value.step = step
    try:
        step(-55.0, value)
        err = None
    except BaseException as e:  # noqa: BLE001 - KeyboardInterrupt is one of the outcomes compared
        err = (type(e).__name__, str(e))
    return x.tolist(), err


@pytest.mark.parametrize("name", list(_POSITIONS))
def test_both_bind_backends_take_the_same_positions(name, monkeypatch):
    from drsc_rt import controller

    if controller._bound is None:
        pytest.skip("drsc_rt._bound was not built (no C compiler at install)")
    value = _POSITIONS[name]
    _, ctrl = _two_controllers()
    fast = _outcome(ctrl.bind(np.zeros(2), np.zeros(2)), value)
    monkeypatch.setattr(controller, "_bound", None)
    slow = _outcome(ctrl.bind(np.zeros(2), np.zeros(2)), value)
    assert fast == slow
    x, err = fast
    if err is None:
        assert x == [-55.0, float(value)]
    else:
        assert x == [-55.0, -55.0], "a refused call wrote into x"
    expected = {"interrupt": "KeyboardInterrupt", "huge int": "OverflowError", "reenters": "RuntimeError"}
    if name in expected:
        assert err is not None and err[0] == expected[name]
    if name in ("str", "None", "list", "complex"):
        assert err is not None and err[0] == "TypeError" and "position 1 must be a real number" in err[1]


def test_bound_step_refuses_keywords(bind_backend):
    _, ctrl = _two_controllers()
    step = ctrl.bind(np.zeros(2), np.zeros(2))
    with pytest.raises(TypeError, match="got 0 and keywords"):
        step(x=1.0)


def test_bind_rejects_wrong_arrays():
    from drsc_rt import Controller
    from drsc_rt.errors import ConfigError

    ctrl = Controller({}, {"start_mm": -55.0, "move": [{"to_mm": -10.0, "duration_s": 0.4}]})
    with pytest.raises(ConfigError, match="shape"):
        ctrl.bind(np.zeros(3), np.zeros(2))
    with pytest.raises(ConfigError, match="float64"):
        ctrl.bind(np.zeros(2, dtype=np.float32), np.zeros(2))
    xy = np.zeros(2)
    with pytest.raises(ConfigError, match="share memory"):
        ctrl.bind(xy, xy)
