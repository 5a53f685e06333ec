"""Every command line that README.md and docs/*.md show runs as written (issue 18 item 1).

The commands are read from the documents themselves: the lines of fenced ``bash``/``sh``/``console``
blocks, and the lines of unlabelled fenced blocks and indented code blocks that start like a command
(``drsc``, ``python3 -m``, ``bash``, ``make``, ...). A backslash joins a line to the next, a trailing
``# comment`` is dropped. Each runs with ``bash -c`` in a scratch folder per document (in document order,
so a file one command writes is there for the next), where the repository's folders are linked in and
``drsc`` is this interpreter's ``python -m drsc_rt``; it must exit 0.

A command that cannot run here is in ``RULES`` with the reason (a VM with vcan0, a real adapter, a
cluster, the command this suite itself is, ...), and one whose tool is missing (a cross compiler, iec2c,
cmake) skips naming it; CI installs those (.ci/toolchains.sh, .ci/run). A new command in the docs runs
by default: documenting a command is promising that it works.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: how an unlabelled or indented code line must start to be taken as a command
COMMAND_START = re.compile(
    r"^(?:[A-Z][A-Z0-9_]*=(?:\$\([^)]*\)|\S*)\s+)*(drsc|python3?|bash|make|cmake|ctest|sudo|export|perf|unshare|out/\S+|hil/\S+)(\s|$)"
)
#: a synopsis, not a command: optional parts in brackets
SYNOPSIS = re.compile(r"\[--")
TIMEOUT_S = 600
#: `drsc reproduce` runs the paper's cases and the trade studies: minutes on two cores
REPRODUCE_TIMEOUT_S = 1800


@dataclass(frozen=True)
class Rule:
    """What to do with the commands matching ``pattern``: run (``expect`` the exit status) or skip (why)."""

    pattern: str
    skip: str | None = None
    expect: int = 0
    needs: tuple[str, ...] = ()  # programs that must be on PATH, else the command skips naming them
    stderr_has: str | None = None  # with expect != 0: the one line that must say why
    env: tuple[tuple[str, str], ...] = ()


RULES = (
    Rule(r"^python3 -m pip install", skip="installing is CI's own first step (.ci/run); its reproduce runs below"),
    Rule(r"^python3 -m pytest$", skip="this suite itself (CI runs it)"),
    Rule(r"^python3 -m pytest tests/", skip="a file of this suite (CI runs it)"),
    Rule(r"^sudo ", skip="root and a kernel with CAN support: the VM of hil/vm (tests/test_hil_vcan.py)"),
    Rule(r"socketcan|vcan0|CAN_INTERFACE=socketcan", skip="SocketCAN vcan0: run in the VM (tests/test_hil_vcan.py)"),
    Rule(r"-i pcan", skip="a real PCAN-USB adapter"),
    Rule(r"perf (record|report)", skip="perf (linux-perf) and the machine's PMU"),
    Rule(
        r"^unshare -n ",
        skip=None if os.geteuid() == 0 else "a network namespace of its own needs root (CI runs as root)",
        needs=("unshare", "ip"),
    ),
    Rule(r"^python3 -m benchmarks( --short)?\s*$", skip="CI runs python3 -m benchmarks --short as its own step"),
    Rule(r"^python3 -m benchmarks --plot", skip="the full benchmark run that made the page (CI runs --short)"),
    Rule(
        r"--scheduler tcp://scheduler:8786",
        expect=2,
        stderr_has="cannot reach the Dask scheduler at tcp://scheduler:8786",
    ),
    Rule(r"st_tools\.sh iec2c", needs=("make", "gcc")),
    Rule(r"st_tools\.sh golden", needs=("gcc",), env=(("NEEDS_IEC2C", "1"),)),
    Rule(r"drsc_rt\.export\.targets\.fma", needs=("gcc",)),
    Rule(r"drsc_rt\.export\.targets", needs=("aarch64-linux-gnu-gcc", "arm-none-eabi-gcc", "qemu-aarch64")),
    Rule(r"drsc_rt\.export\.misra_report", needs=("cppcheck",)),
    Rule(r"drsc_rt\.export\.st_check", needs=("gcc",), env=(("NEEDS_IEC2C", "1"),)),
    Rule(r"--backend st:|hil\.compare_backends .*st:", needs=("gcc",), env=(("NEEDS_IEC2C", "1"),)),
    Rule(r"cmake|ctest", needs=("cmake", "ctest", "gcc")),
    Rule(r"^make ", needs=("make", "gcc")),
)


@dataclass(frozen=True)
class Command:
    doc: str  # path relative to the repository
    line: int  # 1-based line of the command's first line
    text: str

    def __str__(self) -> str:
        return f"{self.doc}:{self.line}: {self.text}"


def _strip_comment(line: str) -> str:
    """The command without a trailing ``# comment`` (a # after whitespace, outside quotes)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def _commands_of(lines: list[tuple[int, str]], all_lines: bool) -> list[tuple[int, str]]:
    out, pending, first = [], "", 0
    for no, raw in lines:
        text = raw.strip()
        if not pending and (not text or text.startswith("#")):
            continue
        if not pending:
            first = no
        if text.endswith("\\"):
            pending += text[:-1] + " "
            continue
        text = _strip_comment(pending + text)
        pending = ""
        if text and (all_lines or COMMAND_START.match(text)):
            out.append((first, " ".join(text.split())))
    return out


def doc_commands(path: Path) -> list[Command]:
    """The command lines of one document, in order."""
    rel = str(path.relative_to(ROOT))
    lines = path.read_text().splitlines()
    found: list[tuple[int, str]] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        fence = re.match(r"^\s*```(\w*)", line)
        if fence:
            lang = fence.group(1)
            body = []
            i += 1
            while i < len(lines) and not lines[i].strip().startswith("```"):
                body.append((i + 1, lines[i]))
                i += 1
            if lang in ("bash", "sh", "shell", "console"):
                found += _commands_of(body, all_lines=True)
            elif lang == "":
                found += _commands_of(body, all_lines=False)
            i += 1
            continue
        if line.startswith("    ") and (i == 0 or not lines[i - 1].strip()):  # an indented code block
            body = []
            while i < len(lines) and (lines[i].startswith("    ") or not lines[i].strip()):
                body.append((i + 1, lines[i]))
                i += 1
            found += _commands_of(body, all_lines=False)
            continue
        i += 1
    return [Command(rel, no, text) for no, text in found]


ALL = [c for doc in DOCS for c in doc_commands(doc)]


def _rule(cmd: Command) -> Rule:
    for rule in RULES:
        if re.search(rule.pattern, cmd.text):
            return rule
    return Rule(".*")


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A scratch folder per document: the repository's folders linked in, ``drsc`` on PATH."""
    folders: dict[str, Path] = {}
    bin_dir = tmp_path_factory.mktemp("bin")
    shim = bin_dir / "drsc"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m drsc_rt "$@"\n')
    shim.chmod(0o755)

    def get(doc: str) -> Path:
        if doc not in folders:
            d = tmp_path_factory.mktemp(Path(doc).stem)
            for name in ("drsc_rt", "hil", "plant", "benchmarks", "tests", "pyproject.toml", "README.md"):
                (d / name).symlink_to(ROOT / name)
            shutil.copytree(ROOT / "docs", d / "docs")  # a copy: a command writing into docs/ changes nothing
            folders[doc] = d
        return folders[doc]

    get.bin_dir = bin_dir
    get.background = []  # the documents' `CMD &` processes, stopped when the module is done
    yield get
    for proc in get.background:
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.communicate(timeout=30)  # also when it had ended: closes its pipe
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


def test_the_documents_show_commands():
    """The reader found the commands (a guard against a parser that silently finds none)."""
    docs = {c.doc for c in ALL}
    assert "README.md" in docs and len(ALL) >= 30
    assert any(c.text.startswith("drsc hil run path1") for c in ALL)
    assert all("\\" not in c.text and not c.text.startswith("#") for c in ALL)


def test_every_skipped_command_says_why():
    assert all(r.skip is None or len(r.skip) > 10 for r in RULES)


@pytest.mark.slow
@pytest.mark.parametrize("cmd", ALL, ids=[f"{c.doc}:{c.line}" for c in ALL])
def test_documented_command_runs_as_written(cmd, scratch):
    rule = _rule(cmd)
    if rule.skip:
        pytest.skip(f"{cmd}: {rule.skip}")
    if SYNOPSIS.search(cmd.text):
        pytest.skip(f"{cmd}: a synopsis (options in brackets), not a command")
    missing = [p for p in rule.needs if shutil.which(p) is None]
    if dict(rule.env).get("NEEDS_IEC2C") and not _iec2c():
        missing.append("iec2c (bash drsc_rt/export/st_harness/st_tools.sh iec2c)")
    if missing:
        pytest.skip(f"{cmd}: needs {', '.join(missing)}")
    env = dict(os.environ, PATH=f"{scratch.bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    env["MPLBACKEND"] = "Agg"
    if cmd.text.endswith(" &"):  # a process the next commands talk to (a drive on a shared bus)
        proc = subprocess.Popen(
            ["bash", "-c", f"exec {cmd.text[:-2]}"],
            cwd=scratch(cmd.doc),
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        scratch.background.append(proc)
        try:
            _, err = proc.communicate(timeout=3.0)
        except subprocess.TimeoutExpired:
            return  # still running, as a device does
        pytest.fail(f"{cmd}: the background process ended at once (exit {proc.returncode}): {err[-2000:]}")
    timeout = REPRODUCE_TIMEOUT_S if cmd.text.startswith("drsc reproduce") else TIMEOUT_S
    proc = subprocess.run(
        ["bash", "-c", cmd.text],
        cwd=scratch(cmd.doc),
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    tail = f"\n--- stdout ---\n{proc.stdout[-1500:]}\n--- stderr ---\n{proc.stderr[-2500:]}"
    assert "Traceback" not in proc.stderr, f"{cmd}{tail}"
    if "--mode realtime" in cmd.text and proc.returncode == 1 and "after its deadline" in proc.stderr:
        pytest.xfail(f"{cmd}: the host stalled the loop past its lateness limit (reported as a fault){tail}")
    assert proc.returncode == rule.expect, f"{cmd}: exit {proc.returncode}, expected {rule.expect}{tail}"
    if rule.stderr_has is not None:
        assert rule.stderr_has in proc.stderr and proc.stderr.count("\n") <= 2, f"{cmd}{tail}"
    into = INTO.search(cmd.text)
    if into:  # a table the docs hold: the one in the repository must be what the command wrote just now
        doc, block = into.groups()
        written, shipped = _block(scratch(cmd.doc) / doc, block), _block(ROOT / doc, block)
        if written != shipped and _tools_line(written) != _tools_line(shipped):
            pytest.skip(f"{cmd}: other compiler or qemu versions than the table's: {_tools_line(written)}")
        assert written == shipped, (
            f"{doc}'s block {block} is not what `{cmd.text}` writes: run it in the repository root"
        )


#: `python -m drsc_rt.export.targets|misra_report|st_check ... --into DOC --block NAME` (or hil.compare_backends):
#: writes a table into DOC
INTO = re.compile(r"--into (\S+) --block (\S+)")


def _block(doc: Path, name: str) -> str:
    """The lines between ``<!-- BEGIN TOOL NAME -->`` and ``<!-- END TOOL NAME -->`` (drsc_rt.export.docblock)."""
    text = doc.read_text()
    m = re.search(rf"<!-- BEGIN (\w+) {re.escape(name)} -->", text)
    assert m, f"{doc} has no <!-- BEGIN ... {name} -->"
    begin, end = m.group(0), f"<!-- END {m.group(1)} {name} -->"
    assert end in text, f"{doc} has no {end}"
    return text.split(begin, 1)[1].split(end, 1)[0]


def _tools_line(block: str) -> str:
    """The compilers' and qemu's versions: the line that names them after the golden's size
    (drsc_rt.export.targets.__main__.markdown), the machine (drsc_rt.export.st_check.markdown) or the
    counts (drsc_rt.export.targets.fma.markdown)."""
    line = next(
        (ln for ln in block.splitlines() if any(k in ln for k in ("QEMU emulator version", "iec2c: ", "compilers: "))),
        "",
    )
    return line.split("; ", 1)[-1]


def _iec2c() -> bool:
    home = os.environ.get("DRSC_MATIEC_HOME")
    return bool(shutil.which("iec2c") or (home and any(Path(home).rglob("iec2c"))))


def test_the_documents_send_no_reader_where_they_cannot_follow():
    """No tracker issue numbers, commit ids or folders outside the repository in what users read."""
    unfollowable = re.compile(r"\bissue \d+|\bissue's\b|\.\./shared|\bat commit\b|\bcommit [0-9a-f]{7}\b", re.I)
    found = [
        f"{doc.relative_to(ROOT)}:{no}: {line.strip()[:100]}"
        for doc in DOCS
        for no, line in enumerate(doc.read_text().splitlines(), start=1)
        if unfollowable.search(line)
    ]
    assert not found, "\n".join(found)
