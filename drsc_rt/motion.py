"""Commanded motion (issue 20): jerk-limited moves commanded at run time, PLCopen-shaped. Not RT-safe here.

The kernel (drsc_rt/_kernels.py) holds the real-time part: ``move_absolute``, ``halt``, ``stop``,
``release_stop`` write a command into CTRL_STATE (its mailbox, or the queue of MV_QUEUE = 4 buffered
moves) and return its id; the next ``step`` plans it in l from the reference's state there (x, dx/dl,
d2x/dl2), so the reference stays continuous in position, velocity and acceleration across every
command, an aborting or reversing one too; ``motion_status`` gives a command's PLCopen bits. The
planner is time-optimal and jerk-limited (S-curve, at most MV_PHASES = 8 phases), checked against
Ruckig in tests/test_motion.py. C and ST get every one of these from the translator.

The profile is planned in l, DRSC's action parameter, so the delay tau and every option act on it as
on the pre-planned path: in DRSC the commanded velocity is dx/dl dl/dt with dl/dt = 1 - chi in [0, 1],
so the limits are met in t as well (acceleration and jerk up to the terms of d2l/dt2, which is 0 for
the paper's law except where chi switches).

Buffered moves start at rest when the motion before them is done (PLCopen mcBuffered; the blending
modes, continuous in velocity, are not done). The learned feed-forward table is keyed by l from the
start of the run: a cycle that repeats the same command script at the same times gives the same l for
the same motion, so learning over repeated cycles works as for the pre-planned path.

This module: the error table, the status record, and the command scripts of scenarios ([[commands]]).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from drsc_rt import layout
from drsc_rt.errors import ConfigError
from plant.model import Field

__all__ = [
    "ERRORS",
    "MotionStatus",
    "COMMAND_FIELDS",
    "COMMAND_KINDS",
    "JERK_DEFAULT_FACTOR",
    "resolve_commands",
    "load_commands",
    "CommandScript",
    "give",
]

#: error_id -> what was wrong (CTRL_STATE.mv_error_id; the same numbers in C as DRSC_MV_ERROR_*, in ST as values)
ERRORS: dict[int, str] = {
    layout.MV_ERROR_NONE: "no error",
    layout.MV_ERROR_LIMIT: (
        "a velocity, acceleration, deceleration or jerk limit is NaN, infinite, or outside [1e-06, 1e+12] "
        "(zero, negative, subnormal or huge)"
    ),
    layout.MV_ERROR_POSITION: "the target position is NaN or infinite",
    layout.MV_ERROR_STROKE: "the target is outside an axis's stroke (-stroke/2 .. +stroke/2 mm)",
    layout.MV_ERROR_SOFT_LIMIT: "the target is outside the soft limits (Controller.set_soft_limits)",
    layout.MV_ERROR_STOPPED: "a move or halt while stopped: call release_stop first",
    layout.MV_ERROR_FAULT: "a command while a fault or a hold is latched: reset_fault first",
    layout.MV_ERROR_QUEUE_FULL: f"a buffered move with {layout.MV_QUEUE} moves already queued",
}


@dataclass(frozen=True)
class MotionStatus:
    """PLCopen status of one command (Controller.motion: the last one given). Read-only."""

    id: int  # the command's id (0: none given yet)
    busy: bool  # accepted, not yet done nor aborted
    active: bool  # its profile has the reference
    done: bool  # ended at its target (halt, stop: at standstill)
    command_aborted: bool  # another command took over first
    error: bool  # refused; error_id says why (ERRORS)
    error_id: int
    target_mm: float  # where it goes (halt, stop: where it stops, once planned; NaN before)

    @classmethod
    def from_bits(cls, cmd_id: int, bits: int, error_id: int, target_mm: float) -> MotionStatus:
        return cls(
            cmd_id,
            bool(bits & layout.MV_STATUS_BUSY),
            bool(bits & layout.MV_STATUS_ACTIVE),
            bool(bits & layout.MV_STATUS_DONE),
            bool(bits & layout.MV_STATUS_ABORTED),
            bool(bits & layout.MV_STATUS_ERROR),
            error_id if bits & layout.MV_STATUS_ERROR else 0,
            target_mm,
        )


# ----------------------------------------------------------------- command scripts ([[commands]])

#: a jerk limit not given is this times the larger of the acceleration and deceleration limits, per second:
#: the acceleration ramps to its limit in 1/JERK_DEFAULT_FACTOR = 0.1 s (a hydraulic axis's valve and
#: pressure build-up take tens of ms; 0.1 s keeps the pressure spike at the corners small)
JERK_DEFAULT_FACTOR = 10.0

COMMAND_KINDS = ("move_absolute", "halt", "stop", "release_stop")

COMMAND_FIELDS: dict[str, Field] = {
    "at_s": Field(math.nan, "s", 0.0, 1e6, "when the command is given (time of the run); or after_done"),
    "position_mm": Field(math.nan, "mm", -1e5, 1e5, "move_absolute: the target, at rest"),
    "velocity_mm_s": Field(math.nan, "mm/s", 0.0, 1e6, "move_absolute: velocity limit", True),
    "acceleration_mm_s2": Field(math.nan, "mm/s^2", 0.0, 1e8, "move_absolute: acceleration limit (|v| growing)", True),
    "deceleration_mm_s2": Field(
        math.nan, "mm/s^2", 0.0, 1e8, "deceleration limit (|v| shrinking); move: default acceleration_mm_s2", True
    ),
    "jerk_mm_s3": Field(
        math.nan, "mm/s^3", 0.0, 1e10, f"jerk limit; default {JERK_DEFAULT_FACTOR:g}/s x the larger of acc, dec", True
    ),
}
_OTHER_KEYS = ("command", "after_done", "buffered")


def _num(where: str, value, f: Field) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ConfigError(f"{where} must be a finite number in {f.unit}, got {value!r}")
    v = float(value)
    if (v <= f.lo if f.lo_open else v < f.lo) or v > f.hi:
        rel = ">" if f.lo_open else ">="
        raise ConfigError(f"{where} = {value!r} {f.unit} is out of range: allowed {rel} {f.lo:g} and <= {f.hi:g}")
    return v


def resolve_commands(items, where: str = "commands") -> list[dict]:
    """Validated, complete command script: a list of tables, each with ``command`` (COMMAND_KINDS) and either
    ``at_s`` (s of the run) or ``after_done = true`` (when the command before it is done, aborted or refused).
    """
    if not isinstance(items, list) or not all(isinstance(c, dict) for c in items):
        raise ConfigError(f"{where} must be an array of tables ([[commands]])")
    out = []
    for n, c in enumerate(items, start=1):
        w = f"{where}[{n}]"
        unknown = sorted(set(c) - set(COMMAND_FIELDS) - set(_OTHER_KEYS))
        if unknown:
            allowed = ", ".join((*_OTHER_KEYS, *COMMAND_FIELDS))
            raise ConfigError(f"{w}: unknown key {unknown[0]!r}; allowed: {allowed}")
        kind = c.get("command")
        if kind not in COMMAND_KINDS:
            raise ConfigError(f"{w}.command = {kind!r} is not allowed; allowed: {', '.join(COMMAND_KINDS)}")
        after = c.get("after_done", False)
        if not isinstance(after, bool):
            raise ConfigError(f"{w}.after_done is a switch: true or false, got {after!r}")
        if after == ("at_s" in c):
            raise ConfigError(f"{w}: give either at_s (s) or after_done = true")
        if after and n == 1:
            raise ConfigError(f"{w}: the first command needs at_s (after_done waits for the one before)")
        r = {
            "command": kind,
            "after_done": after,
            "at_s": None if after else _num(f"{w}.at_s", c["at_s"], COMMAND_FIELDS["at_s"]),
        }
        need = {
            "move_absolute": ("position_mm", "velocity_mm_s", "acceleration_mm_s2"),
            "halt": ("deceleration_mm_s2",),
            "stop": ("deceleration_mm_s2",),
            "release_stop": (),
        }[kind]
        allowed = set(need) | {"deceleration_mm_s2", "jerk_mm_s3"} if kind == "move_absolute" else set(need)
        if kind in ("halt", "stop"):
            allowed.add("jerk_mm_s3")
        for key in COMMAND_FIELDS:
            if key == "at_s" or key not in c:
                continue
            if key not in allowed:
                raise ConfigError(f"{w}: {key} is not a parameter of {kind}")
            r[key] = _num(f"{w}.{key}", c[key], COMMAND_FIELDS[key])
            if COMMAND_FIELDS[key].lo_open and r[key] < layout.MV_LIMIT_MIN:  # the kernel would refuse it
                f = COMMAND_FIELDS[key]
                raise ConfigError(f"{w}.{key} = {c[key]!r} {f.unit} is below the least limit {layout.MV_LIMIT_MIN:g}")
        for key in need:
            if key not in r:
                raise ConfigError(f"{w}: {kind} needs {key} ({COMMAND_FIELDS[key].unit})")
        if kind == "move_absolute":
            r.setdefault("deceleration_mm_s2", r["acceleration_mm_s2"])
            buffered = c.get("buffered", False)
            if not isinstance(buffered, bool):
                raise ConfigError(f"{w}.buffered is a switch: true or false, got {buffered!r}")
            r["buffered"] = buffered
        elif "buffered" in c:
            raise ConfigError(f"{w}: buffered is a parameter of move_absolute only")
        if kind != "release_stop":
            acc = max(r.get("acceleration_mm_s2", 0.0), r["deceleration_mm_s2"])
            r.setdefault("jerk_mm_s3", JERK_DEFAULT_FACTOR * acc)
        order = ("command", "after_done", "at_s", *list(COMMAND_FIELDS)[1:], "buffered")
        out.append({k: r[k] for k in order if k in r})  # one key order, whatever the file's
    return out


def load_commands(path) -> list[dict]:
    """A command script kept apart from the scenario: TOML ([[commands]]) or JSON lines (one table a line)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"--commands {path}: cannot read it ({exc.strerror})") from None
    if p.suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--commands {path}: not valid TOML ({exc})") from None
        return resolve_commands(data.get("commands", []), f"{p.name}: commands")
    items = []
    for n, line in enumerate(text.splitlines(), start=1):
        if line.strip() and not line.lstrip().startswith("#"):
            try:
                items.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ConfigError(f"--commands {path} line {n}: not JSON ({exc.msg})") from None
    return resolve_commands(items, f"{p.name}: commands")


class CommandScript:
    """Gives a resolved script's commands to a controller at their times (a run in chunks). Not RT-safe.

    ``next_tick(tick)``: the tick at which the next command is due, given ``tick`` (the current one):
    at_s -> its tick (round(at_s / dt)), after_done -> the next tick (checked every tick). ``due(ctrl)``
    gives every command due now.
    """

    def __init__(self, commands: list[dict], dt_s: float):
        self.commands = commands
        self.dt_s = dt_s
        self.k = 0  # next command
        self.last_id = 0
        self.ids: list[int] = []

    def next_tick(self, tick: int) -> int | None:
        if self.k >= len(self.commands):
            return None
        c = self.commands[self.k]
        if c["after_done"]:
            return tick
        return max(tick, int(round(c["at_s"] / self.dt_s)))

    def give(self, ctrl, tick: int) -> None:
        """Give every command due at ``tick`` (before that tick's step)."""
        while self.k < len(self.commands):
            c = self.commands[self.k]
            if c["after_done"]:
                st = ctrl.motion
                if st.busy:
                    return
            elif int(round(c["at_s"] / self.dt_s)) > tick:
                return
            self.ids.append(give(ctrl, c))
            self.k += 1


def give(ctrl, c: dict) -> int:
    """Give one resolved command (resolve_commands' dict) to ``ctrl``; the id the call returned."""
    kind = c["command"]
    if kind == "move_absolute":
        return ctrl.move_absolute(
            c["position_mm"],
            c["velocity_mm_s"],
            c["acceleration_mm_s2"],
            c["deceleration_mm_s2"],
            c["jerk_mm_s3"],
            buffered=c["buffered"],
        )
    if kind == "halt":
        return ctrl.halt(c["deceleration_mm_s2"], c["jerk_mm_s3"])
    if kind == "stop":
        return ctrl.stop(c["deceleration_mm_s2"], c["jerk_mm_s3"])
    return ctrl.release_stop()
