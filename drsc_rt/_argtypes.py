"""argparse ``type=`` callables that check a command-line value before anything runs (issue 9, item 6).

    number(lo, hi)                  a finite float in [lo, hi]
    number(lo, hi, lo_open=True)    ... in (lo, hi]
    number(lo, hi, integer=True)    an integer in [lo, hi] (decimal, or 0x..; 1e3 is not an integer here)
    text("DIR")                     a non-empty string without NUL (a file or folder name)
    id_list(lo, hi)                 "1,2,0x10" -> [1, 2, 16]: distinct integers lo..hi, at most hi - lo + 1

Each callable carries ``range_text`` ("[1, 65535]", "(0, 100000]"), which
``drsc_rt.cli.HelpFormatter`` writes into the option's ``--help``, so the
documented range and the checked one are the same object. A refusal is an
``argparse.ArgumentTypeError`` whose message is one short line that never
repeats more than ``ECHO_MAX`` characters of what was given; ``drsc``'s
parser turns it into ``drsc: error: argument --X: ...``, exit 2.
"""

from __future__ import annotations

import argparse
import math

__all__ = ["number", "text", "id_list", "fmt_bound", "ECHO_MAX"]

ECHO_MAX = 40  # characters of a refused value repeated in the message


def _echo(value: str) -> str:
    """``value`` quoted for a message, cut to ECHO_MAX characters (a 49 KB argument stays out of the line)."""
    return repr(value) if len(value) <= ECHO_MAX else repr(value[:ECHO_MAX]) + f"... ({len(value)} characters)"


def fmt_bound(v: float) -> str:
    """A bound as a reader writes it: 65535, 1e+06 -> 1e6, 0.001, 1e-06 -> 1e-6."""
    if float(v).is_integer() and abs(v) < 1e6:
        return str(int(v))
    return f"{v:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def number(lo: float, hi: float, *, integer: bool = False, lo_open: bool = False, key: str | None = None):
    """A ``type=`` callable: the text as a finite float (int with ``integer``) in [lo, hi], or (lo, hi].

    ``key``: the scenario value the option overrides (``controller.k``), named in the message.
    """
    range_text = f"{'(' if lo_open else '['}{fmt_bound(lo)}, {fmt_bound(hi)}]"
    kind = "an integer" if integer else "a number"
    of = f" for {key}" if key else ""

    def convert(value: str):
        try:
            v = int(value, 0) if integer else float(value)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{_echo(value)} is not {kind}{of} (allowed: {range_text})") from None
        low_bad = v <= lo if lo_open else v < lo
        if not math.isfinite(v) or low_bad or v > hi:
            raise argparse.ArgumentTypeError(f"{_echo(value)} is out of range{of} (allowed: {range_text})")
        return v

    convert.range_text = f"integer in {range_text}" if integer else range_text
    convert.__name__ = "integer" if integer else "number"  # argparse names the type in some messages
    return convert


def text(what: str):
    """A ``type=`` callable for a name (file, folder, scenario): non-empty, no NUL character."""

    def convert(value: str) -> str:
        if value == "":
            raise argparse.ArgumentTypeError(f"an empty {what} name")
        if "\0" in value:
            raise argparse.ArgumentTypeError(f"{what} {_echo(value)} contains a NUL character")
        return value

    convert.__name__ = what
    return convert


def id_list(lo: int, hi: int):
    """A ``type=`` callable: ``"1,2,0x10"`` -> ``[1, 2, 16]``, distinct integers in [lo, hi]; one short line if not."""
    range_text = f"comma-separated distinct integers {lo}..{hi}"
    most = hi - lo + 1

    def convert(value: str) -> list[int]:
        items = value.split(",")
        if len(items) > most:
            raise argparse.ArgumentTypeError(f"{len(items)} ids given, at most {most} ({range_text})")
        ids = []
        for item in items:
            try:
                v = int(item.strip(), 0)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{_echo(item)} is not an integer ({range_text})") from None
            if not lo <= v <= hi:
                raise argparse.ArgumentTypeError(f"{v} is out of range ({range_text})")
            if v in ids:
                raise argparse.ArgumentTypeError(f"{v} is given twice ({range_text})")
            ids.append(v)
        return ids

    convert.range_text = range_text
    convert.__name__ = "id list"
    return convert
