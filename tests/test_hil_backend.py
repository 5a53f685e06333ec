"""The exported artifacts in the HIL loop (``drsc hil run|controller --backend c:DIR|st:DIR``): a lockstep
run over the in-process CAN bus stepped by DIR's drsc_step.c (compiled, called through ctypes), or by
iec2c's C of an ST export's DRSC_STEP, gives the numba backend's run bit for bit, with commanded motion
too; a C library or an ST source that computes otherwise differs (so the run did step it); bad --backend
values, an export of another layout and an ST export of other axes are refused in one line. The st tests
skip where iec2c cannot be had (st_tools.sh iec2c; .ci/toolchains.sh builds it).
"""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from drsc_rt import cli
from drsc_rt import scenario as S
from drsc_rt.errors import ConfigError
from drsc_rt.export import backend
from hil.run import prepare, run_hil
from hil.testing import no_bus_leak  # noqa: F401  (autouse)

FIELDS = ("x_mm", "command_v", "x_ref_mm", "tau_s", "l_s", "sync_error_mm", "fault", "status_word")


def _need_cc():
    from drsc_rt.export.build import find_compiler

    if find_compiler() is None:
        pytest.skip("no C compiler here (.ci/toolchains.sh installs gcc)")


def _need_iec2c():
    _need_cc()
    from drsc_rt.export.st_lib import ST_TOOLS

    r = subprocess.run(["bash", str(ST_TOOLS), "iec2c"], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"iec2c cannot be had here: {r.stderr.strip().splitlines()[-1:] or r.returncode}")


def _export(name, folder, kind="c"):
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["export", kind, name, "--out", str(folder)]) == 0
    return folder


def _bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.int64) if a.dtype == np.float64 else a


@pytest.mark.parametrize("name", ["path1", "path1_commands"])
def test_the_c_backend_gives_the_numba_run_bit_for_bit(name, tmp_path):
    _need_cc()
    folder = _export(name, tmp_path / "c")
    resolved = prepare(S.resolve(S.load(name)))
    runs = {b: run_hil(resolved, backend=b) for b in ("numba", f"c:{folder}")}
    a, c = runs["numba"], runs[f"c:{folder}"]
    assert a.fault is None and c.fault is None
    assert len(a.log.x_mm) == int(round(resolved["scenario"]["duration_s"] / resolved["scenario"]["dt_s"]))
    for f in FIELDS:
        np.testing.assert_array_equal(_bits(getattr(a.log, f)), _bits(getattr(c.log, f)), err_msg=f)
    if name == "path1_commands":
        assert np.ptp(a.log.x_ref_mm[:, 0]) > 10.0  # the commands moved the reference


def test_a_c_library_that_computes_otherwise_differs(tmp_path):
    """The negative control: drsc_step.c with one axis's command 1 mV off each step; the run follows it."""
    _need_cc()
    folder = _export("path1", tmp_path / "c")
    src = folder / "drsc_step.c"
    text = src.read_text()
    assert text.count("DRSC_API int64_t drsc_step(") == 1
    text = text.replace("DRSC_API int64_t drsc_step(", "static int64_t drsc_step_as_exported(")
    text += (
        "\nDRSC_API int64_t drsc_step(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap,"
        " const drsc_segment *seg, int64_t n_seg, drsc_ctrl_state *state, drsc_axis_state *ax, int64_t n_ax,"
        " const double *x_meas, int64_t n_x, double *y_cmd, int64_t n_y)\n{\n"
        "    int64_t f = drsc_step_as_exported(params, ap, n_ap, seg, n_seg, state, ax, n_ax,\n"
        "                                      x_meas, n_x, y_cmd, n_y);\n"
        "    y_cmd[0] += 1e-3;\n    return f;\n}\n"
    )
    src.write_text(text)
    resolved = prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.5)))
    a, c = run_hil(resolved), run_hil(resolved, backend=f"c:{folder}")
    diff = np.abs(a.log.command_v[:, 0] - c.log.command_v[:, 0])
    assert diff.max() > 5e-4, diff.max()




def _st_runs(name, tmp_path):
    _need_iec2c()
    folder = _export(name, tmp_path / "st", "st")
    resolved = prepare(S.resolve(S.load(name)))
    a, s = run_hil(resolved), run_hil(resolved, backend=f"st:{folder}")
    assert a.fault is None and s.fault is None
    assert len(s.log.x_mm) == int(round(resolved["scenario"]["duration_s"] / resolved["scenario"]["dt_s"]))
    return a, s


@pytest.mark.parametrize("name", ["path1", "path1_commands"])
def test_the_st_backend_gives_the_numba_run_bit_for_bit(name, tmp_path):
    a, s = _st_runs(name, tmp_path)
    for f in FIELDS:  # sync_error_mm too: a FOR loop in the ST would leave it 0 (MATIEC: test below)
        np.testing.assert_array_equal(_bits(getattr(a.log, f)), _bits(getattr(s.log, f)), err_msg=f)
    if name == "path1_commands":
        assert np.ptp(a.log.x_ref_mm[:, 0]) > 10.0


def test_the_st_has_no_for_loop_which_matiec_runs_zero_times_from_start_equal_to_end(tmp_path):
    """iec2c's C of ``FOR i := 1 TO 1`` tests ``i < 1`` before the first body (IEC 61131-3: one pass), so the
    export uses WHILE loops: with FOR, the sync check ``1 TO n - 1`` saw axis 0 only (sync_error_mm 0 with two
    axes) and a one-axis FB none of its axes."""
    _need_iec2c()
    folder = _export("path1", tmp_path / "st", "st")
    text = next(folder.glob("DRSC_*.st")).read_text()
    code = "\n".join(line.split("(*")[0] for line in text.splitlines())
    assert " FOR " not in code and "END_FOR" not in code and code.count("END_WHILE") >= 20
    assert _passes_of_matiec_for(tmp_path) == {(1, 1): 0, (0, 0): 0, (0, 1): 2, (0, 3): 4}  # the defect


def _passes_of_matiec_for(tmp_path) -> dict:
    """How many times iec2c's C runs ``FOR i := A TO B``, (A, B) -> passes: compiled and run here."""
    import subprocess

    from drsc_rt.export import st_lib
    from drsc_rt.export.build import find_compiler

    exe = st_lib.iec2c("test")
    st = tmp_path / "for.st"
    st.write_text("FUNCTION FOR_PASSES : DINT\nVAR_INPUT\n    A : DINT;\n    B : DINT;\nEND_VAR\nVAR\n    i : DINT;\n"
                  "    n : DINT;\nEND_VAR\n    n := 0;\n    FOR i := A TO B DO\n        n := n + 1;\n    END_FOR;\n"
                  "    FOR_PASSES := n;\nEND_FUNCTION\n")  # fmt: skip
    (tmp_path / "c").mkdir()
    subprocess.run([str(exe), "-I", str(exe.parent / "lib"), "-T", str(tmp_path / "c"), str(st)], check=True)
    cases = ((1, 1), (0, 0), (0, 1), (0, 3))
    calls = " ".join(f'printf("%d ", (int)FOR_PASSES(1, NULL, {a}, {b}));' for a, b in cases)
    main = tmp_path / "main.c"
    main.write_text('#include <stdio.h>\n#include "POUS.h"\n#include "POUS.c"\nTIME __CURRENT_TIME;\nBOOL __DEBUG;\n'
                    f"int main(void) {{ {calls} return 0; }}\n")  # fmt: skip
    cc = [find_compiler(), "-I", str(exe.parent / "lib" / "C"), "-I", str(tmp_path / "c"), str(main), "-lm"]
    subprocess.run([*cc, "-o", str(tmp_path / "for")], check=True)
    out = subprocess.run([str(tmp_path / "for")], check=True, capture_output=True, text=True).stdout.split()
    return dict(zip(cases, map(int, out), strict=True))


def test_an_st_source_that_computes_otherwise_differs(tmp_path):
    """The negative control: DRSC_STEP's last write of the first axis's command 1 mV off; the run follows it."""
    _need_iec2c()
    folder = _export("path1", tmp_path / "st", "st")
    src = next(folder.glob("DRSC_*.st"))
    text = src.read_text()
    step = text.index("FUNCTION DRSC_STEP : LINT")
    end = text.index("END_FUNCTION", step)
    body = text[step:end]
    assert body.count("DRSC_STEP := ") >= 1
    last = body.rindex("DRSC_STEP := ")
    body = body[:last] + "y_cmd[0] := y_cmd[0] + 1.0E-3;\n    " + body[last:]
    src.write_text(text[:step] + body + text[end:])
    resolved = prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.5)))
    a, s = run_hil(resolved), run_hil(resolved, backend=f"st:{folder}")
    diff = np.abs(a.log.command_v[:, 0] - s.log.command_v[:, 0])
    assert diff.max() > 5e-4, diff.max()


def test_an_st_export_of_other_axes_is_refused(tmp_path, capsys):
    _need_iec2c()
    from drsc_rt import layout

    folder = _export("path1", tmp_path / "st", "st")
    ctrl, _ = S.build(prepare(S.resolve(S.load("path1"))))
    backend.kernel(f"st:{folder}", ctrl.arrays)  # its own scenario's arrays: taken
    params, ap, seg, state, ax = ctrl.arrays
    three = (params, np.zeros(3, dtype=layout.AXIS_PARAMS), seg, state, np.zeros(3, dtype=layout.AXIS_STATE))
    with pytest.raises(ConfigError, match="the export has 2 axes and 2 path segments, the scenario 3 and 2") as info:
        backend.kernel(f"st:{folder}", three)
    assert "\n" not in str(info.value)
    more = tmp_path / "path1_three_moves.toml"  # the CLI: a scenario of three path segments
    more.write_text(
        (Path(S.__file__).parent / "scenarios" / "path1.toml").read_text()
        + "\n[[path.move]]\nto_mm = -20.0\nduration_s = 0.4\n"
    )
    assert cli.main(["hil", "run", str(more), "--backend", f"st:{folder}"]) == 2
    err = capsys.readouterr().err
    assert "the export has 2 axes and 2 path segments, the scenario 2 and 3" in err and err.count("\n") == 1, err


def test_an_st_export_of_another_layout_is_refused(tmp_path):
    _need_iec2c()
    folder = _export("path1", tmp_path / "st", "st")
    src = next(folder.glob("DRSC_*.st"))
    text = src.read_text()
    fields = "        n_axes : LINT;\n        mode : LINT;\n"
    assert text.count(fields) == 1
    src.write_text(text.replace(fields, "        mode : LINT;\n        n_axes : LINT;\n"))
    with pytest.raises(ConfigError, match="iec2c's structs of this ST are not this drsc_rt's layout"):
        backend.kernel(f"st:{folder}")


def test_no_iec2c_is_one_line_naming_st_tools(tmp_path, monkeypatch, capsys):
    folder = _export("path1", tmp_path / "st", "st")
    monkeypatch.setenv("IEC2C", str(tmp_path / "no-iec2c"))
    assert cli.main(["hil", "run", "path1", "--backend", f"st:{folder}"]) == 2
    err = capsys.readouterr().err
    assert "no iec2c" in err and "st_tools.sh iec2c" in err and err.count("\n") == 1, err


@pytest.mark.parametrize(
    "spec,needle",
    [
        ("cuda", "allowed: numba, c:DIR"),
        ("c:", "allowed: numba, c:DIR"),
        ("st:", "st:DIR"),
        ("c:/nonexistent/folder", "is not a folder"),
        ("st:/nonexistent/folder", "is not a folder"),
        ("st:tests", "has no DRSC_*.st"),
    ],
)
def test_bad_backends_are_refused_in_one_line(spec, needle, capsys):
    with pytest.raises(ConfigError, match=re.escape(needle)) as info:
        backend.parse(spec)
    assert "\n" not in str(info.value)
    assert cli.main(["hil", "run", "path1", "--backend", spec]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_an_export_of_another_layout_is_refused(tmp_path):
    _need_cc()
    folder = _export("path1", tmp_path / "c")
    h = folder / "drsc_layout.h"
    h.write_text(h.read_text().replace("out[k++] = (int64_t)sizeof(drsc_ctrl_params);",
                                       "out[k++] = (int64_t)sizeof(drsc_ctrl_params) + 8;"))  # fmt: skip
    with pytest.raises(ConfigError, match="is not this drsc_rt's layout"):
        backend.kernel(f"c:{folder}")
    shutil.rmtree(folder)
