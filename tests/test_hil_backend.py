"""The exported C library in the HIL loop (``drsc hil run|controller --backend c:DIR``): a lockstep run
over the in-process CAN bus stepped by DIR's drsc_step.c (compiled, called through ctypes) gives the
numba backend's run bit for bit, with commanded motion too; a C library that computes otherwise differs
(so the run did step it); bad --backend values and an export of another layout are refused in one line.
"""

from __future__ import annotations

import contextlib
import io
import shutil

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


def _export(name, folder):
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["export", "c", name, "--out", str(folder)]) == 0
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


@pytest.mark.parametrize(
    "spec,needle",
    [
        ("st:out/st", "the ST backend is not available yet; allowed: numba, c:DIR"),
        ("cuda", "allowed: numba, c:DIR"),
        ("c:", "allowed: numba, c:DIR"),
        ("c:/nonexistent/folder", "is not a folder"),
    ],
)
def test_bad_backends_are_refused_in_one_line(spec, needle, capsys):
    with pytest.raises(ConfigError, match=needle) as info:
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
