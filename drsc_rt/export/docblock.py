"""Tables the documents hold, written by the command that counts them (``--into DOC --block NAME``).

A block is the lines of DOC between ``<!-- BEGIN TOOL NAME -->`` and ``<!-- END TOOL NAME -->``; TOOL
names the command that writes it (``targets``: python -m drsc_rt.export.targets, ``misra``: python -m
drsc_rt.export.misra_report). tests/test_docs_commands.py runs each such command and checks that the
block in the repository is what it wrote. Not RT-safe.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

__all__ = ["into", "add_arguments", "check_arguments", "write"]


def into(doc: Path, tool: str, block: str, text: str) -> None:
    """Replace the lines between ``<!-- BEGIN TOOL BLOCK -->`` and ``<!-- END TOOL BLOCK -->`` of doc with text."""
    begin, end = f"<!-- BEGIN {tool} {block} -->", f"<!-- END {tool} {block} -->"
    old = Path(doc).read_text(encoding="utf-8")
    if begin not in old or end not in old:
        raise SystemExit(f"error: {doc} has no {begin} ... {end} block")
    head, rest = old.split(begin, 1)
    _, tail = rest.split(end, 1)
    Path(doc).write_text(head + begin + "\n" + text + end + tail, encoding="utf-8")


def add_arguments(ap: argparse.ArgumentParser, tool: str, markdown_help: str) -> None:
    """The options every block-writing command has: --markdown (help ``markdown_help``), --into DOC, --block NAME."""
    ap.add_argument("--markdown", action="store_true", help=markdown_help)
    ap.add_argument("--into", metavar="DOC", help="with --markdown: write the table into DOC's --block")
    ap.add_argument(
        "--block", metavar="NAME", help=f"the block: <!-- BEGIN {tool} NAME --> ... <!-- END {tool} NAME -->"
    )


def check_arguments(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--into needs --markdown and --block (argparse's usage error otherwise)."""
    if args.into and not (args.markdown and args.block):
        ap.error("--into needs --markdown and --block")


def write(args: argparse.Namespace, tool: str, prog: str, argv: list[str] | None, render: Callable[[str], str]) -> None:
    """--markdown's output: ``render(command line)`` on stdout, or with --into into DOC's --block (said in one line)."""
    text = render(" ".join([prog, *(argv if argv is not None else sys.argv[1:])]))
    if args.into:
        into(Path(args.into), tool, args.block, text)
        print(f"wrote the {args.block} block of {args.into}")
    else:
        sys.stdout.write(text)
