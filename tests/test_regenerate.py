"""One command for every generated file (drsc_rt.regenerate): the shipped ones are current, a stale one is found."""

from __future__ import annotations

import shutil
import subprocess
import sys

from drsc_rt import regenerate as R


def test_every_generated_file_is_current():
    assert R.stale() == [], "run `python -m drsc_rt.regenerate` from the repository root"


def test_a_stale_file_is_found_and_rewritten(tmp_path):
    for name, _ in R.GENERATED:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(R.ROOT / name, tmp_path / name)
    step_c = tmp_path / "drsc_rt/export/drsc_step.c"
    step_c.write_text(step_c.read_text(encoding="utf-8") + "/* edited by hand */\n", encoding="utf-8")
    (tmp_path / "hil/drsc_drive.eds").unlink()
    assert R.stale(tmp_path) == ["drsc_rt/export/drsc_step.c", "hil/drsc_drive.eds"]
    assert R.regenerate(tmp_path) == ["drsc_rt/export/drsc_step.c", "hil/drsc_drive.eds"]
    assert R.stale(tmp_path) == []
    assert step_c.read_bytes() == (R.ROOT / "drsc_rt/export/drsc_step.c").read_bytes()


def test_the_check_command_prints_its_count():
    out = subprocess.run(
        [sys.executable, "-m", "drsc_rt.regenerate", "--check"], capture_output=True, text=True, check=True
    ).stdout
    assert out == f"{len(R.GENERATED)} of {len(R.GENERATED)} generated files are current\n"
