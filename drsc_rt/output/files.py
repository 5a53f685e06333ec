"""The files of a run: timeseries.csv, strict JSON, atomic writes, summary.json last. Not RT-safe.

``timeseries.csv`` has one row per control sample, a header row, comma
separators, no index column and 12 significant digits; the README's
"Outputs" documents it too. Columns, in order (N axes, numbered from 1;
``drsc_rt.simulation.timeseries_columns``, and ``SimResult.to_pandas()``
gives the same table):

    t_s                  s        sample time
    then for i = 1 .. N, grouped per axis:
    x{i}_mm              mm       measured position of axis i (mid-stroke = 0)
    x_ref{i}_mm          mm       reference axis i's inner loop tracked: x_ref(l), delayed in DRSC
    command{i}_v         V        valve command of axis i
    pa{i}_bar_abs        bar abs  chamber A pressure of axis i, absolute (gauge + 1.01325); nan in a HIL run
    pb{i}_bar_abs        bar abs  chamber B pressure of axis i, absolute; nan in a HIL run
    delta_x{i}_mm        mm       DRSC tracking-difference estimate delta_x of axis i
    then
    x_ref_undelayed_mm   mm       the planned reference x_ref(t), without delay
    tau_s                s        delay tau after the sample's update
    l_s                  s        action reference parameter l used at the sample
    sync_error_mm        mm       max pairwise |x_i - x_j|
    fault                1        latched fault bits returned by step (0 = healthy; see drsc_rt.faults)

The pressures are absolute while a scenario's supply and tank pressures are
gauge (``bar gauge``): hence the ``_abs`` in their names.

``summary.json`` holds the dict of ``drsc_rt.scenario.summary`` (for
``reproduce``, a list of them, each with an extra ``label``). Non-finite
numbers are written as ``null`` so the file is strict JSON.

Every file is written atomically (``drsc_rt._atomic.atomic_write``: a
temporary name in the same folder, fsync, ``os.replace``): a full disk or a
refused write leaves the previous file, or none, never a partial one, and
raises a one-line OutputError naming the file and the OS reason.
``summary.json`` is written last; when an earlier file failed, the summary
gets ``"output_error"`` (that line) and is still written if it can be
(``write_outputs``), so a reader of summary.json or of ``--json`` sees why
the other files are missing or old. ``"output_error"`` is absent when every
file was written.
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from drsc_rt._atomic import atomic_write
from drsc_rt._interrupt import signal_name
from drsc_rt.errors import OutputError
from drsc_rt.simulation import SimResult, timeseries_columns

__all__ = [
    "csv_columns",
    "write_timeseries",
    "to_json",
    "write_json",
    "write_text",
    "write_outputs",
    "mark_output_error",
    "prepare_output_dir",
]


def csv_columns(n_axes: int) -> list[str]:
    """Header of timeseries.csv for ``n_axes`` axes (see the module docstring)."""
    return timeseries_columns(n_axes)


def write_timeseries(result: SimResult, path: Path) -> Path:
    """Write the run's samples as timeseries.csv (columns: ``csv_columns``)."""
    columns = result.as_columns()
    cols = list(columns.values())
    fmt = ["%.12g"] * (len(cols) - 1) + ["%d"]  # 12 significant digits: 1e-10 mm at 100 mm
    with atomic_write(path) as f:
        np.savetxt(f, np.column_stack(cols), fmt=fmt, delimiter=",", header=",".join(columns), comments="")
    return path


def _strict_json(obj):
    """``obj`` with every non-finite float replaced by None (JSON has no NaN or inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict_json(v) for v in obj]
    return obj


def to_json(obj) -> str:
    """Strict JSON text of a summary (or a list of them), indented."""
    return json.dumps(_strict_json(obj), indent=2, allow_nan=False)


def write_json(obj, path: Path) -> Path:
    """Write ``obj`` as strict JSON (``to_json``) to ``path`` atomically; returns ``path``."""
    write_text(path, to_json(obj) + "\n")
    return path


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_write(path) as f:
        f.write(text)


def write_outputs(summary, summary_path: Path, write_others: Callable[[], list[Path]]) -> list[Path]:
    """``write_others()`` (the other files of a run), then ``summary`` as ``summary_path``, last; returns the paths.

    When ``write_others`` raises OutputError, or is interrupted (SIGINT,
    SIGTERM: see drsc_rt._interrupt), ``summary`` (a dict, or a list of
    dicts: each) gets ``"output_error"`` saying so, summary.json is still
    tried, and the exception is re-raised; when only summary.json fails,
    ``summary`` gets that error. So the caller can still print the summary
    with the reason. ``summary`` is changed in place only then.
    """
    try:
        paths = list(write_others())
    except BaseException as exc:
        name = signal_name(exc)  # SIGINT, SIGTERM (an exception with a signame, such as hil.cli's)
        if name is None and not isinstance(exc, OutputError):
            raise  # a bug: not an output's failure
        mark_output_error(summary, str(exc) if name is None else f"interrupted by {name} while writing the outputs")
        try:
            write_json(summary, summary_path)
        except OutputError:
            pass  # the first error is the one reported
        raise
    try:
        paths.append(write_json(summary, summary_path))
    except OutputError as exc:
        mark_output_error(summary, str(exc))
        raise
    return paths


def mark_output_error(summary, message: str) -> None:
    """Set ``"output_error"`` to ``message`` in ``summary`` (a dict, or each dict of a list)."""
    for s in summary if isinstance(summary, list) else [summary]:
        s["output_error"] = message


def prepare_output_dir(path: str | Path) -> Path:
    """Create the output folder (parents too) and prove it is writable; raise OutputError naming it."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        # os.access is not enough: it says yes to root and knows nothing of read-only mounts.
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise OutputError(f"output folder {str(folder)!r} is not writable: {exc.strerror or exc}") from None
    return folder
