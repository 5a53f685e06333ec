"""What an export carries of a learning run (issue 23, item 2). Not RT-safe.

A scenario with ``[learning] repeat > 1`` is exported as its learned cycle: the learning runs
(drsc_rt.runs.learn), and the controller the export bakes is the one the last cycle ran: for ILC
its feed-forward table (const data in drsc_params.c, assignments in the ST LOAD function), for the
zone its slow-zone keys. ``--learned FILE`` gives a table instead (``learned.csv``: what every export
of a learned scenario writes beside its files):

    # l0_s = 0x1.999999999999ap-5, dl_s = 0x1.73ed29c8173edp-9   (optional: the grid exactly)
    l_s,u1_mm_s,u2_mm_s          one row per grid point l = l0 + k dl (uniform, 2 to ILC_POINTS rows),
    0x1.999999999999ap-5,...     the feed-forward of each axis in mm/s; hex floats (exact) or decimals

Without the comment line the grid is the l_s column's first value and mean step (a hand-written file).

Refused in one line (ExportError): a file with a bad header, a grid that is not uniform as
l0 + k dl, another number of axes than the scenario's, a non-finite value, and a file together with a
scenario that learns itself (one of the two would be dropped).
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

from drsc_rt.errors import ConfigError, DrscError
from drsc_rt.layout import ILC_POINTS

__all__ = ["LEARNED_FILE", "learned_setup", "read_table", "table_csv"]

#: the table file an export of a learned ILC scenario writes (and --learned reads)
LEARNED_FILE = "learned.csv"


def _error(msg: str) -> DrscError:
    from drsc_rt.errors import ExportError

    return ExportError(msg)


def table_csv(table_mm_s: np.ndarray, l0_s: float, dl_s: float) -> str:
    """The text of learned.csv: the grid's l (written as l0 + k dl, as the kernel computes it) and each axis."""
    n_axes, n = table_mm_s.shape
    rows = [f"# l0_s = {float(l0_s).hex()}, dl_s = {float(dl_s).hex()}"]
    rows.append("l_s," + ",".join(f"u{i + 1}_mm_s" for i in range(n_axes)))
    for k in range(n):
        rows.append(",".join([float(l0_s + k * dl_s).hex(), *(float(v).hex() for v in table_mm_s[:, k])]))
    return "\n".join(rows) + "\n"


def read_table(path: str | Path, n_axes: int) -> tuple[np.ndarray, float, float]:
    """(table (n_axes, n), l0_s, dl_s) of a learned.csv; ExportError (one line) for anything else."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = [r for r in csv.reader(f) if r]
    except OSError as exc:
        raise _error(f"--learned {path}: cannot read it ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise _error(f"--learned {path}: not a text file (a CSV: l_s,u1_mm_s,...)") from None
    grid_line = None
    if rows and rows[0][0].lstrip().startswith("#"):
        grid_line = ",".join(rows.pop(0))
    want = ["l_s", *(f"u{i + 1}_mm_s" for i in range(n_axes))]
    if not rows or [h.strip() for h in rows[0]] != want:
        got = ",".join(rows[0])[:60] if rows else "nothing"
        raise _error(f"--learned {path}: the header must be {','.join(want)} (the scenario's {n_axes} axes), got {got}")
    body = rows[1:]
    if not 2 <= len(body) <= ILC_POINTS:
        raise _error(f"--learned {path}: {len(body)} rows; a table has 2 to {ILC_POINTS}")

    def num(text: str, row: int) -> float:
        text = text.strip()
        try:
            v = float.fromhex(text) if "0x" in text.lower() else float(text)
        except ValueError:
            raise _error(f"--learned {path}: row {row}: {text[:30]!r} is not a number") from None
        if not np.isfinite(v):
            raise _error(f"--learned {path}: row {row}: {text[:30]!r} is not finite")
        return v

    values = np.empty((len(body), n_axes + 1))
    for r, cells in enumerate(body, start=2):
        if len(cells) != n_axes + 1:
            raise _error(f"--learned {path}: row {r} has {len(cells)} columns, the header {n_axes + 1}")
        values[r - 2] = [num(c, r) for c in cells]
    l_s = values[:, 0]
    l0, dl = float(l_s[0]), float((l_s[-1] - l_s[0]) / (len(l_s) - 1))
    if grid_line is not None:
        m = re.fullmatch(r"#\s*l0_s\s*=\s*(\S+)\s*,\s*dl_s\s*=\s*(\S+)\s*", grid_line.strip())
        if m is None:
            raise _error(f"--learned {path}: the first line must be '# l0_s = X, dl_s = Y' or the header")
        l0, dl = num(m.group(1), 1), num(m.group(2), 1)
    grid = np.array([l0 + k * dl for k in range(len(l_s))])
    if not dl > 0.0 or np.abs(grid - l_s).max() > 1e-9 * max(1.0, abs(l0), dl * len(l_s)):
        raise _error(f"--learned {path}: l_s must be a uniform grid l0 + k dl, increasing")
    return np.ascontiguousarray(values[:, 1:].T), l0, dl


def learned_setup(resolved: dict, learned_file: str | Path | None = None):
    """The drsc_rt.learning.Learned an export bakes: the scenario's own learning, ``learned_file``'s
    table, or nothing learned (cycles = 1). Checks the table against the controller's rules."""
    from drsc_rt import learning, runs, scenario

    n_axes = len(resolved["plant"])
    repeat = resolved.get("learning", {}).get("repeat", 1)
    if learned_file is not None:
        if repeat > 1:
            raise _error(
                f"--learned {learned_file}: the scenario learns itself ([learning] repeat = {repeat}); "
                "give one of the two (set repeat = 1 to export this table)"
            )
        table, l0, dl = read_table(learned_file, n_axes)
        found = learning.Learned(resolved, table, l0, dl, 1, str(learned_file))
    elif repeat > 1:
        found, _ = runs.learn(resolved)
    else:
        return learning.Learned(resolved)
    ctrl, _ = scenario.build(found.resolved)
    try:
        found.configure(ctrl)  # the controller's own checks of a table (points, grid bounds)
    except ConfigError as exc:
        raise _error(f"--learned {learned_file}: {exc}") from None
    return found
