"""Logged runs as the fit reads them: timeseries.csv, or a python-can capture decoded with the DBC. Not RT-safe.

``read_csv(path)`` reads the ``timeseries.csv`` of ``drsc simulate --out`` and
``drsc hil run --out`` (drsc_rt.simulation.timeseries_columns): ``t_s``,
``x{i}_mm`` and ``command{i}_v`` per axis (required), ``pa{i}_bar_abs`` and
``pb{i}_bar_abs`` where logged (a HIL log has them as ``nan``: not used).
Other columns are ignored, so a user's own logger only needs those names.

``read_capture(path, dbc)`` decodes a python-can capture (``.asc``, ``.blf``,
``.log``, ``.csv``, ... anything ``can.LogReader`` reads) with the project's
DBC (hil/drsc_drive.dbc, cantools): one sample per SYNC frame, the position
``PositionActual`` of each drive's TPDO1 (mm) and the spool setpoint
``SpoolSetpoint`` of its RPDO1 (% of the spool travel, converted to volts with
the BASE scenario's ``command_max_v``), the last of each received before that SYNC.

``check(log, ...)`` refuses, in one line naming what was wrong, a log the fit
cannot use: too short, too quiet (an axis that does not move), a valve
saturated most of the time, a non-uniform sample time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drsc_rt.errors import ConfigError, ScenarioError

__all__ = ["Log", "read_csv", "read_capture", "check", "MIN_MOTION_MM", "SATURATED_SHARE_MAX"]

#: An axis whose logged position spans less than this is "too quiet": nothing but the noise to fit, mm.
MIN_MOTION_MM = 1.0
#: Refused when an axis's command sits at its limit in more than this share of the samples.
SATURATED_SHARE_MAX = 0.5


@dataclass
class Log:
    """One logged run: n samples of N axes at a fixed period. Units in the names; pressures absolute."""

    t_s: np.ndarray  # (n,)
    x_mm: np.ndarray  # measured positions, (n, N)
    command_v: np.ndarray  # valve commands held from each sample to the next, (n, N)
    pa_bar_abs: np.ndarray | None  # chamber A pressures (n, N), None where not logged
    pb_bar_abs: np.ndarray | None
    source: str  # the file it came from

    @property
    def n_axes(self) -> int:
        return self.x_mm.shape[1]

    @property
    def dt_s(self) -> float:
        return float(np.median(np.diff(self.t_s)))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) + self.dt_s


def read_csv(path: str | Path) -> Log:
    """A timeseries.csv as a ``Log``; ScenarioError (one line) when it cannot be read, ConfigError when it
    has no axis or a non-finite required sample."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline().strip().split(",")
            data = np.loadtxt(f, delimiter=",", ndmin=2)
    except OSError as exc:
        raise ScenarioError(f"cannot read log {path}: {exc.strerror or exc}") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"log {path} is not a numeric CSV with a header row: {str(exc).splitlines()[0]}") from None
    if "t_s" not in header:
        raise ConfigError(f"log {path} has no t_s column: the header must name t_s, x1_mm, command1_v, ...")
    if data.shape[0] == 0:
        raise ConfigError(f"log {path} has no samples")
    if data.shape[1] != len(header):
        raise ConfigError(f"log {path}: {data.shape[1]} values a row but {len(header)} names in the header")
    col = {name: data[:, j] for j, name in enumerate(header)}
    n_axes = 0
    while f"x{n_axes + 1}_mm" in col and f"command{n_axes + 1}_v" in col:
        n_axes += 1
    if n_axes == 0:
        raise ConfigError(f"log {path} has no x1_mm and command1_v columns (the names of timeseries.csv)")
    x = np.column_stack([col[f"x{i}_mm"] for i in range(1, n_axes + 1)])
    u = np.column_stack([col[f"command{i}_v"] for i in range(1, n_axes + 1)])
    pressures = []
    for side in ("pa", "pb"):
        names = [f"{side}{i}_bar_abs" for i in range(1, n_axes + 1)]
        if all(n in col for n in names):
            p = np.column_stack([col[n] for n in names])
            pressures.append(None if np.all(np.isnan(p)) else p)  # a HIL log: nan, not measured
        else:
            pressures.append(None)
    log = Log(col["t_s"], x, u, pressures[0], pressures[1], str(path))
    _check_finite(log)
    return log


def _check_finite(log: Log) -> None:
    """ConfigError naming the first non-finite required sample (row counted from 1, after the header)."""
    series = [("t_s", log.t_s[:, None])]
    series += [("x{}_mm", log.x_mm), ("command{}_v", log.command_v)]
    if log.pa_bar_abs is not None:
        series.append(("pa{}_bar_abs", log.pa_bar_abs))
    if log.pb_bar_abs is not None:
        series.append(("pb{}_bar_abs", log.pb_bar_abs))
    for name, values in series:
        bad = ~np.isfinite(values)
        if bad.any():
            row, axis = np.argwhere(bad)[0]
            label = name.format(axis + 1) if "{}" in name else name
            raise ConfigError(
                f"log {log.source}: sample {row + 1} has a non-finite {label} ({float(values[row, axis])!r}); "
                "the fit needs every time, position and command sample finite (cut the log before it)"
            )


def read_capture(path: str | Path, dbc: str | Path, command_max_v: list[float]) -> Log:
    """A python-can capture decoded with the DBC ``dbc`` (see the module docstring); ``command_max_v`` per axis."""
    import can
    import cantools

    try:
        db = cantools.database.load_file(str(dbc))
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise ScenarioError(f"cannot read DBC {dbc}: {' '.join(str(exc).split())}") from None
    n_axes = len(command_max_v)
    tpdo, rpdo = {}, {}
    try:
        for i in range(1, n_axes + 1):
            tpdo[db.get_message_by_name(f"TPDO1_Drive{i}").frame_id] = i - 1
            rpdo[db.get_message_by_name(f"RPDO1_Drive{i}").frame_id] = i - 1
        sync_id = db.get_message_by_name("SYNC").frame_id
    except KeyError as exc:
        raise ConfigError(
            f"DBC {dbc} has no message {exc.args[0]!r}: it must define SYNC and TPDO1_DriveN/RPDO1_DriveN "
            f"for axes 1 to {n_axes} (hil/drsc_drive.dbc, `drsc hil files`)"
        ) from None
    x_now = np.full(n_axes, np.nan)
    u_now = np.full(n_axes, np.nan)
    t, xs, us = [], [], []
    try:
        reader = can.LogReader(str(path))
        for msg in reader:
            if msg.is_error_frame or msg.is_remote_frame:
                continue
            if msg.arbitration_id == sync_id:
                t.append(msg.timestamp)
                xs.append(x_now.copy())
                us.append(u_now.copy())
            elif msg.arbitration_id in tpdo:
                i = tpdo[msg.arbitration_id]
                x_now[i] = db.decode_message(msg.arbitration_id, bytes(msg.data))["PositionActual"]
            elif msg.arbitration_id in rpdo:
                i = rpdo[msg.arbitration_id]
                pct = db.decode_message(msg.arbitration_id, bytes(msg.data))["SpoolSetpoint"]
                u_now[i] = pct / 100.0 * command_max_v[i]
    except OSError as exc:
        raise ScenarioError(f"cannot read capture {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ScenarioError(f"capture {path}: {' '.join(str(exc).split())}") from None
    if len(t) < 2:
        raise ConfigError(f"capture {path} has {len(t)} SYNC frame(s) (id {sync_id:#x}): no samples to fit")
    x = np.array(xs)
    u = np.array(us)
    # a drive's position is its TPDO answer to SYNC k, received after that SYNC: sample k is what arrived before
    # SYNC k+1 (the controller's view at its next cycle), and the setpoint of cycle k follows that SYNC too
    x, u, t = x[1:], u[1:], np.array(t[:-1])
    first = int(np.argmax(np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(u), axis=1)))
    if not (np.all(np.isfinite(x[first])) and np.all(np.isfinite(u[first]))):
        raise ConfigError(f"capture {path}: no SYNC cycle with a position and a setpoint of every axis")
    log = Log(t[first:] - t[first], x[first:], u[first:], None, None, str(path))
    _check_finite(log)
    return log


def check(log: Log, *, n_axes: int, command_max_v: list[float], horizon_s: float) -> None:
    """Refuse (ConfigError, one line) a log the fit cannot use; see the module docstring."""
    where = f"log {log.source}"
    if log.n_axes != n_axes:
        raise ConfigError(f"{where} has {log.n_axes} axes but the scenario has {n_axes}: give the scenario of that rig")
    n = len(log.t_s)
    if n < 3:
        raise ConfigError(f"{where} has {n} samples: too short to fit (at least two prediction horizons)")
    steps = np.diff(log.t_s)
    dt = log.dt_s
    if dt <= 0.0 or np.any(np.abs(steps - dt) > 0.01 * dt):
        k = int(np.argmax(np.abs(steps - dt)))
        raise ConfigError(
            f"{where}: the sample time is not uniform (t_s steps {steps[k]:.6g} s at sample {k + 2}, median "
            f"{dt:.6g} s); the fit needs a fixed period (resample the log)"
        )
    need = max(1.0, 2.0 * horizon_s)
    if log.duration_s < need:
        raise ConfigError(
            f"{where} covers {log.duration_s:.3g} s: too short to fit (at least {need:g} s, two prediction "
            f"horizons of {horizon_s:g} s; `drsc identify plan` makes a run that identifies the plant)"
        )
    for i in range(n_axes):
        span = float(np.ptp(log.x_mm[:, i]))
        if span < MIN_MOTION_MM:
            raise ConfigError(
                f"{where}: axis {i + 1} moves {span:.3g} mm: too quiet to identify (at least {MIN_MOTION_MM:g} mm "
                "of motion; `drsc identify plan` makes a run that identifies the plant)"
            )
        at_limit = np.abs(log.command_v[:, i]) >= command_max_v[i] * (1.0 - 1e-6)
        share = float(np.mean(at_limit))
        if share > SATURATED_SHARE_MAX:
            raise ConfigError(
                f"{where}: axis {i + 1}'s command is saturated (+/- {command_max_v[i]:g} V) in "
                f"{100 * share:.0f} % of the samples: the valve's flow is all the log shows (at most "
                f"{100 * SATURATED_SHARE_MAX:.0f} % allowed)"
            )
    if not math.isfinite(dt):
        raise ConfigError(f"{where}: non-finite sample time")
