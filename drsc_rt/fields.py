"""The schema of a scenario's parameters: a number with its unit and range, a switch, a word. RT-irrelevant.

Every table that a scenario file holds is described with these (plant.model.AXIS_FIELDS,
drsc_rt.config's CONTROLLER_FIELDS and AXIS_FIELDS, drsc_rt.planner's PATH_FIELDS and
MOVE_FIELDS, drsc_rt.learning.LEARNING_FIELDS, drsc_rt.scenario.SCENARIO_FIELDS): the values
are checked when the scenario is resolved (one-line ConfigError naming the key, its unit and
what is allowed), never inside the loop, and ``scenario.dumps`` writes each key's comment from
them. Standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drsc_rt.errors import ConfigError

__all__ = ["Field", "check_value", "Switch", "check_switch", "Choice", "check_choice"]


@dataclass(frozen=True)
class Field:
    """One scenario parameter: default, unit, allowed range, and what it is."""

    default: float
    unit: str
    lo: float
    hi: float
    doc: str
    lo_open: bool = False  # True: the value must be > lo (not >=)


def check_value(table: str, name: str, value, field: Field) -> float:
    """Return ``value`` as float or raise ConfigError naming table, field, unit and range."""
    where = f"{table}.{name}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where} must be a number in {field.unit}, got {value!r}")
    v = float(value)
    low_bad = v <= field.lo if field.lo_open else v < field.lo
    if not math.isfinite(v) or low_bad or v > field.hi:
        lo = f"> {field.lo:g}" if field.lo_open else f">= {field.lo:g}"
        raise ConfigError(
            f"{where} = {value!r} {field.unit} is out of range: allowed {lo} and <= {field.hi:g} {field.unit}"
        )
    return v


@dataclass(frozen=True)
class Switch:
    """An on/off parameter: ``true``/``false`` in a scenario file; 0 and 1 (int or float) still accepted."""

    default: bool
    doc: str
    unit: str = "on/off"


def check_switch(table: str, name: str, value) -> bool:
    """Return ``value`` as bool: true/false, or 0/1 as written by older files; raise ConfigError otherwise."""
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)) and value in (0, 1):
        return bool(value)
    raise ConfigError(f"{table}.{name} is a switch: true or false (0 or 1 accepted), got {value!r}")


@dataclass(frozen=True)
class Choice:
    """A parameter that takes one of a few words (a TOML string)."""

    default: str
    choices: tuple[str, ...]
    doc: str


def check_choice(table: str, name: str, value, f: Choice) -> str:
    if isinstance(value, str) and value in f.choices:
        return value
    raise ConfigError(f"{table}.{name} = {value!r} is not allowed; allowed: {', '.join(f.choices)}")
