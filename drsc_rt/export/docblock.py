"""Tables the documents hold, written by the command that counts them (``--into DOC --block NAME``).

A block is the lines of DOC between ``<!-- BEGIN TOOL NAME -->`` and ``<!-- END TOOL NAME -->``; TOOL
names the command that writes it (``targets``: python -m drsc_rt.export.targets, ``misra``: python -m
drsc_rt.export.misra_report). tests/test_docs_commands.py runs each such command and checks that the
block in the repository is what it wrote. Not RT-safe.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["into"]


def into(doc: Path, tool: str, block: str, text: str) -> None:
    """Replace the lines between ``<!-- BEGIN TOOL BLOCK -->`` and ``<!-- END TOOL BLOCK -->`` of doc with text."""
    begin, end = f"<!-- BEGIN {tool} {block} -->", f"<!-- END {tool} {block} -->"
    old = Path(doc).read_text(encoding="utf-8")
    if begin not in old or end not in old:
        raise SystemExit(f"error: {doc} has no {begin} ... {end} block")
    head, rest = old.split(begin, 1)
    _, tail = rest.split(end, 1)
    Path(doc).write_text(head + begin + "\n" + text + end + tail, encoding="utf-8")
