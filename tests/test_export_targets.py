"""The exported C library's golden test on ARM targets under qemu (issue 10, item 2), bit for bit.

* aarch64 (aarch64-linux-gnu-gcc -static, qemu-aarch64) and armhf (arm-linux-gnueabihf-gcc, qemu-arm):
  Linux user mode;
* cortex-m7 (arm-none-eabi-gcc, fpv5-d16 hard float, newlib semihosting, qemu-system-arm -M mps2-an500):
  bare metal, the verdict over semihosting and the exit status through SYS_EXIT_EXTENDED.

Each with the golden data compiled in (drsc_rt/export/targets/main_golden.c) and, when the export has
one, with its own test/test_golden.c reading the CSVs (on the M7 through semihosting file I/O). A target
whose toolchain or qemu is not installed is skipped, naming what is missing; a failing golden fails.
The export is ``drsc_rt.export.bundle.export_c`` of path1 (or the stand-in of
drsc_rt.export.targets.golden where the bundle module does not exist).
"""

from __future__ import annotations

import shutil
import struct

import pytest

from drsc_rt.export import targets as T


def _export(folder):
    try:
        from drsc_rt.export.bundle import export_c
    except ImportError:
        return T.standin_export(folder, "path1"), "stand-in"
    from drsc_rt import scenario as S

    export_c(S.resolve(S.load("path1")), folder)
    return folder, "bundle"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    return _export(tmp_path_factory.mktemp("export"))


def _need(name: str) -> T.Target:
    t = T.TARGETS[name]
    missing = T.missing_tools(t)
    if missing:
        pytest.skip(f"{name}: missing {', '.join(missing)} (apt-get install {' '.join(t.packages)})")
    return t


@pytest.mark.parametrize("name", sorted(T.TARGETS))
@pytest.mark.parametrize("variant", T.VARIANTS)
def test_golden_on_target(exported, tmp_path, name, variant):
    folder, kind = exported
    target = _need(name)
    if variant == "files" and kind == "stand-in":
        pytest.skip("the stand-in export has no test/test_golden.c")
    r = T.run_golden(folder, target, tmp_path, variant=variant)
    assert r.passed, f"{name} ({variant}) exit {r.status}:\n{r.output[-3000:]}"
    assert "golden: PASS" in r.output


def test_a_wrong_bit_fails_on_the_m7(exported, tmp_path):
    """The verdict path itself: one command's last bit flipped in golden_out.csv gives FAIL, exit 1,
    and names the tick; so a PASS above is not an exit status that is always 0."""
    folder, _ = exported
    target = _need("cortex-m7")
    bad = tmp_path / "export"
    shutil.copytree(folder, bad)
    out = bad / "test" / "golden_out.csv"
    lines = out.read_text().splitlines()
    cells = lines[101].split(",")  # tick 100
    v = float.fromhex(cells[1])

    (bits,) = struct.unpack("<Q", struct.pack("<d", v))
    cells[1] = struct.unpack("<d", struct.pack("<Q", bits ^ 1))[0].hex()
    lines[101] = ",".join(cells)
    out.write_text("\n".join(lines) + "\n")
    r = T.run_golden(bad, target, tmp_path / "work")
    assert not r.passed and r.status == 1, r.output
    assert "tick 100 y[0]" in r.output and "golden: FAIL: 1 of" in r.output


def test_figures_on_the_m7(exported, tmp_path):
    """Sizes, the stack bound and the instruction count come out, and hold together: the measured stack
    (painted) within the static bound (.su plus the library's prologues), a few hundred to a few
    thousand instructions per step, every tick counted."""
    folder, _ = exported
    target = _need("cortex-m7")
    fig = T.figures(folder, target, tmp_path)
    assert fig["drsc_step.o"]["text"] > 0 and fig["drsc_step.o"]["data"] == 0 and fig["drsc_step.o"]["bss"] == 0
    assert fig["elf"]["flash"] < 4 * 1024 * 1024 and fig["elf"]["ram"] < 4 * 1024 * 1024
    static = fig["stack_static"]["bytes"]
    assert isinstance(fig["stack_measured"], int) and 0 < fig["stack_measured"] <= static, fig
    ins = fig["instructions"]
    golden = T.read_golden(folder)
    assert ins["steps"] == golden.n_ticks
    assert 100 < ins["per_step_min"] <= ins["per_step_mean"] <= ins["per_step_max"] < 20000


# ----------------------------------------------------------------- the golden with commands (issue 20 item 6)


@pytest.fixture(scope="module")
def commanded(tmp_path_factory):
    """``drsc export c path1_commands``: a move, an aborting reversal, a halt, a move after it is done and a
    buffered pair given in one tick, at the ticks the simulation gave them (test/golden_commands.csv)."""
    from drsc_rt import scenario as S
    from drsc_rt.export.bundle import export_c

    folder = tmp_path_factory.mktemp("commanded") / "c"
    export_c(S.resolve(S.load("path1_commands")), folder)
    return folder


def test_the_commanded_golden_holds_the_scripts_commands(commanded):
    g = T.read_golden(commanded)
    assert g.n_ticks == 6000
    # kinds (1 move, 2 halt), ids 1..6, the halt's follower given when the halt was done (after_done)
    assert g.commands[:, 1].tolist() == [1, 1, 2, 1, 1, 1] and g.commands[:, 2].tolist() == [1, 2, 3, 4, 5, 6]
    assert g.commands[:, 0].tolist()[:3] == [300, 800, 1300] and g.commands[4, 0] == g.commands[5, 0] == 3500
    assert 1300 < g.commands[3, 0] < 3500 and g.commands[:, 3].tolist() == [0, 0, 0, 0, 0, 1]  # the pair's 2nd buffered


@pytest.mark.parametrize("name", sorted(T.TARGETS))
@pytest.mark.parametrize("variant", T.VARIANTS)
def test_commanded_golden_on_target(commanded, tmp_path, name, variant):
    target = _need(name)
    r = T.run_golden(commanded, target, tmp_path, variant=variant)
    assert r.passed, f"{name} ({variant}) exit {r.status}:\n{r.output[-3000:]}"
    assert "golden: 6 motion commands given at their ticks, every id as the Python controller's" in r.output


def test_a_command_left_out_fails_on_the_m7(commanded, tmp_path):
    """Without the aborting reversal (given before the step of tick 800, planned from the reference there, so
    tick 800's outputs are the same) the outputs differ from tick 801 on: the commands are part of the check."""
    target = _need("cortex-m7")
    bad = tmp_path / "export"
    shutil.copytree(commanded, bad)
    path = bad / "test" / "golden_commands.csv"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:2] + lines[3:]) + "\n")
    r = T.run_golden(bad, target, tmp_path / "work")
    assert not r.passed and r.status == 1, r.output
    assert "(first at tick 801)" in r.output, r.output


def test_markdown_table_and_a_relative_work_folder(commanded, tmp_path, monkeypatch, capsys):
    """`--markdown` (the tables of docs/deploy.md) prints the verdicts per target and names its command;
    `--work` relative to the working folder builds and runs (it reported FAIL on every target before)."""
    from drsc_rt.export.targets.__main__ import main

    target = _need("aarch64")
    monkeypatch.chdir(tmp_path)
    shutil.copytree(commanded, tmp_path / "c")
    assert main(["c", "--target", target.name, "--work", "rel/w", "--markdown"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(
        "<!-- written by `python -m drsc_rt.export.targets c --target aarch64 --work rel/w --markdown`"
    )
    assert "6000 ticks, 2 axes, 6 motion commands in the golden" in out
    assert "| | aarch64 |" in out and "| golden, compiled-in | PASS |" in out
    assert (tmp_path / "rel" / "w" / "aarch64").is_dir()
    assert main(["c", "--target", target.name, "--work", "rel/w"]) == 0  # the default output: one line a variant
    text = capsys.readouterr().out
    assert text.startswith("aarch64 (compiled-in): PASS (exit 0): golden: ")


def test_into_replaces_only_its_block(tmp_path):
    from drsc_rt.export.targets.__main__ import into

    doc = tmp_path / "d.md"
    doc.write_text("a\n<!-- BEGIN targets x -->\nold\n<!-- END targets x -->\nb\n")
    into(doc, "x", "new\n")
    assert doc.read_text() == "a\n<!-- BEGIN targets x -->\nnew\n<!-- END targets x -->\nb\n"
    with pytest.raises(SystemExit, match="has no <!-- BEGIN targets y -->"):
        into(doc, "y", "z\n")


def test_one_work_folder_for_two_exports(exported, commanded, tmp_path):
    """docs/deploy.md builds path1 and then path1_commands in one --work folder: each is built from its own
    golden (the compiled-in data of the first export was reused for the second, which then failed)."""
    target = _need("aarch64")
    folder, _ = exported
    for export, ticks in ((folder, 3000), (commanded, 6000), (folder, 3000)):
        r = T.run_golden(export, target, tmp_path / "work")
        assert r.passed and f"golden: PASS: {ticks} ticks" in r.output, r.output[-2000:]
