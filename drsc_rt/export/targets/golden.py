"""The golden data of an exported C library as C source, and a stand-in export until the bundle exists.

* ``read_golden(dir)``: the golden run of an exported folder (``test/golden_in.csv`` and
  ``test/golden_out.csv``: one row per tick, hex-float text), as arrays.
  The run starts from the exported rest state (drsc_scenario_rest_x_mm/_y_v of drsc_params.c).
* ``golden_c(golden)``: the same as a C99 translation unit (``golden_data.c``) for targets without a
  file system: every double written as a C99 hex-float literal, which the host compiler converts
  exactly, so the data on the target are the golden bits and no target-side parser (newlib's
  strtod of hex floats) is part of what is being proven.
* ``standin_export(dir, scenario)``: what ``drsc export c`` writes, only as much as the targets need
  (drsc.h with the ``drsc_instance`` API, drsc_step.c, drsc_layout.h, drsc_params.c, the golden
  CSVs), for use before ``drsc_rt.export.bundle`` exists. The golden is made as issue 10 says the
  bundle makes it: the scenario's closed-loop run with the plant gives the positions; a fresh
  controller reset at rest replays them through the numba kernel, whose commands, tau, l and fault
  bits per tick are the expected outputs.
"""

from __future__ import annotations

import csv
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Golden", "read_golden", "golden_c", "standin_export", "write_golden"]


@dataclass
class Golden:
    x: np.ndarray  # (n, N) mm: positions in, per tick
    y: np.ndarray  # (n, N) V: commands out
    tau: np.ndarray  # (n,) s
    l: np.ndarray  # (n,) s  # noqa: E741
    fault: np.ndarray  # (n,) int64
    x0: np.ndarray | None = None  # (N,) mm: the rest state the run starts from (drsc_scenario_rest_x_mm)
    y0: np.ndarray | None = None  # (N,) V: (drsc_scenario_rest_y_v)
    #: (r, 2) int64: before the step of tick resets[j, 0], RESET_REST (drsc_instance_reset at the rest
    #: state) or RESET_FAULT (drsc_instance_reset_fault); test/golden_resets.csv, compiled-in runs only
    resets: np.ndarray | None = None
    #: (c, 4) int64 tick, DRSC_MV_CMD_*, id, buffered and (c, 5) float64 position, velocity, acceleration,
    #: deceleration, jerk: the motion commands given before the step of their tick (test/golden_commands.csv)
    commands: np.ndarray | None = None
    command_values: np.ndarray | None = None

    @property
    def n_ticks(self) -> int:
        return self.x.shape[0]

    @property
    def n_axes(self) -> int:
        return self.x.shape[1]


def _num(text: str) -> float:
    text = text.strip()
    try:
        return float.fromhex(text)
    except ValueError:
        return float(text)


def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].lstrip().startswith("#")]
    return [h.strip() for h in rows[0]], rows[1:]


def _columns(header: list[str], rows: list[list[str]], prefix: str) -> np.ndarray:
    """The columns whose names start with ``prefix`` followed by an axis number, in axis order."""
    idx = [i for i, h in enumerate(header) if h.startswith(prefix) and h[len(prefix) :][:1].isdigit()]
    return np.array([[_num(r[i]) for i in idx] for r in rows], dtype=np.float64).reshape(len(rows), len(idx))


def _column(header: list[str], rows: list[list[str]], *names: str) -> np.ndarray:
    for name in names:
        if name in header:
            i = header.index(name)
            return np.array([_num(r[i]) for r in rows])
    raise ValueError(f"golden CSV has none of the columns {names} (header: {','.join(header)})")


RESET_REST = 1
RESET_FAULT = 2


def read_golden(folder: str | Path) -> Golden:
    """The golden run of an exported folder (test/golden_in.csv, test/golden_out.csv, and
    test/golden_resets.csv if there is one: tick,kind rows, kind 1 = reset at rest, 2 = reset_fault)."""
    test = Path(folder) / "test"
    hin, rin = _read_csv(test / "golden_in.csv")
    hout, rout = _read_csv(test / "golden_out.csv")
    x = _columns(hin, rin, "x")
    y = _columns(hout, rout, "y")
    if "fault" not in hout:
        raise ValueError(f"{test}: golden_out.csv has no fault column (header: {','.join(hout)})")
    col = hout.index("fault")  # decimal integers: _num would read "32" as the hex float 0x32 = 50
    fault = np.array([int(r[col]) for r in rout], dtype=np.int64)
    if x.shape[0] != y.shape[0] or x.shape[1] != y.shape[1] or x.shape[1] == 0:
        raise ValueError(f"{test}: golden_in.csv has {x.shape}, golden_out.csv {y.shape} (ticks, axes)")
    resets = None
    if (test / "golden_resets.csv").is_file():
        _, rr = _read_csv(test / "golden_resets.csv")
        resets = np.array([[int(r[0]), int(r[1])] for r in rr], dtype=np.int64).reshape(-1, 2)
    g = Golden(x, y, _column(hout, rout, "tau_s", "tau"), _column(hout, rout, "l_s", "l"), fault)
    g.resets = resets
    if (test / "golden_commands.csv").is_file():
        _, rc = _read_csv(test / "golden_commands.csv")
        g.commands = np.array([[int(r[0]), int(r[1]), int(r[2]), int(r[8])] for r in rc], dtype=np.int64)
        g.commands = g.commands.reshape(-1, 4)
        g.command_values = np.array([[_num(v) for v in r[3:8]] for r in rc], dtype=np.float64).reshape(-1, 5)
    return g


def _hex(v: float) -> str:
    v = float(v)
    if v != v or v in (float("inf"), float("-inf")):
        raise ValueError("the golden data must be finite to be written as C literals")
    return v.hex()


def _c_value(v: float) -> str:
    """A C99 constant of exactly ``v``: a hex float, INFINITY, or NAN (the default quiet NaN, either
    sign: the fault traces' positions; another NaN payload has no portable literal and is refused)."""
    v = float(v)
    neg = "-" if np.signbit(v) else ""
    if v != v:
        (bits,) = np.array([v]).view(np.uint64)
        if int(bits) & ~(1 << 63) != 0x7FF8000000000000:
            raise ValueError(f"NaN 0x{int(bits):016x}: only the default quiet NaN has a C literal (NAN)")
        return f"({neg}NAN)"
    if v in (float("inf"), float("-inf")):
        return f"({neg}INFINITY)"
    return v.hex()


def _array(name: str, values, per_line: int = 4) -> str:
    vals = [_c_value(v) for v in np.asarray(values, dtype=np.float64).ravel()]
    lines = [", ".join(vals[i : i + per_line]) for i in range(0, len(vals), per_line)]
    return f"const double {name}[] = {{\n    " + ",\n    ".join(lines) + "\n};\n"


def golden_c(g: Golden) -> str:
    """C99 source of the golden data (see golden_data.h for the names)."""
    faults = ", ".join(f"INT64_C({int(v)})" for v in g.fault)
    resets = g.resets if g.resets is not None and len(g.resets) else np.array([[-1, 0]])  # C has no empty array
    n_resets = 0 if g.resets is None else len(g.resets)
    return (
        "/* golden_data.c: GENERATED by drsc_rt.export.targets from test/golden_in.csv and test/golden_out.csv;\n"
        " * every double as a C99 hex-float literal (exact), NAN or INFINITY. */\n"
        '#include <math.h>\n#include <stdint.h>\n#include "golden_data.h"\n\n'
        f"const int golden_n_ticks = {g.n_ticks};\nconst int golden_n_axes = {g.n_axes};\n"
        + _array("golden_x", g.x)
        + _array("golden_y", g.y)
        + _array("golden_tau", g.tau)
        + _array("golden_l", g.l)
        + f"const int64_t golden_fault[] = {{{faults}}};\n"
        + f"const int golden_n_resets = {n_resets};\n"
        + f"const int golden_reset_tick[] = {{{', '.join(str(int(r[0])) for r in resets)}}};\n"
        + f"const int golden_reset_kind[] = {{{', '.join(str(int(r[1])) for r in resets)}}};\n"
        + _commands_c(g)
    )


def _commands_c(g: Golden) -> str:
    """golden_n_commands, golden_cmd (tick, kind, id, buffered per command) and golden_cmd_value (5 each)."""
    n = 0 if g.commands is None else len(g.commands)
    cmds = g.commands if n else np.array([[-1, 0, 0, 0]])  # C has no empty array
    vals = g.command_values if n else np.zeros((1, 5))
    rows = ",\n    ".join("{" + ", ".join(f"INT64_C({int(v)})" for v in r) + "}" for r in cmds)
    return (
        f"const int golden_n_commands = {n};\n"
        + f"const int64_t golden_cmd[][4] = {{\n    {rows}\n}};\n"
        + _array("golden_cmd_value", vals, per_line=5)
    )


def write_golden(folder: Path, g: Golden) -> None:
    """test/golden_in.csv and test/golden_out.csv in hex-float text (the columns of drsc export c)."""
    test = folder / "test"
    test.mkdir(parents=True, exist_ok=True)
    n = g.n_axes
    with open(test / "golden_in.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["tick", *[f"x{i + 1}_mm" for i in range(n)]])
        for k in range(g.n_ticks):
            w.writerow([k, *[_hex(v) for v in g.x[k]]])
    with open(test / "golden_out.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["tick", *[f"y{i + 1}_v" for i in range(n)], "tau_s", "l_s", "fault"])
        for k in range(g.n_ticks):
            w.writerow([k, *[_hex(v) for v in g.y[k]], _hex(g.tau[k]), _hex(g.l[k]), int(g.fault[k])])


def _bytes_c(name: str, arr: np.ndarray) -> str:
    data = arr.tobytes()
    body = ",\n    ".join(", ".join(f"0x{b:02x}" for b in data[i : i + 16]) for i in range(0, len(data), 16))
    return f"static const unsigned char {name}[{len(data)}] = {{\n    {body}\n}};\n"


_STANDIN_H = """\
/* drsc.h: STAND-IN written by drsc_rt.export.targets.golden until `drsc export c` exists:
 * only the drsc_instance API the target tests use. */
#ifndef DRSC_H
#define DRSC_H
#include <stdint.h>
#include "drsc_layout.h"

#define DRSC_N_AXES {n}
#define DRSC_N_SEGMENTS {nseg}

int64_t drsc_step(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap,
                  const drsc_segment *seg, int64_t n_seg, drsc_ctrl_state *state, drsc_axis_state *ax,
                  int64_t n_ax, const double *x_meas, int64_t n_x, double *y_cmd, int64_t n_y);
void drsc_reset(const drsc_ctrl_params *params, const drsc_axis_params *ap, drsc_ctrl_state *state,
                drsc_axis_state *ax, const double *x_meas, const double *y0);

typedef struct drsc_instance {{
    drsc_ctrl_params params;
    drsc_axis_params axis_params[DRSC_N_AXES];
    drsc_segment segments[DRSC_N_SEGMENTS];
    drsc_ctrl_state state;
    drsc_axis_state axis_state[DRSC_N_AXES];
}} drsc_instance;

void drsc_instance_init(drsc_instance *c);
void drsc_instance_reset(drsc_instance *c, const double *x0_mm, const double *y0_v);
void drsc_instance_reset_fault(drsc_instance *c);
int64_t drsc_instance_step(drsc_instance *c, const double *x_mm, double *y_v);
void drsc_reset_fault(const drsc_ctrl_params *params, drsc_ctrl_state *state, drsc_axis_state *ax, int64_t n_ax);
extern const double drsc_scenario_rest_x_mm[DRSC_N_AXES];
extern const double drsc_scenario_rest_y_v[DRSC_N_AXES];
#endif
"""

_STANDIN_C = """\
/* drsc_params.c: STAND-IN written by drsc_rt.export.targets.golden until `drsc export c` exists:
 * the scenario's parameter structs as their bytes (little-endian, the layout of drsc_layout.h,
 * whose compile-time checks hold on every target tested), copied into the instance at init. */
#include <string.h>
#include "drsc.h"

{blobs}
const double drsc_scenario_rest_x_mm[DRSC_N_AXES] = {{{x0}}};
const double drsc_scenario_rest_y_v[DRSC_N_AXES] = {{{y0}}};

void drsc_instance_init(drsc_instance *c)
{{
    memcpy(&c->params, drsc_params_bytes, sizeof c->params);
    memcpy(c->axis_params, drsc_axis_params_bytes, sizeof c->axis_params);
    memcpy(c->segments, drsc_segments_bytes, sizeof c->segments);
    memset(&c->state, 0, sizeof c->state);
    memset(c->axis_state, 0, sizeof c->axis_state);
    drsc_reset(&c->params, c->axis_params, &c->state, c->axis_state, drsc_scenario_rest_x_mm, drsc_scenario_rest_y_v);
}}

void drsc_instance_reset(drsc_instance *c, const double *x0_mm, const double *y0_v)
{{
    drsc_reset(&c->params, c->axis_params, &c->state, c->axis_state, x0_mm, y0_v);
}}

void drsc_instance_reset_fault(drsc_instance *c)
{{
    drsc_reset_fault(&c->params, &c->state, c->axis_state, DRSC_N_AXES);
}}

int64_t drsc_instance_step(drsc_instance *c, const double *x_mm, double *y_v)
{{
    return drsc_step(&c->params, c->axis_params, DRSC_N_AXES, c->segments, DRSC_N_SEGMENTS, &c->state,
                     c->axis_state, DRSC_N_AXES, x_mm, DRSC_N_AXES, y_v, DRSC_N_AXES);
}}
"""


def make_golden(scenario: str = "path1") -> tuple[Golden, tuple]:
    """The golden run of a scenario (see the module docstring) and the fresh controller's arrays."""
    from drsc_rt import _kernels
    from drsc_rt import scenario as S
    from drsc_rt.controller import Controller

    resolved = S.resolve(S.load(scenario))
    result = S.simulate(resolved)
    n = len(resolved["plant"])
    x0 = np.full(n, resolved["path"]["start_mm"])
    y0 = result.plant.y_rest.copy()
    x_meas = np.ascontiguousarray(result.x_mm)
    ctrl = Controller(resolved["controller"], resolved["path"], n_axes=n, dt_s=resolved["scenario"]["dt_s"])
    ctrl.reset(x0, y0)
    params, ap, seg = (a.copy() for a in ctrl.arrays[:3])  # before any step: what drsc_params.c bakes
    arrays = ctrl.arrays
    state = arrays[3]
    ticks = x_meas.shape[0]
    y_out = np.zeros((ticks, n))
    tau, l_s, fault = np.zeros(ticks), np.zeros(ticks), np.zeros(ticks, dtype=np.int64)
    y = np.zeros(n)
    for k in range(ticks):
        fault[k] = _kernels.step(*arrays, np.ascontiguousarray(x_meas[k]), y)
        y_out[k] = y
        tau[k] = state[0]["tau_s"]
        l_s[k] = state[0]["l_s"]
    return Golden(x_meas, y_out, tau, l_s, fault, x0, y0), (params, ap, seg)


def standin_export(folder: str | Path, scenario: str = "path1") -> Path:
    """Write the stand-in export of ``scenario`` into ``folder`` (see the module docstring)."""
    from drsc_rt.export import HEADER_PATH, SOURCE_PATH

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    g, (params, ap, seg) = make_golden(scenario)
    shutil.copyfile(SOURCE_PATH, folder / "drsc_step.c")
    shutil.copyfile(SOURCE_PATH.with_suffix(".h"), folder / "drsc_step.h")
    shutil.copyfile(HEADER_PATH, folder / "drsc_layout.h")
    (folder / "drsc.h").write_text(_STANDIN_H.format(n=ap.shape[0], nseg=seg.shape[0]))
    blobs = (
        _bytes_c("drsc_params_bytes", params)
        + _bytes_c("drsc_axis_params_bytes", ap)
        + _bytes_c("drsc_segments_bytes", seg)
    )
    (folder / "drsc_params.c").write_text(
        _STANDIN_C.format(blobs=blobs, x0=", ".join(map(_hex, g.x0)), y0=", ".join(map(_hex, g.y0)))
    )
    write_golden(folder, g)
    return folder
