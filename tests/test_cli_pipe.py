"""`drsc ... | head`: a reader that closes the pipe early ends the command with exit 141 (128 + SIGPIPE, what
a shell shows for a program that SIGPIPE ended) and no traceback, as the --help's exit status table says."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest


@pytest.mark.parametrize("argv", [["scenario", "show", "path1"], ["simulate", "path1", "--json"]])
def test_a_closed_stdout_is_exit_141_without_a_traceback(argv):
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first line: every write gets EPIPE
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "drsc_rt", *argv], stdout=write_end, stderr=subprocess.PIPE, timeout=300
        )
    finally:
        os.close(write_end)
    assert proc.returncode == 141, proc.stderr.decode()[-2000:]
    assert b"Traceback" not in proc.stderr and b"BrokenPipe" not in proc.stderr


def test_every_help_names_exit_141():
    from drsc_rt import cli

    parsers = list(cli._subparsers(cli.build_parser()))
    assert len(parsers) > 15
    for p in parsers:
        help_text = p.format_help()
        assert "exit status:" in help_text and cli.PIPE_EXIT_LINE.split(":")[0] in help_text, p.prog
