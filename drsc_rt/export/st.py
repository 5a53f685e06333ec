"""``drsc export st SCENARIO --out DIR``: the controller as an IEC 61131-3 Structured Text function block.

What DIR gets:

* ``DRSC_<NAME>.st``: the TYPE declarations and FUNCTIONs of the step kernel (generated from
  drsc_rt/_kernels.py by ``drsc_rt.export.translate.to_st``), a FUNCTION ``DRSC_<NAME>_LOAD`` that
  writes the scenario's parameters and path segments (every LREAL as a literal of 17 significant
  digits, which reads back as the same double), and the FUNCTION_BLOCK ``DRSC_<NAME>``:

      inputs   x_mm : DRSC_LREAL_N (measured positions, mm), enable : BOOL, reset : BOOL
      outputs  y_v : DRSC_LREAL_N (valve commands, V), fault : LINT (latched fault bits),
               tau_s : LREAL, l_s : LREAL, sync_error_mm : LREAL, active : BOOL, error : BOOL

  ``enable`` rising edge: the controller is reset at the scenario's rest state (x0_mm, y0_v, set
  by DRSC_<NAME>_LOAD on the first call), or with ``start_here`` where the axes are (``start_x_mm``,
  ``start_y_v``: as C's drsc_instance_reset, bumpless), and steps in the same cycle; while ``enable``
  is TRUE it steps once per call (call it once per task cycle, the task interval = the scenario's dt_s); while FALSE the
  commands are each axis's safe command. ``reset`` rising edge while enabled: the latched fault is
  acknowledged (DRSC_RESET_FAULT: resume from the last good state).
* ``README.md``: how to import it into CODESYS, TwinCAT 3 and OpenPLC, PLCopen style.
* ``test/``: the golden run (``golden_in.csv``, ``golden_out.csv``, ``golden_reset.csv``: hex
  floats, the same files as ``drsc export c`` writes, golden_out.csv with one column more: the sync
  check's ``sync_error_mm``) and ``iec2c_main.st``, the PROGRAM and
  CONFIGURATION that MATIEC's iec2c needs to compile the FB; ``drsc_rt/export/st_harness/`` has the
  C harness and the script that compiles and runs it (tests/test_export_st.py).

Written in the subset of ST that MATIEC compiles without extensions (see docs/deploy.md,
"PLC (IEC 61131-3 ST)"): named array types only, no struct initialisers (MATIEC mistypes them:
the parameters are assignments in DRSC_<NAME>_LOAD instead), every function call inside an
expression, and LREAL literals within MATIEC's range (a value outside +/-[1.2e-38, 3.4e38] is
written as an exact product with powers of two); no array initialisers either (blark refuses
them on a named array type): the rest state is set in DRSC_<NAME>_LOAD as well.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from drsc_rt.errors import ConfigError
from drsc_rt.export.st_literals import st_real
from drsc_rt.faults import FAULT_BAD_ARGUMENT

__all__ = ["export_st", "st_source", "st_real", "fb_name", "make_golden", "HARNESS_DIR", "N_TYPE"]

HARNESS_DIR = Path(__file__).with_name("st_harness")

#: the named array types the FB and the translator share (MATIEC: anonymous arrays are all distinct)
N_TYPE = "DRSC_LREAL_N"
AP_TYPE = "DRSC_AXIS_PARAMS_N"
AX_TYPE = "DRSC_AXIS_STATE_N"
SEG_TYPE = "DRSC_SEGMENT_S"


def fb_name(name: str) -> str:
    """``DRSC_<NAME>``: the scenario's name as an IEC identifier (letters, digits, single underscores)."""
    ident = re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_").upper()
    ident = re.sub(r"_+", "_", ident)
    if not ident:
        raise ConfigError(f"--name {name[:40]!r} has no letter or digit to make an IEC identifier of")
    if len(ident) > 32:
        raise ConfigError(f"--name {name[:40]!r}: at most 32 characters for DRSC_<NAME>")
    return f"DRSC_{ident}"


def _value(dtype: np.dtype, field: str, value, what: str) -> str:
    kind = dtype.fields[field][0].kind
    if kind == "f":
        return st_real(value, what)
    if kind in "iu":
        return str(int(value))
    raise ConfigError(f"{what}: field type {dtype.fields[field][0]} has no ST translation")


def _assignments(target: str, record, what: str) -> list[str]:
    dt = record.dtype
    out = []
    for f in dt.names:
        if dt.fields[f][0].subdtype is not None:  # a table: its non-zero entries (ST initialises to 0)
            out += [
                f"    {target}.{f}[{k}] := {st_real(float(v), f'{what}.{f}[{k}]')};"
                for k, v in enumerate(record[f])
                if v != 0.0 or np.signbit(v)
            ]
        else:
            out.append(f"    {target}.{f} := {_value(dt, f, record[f], f'{what}.{f}')};")
    return out


def _load_function(fb: str, params, ap, seg, x0, y0) -> str:
    lines = [
        f"FUNCTION {fb}_LOAD : BOOL",
        "(* The exported scenario's parameters, path segments and rest state (drsc_rt.export.st). *)",
        "VAR_IN_OUT",
        "    params : DRSC_CTRL_PARAMS;",
        f"    ap : {AP_TYPE};",
        f"    seg : {SEG_TYPE};",
        f"    x0_mm : {N_TYPE};",
        f"    y0_v : {N_TYPE};",
        "END_VAR",
    ]
    lines += _assignments("params", params[0], "params")
    lines += [f"    x0_mm[{i}] := {st_real(v, f'x0_mm[{i}]')};" for i, v in enumerate(x0)]
    lines += [f"    y0_v[{i}] := {st_real(v, f'y0_v[{i}]')};" for i, v in enumerate(y0)]
    for i in range(ap.shape[0]):
        lines += _assignments(f"ap[{i}]", ap[i], f"axis {i + 1}")
    for k in range(seg.shape[0]):
        lines += _assignments(f"seg[{k}]", seg[k], f"segment {k + 1}")
    lines += [f"    {fb}_LOAD := TRUE;", "END_FUNCTION", ""]
    return "\n".join(lines)


def _bit(var: str, bit: int) -> str:
    return f"(LWORD_TO_LINT(LINT_TO_LWORD({var}) AND LINT_TO_LWORD({bit})) <> 0)"


def _motion_fb(name: str, doc: str, inputs: list[str], call: str, extra_vars: str = "", tail: str = "") -> str:
    """A PLCopen-shaped command FB on the group (params, ap, state): the command on Execute's rising edge;
    Busy, Active, Done, CommandAborted, Error from DRSC_MOTION_STATUS; a result is held until Execute is low,
    and at least one cycle when Execute fell before it came (PLCopen's general rules)."""
    decl = "\n".join(f"    {i}" for i in inputs)
    return f"""\
FUNCTION_BLOCK {name}
(* {doc}
   Parameters are read on the rising edge of Execute. Busy, Done, CommandAborted and Error are mutually
   exclusive; Done, CommandAborted and Error stay until Execute is FALSE, and for one cycle at least when
   Execute fell earlier. ErrorID: 1 a limit NaN, infinite or outside [1e-6, 1e12]; 2 the position NaN or infinite;
   3 outside a stroke; 4 outside the soft limits; 5 stopped; 6 a fault or hold latched; 7 the queue full
   (docs/motion.md). *)
VAR_INPUT
    Execute : BOOL;
{decl}
END_VAR
VAR_IN_OUT
    params : DRSC_CTRL_PARAMS;
    ap : {AP_TYPE};
    state : DRSC_CTRL_STATE;
END_VAR
VAR_OUTPUT
    Done : BOOL;
    Busy : BOOL;
    Active : BOOL;
    CommandAborted : BOOL;
    Error : BOOL;
    ErrorID : LINT;
END_VAR
VAR
    execute_prev : BOOL := FALSE;
    id : LINT := 0;
    bits : LINT;
    ended : BOOL := FALSE;
    shown : BOOL := FALSE;
    buf : LINT;
{extra_vars}END_VAR
    IF Execute AND NOT execute_prev THEN
        Done := FALSE;
        Busy := FALSE;
        Active := FALSE;
        CommandAborted := FALSE;
        Error := FALSE;
        ErrorID := 0;
        ended := FALSE;
        shown := FALSE;
{call}
    END_IF;
    IF id > 0 AND NOT ended THEN
        bits := DRSC_MOTION_STATUS(cmd_id := id, state := state);
        Error := {_bit("bits", 16)};
        CommandAborted := {_bit("bits", 8)};
        Done := {_bit("bits", 4)};
        ended := Done OR CommandAborted OR Error;
        Active := {_bit("bits", 2)} AND NOT ended;
        Busy := {_bit("bits", 1)} AND NOT ended;
        IF Error THEN
            ErrorID := state.mv_error_id;
        END_IF;
    ELSIF ended THEN
        IF NOT Execute AND shown THEN
            Done := FALSE;
            CommandAborted := FALSE;
            Error := FALSE;
            ErrorID := 0;
            ended := FALSE;
            id := 0;
        END_IF;
        shown := TRUE;
    END_IF;
{tail}    execute_prev := Execute;
END_FUNCTION_BLOCK
"""


def _motion_fbs() -> str:
    move = _motion_fb(
        "DRSC_MoveAbsolute",
        "PLCopen MC_MoveAbsolute on the DRSC axes group: a time-optimal jerk-limited move to Position (mm) at rest.",
        [
            "Position : LREAL;  (* mm *)",
            "Velocity : LREAL;  (* mm/s *)",
            "Acceleration : LREAL;  (* mm/s^2, while |v| grows *)",
            "Deceleration : LREAL;  (* mm/s^2, while |v| shrinks *)",
            "Jerk : LREAL;  (* mm/s^3 *)",
            "Buffered : BOOL;  (* BufferMode: FALSE mcAborting, TRUE mcBuffered (start when the one before is done) *)",
        ],
        """        IF Buffered THEN
            buf := 1;
        ELSE
            buf := 0;
        END_IF;
        id := DRSC_CMD_MOVE_ABSOLUTE(position_mm := Position, velocity_mm_s := Velocity,
                                     acceleration_mm_s2 := Acceleration, deceleration_mm_s2 := Deceleration,
                                     jerk_mm_s3 := Jerk, buffered := buf,
                                     params := params, ap := ap, state := state);""",
    )
    halt = _motion_fb(
        "DRSC_Halt",
        "PLCopen MC_Halt on the DRSC axes group: a jerk-limited brake to standstill; later moves are accepted.",
        ["Deceleration : LREAL;  (* mm/s^2 *)", "Jerk : LREAL;  (* mm/s^3 *)"],
        """        id := DRSC_CMD_HALT(deceleration_mm_s2 := Deceleration, jerk_mm_s3 := Jerk, state := state);""",
    )
    stop = _motion_fb(
        "DRSC_Stop",
        "PLCopen MC_Stop on the DRSC axes group: a jerk-limited brake to standstill, and while Execute is TRUE\n"
        "   moves and halts are refused (ErrorID 5); once Execute is FALSE and the stop is done (or taken over by\n"
        "   another stop) they are accepted again (DRSC_CMD_RELEASE_STOP), in the cycle Execute falls when the stop\n"
        "   is done by then.",
        ["Deceleration : LREAL;  (* mm/s^2 *)", "Jerk : LREAL;  (* mm/s^3 *)"],
        """        id := DRSC_CMD_STOP(deceleration_mm_s2 := Deceleration, jerk_mm_s3 := Jerk, state := state);
        held := TRUE;
        over := FALSE;""",
        extra_vars="""    held : BOOL := FALSE;  (* this FB's stop holds the group (moves refused) *)
    over : BOOL := FALSE;  (* ... and it is done or taken over *)
    released : LINT;
""",
        tail="""    IF Error THEN
        held := FALSE;  (* refused: it holds nothing *)
    END_IF;
    IF Done OR CommandAborted THEN
        over := TRUE;
    END_IF;
    IF held AND over AND NOT Execute THEN
        released := DRSC_CMD_RELEASE_STOP(state := state);
        held := FALSE;
    END_IF;
""",
    )
    return move + "\n" + halt + "\n" + stop


def _function_block(fb: str, n: int, dt_s: float) -> str:
    return f"""\
FUNCTION_BLOCK {fb}
(* The DRSC controller of the exported scenario: call once per task cycle, the cycle = {dt_s!r} s.
   enable rising edge: reset at rest at x0_mm with the commands y0_v (start_here: at start_x_mm with
   start_y_v, bumpless: the first command is start_y_v where the axes are on the path), then step in the
   same call (a start value that is not finite: no start, fault = DRSC_FAULT_BAD_ARGUMENT, safe commands);
   enable TRUE: one step per call; FALSE: every command is the axis's safe_command_v.
   reset rising edge (while enabled): acknowledge the latched fault, resume (DRSC_RESET_FAULT). *)
VAR_INPUT
    x_mm : {N_TYPE};  (* measured positions, mm *)
    enable : BOOL;
    reset : BOOL;
    (* commanded motion (docs/motion.md): two DRSC_MoveAbsolute, a DRSC_Halt and a DRSC_Stop on this group,
       called in that order each cycle before the step *)
    move_execute : BOOL;
    move_position_mm : LREAL;
    move_velocity_mm_s : LREAL;
    move_acceleration_mm_s2 : LREAL;
    move_deceleration_mm_s2 : LREAL;
    move_jerk_mm_s3 : LREAL;
    move_buffered : BOOL;
    (* a second DRSC_MoveAbsolute, called after the first: a move given in the same cycle (one queued behind
       it, Buffered) or while the first one's Execute is still high (PLCopen: one FB instance per command) *)
    move2_execute : BOOL;
    move2_position_mm : LREAL;
    move2_velocity_mm_s : LREAL;
    move2_acceleration_mm_s2 : LREAL;
    move2_deceleration_mm_s2 : LREAL;
    move2_jerk_mm_s3 : LREAL;
    move2_buffered : BOOL;
    halt_execute : BOOL;
    halt_deceleration_mm_s2 : LREAL;
    halt_jerk_mm_s3 : LREAL;
    stop_execute : BOOL;  (* DRSC_Stop (MC_Stop): TRUE brakes and holds the group, FALSE releases it once stopped *)
    stop_deceleration_mm_s2 : LREAL;
    stop_jerk_mm_s3 : LREAL;
    start_here : BOOL;  (* at the enable rising edge: TRUE starts at start_x_mm, FALSE at the rest state *)
    start_x_mm : {N_TYPE};  (* where the axes are, mm (typically x_mm of this cycle) *)
    start_y_v : {N_TYPE};  (* the commands holding them there, V: the first command (bumpless) *)
END_VAR
VAR_OUTPUT
    y_v : {N_TYPE};  (* valve commands, V *)
    fault : LINT;  (* latched fault bits, 0 = none (drsc_rt.faults) *)
    tau_s : LREAL;  (* DRSC time delay tau, s *)
    l_s : LREAL;  (* action reference parameter l = t - tau - hold, s *)
    sync_error_mm : LREAL;  (* the sync check's largest |x_i - x_j| of this cycle, mm *)
    active : BOOL;  (* enabled and no reaction (hold or fault) latched *)
    error : BOOL;  (* fault <> 0 *)
    move_done : BOOL;  (* the move's PLCopen outputs (DRSC_MoveAbsolute) *)
    move_busy : BOOL;
    move_active : BOOL;
    move_aborted : BOOL;
    move_error : BOOL;
    move_error_id : LINT;
    move2_done : BOOL;  (* the second move's *)
    move2_busy : BOOL;
    move2_active : BOOL;
    move2_aborted : BOOL;
    move2_error : BOOL;
    move2_error_id : LINT;
    halt_done : BOOL;  (* the halt's (DRSC_Halt) *)
    halt_busy : BOOL;
    halt_aborted : BOOL;
    halt_error : BOOL;
    halt_error_id : LINT;
    stop_done : BOOL;  (* the stop's (DRSC_Stop) *)
    stop_busy : BOOL;
    stop_aborted : BOOL;
    stop_error : BOOL;
    stop_error_id : LINT;
END_VAR
VAR
    params : DRSC_CTRL_PARAMS;
    ap : {AP_TYPE};
    seg : {SEG_TYPE};
    state : DRSC_CTRL_STATE;
    ax : {AX_TYPE};
    x0_mm : {N_TYPE};  (* rest state: positions, mm (set by the LOAD function) *)
    y0_v : {N_TYPE};  (* rest state: commands, V *)
    x_in : {N_TYPE};
    x_start : {N_TYPE};
    y_start : {N_TYPE};
    loaded : BOOL := FALSE;
    move_fb : DRSC_MoveAbsolute;  (* MOVE is a standard function's name: the instances have suffixes *)
    move2_fb : DRSC_MoveAbsolute;
    halt_fb : DRSC_Halt;
    stop_fb : DRSC_Stop;
    enable_prev : BOOL := FALSE;
    reset_prev : BOOL := FALSE;
    started : BOOL := FALSE;  (* the last rising edge of enable reset the controller *)
    done : BOOL;
    i : LINT;
END_VAR
    IF NOT loaded THEN
        done := {fb}_LOAD(params := params, ap := ap, seg := seg, x0_mm := x0_mm, y0_v := y0_v);
        loaded := TRUE;
    END_IF;
    IF enable AND NOT enable_prev THEN
        x_start := x0_mm;
        y_start := y0_v;
        IF start_here THEN
            x_start := start_x_mm;
            y_start := start_y_v;
        END_IF;
        started := TRUE;  (* a start value that is not finite: no start, DRSC_FAULT_BAD_ARGUMENT (as C) *)
        i := 0;  (* WHILE, not FOR: MATIEC runs a FOR whose start is its end zero times (translate.py) *)
        WHILE i < {n} DO
            IF NOT (DRSC_ISFINITE(x_start[i]) AND DRSC_ISFINITE(y_start[i])) THEN
                started := FALSE;
            END_IF;
            i := i + 1;
        END_WHILE;
        IF started THEN
            done := DRSC_RESET(params := params, ap := ap, state := state, ax := ax, x_meas := x_start, y0 := y_start);
        END_IF;
    ELSIF enable AND started AND reset AND NOT reset_prev THEN
        done := DRSC_RESET_FAULT(params := params, state := state, ax := ax);
    END_IF;
    enable_prev := enable;
    reset_prev := reset;
    IF enable AND started THEN
        move_fb(Execute := move_execute, Position := move_position_mm, Velocity := move_velocity_mm_s,
             Acceleration := move_acceleration_mm_s2, Deceleration := move_deceleration_mm_s2,
             Jerk := move_jerk_mm_s3, Buffered := move_buffered, params := params, ap := ap, state := state);
        move2_fb(Execute := move2_execute, Position := move2_position_mm, Velocity := move2_velocity_mm_s,
             Acceleration := move2_acceleration_mm_s2, Deceleration := move2_deceleration_mm_s2,
             Jerk := move2_jerk_mm_s3, Buffered := move2_buffered, params := params, ap := ap, state := state);
        halt_fb(Execute := halt_execute, Deceleration := halt_deceleration_mm_s2, Jerk := halt_jerk_mm_s3,
             params := params, ap := ap, state := state);
        stop_fb(Execute := stop_execute, Deceleration := stop_deceleration_mm_s2, Jerk := stop_jerk_mm_s3,
             params := params, ap := ap, state := state);
        move_done := move_fb.Done;
        move_busy := move_fb.Busy;
        move_active := move_fb.Active;
        move_aborted := move_fb.CommandAborted;
        move_error := move_fb.Error;
        move_error_id := move_fb.ErrorID;
        move2_done := move2_fb.Done;
        move2_busy := move2_fb.Busy;
        move2_active := move2_fb.Active;
        move2_aborted := move2_fb.CommandAborted;
        move2_error := move2_fb.Error;
        move2_error_id := move2_fb.ErrorID;
        halt_done := halt_fb.Done;
        halt_busy := halt_fb.Busy;
        halt_aborted := halt_fb.CommandAborted;
        halt_error := halt_fb.Error;
        halt_error_id := halt_fb.ErrorID;
        stop_done := stop_fb.Done;
        stop_busy := stop_fb.Busy;
        stop_aborted := stop_fb.CommandAborted;
        stop_error := stop_fb.Error;
        stop_error_id := stop_fb.ErrorID;
        x_in := x_mm;
        fault := DRSC_STEP(params := params, ap := ap, seg := seg, state := state, ax := ax,
                           x_meas := x_in, y_cmd := y_v);
    ELSE
        i := 0;
        WHILE i < {n} DO
            y_v[i] := ap[i].safe_command_v;
            i := i + 1;
        END_WHILE;
        IF enable THEN
            fault := {FAULT_BAD_ARGUMENT};  (* DRSC_FAULT_BAD_ARGUMENT: the start was refused; a new edge retries *)
        END_IF;
    END_IF;
    tau_s := state.tau_s;
    l_s := state.l_s;
    sync_error_mm := state.sync_error_mm;
    active := enable AND started AND (state.reaction = 0);
    error := fault <> 0;
END_FUNCTION_BLOCK
"""


def _kernel_st(n_axes: int, n_segments: int) -> str:
    from drsc_rt.export import translate

    return translate.to_st(n_axes, n_segments)


def st_source(fb: str, params, ap, seg, x0, y0) -> str:
    """The whole ``DRSC_<NAME>.st``: the kernel's types and functions, the LOAD function, the FB."""
    n, s = ap.shape[0], seg.shape[0]
    dt_s = float(params[0]["dt_s"])
    head = (
        f"(* {fb}: the DRSC synchronisation controller as an IEC 61131-3 function block,\n"
        f"   {n} axes, {s} path segments; written by `drsc export st` (drsc_rt.export.st). *)\n\n"
    )
    return (
        head
        + _kernel_st(n, s)
        + "\n"
        + _load_function(fb, params, ap, seg, x0, y0)
        + "\n"
        + _motion_fbs()
        + "\n"
        + _function_block(fb, n, dt_s)
    )


def iec2c_main(fb: str) -> str:
    """The PROGRAM and CONFIGURATION MATIEC needs to compile the FB (not for a PLC project: it has its own)."""
    return f"""\
(* For MATIEC's iec2c only: a program instance of {fb} in a configuration (drsc_rt/export/st_harness). *)
PROGRAM DRSC_TEST_PRG
VAR
    fb : {fb};
END_VAR
    fb();
END_PROGRAM

CONFIGURATION DRSC_TEST_CFG
    RESOURCE DRSC_TEST_RES ON PLC
        TASK DRSC_TEST_TASK(INTERVAL := T#1ms, PRIORITY := 0);
        PROGRAM DRSC_TEST_INST WITH DRSC_TEST_TASK : DRSC_TEST_PRG;
    END_RESOURCE
END_CONFIGURATION
"""


def make_golden(resolved: dict, learned=None) -> dict:
    """The golden run (issue 10): the scenario's closed-loop positions replayed into a fresh controller.

    ``learned`` (drsc_rt.learning.Learned): the learned cycle instead, its scenario and table in both.
    Returns x0, y0, x (ticks, N), y (ticks, N), tau, l, fault, the parameter arrays before any step and
    ``commands``: a bundle.GivenCommand of every command the scenario's script gave
    (drsc_rt.export.bundle.replay, as the C golden's).
    """
    from drsc_rt import scenario as S
    from drsc_rt.export.bundle import replay
    from drsc_rt.motion import CommandScript

    configure = None
    if learned is not None:
        resolved, configure = learned.resolved, learned.configure
    result = S.simulate(resolved, configure=configure)
    n = len(resolved["plant"])
    x0 = np.full(n, float(resolved["path"]["start_mm"]))
    ctrl, plant = S.build(resolved)  # reset at the rest state, as the run's
    if configure is not None:
        configure(ctrl)
    params, ap, seg = (a.copy() for a in ctrl.arrays[:3])
    script = CommandScript(resolved["commands"], resolved["scenario"]["dt_s"]) if resolved.get("commands") else None
    r = replay(ctrl, result.x_mm, script)
    g = {"x0": x0, "y0": np.array(plant.y_rest, dtype=np.float64), "x": r["x_mm"], "y": r["y_v"]}
    g.update({"tau": r["tau_s"], "l": r["l_s"], "fault": r["fault"], "commands": r["commands"]})
    g["sync_error"] = r["sync_error_mm"]
    g["arrays"] = (params, ap, seg)
    return g


def _hex(v: float) -> str:
    return float(v).hex()


def golden_csvs(g: dict) -> dict[str, str]:
    """test/golden_in.csv, golden_out.csv, golden_reset.csv (and golden_commands.csv when commands were given)
    as text (hex floats, as `drsc export c`)."""
    n = g["x"].shape[1]
    rows_in = ["tick," + ",".join(f"x{i + 1}_mm" for i in range(n))]
    rows_out = ["tick," + ",".join(f"y{i + 1}_v" for i in range(n)) + ",tau_s,l_s,fault,sync_error_mm"]
    for k in range(g["x"].shape[0]):
        rows_in.append(f"{k}," + ",".join(_hex(v) for v in g["x"][k]))
        rows_out.append(
            f"{k},"
            + ",".join(_hex(v) for v in g["y"][k])
            + f",{_hex(g['tau'][k])},{_hex(g['l'][k])},{int(g['fault'][k])},{_hex(g['sync_error'][k])}"
        )
    rows_reset = ["axis,x0_mm,y0_v"] + [f"{i + 1},{_hex(g['x0'][i])},{_hex(g['y0'][i])}" for i in range(n)]
    out = {
        "golden_in.csv": "\n".join(rows_in) + "\n",
        "golden_out.csv": "\n".join(rows_out) + "\n",
        "golden_reset.csv": "\n".join(rows_reset) + "\n",
    }
    if g.get("commands"):
        out["golden_commands.csv"] = _commands_csv(g["commands"])
    return out


#: the FB's command inputs in the order it calls its command FBs (move, move2, halt, stop), each cycle
_FB_INPUTS = {
    "move": ("execute", "position_mm", "velocity_mm_s", "acceleration_mm_s2", "deceleration_mm_s2", "jerk_mm_s3",
             "buffered"),
    "move2": ("execute", "position_mm", "velocity_mm_s", "acceleration_mm_s2", "deceleration_mm_s2", "jerk_mm_s3",
              "buffered"),
    "halt": ("execute", "deceleration_mm_s2", "jerk_mm_s3"),
    "stop": ("execute", "deceleration_mm_s2", "jerk_mm_s3"),
}  # fmt: skip
#: golden_commands.csv: the FB's command inputs from each row's tick on, held until the next row (a move's
#: or halt's Execute is high the tick its command is given, low from the next; the stop's from the stop to
#: the release_stop)
COMMAND_COLUMNS = "tick," + ",".join(f"{fb}_{name}" for fb, names in _FB_INPUTS.items() for name in names)


def _commands_csv(commands) -> str:
    """The FB inputs that give ``commands`` (bundle.replay's GivenCommands) at their ticks.

    One ConfigError line where the FB cannot give the script as the Python controller was given it: more
    than two moves, one halt or one stop/release in a tick, an order within a tick other than the FB's
    (moves, halt, stop), a command FB given a command two ticks in a row (Execute must fall between), a
    stop while the FB's stop holds, a release_stop before that stop is done (the FB releases once it is)."""
    from drsc_rt.errors import ConfigError

    by_tick: dict[int, list] = {}
    for given in commands:
        by_tick.setdefault(int(given.tick), []).append((given.command, given.ready, given.refused))
    values = {fb: [0.0] * len(names) for fb, names in _FB_INPUTS.items()}
    last_given = {fb: -2 for fb in _FB_INPUTS}
    rows = [COMMAND_COLUMNS]
    stop_pulse = False
    ticks = sorted(set(by_tick) | {k + 1 for k in by_tick})
    order = {"move": 0, "move2": 1, "halt": 2, "stop": 3}
    for k in ticks:
        fbs = []
        for c, ready, refused in by_tick.get(k, ()):
            kind = c["command"]
            if kind == "move_absolute":
                fb = "move" if "move" not in fbs else "move2"
            else:
                fb = {"halt": "halt", "stop": "stop", "release_stop": "stop"}[kind]
            if fb in fbs:
                raise ConfigError(
                    f"the ST golden: tick {k} has more commands than the FB gives in a cycle (two moves, a halt, "
                    f"a stop or release_stop): {', '.join(c['command'] for c, *_ in by_tick[k])}"
                )
            if fbs and order[fb] < order[fbs[-1]]:
                raise ConfigError(
                    f"the ST golden: tick {k} gives {', '.join(c['command'] for c, *_ in by_tick[k])}; the FB calls "
                    "its moves, then its halt, then its stop: give them in that order"
                )
            fbs.append(fb)
            v = values[fb]
            if kind == "release_stop":
                if v[0] == 1.0 and not ready:
                    raise ConfigError(
                        f"the ST golden: tick {k} releases a stop that is not done yet; DRSC_Stop releases "
                        "the group once its stop is done: give release_stop after it"
                    )
                v[0] = 0.0
                continue
            if last_given[fb] == k - 1 or (fb == "stop" and v[0] == 1.0):
                raise ConfigError(
                    f"the ST golden: tick {k} gives {kind} through {fb}_execute, whose Execute was high the tick "
                    "before (it must fall in between: a tick apart, or a release_stop before a new stop)"
                )
            last_given[fb] = k
            v[:] = [1.0] + [float(c.get(name, 0.0)) for name in _FB_INPUTS[fb][1:]]
            if fb == "stop" and refused:
                stop_pulse = True  # refused: DRSC_Stop holds nothing, its Execute falls at the next tick
        for fb in ("move", "move2", "halt", "stop"):
            if last_given[fb] != k and (fb != "stop" or stop_pulse):
                values[fb][0] = 0.0
                if fb == "stop":
                    stop_pulse = False
        cells = [str(k)]
        for fb, names in _FB_INPUTS.items():
            for name, v in zip(names, values[fb], strict=True):
                cells.append(str(int(v)) if name in ("execute", "buffered") else _hex(v))
        rows.append(",".join(cells))
    return "\n".join(rows) + "\n"


def export_st(resolved: dict, out_dir: str | Path, name: str, learned_file=None) -> dict:
    """Write the ST export of the resolved scenario into ``out_dir``; return a summary (files, FB, sizes).

    A scenario that learns, or ``learned_file``, is exported as its learned cycle (drsc_rt.export.learned):
    the table is written by the LOAD function, ``learned.csv`` beside the FB."""
    from drsc_rt import _atomic
    from drsc_rt.errors import OutputError
    from drsc_rt.export.learned import LEARNED_FILE, learned_setup, table_csv

    fb = fb_name(name)
    learned = learned_setup(resolved, learned_file)
    g = make_golden(resolved, learned)
    params, ap, seg = g["arrays"]
    text = st_source(fb, params, ap, seg, g["x0"], g["y0"])
    out = Path(out_dir)
    try:
        (out / "test").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the output folder {out}: {exc.strerror}") from None
    files = {f"{fb}.st": text, "README.md": readme(fb, ap.shape[0], seg.shape[0], float(params[0]["dt_s"]))}
    files["test/iec2c_main.st"] = iec2c_main(fb)
    for k, v in golden_csvs(g).items():
        files[f"test/{k}"] = v
    if learned.table_mm_s is not None:
        files[LEARNED_FILE] = table_csv(learned.table_mm_s, learned.l0_s, learned.dl_s)
    for rel, content in files.items():
        with _atomic.atomic_write(out / rel) as f:
            f.write(content)
    return {
        "function_block": fb,
        "out": str(out),
        "files": sorted(files),
        "n_axes": int(ap.shape[0]),
        "n_segments": int(seg.shape[0]),
        "golden_ticks": int(g["x"].shape[0]),
        "learned": learned_summary(learned),
        "st_lines": text.count("\n"),
    }


def learned_summary(learned):
    """The JSON of what an export learned (drsc_rt.export.bundle.learned_summary)."""
    from drsc_rt.export import bundle

    return bundle.learned_summary(learned)


def readme(fb: str, n: int, s: int, dt_s: float) -> str:
    return f"""\
# {fb}: the DRSC controller as an IEC 61131-3 function block

Written by `drsc export st`. One file, `{fb}.st`, holds everything (PLCopen style: a library POU
with its data types and functions, no global variables, no pointers, no dynamic memory):

| POU / type | what |
|---|---|
| `FUNCTION_BLOCK {fb}` | the controller of this scenario ({n} axes, {s} path segments, cycle {dt_s!r} s) |
| `FUNCTION {fb}_LOAD` | writes the scenario's parameters, path and rest state into the FB's variables (first call) |
| `FUNCTION DRSC_STEP`, `DRSC_RESET`, `DRSC_RESET_FAULT` | the step kernel (generated from drsc_rt/_kernels.py) |
| `TYPE DRSC_CTRL_PARAMS`, `DRSC_AXIS_PARAMS`, `DRSC_SEGMENT`, ... | the structs of drsc_rt.layout |
| `TYPE {N_TYPE}`, `{AP_TYPE}`, `{AX_TYPE}`, `{SEG_TYPE}` | arrays sized by this export ({n} axes, {s} segments) |

## Interface of {fb}

| | name | type | meaning |
|---|---|---|---|
| IN | `x_mm` | `{N_TYPE}` (ARRAY[0..{n - 1}] OF LREAL) | measured positions, mm, axis 1 at index 0 |
| IN | `enable` | BOOL | rising edge: reset at rest (`x0_mm`, `y0_v`), start; TRUE: step; FALSE: safe commands |
| IN | `reset` | BOOL | rising edge while enabled: acknowledge a latched fault and resume from the last good state |
| IN | `start_here` | BOOL | at the `enable` rising edge: TRUE starts at `start_x_mm`/`start_y_v`, FALSE at rest |
| IN | `start_x_mm` | `{N_TYPE}` | where the axes are at the start, mm (e.g. this cycle's `x_mm`) |
| IN | `start_y_v` | `{N_TYPE}` | the commands holding them there, V (bumpless); not finite: no start, fault 16 |
| OUT | `y_v` | `{N_TYPE}` | valve commands, V |
| OUT | `fault` | LINT | latched fault bits (0 = none; the bits of drsc_rt.faults, listed in docs/supervision.md) |
| OUT | `tau_s`, `l_s` | LREAL | the DRSC delay tau and the path parameter l, s |
| OUT | `sync_error_mm` | LREAL | the sync check's largest difference between two axes this cycle, mm |
| OUT | `active`, `error` | BOOL | enabled with no hold/fault reaction; fault <> 0 |

Call the FB **once per cycle of a cyclic task whose interval is the scenario's period, {dt_s!r} s**
(the parameters were derived for that period), with the positions sampled in that cycle, and write
`y_v` to the valve outputs in the same cycle. All arithmetic is LREAL (64-bit IEEE 754): the target
must have double precision (CODESYS and TwinCAT on x86/ARM do; check small controllers).

```iecst
VAR
    ctrl : {fb};
END_VAR
ctrl(x_mm := positions_mm, enable := run, reset := ack);
valve_v := ctrl.y_v;
IF ctrl.error THEN (* ctrl.fault names the cause *) END_IF;
```

## Import

* **CODESYS (V3.5)**: CODESYS imports plain-text ST only by pasting (its file import takes
  PLCopenXML): *Add Object > DUT* with the whole `TYPE ... END_TYPE` block (or one DUT per type),
  then *Add Object > POU* for each FUNCTION in the file's order (the text up to the last END_VAR
  goes into the declaration editor, the statements into the implementation), then the
  FUNCTION_BLOCK the same way. Add `ctrl : {fb};` to a program in a cyclic task of {dt_s * 1000:g} ms.
* **TwinCAT 3**: the same objects as in CODESYS (*Add > DUT*, *Add > POU*, declaration and
  implementation pasted separately), in a PlcTask of {dt_s * 1000:g} ms. The file parses with
  `blark` (the TwinCAT ST parser on PyPI), which the package's tests run on it.
* **OpenPLC (runtime, MATIEC)**: concatenate `{fb}.st` and your PROGRAM (and a CONFIGURATION if your
  editor does not add one) into one .st file and upload it as the program; `test/iec2c_main.st`
  is a minimal example. The cycle time of the runtime must be {dt_s * 1000:g} ms.
* **Beremiz**: add the file's POUs through *Add POU* (ST), or compile directly with `iec2c`.

## Proof that it executes

`test/` holds the golden run of this scenario (positions in, commands, tau, l, fault bits and the sync
error out, every tick, hex floats) and `iec2c_main.st`. The package's harness compiles the ST with MATIEC's
`iec2c`, the generated C with `-ffp-contract=off -fno-fast-math`, runs the FB once per tick and
compares every output bit for bit:

    bash $(python3 -c "import drsc_rt.export.st as s; print(s.HARNESS_DIR)")/st_tools.sh golden OUT_DIR

Exit 0 and `golden: ... bit for bit` when every output of every tick is the Python controller's.
"""
