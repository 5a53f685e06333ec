"""python -m drsc_rt.export.targets.fma: the count of fused multiply-adds finds gcc's contraction in GNU
mode on an FMA machine and none with -ffp-contract=off (the flag every build of the export uses), and
tells fused from chained ARM instructions."""

from __future__ import annotations

import shutil

import pytest

from drsc_rt.export import build
from drsc_rt.export.targets import fma


def test_the_regexes_tell_fused_from_chained():
    asm = "\tvfmadd231sd\t%xmm1, %xmm2, %xmm0\n\tfmadd\td0, d1, d2, d3\n\tvfma.f64\td16, d17, d18\n"
    asm += "\tvmla.f64\td16, d17, d18\n\tvmul.f64\td0, d1, d2\n\tfmul\td0, d1, d2\n\tvfmaxnm.f64\td0, d1, d2\n"
    assert len(fma.FUSED.findall(asm)) == 3
    assert len(fma.CHAINED.findall(asm)) == 1


def test_gcc_contracts_in_gnu_mode_and_not_with_the_flag(tmp_path):
    if shutil.which("gcc") is None:
        pytest.skip("no gcc here (.ci/toolchains.sh installs it)")
    source = build.SOURCE_PATH  # this package's drsc_step.c, drsc_layout.h beside it
    fused_gnu, _ = fma.count(("gcc", "-O2", "-march=haswell"), source)
    fused_off, _ = fma.count(("gcc", "-O2", "-std=c99", "-ffp-contract=off", "-march=haswell"), source)
    assert fused_gnu > 0 and fused_off == 0, (fused_gnu, fused_off)


def test_a_folder_without_drsc_step_c_is_refused(tmp_path, capsys):
    assert fma.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "has no drsc_step.c" in err and err.count("\n") == 1
