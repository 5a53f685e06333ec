"""Scenarios: TOML files holding everything one simulation needs, and their runner.

RT-safety: nothing here is RT-safe; it all runs before a loop starts (load, resolve, check,
build) or after it ends (summary). ``simulate`` hands one run to the RT-safe loop
(drsc_rt.simulation.simulate_loop); a run with learning cycles is drsc_rt.runs'.

Layout of a scenario file (every key has a unit in its name or its comment):

    [scenario]            name, description, duration_s, dt_s, substeps
    [controller]          mode, k, deadband_mm, master_axis, ... (drsc_rt.config)
    [controller.axisN]    inner-loop gains and nominal model of axis N
    [path]                start_mm, start_delay_s
    [[path.move]]         to_mm, duration_s, accel_fraction, dwell_s
    [plant.axisN]         the simulated hardware of axis N (plant.model.AXIS_FIELDS)

The number of axes is the number of ``[plant.axisN]`` tables (2 <= N <=
MAX_AXES = 126, numbered from 1 without gaps). ``resolve`` fills every default, so
``dumps(resolve(...))`` is a complete, explicit file that runs unchanged.
Switches (``gain_schedule``) are TOML booleans; 0 and 1 are accepted too.

Pressures: a unit ``bar gauge`` is above the ambient 1.01325 bar (supply,
tank); ``bar abs`` and names ending in ``_abs`` are absolute, as are the
chamber pressures the simulation records (timeseries.csv ``pa{i}_bar_abs``).

``dumps`` writes through tomlkit, generating the document from the values and
the parameter tables (``Field``: unit, range, meaning), so every key carries
its comment and any string (newlines, quotes) is escaped as TOML requires.

Checked before a run (issue 9, item 6), besides each value's range: the
plant's RK4 step dt_s/substeps against its fastest mode
(plant.model.fastest_rate, RK4_STEP_BOUND), the control period against the
position loop's gain (LOOP_STEP_BOUND), and ``check_memory``: the logs of
the run against half the memory available (drsc_rt.simulation.memory_limit).
A file is at most MAX_FILE_BYTES and nests at most MAX_DEPTH levels.
"""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import tomlkit

from drsc_rt.config import AXIS_FIELDS as CTRL_AXIS_FIELDS
from drsc_rt.config import CONTROLLER_FIELDS, MODES, resolve_controller
from drsc_rt.controller import Controller
from drsc_rt.errors import ConfigError, ScenarioError
from drsc_rt.fields import Choice, Field, Switch, check_value
from drsc_rt.learning import LEARNING_FIELDS, resolve_learning
from drsc_rt.motion import COMMAND_FIELDS, CommandScript, resolve_commands
from drsc_rt.planner import MOVE_FIELDS, PATH_FIELDS, resolve_path
from drsc_rt.simulation import SimResult, check_log_memory, log_bytes_per_sample, run_closed_loop
from drsc_rt.vocabulary import MAX_AXES, SETTLE_TOLERANCE_MM  # the most axes; the settling band, mm
from plant.model import AXIS_FIELDS as PLANT_AXIS_FIELDS
from plant.model import RK4_STEP_BOUND, Plant, axis_params, fastest_rate, resolve_axis

__all__ = [
    "builtin_names",
    "load",
    "resolve",
    "dumps",
    "build",
    "simulate",
    "summary",
    "settle_time",
    "check_memory",
    "MAX_AXES",
    "SETTLE_TOLERANCE_MM",
]

#: Largest scenario file read (a complete 126-axis file is about 0.6 MB).
MAX_FILE_BYTES = 16 * 1024**2
#: Deepest nesting of tables and arrays in a scenario file ([plant.axis1] and [[path.move]] are 2 or 3 deep).
MAX_DEPTH = 8
#: Largest kp_per_s x (gain schedule's top factor) x dt_s accepted, see ``_check_timing``.
LOOP_STEP_BOUND = 1.0
#: The gain schedule multiplies kp by at most this (drsc_rt._kernels._schedule clips omega_p(x)/omega_p(mid) to 2).
SCHEDULE_MAX = 2.0

SCENARIO_FIELDS = {
    "duration_s": Field(3.0, "s", 0.0, 1e5, "simulated time (at least two samples)", True),
    "dt_s": Field(1e-3, "s", 1e-6, 1.0, "control period"),
    "substeps": Field(10, "1", 1, 10000, "RK4 sub-steps of the plant per control period (an integer)"),
    "seed": Field(0, "1", 0, 2**31 - 1, "seed of the sensor-noise generator (an integer)"),
}

# the comments of the [scenario] keys in ``dumps``: the Fields, and a text for the two strings
SCENARIO_NOTES: dict[str, Field | str] = {
    "name": "text: the run's name in summaries and plot titles",
    "description": "text: what the scenario is (`drsc scenario list` shows it)",
    **SCENARIO_FIELDS,
}


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return sorted(p.name[:-5] for p in resources.files("drsc_rt.scenarios").iterdir() if p.name.endswith(".toml"))


def load(name_or_path: str) -> dict:
    """Read a built-in scenario by name, or a TOML file by path; raise ScenarioError."""
    if name_or_path in builtin_names():
        text = resources.files("drsc_rt.scenarios").joinpath(f"{name_or_path}.toml").read_text(encoding="utf-8")
        source = f"built-in scenario {name_or_path!r}"
    else:
        path = Path(name_or_path)
        try:
            if path.is_dir():
                raise ScenarioError(f"scenario {name_or_path!r} is a folder, not a TOML file")
            if not path.is_file():
                raise ScenarioError(
                    f"unknown scenario {name_or_path!r}: not a built-in ({', '.join(builtin_names())}) and no such file"
                )
            if path.stat().st_size > MAX_FILE_BYTES:
                raise ScenarioError(
                    f"{path} has {path.stat().st_size} bytes; a scenario file is at most {MAX_FILE_BYTES} bytes"
                )
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScenarioError(f"cannot read {path}: {exc.strerror or exc}") from None
        except ValueError as exc:  # a NUL in the name; UnicodeDecodeError is a ValueError too
            if isinstance(exc, UnicodeDecodeError):
                raise ScenarioError(f"{path} is not a UTF-8 text file (a scenario is TOML text)") from None
            raise ScenarioError(f"cannot read scenario {name_or_path!r}: {exc}") from None
        source = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source} is not valid TOML: {' '.join(str(exc).split())}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ScenarioError(
            f"{source}: arrays or tables nested too deeply for the TOML parser (a scenario nests at most {MAX_DEPTH})"
        ) from None
    _check_depth(source, data)
    data.setdefault("scenario", {}).setdefault("name", Path(name_or_path).stem)
    return data


def _check_depth(source: str, data: dict) -> None:
    """Refuse tables and arrays nested deeper than MAX_DEPTH (iteratively: no recursion on hostile input)."""
    stack = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(f"{source}: tables or arrays nested deeper than {MAX_DEPTH} levels")
        children = value.values() if isinstance(value, dict) else value
        stack.extend((v, depth + 1) for v in children if isinstance(v, (dict, list)))


def _axis_count(data: dict) -> int:
    plant = data.get("plant")
    if not isinstance(plant, dict) or not plant or not all(isinstance(k, str) for k in plant):
        raise ConfigError("the scenario needs [plant.axis1], [plant.axis2], ... (one table per axis)")
    n = len(plant)
    if n > MAX_AXES:
        raise ConfigError(f"the scenario has {n} axis tables; at most {MAX_AXES} axes (one CANopen drive node each)")
    expected = {f"axis{i}" for i in range(1, n + 1)}
    if set(plant) != expected:
        bad = sorted(set(plant) - expected)
        raise ConfigError(f"plant.{bad[0]}: axis tables must be named axis1 .. axis{n} without gaps")
    if n < 2:
        raise ConfigError("the scenario has 1 axis; DRSC needs at least 2 ([plant.axis1], [plant.axis2])")
    return n


def _table_of(data: dict, key: str) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"[{key}] must be a table, got {type(value).__name__}")
    return value


def _scenario_table(table: dict) -> dict:
    unknown = sorted(set(table) - set(SCENARIO_FIELDS) - {"name", "description"})
    if unknown:
        raise ConfigError(
            f"scenario: unknown key {unknown[0]!r}; allowed: name, description, {', '.join(SCENARIO_FIELDS)}"
        )
    out = {}
    for key in ("name", "description"):
        value = table.get(key, "scenario" if key == "name" else "")
        if not isinstance(value, str):
            raise ConfigError(f"scenario.{key} must be a string, got {value!r}")
        out[key] = value
    for key, f in SCENARIO_FIELDS.items():
        out[key] = check_value("scenario", key, table.get(key, f.default), f)
    for key in ("substeps", "seed"):
        if not float(out[key]).is_integer():
            raise ConfigError(f"scenario.{key} = {out[key]!r} must be an integer")
        out[key] = int(out[key])
    if out["duration_s"] < 2 * out["dt_s"]:
        raise ConfigError(f"scenario.duration_s = {out['duration_s']:g} s must cover at least two periods of dt_s")
    return out


def resolve(data: dict) -> dict:
    """Validate a scenario and return it complete (every default explicit)."""
    unknown = sorted(set(data) - {"scenario", "controller", "path", "plant", "learning", "commands"})
    if unknown:
        raise ConfigError(
            f"unknown table [{unknown[0]}]; allowed: scenario, controller, path, plant, learning, commands"
        )
    n = _axis_count(data)
    plant = {}
    for i in range(1, n + 1):
        table = data["plant"][f"axis{i}"]
        if not isinstance(table, dict):
            raise ConfigError(f"[plant.axis{i}] must be a table, got {type(table).__name__}")
        plant[f"axis{i}"] = resolve_axis(f"plant.axis{i}", table)
    out = {
        "scenario": _scenario_table(_table_of(data, "scenario")),
        "controller": resolve_controller(_table_of(data, "controller"), n),
        "path": resolve_path(_table_of(data, "path")),
        "plant": plant,
        "learning": resolve_learning(_table_of(data, "learning")),
    }
    if "commands" in data:  # a command script (drsc_rt.motion): given at run time, after the path's start
        out["commands"] = resolve_commands(data["commands"])
    _check_path_in_stroke(out)
    _check_timing(out)
    return out


def _check_timing(resolved: dict) -> None:
    """Refuse a plant step the RK4 integrator cannot follow, and a control period the position loop cannot.

    Plant: h = dt_s / substeps against the fastest linear mode of each
    axis, omega_max (plant.model.fastest_rate: the hydraulic natural
    frequency of eq. 11 at the stroke end, the valve's omega_v, ...):
    h * omega_max <= RK4_STEP_BOUND (1.0; why there). Without it a too-long
    step or a tiny mass makes the pressures NaN, reported as a sync error.

    Controller: the valve and the hydraulic resonance need not be sampled
    by the controller (the plant integrates them in sub-steps, the y_hat
    model is an exact zero-order-hold discretisation), but the position
    loop must be: on an integrating axis (velocity proportional to the
    command) a sampled P loop has its pole at 1 - kp dt, which alternates
    from kp dt = 1 and is unstable from 2 (path1 holds at dt_s = 80 ms,
    kp dt = 2.0, and fails at 100 ms). So kp_per_s x SCHEDULE_MAX (the gain
    schedule's top factor, if on) x dt_s <= LOOP_STEP_BOUND = 1.0, which
    leaves a factor 2 for the integral action and the valve's lag; path1:
    25/s x 2 x 1 ms = 0.05.
    """
    sc = resolved["scenario"]
    dt, substeps = sc["dt_s"], sc["substeps"]
    h = dt / substeps
    worst = max(
        ((*fastest_rate(axis_params(key, table)), key) for key, table in resolved["plant"].items()),
        key=lambda item: item[0],
    )
    omega, what, key = worst
    if h * omega > RK4_STEP_BOUND:
        need = math.ceil(dt * omega / RK4_STEP_BOUND)
        top = int(SCENARIO_FIELDS["substeps"].hi)
        smallest_dt = top * RK4_STEP_BOUND / omega
        if need <= top:
            way = f"use substeps >= {need} or a smaller dt_s"
        elif smallest_dt >= SCENARIO_FIELDS["dt_s"].lo:
            way = f"use dt_s <= {smallest_dt:.3g} s with substeps = {top}, or check those values"
        else:
            way = "no allowed dt_s and substeps integrate that: check those values"
        raise ConfigError(
            f"scenario.dt_s = {dt:g} s / substeps = {substeps} is an RK4 step of {h:.3g} s, too long for plant.{key}'s "
            f"{what} of {omega:.4g}/s: h x omega = {h * omega:.3g} > {RK4_STEP_BOUND:g} "
            f"(the integration goes wrong, then NaN); {way}"
        )
    for key in _axis_keys(resolved["controller"]):
        ax = resolved["controller"][key]
        kp = ax["kp_per_s"] * (SCHEDULE_MAX if ax["gain_schedule"] else 1.0)
        if kp * dt > LOOP_STEP_BOUND:
            schedule = f" x {SCHEDULE_MAX:g} (gain schedule's top)" if ax["gain_schedule"] else ""
            raise ConfigError(
                f"scenario.dt_s = {dt:g} s is too slow for controller.{key}'s position loop: kp_per_s "
                f"{ax['kp_per_s']:g}/s{schedule} x dt_s = {kp * dt:.3g} > {LOOP_STEP_BOUND:g} (a sampled loop "
                f"oscillates from 1 and is unstable from 2); use dt_s <= {LOOP_STEP_BOUND / kp:.3g} s "
                "or a lower kp_per_s"
            )


def check_memory(resolved: dict, *, outputs: bool = False) -> None:
    """Refuse (one-line ConfigError) a run whose logs would not fit in memory; ``outputs``: with timeseries.csv."""
    sc = resolved["scenario"]
    n_axes = len(resolved["plant"])
    check_log_memory(
        int(round(sc["duration_s"] / sc["dt_s"])),
        n_axes,
        log_bytes_per_sample(n_axes, outputs=outputs),
        sc["dt_s"],
        what=f"scenario {sc['name']!r}",
    )


def _check_path_in_stroke(resolved: dict) -> None:
    """Every point of the path must lie inside every axis's stroke (plant and controller)."""
    points = [resolved["path"]["start_mm"]] + [m["to_mm"] for m in resolved["path"]["move"]]
    for key, table in resolved["plant"].items():
        half = 0.5 * min(table["stroke_mm"], resolved["controller"][key]["stroke_mm"])
        for x in points:
            if not -half <= x <= half:
                raise ConfigError(
                    f"path position {x:g} mm lies outside the stroke of {key} (allowed -{half:g} to +{half:g} mm)"
                )


def _bound(v: float) -> str:
    """A range bound as a reader writes it: 100000, 1e6, 2147483647, 1e-6, 0.5."""
    if float(v).is_integer():
        text = str(int(v))
        return f"1e{len(text) - 1}" if len(text) > 6 and text.rstrip("0") == "1" else text
    return f"{v:g}".replace("e-0", "e-")


def _range(f: Field) -> str:
    """``[lo, hi]``, with ``(`` where the low bound is excluded."""
    return f"{'(' if f.lo_open else '['}{_bound(f.lo)}, {_bound(f.hi)}]"


def _note(f: Field | Switch | Choice | str) -> str:
    """The comment of one key: unit, allowed range, meaning (or a plain text for keys without a Field)."""
    if isinstance(f, str):
        return f
    if isinstance(f, Switch):
        return f"{f.unit}: {f.doc}"
    if isinstance(f, Choice):
        return f"{' | '.join(f.choices)}: {f.doc}"
    return f"{f.unit}, {_range(f)}: {f.doc}"


def _value(value, note: str):
    item = tomlkit.item(value)
    item.comment(note)
    item.trivia.comment_ws = "  "  # two spaces before the comment, as in Python
    return item


def _toml_table(intro: str, values: dict, notes: dict):
    """A tomlkit table of the scalar keys of ``values`` (in their order), each with its comment."""
    table = tomlkit.table()
    table.add(tomlkit.comment(intro))
    for key, value in values.items():
        if isinstance(value, (dict, list)):
            continue
        if key in notes:
            table.add(key, _value(value, _note(notes[key])))
        else:  # not a parameter (resolve would refuse it): written as given, without a comment
            table.add(key, value)
    return table


def _axis_keys(table: dict) -> list[str]:
    return sorted((k for k in table if k.startswith("axis")), key=lambda k: int(k[4:]))


HEADER = (
    "drsc_rt scenario: every parameter explicit; runs with `drsc simulate FILE`",
    "Each comment: unit, [allowed range] (a parenthesis excludes that bound): meaning.",
    "Pressures: `bar gauge` is above the 1.01325 bar ambient, `bar abs` absolute (as the CSV's pa/pb);",
    "plain `bar` is a pressure difference or a modulus.",
)


def dumps(resolved: dict) -> str:
    """A resolved scenario as TOML text: one parameter per line, each with its unit, range and meaning.

    Written with tomlkit from the values alone (no comment of the file it was
    read from survives), so ``dumps(resolve(tomllib.loads(dumps(r)))) == dumps(r)``:
    showing a shown file changes no byte. Switches are ``true``/``false``,
    counts and axis numbers integers, every other number a float.
    """
    doc = tomlkit.document()
    for line in HEADER:
        doc.add(tomlkit.comment(line))
    doc.add(tomlkit.nl())
    sc = resolved["scenario"]
    doc.add("scenario", _toml_table("the run: simulated time, control period, plant integration", sc, SCENARIO_NOTES))

    ctrl = resolved["controller"]
    axes = _axis_keys(ctrl)
    notes = {
        "mode": f"{' | '.join(MODES)}: how the axes are kept together",
        "master_axis": f"1 to {len(axes)}: the axis the others follow in master-slave",
        **CONTROLLER_FIELDS,
    }
    table = _toml_table("the outer loop, one for all axes (drsc_rt.config)", ctrl, notes)
    for key in axes:
        intro = f"{key} as the controller knows it: inner-loop gains and the nominal model"
        table.add(key, _toml_table(intro, ctrl[key], CTRL_AXIS_FIELDS))
    doc.add("controller", table)

    path = resolved["path"]
    table = _toml_table(
        "the reference x_ref(l) every axis tracks: at rest at start_mm, then each move", path, PATH_FIELDS
    )
    moves = tomlkit.aot()
    for n, mv in enumerate(path["move"], start=1):
        moves.append(_toml_table(f"move {n}: rest to rest, then dwell_s at rest", mv, MOVE_FIELDS))
    table.add("move", moves)
    doc.add("path", table)

    plant = tomlkit.table(is_super_table=True)
    for key in _axis_keys(resolved["plant"]):
        plant.add(
            key, _toml_table(f"{key}: the simulated hardware (plant.model)", resolved["plant"][key], PLANT_AXIS_FIELDS)
        )
    doc.add("plant", plant)
    if "learning" in resolved:
        doc.add(
            "learning",
            _toml_table(
                "repeated cycles: the look-ahead zone learned after each (drsc_rt.learning)",
                resolved["learning"],
                LEARNING_FIELDS,
            ),
        )
    if "commands" in resolved:
        cmds = tomlkit.aot()
        for n, c in enumerate(resolved["commands"], start=1):
            shown = {k: v for k, v in c.items() if v is not None and not (k == "after_done" and not v)}
            notes = {
                "command": "move_absolute | halt | stop | release_stop (drsc_rt.motion)",
                "after_done": "true: given when the command before it is done, aborted or refused",
                "buffered": "move_absolute: true = start when the motion before it is done (queued)",
                **COMMAND_FIELDS,
            }
            cmds.append(_toml_table(f"command {n}", shown, notes))
        doc.add("commands", cmds)
    return tomlkit.dumps(doc)


def build(resolved: dict) -> tuple[Controller, Plant]:
    """Controller and plant of a resolved scenario, both reset to the same rest state."""
    n = len(resolved["plant"])
    sc = resolved["scenario"]
    ctrl = Controller(resolved["controller"], resolved["path"], n_axes=n, dt_s=sc["dt_s"])
    params = [axis_params(f"plant.axis{i}", resolved["plant"][f"axis{i}"]) for i in range(1, n + 1)]
    x0 = np.full(n, resolved["path"]["start_mm"])
    plant = Plant(params, x0, substeps=sc["substeps"], seed=sc["seed"])
    ctrl.reset(x0, plant.y_rest)
    return ctrl, plant


def apply_overrides(data: dict, **overrides) -> dict:
    """Return a copy of raw scenario data with CLI-style overrides applied (None = keep)."""
    out = copy.deepcopy(data)
    ctrl = dict(out.get("controller", {}))
    sc = dict(out.get("scenario", {}))
    for key, target, name in (
        ("controller", ctrl, "mode"),
        ("k", ctrl, "k"),
        ("deadband_mm", ctrl, "deadband_mm"),
        ("master", ctrl, "master_axis"),
        ("chi_filter_s", ctrl, "chi_filter_s"),
        ("duration_s", sc, "duration_s"),
    ):
        if overrides.get(key) is not None:
            target[name] = overrides[key]
    out["controller"] = ctrl
    out["scenario"] = sc
    return out


def simulate(resolved: dict, *, memory_checked: bool = False, configure=None) -> SimResult:
    """Run a resolved scenario; ``result.meta`` holds the resolved scenario.

    ``memory_checked``: the caller has run ``check_memory`` for this run
    already (a study's worker checks once per batch, not per run).
    ``configure(controller)``: called on the built controller before the
    run, for what a scenario table does not hold (a learned feed-forward).
    """
    if not memory_checked:
        check_memory(resolved)
    ctrl, plant = build(resolved)
    if configure is not None:
        configure(ctrl)
    sc = resolved["scenario"]
    script = CommandScript(resolved["commands"], sc["dt_s"]) if resolved.get("commands") else None
    result = run_closed_loop(ctrl, plant, sc["duration_s"], sc["substeps"], script)
    result.meta = resolved
    return result


def settle_time(t_s: np.ndarray, x_mm: np.ndarray, target_mm: float, tolerance_mm: float) -> float | None:
    """The first sample time from which every axis stays within ``tolerance_mm`` of ``target_mm``, s; or None.

    ``x_mm`` is (n,) or (n, N): the time is when the last axis enters the
    band |x_i - target| <= tolerance and never leaves it again before the end
    of the run. None when the last sample is outside the band (the run ends
    before the axes settle: too short, stalled, or faulted), or a sample is
    NaN there. Not RT-safe.
    """
    x = np.asarray(x_mm, dtype=float).reshape(len(t_s), -1)
    inside = np.all(np.abs(x - target_mm) <= tolerance_mm, axis=1)  # NaN compares False: outside
    if len(inside) == 0 or not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return float(t_s[outside[-1] + 1]) if len(outside) else float(t_s[0])


def _samples_s(span_s: float, dt_s: float) -> float:
    """A span between two sample times as the nearest double of its whole number of samples: n / rate where
    the rate is a whole number of hertz (2147 samples at 1 kHz: 2.147, not the difference 2.1470000000000002)."""
    n = round(span_s / dt_s)
    rate_hz = 1.0 / dt_s
    return n / round(rate_hz) if abs(rate_hz - round(rate_hz)) < 1e-9 * rate_hz else n * dt_s


def summary(result: SimResult, *, settle_tolerance_mm: float = SETTLE_TOLERANCE_MM) -> dict:
    """The summary keys of ``drsc simulate --json`` for one run.

    ``settle_time_s``: ``settle_time`` of the measured positions, the time
    at which the last axis enters and stays within ``settle_tolerance_mm``
    of the final target; ``added_time_s``: that minus the same time for the
    undelayed reference x_ref(t), i.e. what the controller adds to the move
    (DRSC: about the final delay tau plus the axes' settling after the
    delayed reference arrives; master/slave and independent axes: their
    settling lag). Both None when the axes do not settle before the run
    ends; ``added_time_s`` also when x_ref(t) itself has not (a run shorter
    than its path). README "Outputs" defines them too.
    """
    resolved = result.meta
    ctrl = result.controller
    n_tail = max(1, int(round(0.1 / ctrl.dt_s)))  # last 100 ms
    tau = result.tau_s
    n_tail = min(n_tail, len(tau) - 1)  # shorter runs: over the whole run
    rate = float((tau[-1] - tau[-1 - n_tail]) / (n_tail * ctrl.dt_s))
    mode = resolved["controller"]["mode"]
    target = float(ctrl.params[0]["x_final_mm"])
    if int(ctrl.state[0]["mv_mode"]) != 0:  # a command script took over: the last profile's target
        target = float(ctrl.state[0]["mv_target_mm"])
    settle = settle_time(result.t_s, result.x_mm, target, settle_tolerance_mm)
    settle_ref = settle_time(result.t_s, result.x_ref_undelayed_mm, target, settle_tolerance_mm)
    if settle is not None:  # the sample's time written as its sample count: 2.639, not 2.6390000000000002
        settle = _samples_s(settle - float(result.t_s[0]), ctrl.dt_s) + float(result.t_s[0])
    return {
        "scenario": resolved["scenario"]["name"],
        "controller": mode,
        "k": resolved["controller"]["k"] if mode == "drsc" else None,
        "master_axis": resolved["controller"]["master_axis"] if mode == "master-slave" else None,
        "deadband_mm": resolved["controller"]["deadband_mm"] if mode == "drsc" else None,
        "duration_s": resolved["scenario"]["duration_s"],
        "max_sync_error_mm": float(result.sync_error_mm.max()),
        "final_sync_error_mm": float(result.sync_error_mm[-1]),
        "final_delay_s": float(tau[-1]),
        "final_delay_rate": rate,
        "final_positions_mm": [float(v) for v in result.x_mm[-1]],
        "target_mm": target,
        "max_abs_command_v": float(np.abs(result.command_v).max()),
        "settle_time_s": settle,
        "added_time_s": None if settle is None or settle_ref is None else _samples_s(settle - settle_ref, ctrl.dt_s),
        "fault": ctrl.fault_message,
        "reaction": ctrl.reaction,
        "warning": ctrl.warning_message,
    }
