"""``drsc export c``: one scenario's controller as a self-contained C99 library in a folder. Not RT-safe.

    resolved = scenario.resolve(scenario.load("path1"))
    summary = export_c(resolved, "out/c", prefix="drsc")    # the --json summary: files, sizes, golden

What the folder holds (``FILES``; the README written into it says the same):

* ``drsc.h``: the public API (prototypes with their contracts, the fault bits with their meaning,
  the reactions, ``DRSC_N_AXES``, ``DRSC_N_SEGMENTS``, ``DRSC_DT_S``, ``DRSC_VERSION``), the
  convenience instance ``drsc_instance``; it includes ``drsc_layout.h``.
* ``drsc_layout.h``, ``drsc_step.c`` and ``drsc_step.h``: byte copies of drsc_rt/export/ (generated from
  drsc_rt.layout and from the kernel): one source for every export, the benchmarks and the Python tests.
* ``drsc_params.c``: the scenario's CTRL_PARAMS, AXIS_PARAMS, segments and rest state as ``const``
  data, every double a C99 hex floating constant (exact), and the instance's functions.
* ``CMakeLists.txt`` (static library, example, ``ctest`` golden), ``cmake/arm-none-eabi.cmake``
  (a toolchain file for a Cortex-M7), ``Makefile`` (lib, example, test).
* ``example/main.c``: a fixed-period POSIX loop with two stub I/O functions.
* ``test/golden_in.csv``, ``test/golden_out.csv``, ``test/test_golden.c`` (and ``test/drsc_fpe.h``, its
  floating-point exception check around every step): a closed-loop run of the
  scenario with the simulated plant (drsc_rt.scenario.simulate), its measured positions replayed
  through a fresh Python controller (the numba kernel), which gives the commands, tau, l and the
  fault bits of every tick; doubles as hex floats (``float.hex``, read back exactly by strtod). The C
  test replays the positions and compares every output as bits.
* ``scenario.toml``: the resolved scenario (``drsc simulate scenario.toml`` runs it).

The fixed files are templates in drsc_rt/export/templates/ with ``@@KEY@@`` placeholders. A scenario
that cannot be exported (more than MAX_AXES axes, more than MAX_SEGMENTS segments, a NaN parameter)
and a bad ``prefix`` raise ExportError, one line. Every file is written atomically (drsc_rt._atomic).
"""

from __future__ import annotations

import copy
import hashlib
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

import drsc_rt
from drsc_rt import _kernels, faults, layout, scenario
from drsc_rt._atomic import atomic_write
from drsc_rt.errors import ExportError  # ExportError: raised here, defined with the other errors
from drsc_rt.export import HEADER_PATH, SOURCE_PATH, header
from drsc_rt.output.files import prepare_output_dir

__all__ = [
    "ExportError",
    "export_c",
    "FILES",
    "MAX_AXES",
    "MAX_SEGMENTS",
    "GOLDEN_MAX_VALUES",
    "c_double",
    "golden_run",
    "replay",
    "commands_csv",
    "check_prefix",
]

TEMPLATES = Path(__file__).with_name("templates")
#: drsc_rt.export.targets: the Cortex-M7 board files (startup.c, link.ld) the export ships in board/cortex-m7/
TARGETS_DIR = Path(__file__).with_name("targets")

#: Most axes exported: the scenario's own bound (one CANopen node each); the instance's state is
#: 144 bytes per axis (drsc_axis_state) plus 120, the parameters 272 bytes per axis in const data.
MAX_AXES = scenario.MAX_AXES
#: Most path segments baked (56 bytes each in const data); a path of moves has two per move.
MAX_SEGMENTS = 4096
#: The golden run is the scenario's whole run (issue 23 item 5: it was cut at 24 000 values, 2666 of
#: 4800 ticks for three axes); ticks x (2 N + 3) values at about 22 bytes each (path1's 3000 ticks x 2
#: axes is 0.4 MB); a run of more values than this (about 90 MB of CSV) is refused in one line.
GOLDEN_MAX_VALUES = 4_000_000
#: --name: a C identifier (the library's and the CMake target's name)
PREFIX_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,31}")

#: every file the folder gets, in the order written (the summary's ``files``)
FILES = (
    "drsc.h",
    "drsc_layout.h",
    "drsc_step.h",
    "drsc_step.c",
    "drsc_params.c",
    "CMakeLists.txt",
    "cmake/arm-none-eabi.cmake",
    "Makefile",
    "example/main.c",
    "test/test_golden.c",
    "test/drsc_fpe.h",
    "test/golden_in.csv",
    "test/golden_out.csv",
    "test/golden_commands.csv",
    "board/cortex-m7/startup.c",
    "board/cortex-m7/link.ld",
    "scenario.toml",
    "README.md",
)
_TEMPLATED = (
    "drsc.h",
    "drsc_params.c",
    "CMakeLists.txt",
    "cmake/arm-none-eabi.cmake",
    "Makefile",
    "example/main.c",
    "test/test_golden.c",
    "README.md",
)


# ---------------------------------------------------------------- C literals


def c_double(v: float) -> str:
    """``v`` as a C99 constant that is exactly ``v``: a hex float (HUGE_VAL for an infinity)."""
    v = float(v)
    if v != v:
        raise ExportError("a parameter is NaN: it cannot be baked as a constant")
    if v in (float("inf"), float("-inf")):
        return "HUGE_VAL" if v > 0 else "(-HUGE_VAL)"
    return v.hex()


def _c_int(v: int) -> str:
    v = int(v)
    return "INT64_MIN" if v == -(2**63) else f"INT64_C({v})"


def _comment_text(s: str, limit: int = 80) -> str:
    """``s`` safe inside a C, CMake, make or markdown comment line: printable ASCII, no ``*/``, one line."""
    out = "".join(ch if " " <= ch <= "~" else "?" for ch in str(s)[:limit])
    return out.replace("*/", "*?").replace("@@", "@?")


def _c_string(s: str, limit: int = 80) -> str:
    """The body of a C string literal holding ``s`` (cut to ``limit`` characters); non-ASCII as octal escapes."""
    out = []
    for byte in str(s)[:limit].encode("utf-8"):
        ch = chr(byte)
        if ch in '"\\?':  # ? too: no trigraphs
            out.append("\\" + ch)
        elif " " <= ch <= "~":
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
    return "".join(out)


def _record(dt: np.dtype, rec, indent: str) -> list[str]:
    """A C designated initializer of one struct record: ``.field = value, /* shortest decimal */``."""
    lines = []
    for name in dt.names:
        value = rec[name]
        if dt.fields[name][0].subdtype is not None:  # a table of doubles: {0} when it is all zero
            body = ", ".join(c_double(v) for v in value) if np.any(value != 0.0) or np.signbit(value).any() else "0"
            lines.append(f"{indent}.{name} = {{{body}}},")
        elif dt.fields[name][0].kind == "f":
            lines.append(f"{indent}.{name} = {c_double(value)}, /* {float(value)!r} */")
        else:
            lines.append(f"{indent}.{name} = {_c_int(value)},")
    return lines


def _double_array(name: str, values, size: str, what: str) -> list[str]:
    body = ", ".join(c_double(v) for v in values)
    shown = ", ".join(repr(float(v)) for v in values[:8]) + (", ..." if len(values) > 8 else "")
    return [f"/* {what}: {shown} */", f"const double {name}[{size}] = {{{body}}};", ""]


def params_data(ctrl, x0: np.ndarray, y0: np.ndarray) -> str:
    """The const data of drsc_params.c: the controller's arrays and the rest state."""
    out = ["const drsc_ctrl_params drsc_scenario_params = {"]
    out += _record(layout.CTRL_PARAMS, ctrl.params[0], "    ")
    out += ["};", "", "const drsc_axis_params drsc_scenario_axis_params[DRSC_N_AXES] = {"]
    for i, rec in enumerate(ctrl.axis_params):
        out.append(f"    {{ /* axis {i + 1} */")
        out += _record(layout.AXIS_PARAMS, rec, "        ")
        out.append("    },")
    out += ["};", "", "const drsc_segment drsc_scenario_segments[DRSC_N_SEGMENTS] = {"]
    for i, rec in enumerate(ctrl.segments):
        out.append(f"    {{ /* segment {i} */")
        out += _record(layout.SEGMENT, rec, "        ")
        out.append("    },")
    out += ["};", ""]
    out += _double_array("drsc_scenario_rest_x_mm", x0, "DRSC_N_AXES", "rest positions, mm: the path's start")
    out += _double_array(
        "drsc_scenario_rest_y_v", y0, "DRSC_N_AXES", "rest commands, V: what held the simulated axes at rest"
    )
    return "\n".join(out).rstrip("\n")


# ---------------------------------------------------------------- fault documentation


def _fault_bits() -> list[tuple[str, int, str]]:
    """(macro, bit, meaning) of every DRSC_FAULT_* of drsc_layout.h, with drsc_rt.faults' text."""
    bits = []
    for macro, value in header.CONSTANTS:
        if macro.startswith("DRSC_FAULT_"):
            bits.append((macro, value, faults.FAULT_TEXT[value]))  # the messages Controller.fault_message shows
    return bits


def _fault_docs() -> str:
    width = max(len(m) for m, _, _ in _fault_bits())
    return "\n".join(f" *   {m:<{width}} {v:>4}  {t}" for m, v, t in _fault_bits())


def _reaction_docs() -> str:
    lines = []
    for macro, value in header.CONSTANTS:
        if macro.startswith("DRSC_REACTION_"):
            lines.append(f" *   {macro:<20} {value}  {faults.REACTION_TEXT[value]}")
    return "\n".join(lines)


def _fault_cases() -> str:
    lines = []
    for macro, _, text in _fault_bits():
        lines.append(f"    case {macro}:")
        lines.append(f'        return "{_c_string(text, 200)}";')
    return "\n".join(lines)


# ---------------------------------------------------------------- the golden run


def golden_ticks(resolved: dict) -> int:
    """Ticks of the golden run: the scenario's whole run; ExportError beyond GOLDEN_MAX_VALUES."""
    sc = resolved["scenario"]
    n_axes = len(resolved["plant"])
    total = max(2, int(round(sc["duration_s"] / sc["dt_s"])))
    values = total * (2 * n_axes + 3)
    if values > GOLDEN_MAX_VALUES:
        raise ExportError(
            f"scenario {_comment_text(sc['name'], 40)}: its golden run is {total} ticks x {n_axes} axes = {values} "
            f"values, more than {GOLDEN_MAX_VALUES}; shorten [scenario] duration_s"
        )
    return total


#: test/golden_commands.csv: every command the golden run gave, in order, each before the step of its tick;
#: ``command`` is DRSC_MV_CMD_* (1 move_absolute, 2 halt, 3 stop, 4 release_stop), ``id`` what the call
#: returned (release_stop: 0), the limits as hex floats (0 where the command has none: NaN and inf as
#: strtod reads them), ``buffered`` 0 or 1
COMMAND_COLUMNS = "tick,command,id,position_mm,velocity_mm_s,acceleration_mm_s2,deceleration_mm_s2,jerk_mm_s3,buffered"
COMMAND_CODES = {
    "move_absolute": layout.MV_CMD_MOVE,
    "halt": layout.MV_CMD_HALT,
    "stop": layout.MV_CMD_STOP,
    "release_stop": layout.MV_CMD_RELEASE,
}
_COMMAND_VALUES = ("position_mm", "velocity_mm_s", "acceleration_mm_s2", "deceleration_mm_s2", "jerk_mm_s3")


class GivenCommand(NamedTuple):
    """A command a golden run gave: before the step of ``tick``; what ``id`` it got; ``refused`` at once
    (its error recorded by the call); for a release_stop, ``ready``: the stop before it done or taken over."""

    tick: int
    command: dict
    id: int
    ready: bool
    refused: bool


def give_command(ctrl, c: dict) -> int:
    """Give one command of a resolved script (or of a fault trace: any double as a limit) to ``ctrl``."""
    from drsc_rt.motion import give

    return give(ctrl, {"buffered": False, **c})


def replay(ctrl, x_mm: np.ndarray, script=None, events=None) -> dict[str, np.ndarray]:
    """``ctrl`` (scenario.build's, at its start) fed every row of ``x_mm`` through its kernel: the golden.

    Before the step of tick k: the ``events`` at k in order (``(k, "reset", (x0, y0))``,
    ``(k, "reset_fault", None)`` or ``(k, "command", dict)``), then the commands ``script`` (a
    drsc_rt.motion.CommandScript) gives at k. Returns ``x_mm``, ``y_v``, ``tau_s``, ``l_s``, ``fault``
    (what the C library must give bit for bit), ``sync_error_mm`` (the sync check's largest pairwise
    difference, which the ST golden also compares) and ``commands``: a GivenCommand of every one given.
    """
    x_mm = np.ascontiguousarray(x_mm, dtype=np.float64)
    ticks, n = x_mm.shape
    out = {"x_mm": x_mm, "y_v": np.zeros((ticks, n)), "tau_s": np.zeros(ticks), "l_s": np.zeros(ticks)}
    out["sync_error_mm"] = np.zeros(ticks)
    out["fault"] = np.zeros(ticks, dtype=np.int64)
    commands: list[GivenCommand] = []
    by_tick: dict[int, list] = {}
    for k, kind, arg in events or ():
        by_tick.setdefault(int(k), []).append((kind, arg))
    y = np.zeros(n)
    state = ctrl.state
    last_stop = [0]

    def given(k: int, c: dict, cmd_id: int, ready: bool) -> None:
        refused = cmd_id > 0 and int(state[0]["mv_error_cmd_id"]) == cmd_id
        commands.append(GivenCommand(k, c, cmd_id, ready, refused))
        if c["command"] == "stop":
            last_stop[0] = cmd_id

    for k in range(ticks):
        # a release_stop's "ready": the stop before it is done or taken over (the ST FB releases only then)
        ready = bool(_kernels.motion_status(state, last_stop[0]) & (layout.MV_STATUS_DONE | layout.MV_STATUS_ABORTED))
        for kind, arg in by_tick.get(k, ()):
            if kind == "reset":
                ctrl.reset(*arg)
            elif kind == "reset_fault":
                ctrl.reset_fault()
            else:
                given(k, arg, give_command(ctrl, arg), ready)
        if script is not None:
            before = len(script.ids)
            script.give(ctrl, k)
            for c, i in zip(script.commands[before:], script.ids[before:], strict=False):  # the ones given
                given(k, c, i, ready)
        out["fault"][k] = ctrl.kernel(*ctrl.arrays, x_mm[k], y)
        out["y_v"][k] = y
        out["tau_s"][k] = state[0]["tau_s"]
        out["l_s"][k] = state[0]["l_s"]
        out["sync_error_mm"][k] = state[0]["sync_error_mm"]
    out["commands"] = commands
    return out


def golden_run(resolved: dict, ticks: int, configure=None) -> dict:
    """The closed loop with the plant for ``ticks``, its positions replayed through a fresh controller.

    Returns ``x_mm`` (ticks, N) fed in and ``y_v`` (ticks, N), ``tau_s``, ``l_s``, ``fault`` (ticks,)
    the numba kernel answered: what the C library must give bit for bit, and ``commands`` (tick,
    command, id, ...: GivenCommand) the scenario's [[commands]] script gave at the ticks the simulation gave them.
    (The replay is what the closed loop computed too; replaying keeps the definition to "these inputs,
    these outputs".) ``configure(controller)`` (a learned table: drsc_rt.learning.Learned.configure) is
    applied to both.
    """
    from drsc_rt.motion import CommandScript

    res = copy.deepcopy(resolved)
    res["scenario"]["duration_s"] = ticks * res["scenario"]["dt_s"]
    result = scenario.simulate(res, configure=configure)
    x_mm = np.ascontiguousarray(result.x_mm[:ticks], dtype=np.float64)
    ctrl, _ = scenario.build(res)  # a fresh controller, reset at the rest state like the run's
    if configure is not None:
        configure(ctrl)
    script = CommandScript(res["commands"], res["scenario"]["dt_s"]) if res.get("commands") else None
    return replay(ctrl, x_mm, script)


def commands_csv(commands) -> str:
    """The text of test/golden_commands.csv (COMMAND_COLUMNS) of replay's GivenCommands."""
    rows = [COMMAND_COLUMNS]
    for k, c, cmd_id, *_ in commands:
        values = ",".join(float(c.get(f, 0.0)).hex() for f in _COMMAND_VALUES)
        rows.append(f"{int(k)},{COMMAND_CODES[c['command']]},{int(cmd_id)},{values},{int(bool(c.get('buffered')))}")
    return "\n".join(rows) + "\n"


def golden_csv(g: dict[str, np.ndarray]) -> tuple[str, str]:
    """The text of golden_in.csv and golden_out.csv: a header, then one row per tick, doubles as hex."""
    n = g["x_mm"].shape[1]
    hx = float.hex
    head_in = ",".join(["tick", *(f"x{i}_mm" for i in range(1, n + 1))])
    head_out = ",".join(["tick", *(f"y{i}_v" for i in range(1, n + 1)), "tau_s", "l_s", "fault"])
    rows_in = [head_in]
    rows_out = [head_out]
    for k in range(len(g["x_mm"])):
        rows_in.append(f"{k}," + ",".join(hx(float(v)) for v in g["x_mm"][k]))
        ys = ",".join(hx(float(v)) for v in g["y_v"][k])
        rows_out.append(f"{k},{ys},{hx(float(g['tau_s'][k]))},{hx(float(g['l_s'][k]))},{int(g['fault'][k])}")
    return "\n".join(rows_in) + "\n", "\n".join(rows_out) + "\n"


# ---------------------------------------------------------------- the folder


def check_prefix(prefix: str) -> str:
    if not PREFIX_RE.fullmatch(prefix or ""):
        shown = repr(prefix[:40]) + ("..." if len(prefix) > 40 else "")
        raise ExportError(
            f"--name {shown} is not a C identifier of at most 32 characters (letters, digits, _; not a digit first)"
        )
    return prefix


def _check_exportable(resolved: dict, ctrl) -> None:
    name = _comment_text(resolved["scenario"]["name"], 40)
    n = ctrl.n_axes
    if n > MAX_AXES:
        raise ExportError(f"scenario {name} has {n} axes; the C export takes at most {MAX_AXES}")
    if len(ctrl.segments) > MAX_SEGMENTS:
        raise ExportError(f"scenario {name} has {len(ctrl.segments)} path segments; at most {MAX_SEGMENTS}")
    for arr in (ctrl.params, ctrl.axis_params, ctrl.segments):
        for field in arr.dtype.names:
            if arr.dtype[field].kind == "f" and np.isnan(arr[field]).any():
                raise ExportError(f"scenario {name}: {field} is NaN; it cannot be baked as a constant")


def learned_summary(learned) -> dict | None:
    """What the export carries of a learning run (None: nothing learned)."""
    if learned.table_mm_s is None and learned.cycles <= 1:
        return None
    out = {"cycles": learned.cycles, "method": "ilc" if learned.table_mm_s is not None else "zone"}
    out["file"] = None if learned.file is None else str(learned.file)
    if learned.table_mm_s is not None:
        out.update({"table_points": int(learned.table_mm_s.shape[1]), "l0_s": learned.l0_s, "dl_s": learned.dl_s})
    else:
        c = learned.resolved["controller"]
        out.update({k: c[k] for k in ("slow_zone_from_mm", "slow_zone_to_mm", "slow_zone_rate")})
    return out


def _render(template: str, values: dict[str, str]) -> str:
    text = (TEMPLATES / template).read_text(encoding="utf-8")
    for key, value in values.items():
        text = text.replace(f"@@{key}@@", value)
    left = re.search(r"@@[A-Z0-9_]+@@", text)
    if left:  # a template and this module disagree: a bug here, not bad input
        raise AssertionError(f"template {template}: {left.group(0)} not filled")
    return text


def export_c(resolved: dict, out_dir: str | Path, *, prefix: str = "drsc", learned_file=None) -> dict:
    """Write the C library of the resolved scenario into ``out_dir``; return the summary (``--json``).

    A scenario that learns ([learning] repeat > 1) is exported as its learned cycle, and
    ``learned_file`` gives a feed-forward table instead (drsc_rt.export.learned): the table is const
    data, ``learned.csv`` beside the files, and the golden run is the learned cycle.
    Raises ExportError (a scenario it cannot export, a bad prefix or table), OutputError (a folder or file
    that cannot be written), ConfigError (the scenario's own checks). Takes about as long as one simulation
    (and the learning's cycles).
    """
    from drsc_rt.export.learned import LEARNED_FILE, learned_setup, table_csv

    check_prefix(prefix)
    ctrl, plant = scenario.build(resolved)
    _check_exportable(resolved, ctrl)
    ticks = golden_ticks(resolved)  # a run too long for a golden is refused before any work
    out = prepare_output_dir(out_dir)  # before the run: a folder that cannot be written is said first
    learned = learned_setup(resolved, learned_file)
    ctrl, plant = scenario.build(learned.resolved)
    learned.configure(ctrl)
    n = ctrl.n_axes
    x0 = np.full(n, resolved["path"]["start_mm"], dtype=np.float64)
    y0 = np.ascontiguousarray(plant.y_rest, dtype=np.float64)
    g = golden_run(learned.resolved, ticks, configure=learned.configure)
    golden_in, golden_out = golden_csv(g)
    toml_text = scenario.dumps(resolved)
    version = drsc_rt.__version__
    major, minor, patch = ([*version.split(".")[:3], "0", "0"])[:3]
    dt = float(ctrl.params[0]["dt_s"])
    mode = layout.MODE_NAMES[int(ctrl.params[0]["mode"])]
    name = resolved["scenario"]["name"]
    values = {
        "SCENARIO": _comment_text(name),
        "SCENARIO_C": _c_string(name),
        "VERSION": version,
        "VERSION_MAJOR": str(int(re.match(r"\d*", major).group(0) or 0)),
        "VERSION_MINOR": str(int(re.match(r"\d*", minor).group(0) or 0)),
        "VERSION_PATCH": str(int(re.match(r"\d*", patch).group(0) or 0)),
        "SHA256": hashlib.sha256(toml_text.encode("utf-8")).hexdigest(),
        "N_AXES": str(n),
        "N_SEGMENTS": str(len(ctrl.segments)),
        "DT_HEX": c_double(dt),
        "DT_REPR": repr(dt),
        "PERIOD_NS": str(max(1, int(round(dt * 1e9)))),
        "MODE": mode,
        "MODE_MACRO": f"DRSC_MODE_{mode.upper().replace('-', '_')}",
        "FAULT_DOCS": _fault_docs(),
        "REACTION_DOCS": _reaction_docs(),
        "FAULT_CASES": _fault_cases(),
        "DATA": params_data(ctrl, x0, y0),
        "PREFIX": prefix,
        "GOLDEN_TICKS": str(ticks),
    }
    contents: dict[str, bytes] = {}
    for rel in _TEMPLATED:
        contents[rel] = _render(rel, values).encode("utf-8")
    contents["drsc_layout.h"] = HEADER_PATH.read_bytes()
    contents["drsc_step.c"] = SOURCE_PATH.read_bytes()
    contents["drsc_step.h"] = SOURCE_PATH.with_suffix(".h").read_bytes()
    contents["test/drsc_fpe.h"] = (TEMPLATES / "test" / "drsc_fpe.h").read_bytes()
    for rel in ("board/cortex-m7/startup.c", "board/cortex-m7/link.ld"):  # the qemu mps2-an500 board's
        contents[rel] = (TARGETS_DIR / Path(rel).name).read_bytes()
    contents["test/golden_in.csv"] = golden_in.encode("ascii")
    contents["test/golden_out.csv"] = golden_out.encode("ascii")
    contents["test/golden_commands.csv"] = commands_csv(g["commands"]).encode("ascii")
    contents["scenario.toml"] = toml_text.encode("utf-8")
    files = list(FILES)
    if learned.table_mm_s is not None:
        contents[LEARNED_FILE] = table_csv(learned.table_mm_s, learned.l0_s, learned.dl_s).encode("ascii")
        files.append(LEARNED_FILE)
    for rel in files:
        path = out / rel
        prepare_output_dir(path.parent)
        with atomic_write(path, "wb") as f:
            f.write(contents[rel])
    fault_or = int(np.bitwise_or.reduce(g["fault"])) if len(g["fault"]) else 0
    return {
        "scenario": name,
        "out": str(out),
        "name": prefix,
        "library": f"lib{prefix}.a",
        "version": version,
        "mode": mode,
        "n_axes": n,
        "n_segments": len(ctrl.segments),
        "dt_s": dt,
        "golden_ticks": ticks,
        "golden_fault": fault_or,
        "golden_fault_message": "; ".join(t for _, v, t in _fault_bits() if fault_or & v) or None,
        "learned": learned_summary(learned),
        "files": {rel: len(contents[rel]) for rel in files},
        "total_bytes": sum(len(v) for v in contents.values()),
        "build": (f"cmake -S {out} -B {out}/build && cmake --build {out}/build && ctest --test-dir {out}/build"),
    }
