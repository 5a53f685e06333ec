"""Translate the step kernel's Python source (drsc_rt/_kernels.py) into C99 and IEC 61131-3 ST. Not RT-safe.

    python3 -m drsc_rt.export.translate        # rewrites drsc_rt/export/drsc_step.c

One source of truth: the numba kernel is the specification and the code; the C reference is generated
from its AST, so the two cannot drift (tests/test_export.py checks the committed C is what this module
writes, and replays the golden traces through it bit for bit).

The kernel is written in a small subset of Python, and this translator refuses anything outside it with
the line number:

* functions of the module (the entry points in ``ENTRY`` and the helpers they call), arguments typed by
  ``SIGNATURES`` below: struct arrays of drsc_rt.layout, float64 arrays, int64 and float64 scalars;
* statements: assignment to a name, a struct field or an array element (``+=``, ``|=``, ... too),
  tuple assignment from a helper returning a tuple, ``if``/``elif``/``else``, ``for i in range(...)``,
  ``while``, ``return``, a call as a statement, docstrings;
* expressions: float and int literals, names, module constants (FAULT_*, REACTION_*, MODE_*), struct
  field access, array indexing, ``arr.shape[0]`` (the array's length argument), + - * / % | &,
  comparisons (chains too), ``and``/``or``/``not``, ``a if c else b``, ``math.isfinite``,
  ``math.sqrt``, ``abs``, ``max``/``min`` of two, ``int`` of a float (C's truncating conversion; ST's
  LREAL_TO_LINT, which rounds), calls of helpers.

Evaluation order and rounding are kept: every binary operation is parenthesised as Python parsed it
(C's left-to-right associativity is then never relied on), ints and floats mix as in numba (an int64
operand of a float operation is converted to double), and the build uses no fast-math and no FMA
contraction. Locals are declared at the top of each function with their inferred type, initialised
to zero; a local whose assignments disagree on the type is an error. ``max(a, b)`` is ``b > a ? b : a``
and ``min(a, b)`` is ``b < a ? b : a`` (numba's results for non-NaN operands; the kernel only takes
them of finite values). Comments of the Python source are carried over.

``to_st(n_axes, n_segments)`` writes the same functions in Structured Text, for fixed array sizes
(ST has no pointers nor open arrays in the subset CODESYS, TwinCAT 3 and matiec share): one-record
arrays (params, state) become single structs, a local naming one record becomes its array and an index
local, ``v = a if c else b`` (and a return of one) becomes IF c THEN v := a ELSE v := b, ``v = p and q``
nested IFs (SEL and IEC's AND/OR evaluate every operand, and an operand the condition guards may trap:
``isfinite(x) and x <= hi`` compares a NaN; a conditional or and/or inside a larger expression is
refused, in if/while conditions and/or are IEC's AND/OR, so the kernel keeps guarded operands out of
them), ``math.isfinite`` DRSC_ISFINITE (x = x, then |x| against the largest LREAL inside an IF: comparisons
and an exact subtraction, no floating-point exception on any input), an int operand of a float
operation LINT_TO_LREAL, a scalar argument the body assigns an input ``NAME_in`` copied into a local,
a function without a result returns BOOL TRUE; names ST reserves (case-insensitive) get a suffix.
"""

from __future__ import annotations

import ast
import inspect
import io
import sys
import tokenize
from dataclasses import dataclass, field
from pathlib import Path

from drsc_rt import _kernels, faults, layout
from drsc_rt.export.header import STRUCTS

__all__ = ["TranslationError", "to_c", "to_h", "to_st", "C_PATH", "H_PATH", "main"]

C_PATH = Path(__file__).with_name("drsc_step.c")
H_PATH = Path(__file__).with_name("drsc_step.h")  # the prototypes of drsc_step.c's public functions


class TranslationError(Exception):
    """The kernel's source uses something outside the translatable subset (the message has the line)."""


# ----------------------------------------------------------------- types

DOUBLE, INT, BOOL, VOID = "double", "int64_t", "bool", "void"  # bool: <stdbool.h> (MISRA C:2012 10.3, 14.4)
_STRUCT_OF_DTYPE = {id(dt): name for name, dt in STRUCTS}


@dataclass(frozen=True)
class Ptr:
    """A pointer to (an array of) struct ``name``, or of double when name is ``double``."""

    name: str
    const: bool

    def c(self) -> str:
        return f"{'const ' if self.const else ''}{self.name} *"


def _struct(dt) -> str:
    return _STRUCT_OF_DTYPE[id(dt)]


CP = Ptr(_struct(layout.CTRL_PARAMS), True)
AP = Ptr(_struct(layout.AXIS_PARAMS), True)
SG = Ptr(_struct(layout.SEGMENT), True)
CS = Ptr(_struct(layout.CTRL_STATE), False)
CSR = Ptr(_struct(layout.CTRL_STATE), True)  # the state, read only
AS = Ptr(_struct(layout.AXIS_STATE), False)
XIN = Ptr(DOUBLE, True)
YOUT = Ptr(DOUBLE, False)


@dataclass
class Sig:
    """How a kernel function looks in C: its C name, return type(s), and its arguments in C order.

    ``args`` maps each Python argument to its C type (a Python argument left out is not in the C
    signature: it must be unused); ``lengths`` names the C length argument that follows an array
    argument (``arr.shape[0]`` in Python); ``public``: exported (DRSC_API), else ``static``.
    """

    c_name: str
    returns: tuple
    args: dict
    lengths: dict = field(default_factory=dict)
    public: bool = False


SIGNATURES: dict[str, Sig] = {
    "_clip": Sig("clip", (DOUBLE,), {"v": DOUBLE, "lo": DOUBLE, "hi": DOUBLE}),
    "path_eval": Sig(
        "path_eval", (INT, DOUBLE, DOUBLE, DOUBLE), {"seg": SG, "n_segments": INT, "idx": INT, "l_s": DOUBLE}
    ),
    "_schedule": Sig("schedule", (DOUBLE,), {"p": AP, "x_mm": DOUBLE}),
    "_kvy": Sig("kvy", (DOUBLE,), {"p": AP, "y_v": DOUBLE}),
    "_trip": Sig("trip", (VOID,), {"state": CS, "bit": INT, "axis": INT, "reaction": INT}),
    "_measurement_ok": Sig("measurement_ok", (BOOL,), {"p": AP, "x": DOUBLE}),
    "_clear_faults": Sig("clear_faults", (VOID,), {"state": CS}),
    "_mv_advance": Sig(
        "mv_advance", (DOUBLE, DOUBLE, DOUBLE), {"x": DOUBLE, "v": DOUBLE, "a": DOUBLE, "j": DOUBLE, "t": DOUBLE}
    ),
    "_mv_phase": Sig(
        "mv_phase",
        (DOUBLE, DOUBLE, DOUBLE),
        {"state": CS, "write": INT, "x": DOUBLE, "v": DOUBLE, "a": DOUBLE, "j": DOUBLE, "t": DOUBLE},
    ),
    "_mv_vel_change": Sig(
        "mv_vel_change",
        (DOUBLE, DOUBLE, DOUBLE),
        {
            "state": CS,
            "write": INT,
            "x": DOUBLE,
            "v": DOUBLE,
            "a": DOUBLE,
            "vt": DOUBLE,
            "amax": DOUBLE,
            "jmax": DOUBLE,
        },
    ),
    "_mv_member": Sig(
        "mv_member",
        (DOUBLE,),
        {
            "state": CS,
            "write": INT,
            **{k: DOUBLE for k in ("x", "v", "a", "dirn", "sigma", "vlo", "vmax", "amax", "dmax", "jmax", "cruise_s")},
        },
    ),
    "_mv_plan": Sig(
        "mv_plan",
        (VOID,),
        {"state": CS, **{k: DOUBLE for k in ("l_s", "x", "v", "a", "xt", "vmax", "amax", "dmax", "jmax")}},
    ),
    "_mv_brake": Sig("mv_brake", (VOID,), {"state": CS, **{k: DOUBLE for k in ("l_s", "x", "v", "a", "dmax", "jmax")}}),
    "_mv_eval": Sig("mv_eval", (DOUBLE, DOUBLE, DOUBLE), {"state": CS, "l_s": DOUBLE}),
    "_mv_clear": Sig("mv_clear", (VOID,), {"state": CS}),
    "_mv_refuse": Sig("mv_refuse", (VOID,), {"state": CS, "cmd_id": INT, "error_id": INT}),
    "_mv_limit_ok": Sig("mv_limit_ok", (BOOL,), {"v": DOUBLE}),
    "_mv_new_id": Sig("mv_new_id", (INT,), {"state": CS}),
    "_mv_post": Sig(
        "mv_post",
        (VOID,),
        {"state": CS, "kind": INT, "cmd_id": INT, **{k: DOUBLE for k in ("pos", "vel", "acc", "dec", "jerk")}},
    ),
    "_mv_reference": Sig(
        "mv_reference", (DOUBLE, DOUBLE, DOUBLE), {"params": CP, "seg": SG, "state": CS, "l_s": DOUBLE}
    ),
    "_mv_queue_move": Sig("mv_queue_move", (VOID,), {"state": CS, "dst": INT, "src": INT}),
    "_mv_take": Sig("mv_take", (VOID,), {"params": CP, "seg": SG, "state": CS, "l_s": DOUBLE}),
    "move_absolute": Sig(
        "drsc_move_absolute",
        (INT,),
        {
            "params": CP,
            "ap": AP,
            "state": CS,
            **{
                k: DOUBLE
                for k in ("position_mm", "velocity_mm_s", "acceleration_mm_s2", "deceleration_mm_s2", "jerk_mm_s3")
            },
            "buffered": INT,
        },
        {"ap": "n_ap"},
        True,
    ),
    "halt": Sig("drsc_halt", (INT,), {"state": CS, "deceleration_mm_s2": DOUBLE, "jerk_mm_s3": DOUBLE}, public=True),
    "stop": Sig("drsc_stop", (INT,), {"state": CS, "deceleration_mm_s2": DOUBLE, "jerk_mm_s3": DOUBLE}, public=True),
    "release_stop": Sig("drsc_release_stop", (INT,), {"state": CS}, public=True),
    "motion_status": Sig("drsc_motion_status_bits", (INT,), {"state": CSR, "cmd_id": INT}, public=True),
    "reset": Sig(
        "drsc_reset",
        (VOID,),
        {"params": CP, "ap": AP, "state": CS, "ax": AS, "x_meas": XIN, "y0": XIN},
        public=True,
    ),
    "reset_fault": Sig("drsc_reset_fault", (VOID,), {"params": CP, "state": CS, "ax": AS}, {"ax": "n_ax"}, True),
    "step": Sig(
        "drsc_step",
        (INT,),
        {"params": CP, "ap": AP, "seg": SG, "state": CS, "ax": AS, "x_meas": XIN, "y_cmd": YOUT},
        {"ap": "n_ap", "seg": "n_seg", "ax": "n_ax", "x_meas": "n_x", "y_cmd": "n_y"},
        True,
    ),
}

#: the functions written out, in this order (helpers first: C needs them declared before use)
ORDER = (
    "_clip",
    "path_eval",
    "_schedule",
    "_kvy",
    "_trip",
    "_clear_faults",
    "_measurement_ok",
    "_mv_advance",
    "_mv_phase",
    "_mv_vel_change",
    "_mv_member",
    "_mv_plan",
    "_mv_brake",
    "_mv_eval",
    "_mv_clear",
    "_mv_refuse",
    "_mv_limit_ok",
    "_mv_new_id",
    "_mv_post",
    "_mv_reference",
    "_mv_queue_move",
    "_mv_take",
    "move_absolute",
    "halt",
    "stop",
    "release_stop",
    "motion_status",
    "reset",
    "reset_fault",
    "step",
)

#: module constants and their C names (drsc_layout.h defines them)
CONSTANTS = {
    **{n: f"DRSC_{n}" for n in dir(faults) if n.startswith("FAULT_") and n != "FAULT_NONE"},
    **{n: f"DRSC_{n}" for n in dir(layout) if n.startswith(("MODE_", "REACTION_")) and not n.endswith("NAMES")},
    "ILC_POINTS": "DRSC_ILC_POINTS",
    **{n: f"DRSC_{n}" for n in dir(layout) if n.startswith("MV_")},
}
_CONSTANT_VALUES = {n: getattr(faults, n, getattr(layout, n, None)) for n in CONSTANTS}

#: C keywords a Python name may be; such a name gets a trailing underscore
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    "_Bool _Complex _Imaginary".split()
)


def _bare(text: str) -> str:
    """``text`` without one pair of outer parentheses that enclose all of it (if/while conditions: clang's
    -Wparentheses-equality reads ``if ((a == b))`` as a mistyped assignment)."""
    if not (text.startswith("(") and text.endswith(")")):
        return text
    depth = 0
    for k, ch in enumerate(text):
        depth += ch == "("
        depth -= ch == ")"
        if depth == 0 and k < len(text) - 1:
            return text  # the first group closes before the end: (a) && (b)
    return text[1:-1]


def _c_name(name: str) -> str:
    return name + "_" if name in _C_KEYWORDS else name


_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Mod: "%", ast.BitOr: "|", ast.BitAnd: "&"}
_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}


def _field_type(struct: str, name: str, node, const: bool = True) -> str:
    dt = dict(STRUCTS)[struct]
    if name not in dt.names:
        raise TranslationError(f"line {node.lineno}: {struct} has no field {name!r}")
    fdt = dt.fields[name][0]
    if fdt.subdtype is not None:  # a fixed table inside the record: writable where the record is
        return Ptr(DOUBLE if fdt.subdtype[0].kind == "f" else INT, const)
    return DOUBLE if fdt.kind == "f" else INT


# ----------------------------------------------------------------- comments of the source


def _comments(source: str, first_line: int) -> dict[int, tuple[str, bool]]:
    """line -> (comment text, whether it is on a line of its own), line numbers of the module."""
    out = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            own = tok.line[: tok.start[1]].strip() == ""
            out[tok.start[0] + first_line - 1] = (tok.string[1:].strip(), own)
    return out


# ----------------------------------------------------------------- one function


class _Function:
    def __init__(self, tree: ast.FunctionDef, sig: Sig, comments: dict):
        self.tree = tree
        self.sig = sig
        self.comments = comments
        self.types: dict[str, object] = dict(sig.args)
        self.locals: dict[str, object] = {}
        self.out_names: list[str] = []
        for a in tree.args.args:
            if a.arg not in sig.args:
                self._check_unused(a.arg)
        self._infer(tree.body)

    # --- errors and names
    def _err(self, node, what: str):
        raise TranslationError(f"drsc_rt/_kernels.py line {node.lineno}: {what} (not in the translatable subset)")

    def _check_unused(self, name: str):
        for node in ast.walk(self.tree):
            if isinstance(node, ast.Name) and node.id == name:
                self._err(node, f"{self.tree.name}: argument {name!r} is used but has no C argument")

    # --- type inference
    def _set(self, name: str, t, node):
        if name in self.sig.args:  # a scalar argument may change (it is a copy in C as in Python)
            if isinstance(self.sig.args[name], Ptr):
                self._err(node, f"argument {name!r} (an array) assigned")
            return
        old = self.locals.get(name)
        if old is not None and old != t:
            if {old, t} <= {INT, BOOL}:
                t = INT
            else:
                self._err(node, f"local {name!r} is both {old} and {t}")
        self.locals[name] = t
        self.types[name] = t

    def _infer(self, body):
        for st in body:
            if isinstance(st, ast.Assign):
                if len(st.targets) != 1:
                    self._err(st, "chained assignment")
                tgt = st.targets[0]
                if isinstance(tgt, ast.Name):
                    self._set(tgt.id, self.type_of(st.value), st)
                elif isinstance(tgt, ast.Tuple):
                    if not (isinstance(st.value, ast.Call) and isinstance(st.value.func, ast.Name)):
                        self._err(st, "tuple assignment from anything but a helper's call")
                    rets = SIGNATURES[st.value.func.id].returns
                    if len(rets) != len(tgt.elts):
                        self._err(st, "tuple assignment of the wrong length")
                    for e, t in zip(tgt.elts, rets, strict=True):
                        self._set(e.id, t, st)
            elif isinstance(st, ast.AugAssign) and isinstance(st.target, ast.Name):
                self._set(st.target.id, self.type_of(st.target), st)
            elif isinstance(st, ast.For):
                if not (isinstance(st.target, ast.Name) and isinstance(st.iter, ast.Call)):
                    self._err(st, "a for loop not over range()")
                self._set(st.target.id, INT, st)
                self._infer(st.body)
            elif isinstance(st, (ast.If, ast.While)):
                self._infer(st.body)
                self._infer(st.orelse)

    def type_of(self, node):
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool):
                return BOOL
            if isinstance(node.value, int):
                return INT
            if isinstance(node.value, float):
                return DOUBLE
            self._err(node, f"constant {node.value!r}")
        if isinstance(node, ast.Name):
            if node.id in CONSTANTS:
                return INT
            if node.id not in self.types:
                self._err(node, f"name {node.id!r} used before it is assigned")
            return self.types[node.id]
        if isinstance(node, ast.Attribute):
            if isinstance(node.value, ast.Name) and node.value.id == "math":
                self._err(node, "math attribute outside a call")
            base = self.type_of(node.value)
            if isinstance(base, Ptr) and base.name not in (DOUBLE, INT):
                return _field_type(base.name, node.attr, node, base.const)
            self._err(node, f"attribute {node.attr!r} of a non-struct")
        if isinstance(node, ast.Subscript):
            if self._is_shape(node):
                return INT
            base = self.type_of(node.value)
            if not isinstance(base, Ptr):
                self._err(node, "indexing a non-array")
            return base.name if base.name in (DOUBLE, INT) else Ptr(base.name, base.const)
        if isinstance(node, ast.BinOp):
            a, b = self.type_of(node.left), self.type_of(node.right)
            if type(node.op) not in _BINOPS:
                self._err(node, f"operator {type(node.op).__name__}")
            if isinstance(node.op, ast.Div) or DOUBLE in (a, b):
                return DOUBLE
            return INT
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.Not):
                return BOOL
            if isinstance(node.op, ast.USub):
                return self.type_of(node.operand)
            self._err(node, f"unary {type(node.op).__name__}")
        if isinstance(node, (ast.Compare, ast.BoolOp)):
            return BOOL
        if isinstance(node, ast.IfExp):
            a, b = self.type_of(node.body), self.type_of(node.orelse)
            return DOUBLE if DOUBLE in (a, b) else a
        if isinstance(node, ast.Call):
            name = self._call_name(node)
            if name in ("math.isfinite",):
                return BOOL
            if name in ("math.sqrt",):
                return DOUBLE
            if name == "int":
                return INT
            if name in ("abs", "max", "min"):
                ts = {self.type_of(a) for a in node.args}
                return DOUBLE if DOUBLE in ts else INT
            if name in SIGNATURES:
                rets = SIGNATURES[name].returns
                if len(rets) != 1:
                    self._err(node, f"{name} returns a tuple: assign it to as many names")
                return rets[0]
            self._err(node, f"call of {name}")
        self._err(node, f"expression {type(node).__name__}")

    def _is_shape(self, node) -> bool:
        v = node.value
        return isinstance(v, ast.Attribute) and v.attr == "shape"

    def _call_name(self, node) -> str:
        f = node.func
        if isinstance(f, ast.Name):
            return f.id
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
            return f"{f.value.id}.{f.attr}"
        self._err(node, "call of an expression")

    # --- expressions
    def expr(self, node) -> str:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool):
                return "true" if node.value else "false"
            if isinstance(node.value, float):
                text = repr(node.value)
                return text if ("." in text or "e" in text) else text + ".0"
            return str(node.value)
        if isinstance(node, ast.Name):
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            return _c_name(node.id)
        if isinstance(node, ast.Attribute):
            self.type_of(node)  # a field the struct has
            base = node.value
            if isinstance(base, ast.Name) and isinstance(self.types.get(base.id), Ptr):
                return f"{_c_name(base.id)}->{node.attr}"  # a name pointing at one record
            return f"{self.expr(base)}.{node.attr}"
        if isinstance(node, ast.Subscript):
            if self._is_shape(node):
                arr = node.value.value
                if not (isinstance(arr, ast.Name) and arr.id in self.sig.lengths):
                    self._err(node, "shape of an array without a length argument")
                return self.sig.lengths[arr.id]
            return f"{self.expr(node.value)}[{self.expr(node.slice)}]"
        if isinstance(node, ast.BinOp):
            dbl = self.type_of(node) == DOUBLE
            a, b = self._c_operand(node.left, dbl), self._c_operand(node.right, dbl)
            return f"({a} {_BINOPS[type(node.op)]} {b})"
        if isinstance(node, ast.UnaryOp):
            op = "!" if isinstance(node.op, ast.Not) else "-"
            return f"({op}{self.expr(node.operand)})"
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) for v in node.values) + ")"
        if isinstance(node, ast.Compare):
            parts = []
            left = node.left
            for op, right in zip(node.ops, node.comparators, strict=True):
                if type(op) not in _CMPOPS:
                    self._err(node, f"comparison {type(op).__name__}")
                dbl = DOUBLE in (self.type_of(left), self.type_of(right))
                a, b = self._c_operand(left, dbl), self._c_operand(right, dbl)
                parts.append(f"({a} {_CMPOPS[type(op)]} {b})")
                left = right
            return parts[0] if len(parts) == 1 else "(" + " && ".join(parts) + ")"
        if isinstance(node, ast.IfExp):
            test = self.expr(node.test)
            test = test if test.startswith("(") and _bare(test) != test else f"({test})"  # MISRA 12.1
            return f"({test} ? {self.expr(node.body)} : {self.expr(node.orelse)})"
        if isinstance(node, ast.Call):
            name = self._call_name(node)
            args = [self.expr(a) for a in node.args]
            if node.keywords:
                self._err(node, "keyword arguments")
            if name == "math.isfinite":
                return f"isfinite({args[0]})"
            if name == "math.sqrt":
                return f"sqrt({args[0]})"
            if name == "int":  # truncation, as numba's int() of a float (the kernel converts values in range)
                return f"((int64_t)({args[0]}))"
            if name == "abs":
                return f"{'fabs' if self.type_of(node) == DOUBLE else 'llabs'}({args[0]})"
            if name in ("max", "min"):
                if len(args) != 2:
                    self._err(node, f"{name} of {len(args)} arguments")
                op = ">" if name == "max" else "<"
                return f"(({args[1]} {op} {args[0]}) ? {args[1]} : {args[0]})"
            sig = SIGNATURES.get(name)
            if sig is None:
                self._err(node, f"call of {name}")
            return f"{sig.c_name}({', '.join(self._call_args(node, sig))})"
        self._err(node, f"expression {type(node).__name__}")

    def _c_operand(self, node, want_double: bool) -> str:
        """An operand of a float operation: an int one converted explicitly, as C (and numba) would
        implicitly (the same value; MISRA C:2012 10.4 asks for the conversion in writing)."""
        text = self.expr(node)
        if want_double and self.type_of(node) in (INT, BOOL):
            if isinstance(node, ast.Constant) and not isinstance(node.value, bool):
                return f"{node.value}.0"
            return f"((double){text})"
        return text

    def _call_args(self, node, sig: Sig) -> list[str]:
        fn = _source_tree(node_func_name(node))
        names = [a.arg for a in fn.args.args]
        if len(names) != len(node.args):
            self._err(node, "a helper called with a different number of arguments")
        given = dict(zip(names, node.args, strict=True))
        out = []
        for name in sig.args:
            arg = given[name]
            ref = isinstance(sig.args[name], Ptr) and isinstance(arg, ast.Subscript)
            out.append(f"&{self.expr(arg)}" if ref else self.expr(arg))  # one record of an array
            if name in sig.lengths:
                out.append(self.expr(ast.Subscript(ast.Attribute(given[name], "shape"), ast.Constant(0))))
        return out

    # --- statements
    def stmts(self, body, indent: int, prev_line: int) -> list[str]:
        out = []
        for st in body:
            out += self._leading_comments(prev_line, st.lineno, indent)
            out += self.stmt(st, indent)
            prev_line = getattr(st, "end_lineno", st.lineno)
        return out

    def _leading_comments(self, after: int, before: int, indent: int) -> list[str]:
        pad = "    " * indent
        return [
            f"{pad}/* {self.comments[ln][0]} */"
            for ln in range(after + 1, before)
            if ln in self.comments and self.comments[ln][1]
        ]

    def _trailing(self, st) -> str:
        c = self.comments.get(st.lineno)
        return f" /* {c[0]} */" if c and not c[1] else ""

    def stmt(self, st, indent: int) -> list[str]:
        pad = "    " * indent
        if isinstance(st, ast.Expr):
            if isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
                return []  # a docstring
            if isinstance(st.value, ast.Call):
                return [f"{pad}{self.expr(st.value)};{self._trailing(st)}"]
            self._err(st, "an expression statement")
        if isinstance(st, ast.Assign):
            tgt = st.targets[0]
            if isinstance(tgt, ast.Tuple):
                call = st.value
                sig = SIGNATURES[call.func.id]
                args = self._call_args(call, sig)
                outs = [f"&{_c_name(e.id)}" for e in tgt.elts[1:]]
                return [f"{pad}{_c_name(tgt.elts[0].id)} = {sig.c_name}({', '.join(args + outs)});{self._trailing(st)}"]
            value = self.expr(st.value)
            if isinstance(tgt, ast.Name) and isinstance(self.types.get(tgt.id), Ptr):
                value = f"&{value}"  # a local pointing at one record of an array
            return [f"{pad}{self.expr(tgt)} = {value};{self._trailing(st)}"]
        if isinstance(st, ast.AugAssign):
            if type(st.op) not in _BINOPS:
                self._err(st, f"augmented {type(st.op).__name__}")
            return [f"{pad}{self.expr(st.target)} {_BINOPS[type(st.op)]}= {self.expr(st.value)};{self._trailing(st)}"]
        if isinstance(st, ast.If):
            return self._if(st, indent)
        if isinstance(st, ast.For):
            call = st.iter
            if not (isinstance(call, ast.Call) and self._call_name(call) == "range") or st.orelse:
                self._err(st, "a for loop not over range()")
            if len(call.args) == 1:
                lo, hi = "0", self.expr(call.args[0])
            elif len(call.args) == 2:
                lo, hi = self.expr(call.args[0]), self.expr(call.args[1])
            else:
                self._err(st, "range with a step")
            i = _c_name(st.target.id)
            out = [f"{pad}for ({i} = {lo}; {i} < {hi}; {i}++) {{{self._trailing(st)}"]
            out += self.stmts(st.body, indent + 1, st.lineno)
            return out + [f"{pad}}}"]
        if isinstance(st, ast.While):
            if st.orelse:
                self._err(st, "while ... else")
            out = [f"{pad}while ({_bare(self.expr(st.test))}) {{{self._trailing(st)}"]
            out += self.stmts(st.body, indent + 1, st.lineno)
            return out + [f"{pad}}}"]
        if isinstance(st, ast.Return):
            rets = self.sig.returns
            if st.value is None:
                return [f"{pad}return;"]
            if len(rets) > 1:
                if not (isinstance(st.value, ast.Tuple) and len(st.value.elts) == len(rets)):
                    self._err(st, "a return of the wrong length")
                out = [f"{pad}*{o} = {self.expr(e)};" for o, e in zip(self.out_names, st.value.elts[1:], strict=True)]
                return out + [f"{pad}return {self.expr(st.value.elts[0])};{self._trailing(st)}"]
            return [f"{pad}return {self.expr(st.value)};{self._trailing(st)}"]
        if isinstance(st, ast.Pass):
            return []
        self._err(st, f"statement {type(st).__name__}")

    #: if / else-if / else / end of an if statement ({} is the condition); _StFunction has ST's
    IF_SYNTAX = ("if ({}) {{", "}} else if ({}) {{", "} else {", "}")

    def _cond(self, test) -> str:
        return _bare(self.expr(test))  # clang's -Wparentheses-equality refuses `if ((a == b))`

    def _if(self, st: ast.If, indent: int) -> list[str]:
        """An if with its elif chain and else, in the syntax of IF_SYNTAX."""
        pad = "    " * indent
        first, elif_, else_, end = self.IF_SYNTAX
        out = [f"{pad}{first.format(self._cond(st.test))}{self._trailing(st)}"]
        out += self.stmts(st.body, indent + 1, st.lineno)
        orelse = st.orelse
        while len(orelse) == 1 and isinstance(orelse[0], ast.If):
            e = orelse[0]
            out.append(f"{pad}{elif_.format(self._cond(e.test))}{self._trailing(e)}")
            out += self.stmts(e.body, indent + 1, e.lineno)
            orelse = e.orelse
        if orelse:
            out.append(f"{pad}{else_}")
            out += self.stmts(orelse, indent + 1, orelse[0].lineno - 1)
        return out + [f"{pad}{end}"]

    # --- the whole function
    def signature(self) -> str:
        """``int64_t drsc_step(const drsc_ctrl_params *params, ...)``, without the storage class."""
        sig = self.sig
        params = []
        for name, t in sig.args.items():
            params.append(f"{t.c()}{name}" if isinstance(t, Ptr) else f"{t} {name}")
            if name in sig.lengths:
                params.append(f"int64_t {sig.lengths[name]}")
        if len(sig.returns) > 1:
            params += [f"{t} *out{k}" for k, t in enumerate(sig.returns[1:], start=1)]
        return f"{sig.returns[0]} {sig.c_name}({', '.join(params)})"

    def c(self) -> str:
        sig = self.sig
        params = []
        for name, t in sig.args.items():
            params.append(f"{t.c()}{name}" if isinstance(t, Ptr) else f"{t} {name}")
            if name in sig.lengths:
                params.append(f"int64_t {sig.lengths[name]}")
        ret = sig.returns[0]
        if len(sig.returns) > 1:
            self.out_names = [f"out{k}" for k in range(1, len(sig.returns))]
            params += [f"{t} *{o}" for t, o in zip(sig.returns[1:], self.out_names, strict=True)]
        storage = "DRSC_API " if sig.public else "static "
        lines = [f"{storage}{ret} {sig.c_name}({', '.join(params)})", "{"]
        if lines[0] != storage + self.signature():  # the header's prototype is this very text
            raise TranslationError(f"{sig.c_name}: prototype and definition written differently")
        for name, t in self.locals.items():
            if isinstance(t, Ptr):
                lines.append(f"    {t.c()}{_c_name(name)} = NULL;")  # MISRA C:2012 11.9
            else:
                init = {DOUBLE: "0.0", BOOL: "false"}.get(t, "0")  # of its own type (MISRA C:2012 10.3)
                lines.append(f"    {t} {_c_name(name)} = {init};")
        body = self.tree.body
        lines += self.stmts(body, 1, self.tree.body[0].lineno - 1 if body else self.tree.lineno)
        lines.append("}")
        return "\n".join(lines)


def node_func_name(node) -> str:
    return node.func.id


_TREES: dict[str, ast.FunctionDef] = {}


def _source_tree(name: str) -> ast.FunctionDef:
    return _TREES[name]


# ----------------------------------------------------------------- IEC 61131-3 Structured Text

_ST_TYPES = {DOUBLE: "LREAL", INT: "LINT", BOOL: "BOOL"}
_ST_BINOPS = {
    ast.Add: "+",
    ast.Sub: "-",
    ast.Mult: "*",
    ast.Div: "/",
    ast.Mod: "MOD",
    ast.BitOr: "OR",
    ast.BitAnd: "AND",
}
_ST_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "=", ast.NotEq: "<>"}
#: ST keywords and names a local may not take (ST is case-insensitive): such a local gets a suffix
_ST_RESERVED = frozenset(
    "and or xor not mod if then else elsif end_if for to by do end_for while end_while repeat until end_repeat "
    "return exit case of end_case var var_input var_output var_in_out var_temp end_var function end_function "
    "function_block end_function_block type end_type struct end_struct array true false t d dt tod time date "
    "real lreal int lint dint sint bool byte word dword lword string at constant retain program end_program".split()
)
#: the one-record arrays of the kernel: a single struct in ST (``params[0]`` is ``params``)
_ST_SINGLE = {"params", "state"}
_ST_NAMES = {
    "_clip": "DRSC_CLIP",
    "path_eval": "DRSC_PATH_EVAL",
    "_schedule": "DRSC_SCHEDULE",
    "_kvy": "DRSC_KVY",
    "_trip": "DRSC_TRIP",
    "_clear_faults": "DRSC_CLEAR_FAULTS",
    "_measurement_ok": "DRSC_MEASUREMENT_OK",
    **{n: "DRSC_" + n.lstrip("_").upper() for n in ("_mv_advance", "_mv_phase", "_mv_vel_change", "_mv_member")},
    **{n: "DRSC_" + n.lstrip("_").upper() for n in ("_mv_plan", "_mv_brake", "_mv_eval", "_mv_clear", "_mv_refuse")},
    **{n: "DRSC_" + n.lstrip("_").upper() for n in ("_mv_limit_ok", "_mv_new_id", "_mv_post", "_mv_reference")},
    "_mv_queue_move": "DRSC_MV_QUEUE_MOVE",
    "_mv_take": "DRSC_MV_TAKE",
    # DRSC_CMD_*: ST is case-insensitive, and DRSC_Halt is the PLCopen FB's name (drsc_rt.export.st)
    **{n: "DRSC_CMD_" + n.upper() for n in ("move_absolute", "halt", "stop", "release_stop")},
    "motion_status": "DRSC_MOTION_STATUS",
    "reset": "DRSC_RESET",
    "reset_fault": "DRSC_RESET_FAULT",
    "step": "DRSC_STEP",
}


def _st_isfinite() -> str:
    """DRSC_ISFINITE: math.isfinite with comparisons and an exact subtraction, which raise no floating-point
    exception on any IEEE input (x - x would: inf - inf signals invalid, and a PLC runtime may stop on it)."""
    from drsc_rt.export.st_literals import st_real

    half = st_real(sys.float_info.max / 2.0, "half the largest LREAL")
    return f"""\
FUNCTION DRSC_ISFINITE : BOOL
(* math.isfinite without an exception on any input: x = x (a quiet comparison) is FALSE only for NaN; the
   ordered comparisons, which signal invalid on a NaN (ABS's own x < 0 too), run only inside the IF.
   There a <= half (half the largest LREAL: MATIEC refuses the largest itself, as a literal through
   strtof and as a folded product) or a - half <= half (exact for a in (half, largest], +inf for +inf,
   no exception either) is FALSE only for +/-inf. *)
VAR_INPUT
    x : LREAL;
END_VAR
VAR
    a : LREAL;
    half : LREAL;
END_VAR
    DRSC_ISFINITE := FALSE;
    IF x = x THEN
        a := ABS(x);
        half := {half};
        DRSC_ISFINITE := (a <= half) OR ((a - half) <= half);
    END_IF;
END_FUNCTION
"""


#: named array types (matiec has no structural equivalence for anonymous arrays): per array argument
_ST_ARRAY_TYPES = {"ap": "DRSC_AXIS_PARAMS_N", "ax": "DRSC_AXIS_STATE_N", "seg": "DRSC_SEGMENT_S"}
_ST_LREAL_ARRAY = "DRSC_LREAL_N"
_ST_TABLE = "DRSC_ILC_TABLE"  # the learned feed-forward table inside DRSC_AXIS_PARAMS


def _st_table(sub) -> str:
    """The ST type name of a table field (base dtype, (length,)): DRSC_ILC_TABLE, else DRSC_LREAL_8 and the like."""
    base, shape = sub
    if len(shape) != 1 or base.kind not in "fi":
        raise TranslationError(f"a table field of {base} {shape} has no ST type")
    if base.kind == "f" and shape[0] == layout.ILC_POINTS:
        return _ST_TABLE
    return f"DRSC_{'LREAL' if base.kind == 'f' else 'LINT'}_{shape[0]}"


def _st_struct(name: str) -> str:
    return name.upper()


def _st_name(name: str) -> str:
    # an IEC identifier may not end with "_" nor contain "__" (matiec refuses both)
    return name + "_v" if name.lower() in _ST_RESERVED else name


class _StFunction(_Function):
    """The same function in Structured Text (types inferred as for C). ``n`` axes, ``n_seg`` segments."""

    def __init__(self, tree, sig, comments, n_axes: int, n_segments: int):
        super().__init__(tree, sig, comments)
        self.n_axes, self.n_segments = n_axes, n_segments
        self.st_name = _ST_NAMES[tree.name]
        self.needs_dummy = False  # a call as a statement: its result goes to a local dummy_v
        self.alias_root = {
            node.targets[0].id: node.value.value.id
            for node in ast.walk(tree)
            if isinstance(node, ast.Assign)
            and isinstance(node.targets[0], ast.Name)
            and isinstance(node.value, ast.Subscript)
            and isinstance(node.value.value, ast.Name)
            and isinstance(self.types.get(node.targets[0].id), Ptr)
        }
        # a local pointing at one record: (its array, the name of the local holding its index or None)
        self.alias: dict[str, tuple[str, str | None]] = {}
        # a scalar argument the body assigns: an input of its own name + "_in", copied into a local
        # (IEC 61131-3 implementations refuse or warn on writing a VAR_INPUT)
        self.copied = self.copied_args(tree, sig)
        seen = {}
        for name in [*sig.args, *self.locals]:
            low = _st_name(name).lower()
            if low in seen and seen[low] != name:
                self._err(tree, f"names {seen[low]!r} and {name!r} are one name in case-insensitive ST")
            seen[low] = name

    @staticmethod
    def copied_args(tree, sig) -> set:
        return {
            t.id
            for node in ast.walk(tree)
            if isinstance(node, (ast.Assign, ast.AugAssign))
            for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
            if isinstance(t, ast.Name) and t.id in sig.args and not isinstance(sig.args[t.id], Ptr)
        }

    def written_records(self) -> set:
        """Record arguments this function assigns a field of (directly, ``p.x = ...`` or ``p[i].x = ...``)."""
        out = set()
        for node in ast.walk(self.tree):
            if isinstance(node, (ast.Assign, ast.AugAssign)):
                for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                    base = t
                    while isinstance(base, (ast.Attribute, ast.Subscript)):
                        base = base.value
                    if isinstance(base, ast.Name):
                        out.add(self.alias_root.get(base.id, base.id))
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in SIGNATURES:
                out |= {a.id for a in node.args if isinstance(a, ast.Name) and isinstance(self.types.get(a.id), Ptr)}
        return out

    IF_SYNTAX = ("IF {} THEN", "ELSIF {} THEN", "ELSE", "END_IF;")

    def _cond(self, test) -> str:
        return self.expr(test)

    def _len(self, arr: str) -> int:
        return self.n_segments if arr == "seg" else self.n_axes

    # --- expressions
    def _record(self, node) -> str:
        """The ST variable of the record a Name or Subscript expression denotes."""
        if isinstance(node, ast.Name):
            if node.id in self.alias:
                arr, idx = self.alias[node.id]
                return arr if idx is None else f"{arr}[{idx}]"
            return _st_name(node.id)
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name):
            if node.value.id in _ST_SINGLE:
                return node.value.id
            return f"{node.value.id}[{self.expr(node.slice)}]"
        self._err(node, "a record that is not an array element")

    def _operand(self, node, want_double: bool) -> str:
        text = self.expr(node)
        if want_double and self.type_of(node) == INT:
            if isinstance(node, ast.Constant):
                return f"{node.value}.0"
            return f"LINT_TO_LREAL({text})"
        return text

    def expr(self, node) -> str:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool):
                return "TRUE" if node.value else "FALSE"
            if isinstance(node.value, float):
                return _st_real(node.value)
            return str(node.value)
        if isinstance(node, ast.Name):
            if node.id in CONSTANTS:
                return f"{_CONSTANT_VALUES[node.id]} (* {node.id} *)"
            return _st_name(node.id)
        if isinstance(node, ast.Attribute):
            self.type_of(node)
            return f"{self._record(node.value)}.{node.attr}"
        if isinstance(node, ast.Subscript):
            if self._is_shape(node):
                return str(self._len(node.value.value.id))
            t = self.type_of(node)
            if isinstance(t, Ptr):
                return self._record(node)
            return f"{self.expr(node.value)}[{self.expr(node.slice)}]"
        if isinstance(node, ast.BinOp):
            dbl = self.type_of(node) == DOUBLE
            a, b = self._operand(node.left, dbl), self._operand(node.right, dbl)
            if isinstance(node.op, (ast.BitOr, ast.BitAnd)):  # bit operations are for ANY_BIT: via LWORD
                return f"LWORD_TO_LINT(LINT_TO_LWORD({a}) {_ST_BINOPS[type(node.op)]} LINT_TO_LWORD({b}))"
            return f"({a} {_ST_BINOPS[type(node.op)]} {b})"
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.Not):
                return f"(NOT {self.expr(node.operand)})"
            return f"(-{self.expr(node.operand)})"
        if isinstance(node, ast.BoolOp):
            op = " AND " if isinstance(node.op, ast.And) else " OR "
            return "(" + op.join(self.expr(v) for v in node.values) + ")"
        if isinstance(node, ast.Compare):
            parts = []
            left = node.left
            for op, right in zip(node.ops, node.comparators, strict=True):
                dbl = DOUBLE in (self.type_of(left), self.type_of(right))
                parts.append(f"({self._operand(left, dbl)} {_ST_CMPOPS[type(op)]} {self._operand(right, dbl)})")
                left = right
            return parts[0] if len(parts) == 1 else "(" + " AND ".join(parts) + ")"
        if isinstance(node, ast.IfExp):
            self._err(node, "a conditional expression inside a larger expression (ST: assign or return it)")
        if isinstance(node, ast.Call):
            name = self._call_name(node)
            if name == "math.isfinite":
                return f"DRSC_ISFINITE({self.expr(node.args[0])})"
            if name == "math.sqrt":
                return f"SQRT({self.expr(node.args[0])})"
            if name == "int":  # IEC's conversion rounds to nearest: the kernel corrects it to a floor
                return f"LREAL_TO_LINT({self._operand(node.args[0], True)})"
            if name == "abs":
                return f"ABS({self.expr(node.args[0])})"
            if name in ("max", "min"):
                dbl = self.type_of(node) == DOUBLE
                a, b = (self._operand(x, dbl) for x in node.args)
                op = ">" if name == "max" else "<"
                return f"SEL({b} {op} {a}, {a}, {b})"
            sig = SIGNATURES.get(name)
            if sig is None:
                self._err(node, f"call of {name}")
            return f"{_ST_NAMES[name]}({', '.join(self._st_call_args(node, name))})"
        return super().expr(node)

    def _st_call_args(self, node, name: str, outs=()) -> list[str]:
        fn = _source_tree(name)
        sig = SIGNATURES[name]
        given = dict(zip([a.arg for a in fn.args.args], node.args, strict=True))
        copied = _StFunction.copied_args(fn, sig)
        out = []
        for arg, t in sig.args.items():
            value = given[arg]
            if isinstance(t, Ptr) and t.name != DOUBLE:
                out.append(f"{arg} := {self._record(value)}")
            elif isinstance(t, Ptr):
                out.append(f"{arg} := {self.expr(value)}")
            else:
                name = f"{arg}_in" if arg in copied else _st_name(arg)
                out.append(f"{name} := {self._operand(value, t == DOUBLE)}")
        out += [f"out{k} := {o}" for k, o in enumerate(outs, start=1)]
        return out

    # --- statements
    def _leading_comments(self, after: int, before: int, indent: int) -> list[str]:
        pad = "    " * indent
        return [
            f"{pad}(* {_st_comment(self.comments[ln][0])} *)"
            for ln in range(after + 1, before)
            if ln in self.comments and self.comments[ln][1]
        ]

    def _trailing(self, st) -> str:
        c = self.comments.get(st.lineno)
        return f" (* {_st_comment(c[0])} *)" if c and not c[1] else ""

    def _assign_value(self, target_type, value) -> str:
        return self._operand(value, target_type == DOUBLE)

    def stmt(self, st, indent: int) -> list[str]:
        pad = "    " * indent
        if isinstance(st, ast.Expr):
            if isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
                return []
            if isinstance(st.value, ast.Call):  # IEC: a function call only inside an expression
                self.needs_dummy = True
                return [f"{pad}dummy_v := {self.expr(st.value)};{self._trailing(st)}"]
            self._err(st, "an expression statement")
        if isinstance(st, ast.Assign):
            tgt = st.targets[0]
            if isinstance(tgt, ast.Tuple):
                call = st.value
                outs = [_st_name(e.id) for e in tgt.elts[1:]]
                args = self._st_call_args(call, call.func.id, outs)
                return [f"{pad}{_st_name(tgt.elts[0].id)} := {_ST_NAMES[call.func.id]}({', '.join(args)});"]
            if isinstance(tgt, ast.Name) and isinstance(self.types.get(tgt.id), Ptr):
                # a local naming one record: remember which, and keep its index in a local of its own
                v = st.value
                if not (isinstance(v, ast.Subscript) and isinstance(v.value, ast.Name)):
                    self._err(st, "a record alias that is not an array element")
                if v.value.id in _ST_SINGLE:
                    self.alias[tgt.id] = (v.value.id, None)
                    return []
                idx = f"{_st_name(tgt.id)}_i"
                self.alias[tgt.id] = (v.value.id, idx)
                return [f"{pad}{idx} := {self.expr(v.slice)};{self._trailing(st)}"]
            ttype = self.type_of(tgt)
            if isinstance(st.value, (ast.IfExp, ast.BoolOp)):
                return self._guarded(self.expr(tgt), ttype, st.value, indent, self._trailing(st), tgt)
            return [f"{pad}{self.expr(tgt)} := {self._assign_value(ttype, st.value)};{self._trailing(st)}"]
        if isinstance(st, ast.AugAssign):
            ttype = self.type_of(tgt := st.target)
            value = ast.BinOp(tgt, st.op, st.value)
            ast.copy_location(value, st)
            return [f"{pad}{self.expr(tgt)} := {self._assign_value(ttype, value)};{self._trailing(st)}"]
        if isinstance(st, ast.If):
            return self._if(st, indent)
        if isinstance(st, ast.For):
            call = st.iter
            if not (isinstance(call, ast.Call) and self._call_name(call) == "range") or st.orelse:
                self._err(st, "a for loop not over range()")
            lo, hi = ("0", call.args[0]) if len(call.args) == 1 else (self.expr(call.args[0]), call.args[1])
            # a WHILE, not FOR i := lo TO hi - 1: MATIEC's iec2c runs a FOR whose start equals its end zero
            # times (IEC 61131-3: once), so one axis, or the sync check's 1 TO n - 1 with two, would not run
            i = _st_name(st.target.id)
            out = [f"{pad}{i} := {lo};", f"{pad}WHILE {i} < {self.expr(hi)} DO{self._trailing(st)}"]
            out += self.stmts(st.body, indent + 1, st.lineno)
            return out + [f"{pad}    {i} := {i} + 1;", f"{pad}END_WHILE;"]
        if isinstance(st, ast.While):
            out = [f"{pad}WHILE {self.expr(st.test)} DO{self._trailing(st)}"]
            out += self.stmts(st.body, indent + 1, st.lineno)
            return out + [f"{pad}END_WHILE;"]
        if isinstance(st, ast.Return):
            rets = self.sig.returns
            name = self.st_name
            if st.value is None:
                return [f"{pad}{name} := TRUE;", f"{pad}RETURN;"]
            if len(rets) > 1:
                out = [
                    f"{pad}out{k} := {self._operand(e, t == DOUBLE)};"
                    for k, (e, t) in enumerate(zip(st.value.elts[1:], rets[1:], strict=True), start=1)
                ]
                return out + [f"{pad}{name} := {self.expr(st.value.elts[0])};{self._trailing(st)}", f"{pad}RETURN;"]
            if isinstance(st.value, (ast.IfExp, ast.BoolOp)):
                return [*self._guarded(name, rets[0], st.value, indent, self._trailing(st)), f"{pad}RETURN;"]
            return [f"{pad}{name} := {self._assign_value(rets[0], st.value)};{self._trailing(st)}", f"{pad}RETURN;"]
        if isinstance(st, ast.Pass):
            return []
        self._err(st, f"statement {type(st).__name__}")

    def _guarded(self, target: str, ttype, value, indent: int, trailing: str = "", tgt_node=None) -> list[str]:
        """``target := value`` for a conditional expression or an and/or, as IF statements that compute
        only the operand that is taken (SEL and IEC's AND/OR evaluate every operand: ``isfinite(x) and
        x <= hi`` would compare a NaN, which signals invalid). Nested conditionals become ELSIF, nested
        and/or nested IFs; the target is the running value of an and/or, so it may not be an operand."""
        pad = "    " * indent
        if isinstance(value, ast.IfExp):
            out = [f"{pad}IF {self.expr(value.test)} THEN{trailing}"]
            out += self._guarded(target, ttype, value.body, indent + 1)
            orelse = value.orelse
            while isinstance(orelse, ast.IfExp):
                out.append(f"{pad}ELSIF {self.expr(orelse.test)} THEN")
                out += self._guarded(target, ttype, orelse.body, indent + 1)
                orelse = orelse.orelse
            out.append(f"{pad}ELSE")
            out += self._guarded(target, ttype, orelse, indent + 1)
            return out + [f"{pad}END_IF;"]
        if isinstance(value, ast.BoolOp):
            if tgt_node is not None and isinstance(tgt_node, ast.Name):
                later = [n for v in value.values[1:] for n in ast.walk(v)]
                if any(isinstance(n, ast.Name) and n.id == tgt_node.id for n in later):
                    self._err(value, f"{tgt_node.id!r} assigned an and/or that reads it after the first operand")
            out = self._guarded(target, BOOL, value.values[0], indent)
            out[0] += trailing
            test = target if isinstance(value.op, ast.And) else f"NOT {target}"
            inner = out
            depth = indent
            for v in value.values[1:]:
                depth += 1
                inner.append(f"{'    ' * (depth - 1)}IF {test} THEN")
                inner += self._guarded(target, BOOL, v, depth)
            for d in range(depth, indent, -1):
                inner.append(f"{'    ' * (d - 1)}END_IF;")
            return inner
        return [f"{pad}{target} := {self._assign_value(ttype, value)};{trailing}"]

    def st(self) -> str:
        sig = self.sig
        ret = sig.returns[0]
        rtype = "BOOL" if ret == VOID else _ST_TYPES[ret]
        lines = [f"FUNCTION {self.st_name} : {rtype}"]
        doc = ast.get_docstring(self.tree)
        if doc:
            lines.append(f"(* {_st_comment(doc.splitlines()[0])} *)")
        # a single record the function only reads is a VAR_INPUT (matiec's C for an array element passed to
        # a VAR_IN_OUT does not compile: `&(AP).table[(&(P_I)) - (0)]`); what it writes stays VAR_IN_OUT
        written = self.written_records()
        single = {n for n, t in sig.args.items() if isinstance(t, Ptr) and t.name != DOUBLE}
        single -= set(_ST_ARRAY_TYPES)
        ro = [(n, sig.args[n]) for n in sig.args if n in single and n not in written]
        ins = [(n, t) for n, t in sig.args.items() if not isinstance(t, Ptr)]
        refs = [(n, t) for n, t in sig.args.items() if isinstance(t, Ptr) and (n, t) not in ro]
        if ins or ro:
            lines.append("VAR_INPUT")
            lines += [f"    {n + '_in' if n in self.copied else _st_name(n)} : {_ST_TYPES[t]};" for n, t in ins]
            lines += [f"    {n} : {_st_struct(t.name)};" for n, t in ro]
            lines.append("END_VAR")
        if refs or len(sig.returns) > 1:
            lines.append("VAR_IN_OUT")
            for n, t in refs:
                if t.name == DOUBLE:
                    lines.append(f"    {n} : {_ST_LREAL_ARRAY};")
                elif n in _ST_ARRAY_TYPES:
                    lines.append(f"    {n} : {_ST_ARRAY_TYPES[n]};")
                else:  # one record (params, state, a helper's p)
                    lines.append(f"    {n} : {_st_struct(t.name)};")
            lines += [f"    out{k} : {_ST_TYPES[t]};" for k, t in enumerate(sig.returns[1:], start=1)]
            lines.append("END_VAR")
        body = self.stmts(self.tree.body, 1, self.tree.body[0].lineno - 1)  # fills self.alias
        local = [(n, sig.args[n]) for n in sorted(self.copied)]
        local += [(n, t) for n, t in self.locals.items() if not isinstance(t, Ptr)]
        body = [f"    {_st_name(n)} := {n}_in;" for n in sorted(self.copied)] + body
        idx = [f"{_st_name(n)}_i" for n, (arr, i) in self.alias.items() if i is not None]
        if local or idx or self.needs_dummy:
            lines.append("VAR")
            lines += [f"    {_st_name(n)} : {_ST_TYPES[t]};" for n, t in local]
            lines += [f"    {i} : LINT;" for i in idx]
            lines += ["    dummy_v : BOOL;"] if self.needs_dummy else []
            lines.append("END_VAR")
        return "\n".join([*lines, *body, "END_FUNCTION", ""])


def _st_real(v: float) -> str:
    """An LREAL literal that reads back as exactly ``v`` (17 significant digits)."""
    text = f"{v:.17g}"
    if "e" in text:
        mant, exp = text.split("e")
        mant = mant if "." in mant else mant + ".0"
        return f"{mant}E{int(exp)}"
    return text if "." in text else text + ".0"


def _st_comment(text: str) -> str:
    return text.replace("(*", "( *").replace("*)", "* )")


def _st_types(n_axes: int, n_segments: int) -> str:
    """One TYPE ... END_TYPE per type (blark, the TwinCAT parser, takes one type per block)."""
    out = []
    subs = {dt.fields[f][0].subdtype for _, dt in STRUCTS for f in dt.names}
    tables = sorted((s for s in subs if s is not None), key=str)
    for sub in tables:
        base = "LREAL" if sub[0].kind == "f" else "LINT"
        out += ["TYPE", f"    {_st_table(sub)} : ARRAY[0..{sub[1][0] - 1}] OF {base};", "END_TYPE", ""]
    for name, dt in STRUCTS:
        out += ["TYPE", f"    {_st_struct(name)} : STRUCT"]
        for f in dt.names:
            fdt = dt.fields[f][0]
            if fdt.subdtype is not None:  # a table field: a named type (matiec needs names for arrays)
                out.append(f"        {f} : {_st_table(fdt.subdtype)};")
            else:
                out.append(f"        {f} : {'LREAL' if fdt.kind == 'f' else 'LINT'};")
        out += ["    END_STRUCT;", "END_TYPE", ""]
    for name, text in (
        ("DRSC_AXIS_PARAMS_N", f"ARRAY[0..{n_axes - 1}] OF DRSC_AXIS_PARAMS"),
        ("DRSC_AXIS_STATE_N", f"ARRAY[0..{n_axes - 1}] OF DRSC_AXIS_STATE"),
        ("DRSC_SEGMENT_S", f"ARRAY[0..{n_segments - 1}] OF DRSC_SEGMENT"),
        (_ST_LREAL_ARRAY, f"ARRAY[0..{n_axes - 1}] OF LREAL"),
    ):
        out += ["TYPE", f"    {name} : {text};", "END_TYPE", ""]
    return "\n".join(out)


def to_st(n_axes: int, n_segments: int) -> str:
    """The ST text of the kernel: the struct TYPEs, DRSC_ISFINITE, the helpers, DRSC_RESET, DRSC_RESET_FAULT
    and DRSC_STEP, for arrays of ``n_axes`` axes and ``n_segments`` path segments."""
    source = inspect.getsource(_kernels)
    module = ast.parse(source)
    comments = _comments(source, 1)
    for node in module.body:
        if isinstance(node, ast.FunctionDef):
            _TREES[node.name] = node
    parts = [
        "(* GENERATED from drsc_rt/_kernels.py by drsc_rt.export.translate.to_st; do not edit. *)",
        "(* IEC 61131-3 Structured Text, the subset CODESYS, TwinCAT 3 and OpenPLC (matiec) accept. *)",
        "",
        _st_types(n_axes, n_segments),
        _st_isfinite(),
    ]
    for name in ORDER:
        parts.append(_StFunction(_TREES[name], SIGNATURES[name], comments, n_axes, n_segments).st())
    return "\n".join(parts)


HEAD = """\
/* drsc_step.c: the DRSC controller step in C99, GENERATED from drsc_rt/_kernels.py by
 * `python3 -m drsc_rt.export.translate`; do not edit: change the kernel and regenerate.
 *
 * The specification is the kernel's docstrings (drsc_rt/_kernels.py::step). The translator keeps the
 * order of every floating-point operation (each one parenthesised as Python parsed it), so with IEEE
 * double, no -ffast-math and no FMA contraction (-ffp-contract=off) it gives the numba kernel's results
 * to the last bit: tests/test_export.py. The flag is needed wherever the target has a fused multiply-add
 * (aarch64, ARMv7 VFPv4/ARMv8, Cortex-M7's fpv5, x86 with -mfma or -march=native): gcc contracts a*b+c
 * by default in its GNU modes (-std=gnu99, its default; -std=c99 alone turns it off in gcc), clang in
 * every mode, -std=c99 too (clang 14: 34 fused operations here on aarch64 and x86 haswell without it).
 *
 * RT-safe: no allocation, no I/O, no libc beyond <math.h> (sqrt, fabs, isfinite). The structs are
 * drsc_layout.h, generated from the numpy dtypes (drsc_rt.layout), so a numpy structured array's
 * buffer is an array of these structs.
 *
 * Build (what drsc_rt.export.build does):
 *     cc -O2 -std=c99 -fno-fast-math -ffp-contract=off -fPIC -shared drsc_step.c -o libdrsc_step.so -lm
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "drsc_layout.h"
#include "drsc_step.h" /* the prototypes of the public functions below, generated with them */
"""

H_HEAD = """\
/* drsc_step.h: the prototypes of drsc_step.c's public functions, GENERATED with it from
 * drsc_rt/_kernels.py by `python3 -m drsc_rt.export.translate`; do not edit. drsc_step.c includes it, so a
 * prototype that differs from its definition is a compile error; drsc.h includes it for the API.
 * Contracts: drsc.h and the kernel's docstrings (drsc_rt/_kernels.py). */
#ifndef DRSC_STEP_H
#define DRSC_STEP_H

#include <stdint.h>

#include "drsc_layout.h"

#ifndef DRSC_API /* define it (empty, or your toolchain's export attribute) to override */
#if defined(_WIN32)
#define DRSC_API __declspec(dllexport)
#elif defined(__GNUC__) || defined(__clang__)
#define DRSC_API __attribute__((visibility("default")))
#else
#define DRSC_API
#endif
#endif

#ifdef __cplusplus
extern "C" {
#endif
"""

H_TAIL = """
/* n_ticks steps in a row (drsc_step.c's drsc_run) */
DRSC_API int64_t drsc_run(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap,
                          const drsc_segment *seg, int64_t n_seg, drsc_ctrl_state *state, drsc_axis_state *ax,
                          int64_t n_ax, const double *x_series, double *y_series, int64_t n_ticks, int64_t stride);

/* sizeof and offsetof of every struct field (drsc_layout.h) */
DRSC_API int64_t drsc_layout_offsets(int64_t *out);

#ifdef __cplusplus
}
#endif

#endif /* DRSC_STEP_H */
"""

TAIL = """
/* n_ticks steps in a row: row k of x_series (n_ticks x n_axes, C order) in,
 * row k of y_series out. Returns the OR of the fault bits. The speed anchor
 * of the benchmarks (the loop runs in C, no call overhead per sample). */
DRSC_API int64_t drsc_run(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap,
                          const drsc_segment *seg, int64_t n_seg, drsc_ctrl_state *state, drsc_axis_state *ax,
                          int64_t n_ax, const double *x_series, double *y_series, int64_t n_ticks, int64_t stride)
{
    int64_t status = 0;
    for (int64_t k = 0; k < n_ticks; k++) {
        status |= drsc_step(params, ap, n_ap, seg, n_seg, state, ax, n_ax, x_series + (k * stride), stride,
                            y_series + (k * stride), stride);
    }
    return status;
}

/* sizeof and offsetof of every struct field (see drsc_layout.h); returns how many were written */
DRSC_API int64_t drsc_layout_offsets(int64_t *out)
{
    drsc_layout_offsets_fill(out);
    return DRSC_LAYOUT_N_OFFSETS;
}
"""


def to_c() -> str:
    """The text of drsc_step.c, translated from the kernel's current source."""
    source = inspect.getsource(_kernels)
    module = ast.parse(source)
    comments = _comments(source, 1)
    for node in module.body:
        if isinstance(node, ast.FunctionDef):
            _TREES[node.name] = node
    parts = [HEAD]
    for name in ORDER:
        if name not in _TREES:
            raise TranslationError(f"drsc_rt/_kernels.py has no function {name!r}")
        tree = _TREES[name]
        doc = ast.get_docstring(tree)
        parts.append(f"\n/* {tree.name}: {doc.splitlines()[0]} */" if doc else f"\n/* {tree.name} */")
        parts.append(_Function(tree, SIGNATURES[name], comments).c())
    parts.append(TAIL)
    return "\n".join(parts)


def to_h() -> str:
    """The text of drsc_step.h: the prototypes of the public functions of to_c(), in its order."""
    to_c()  # parses the kernel into _TREES
    parts = [H_HEAD]
    for name in ORDER:
        sig = SIGNATURES[name]
        if sig.public:
            doc = ast.get_docstring(_TREES[name])
            parts.append(f"/* {name}: {doc.splitlines()[0]} */" if doc else f"/* {name} */")
            parts.append(f"DRSC_API {_Function(_TREES[name], sig, {}).signature()};\n")
    parts.append(H_TAIL)
    return "\n".join(parts)


def main() -> int:
    C_PATH.write_text(to_c(), encoding="utf-8")
    print(f"wrote {C_PATH}")
    H_PATH.write_text(to_h(), encoding="utf-8")
    print(f"wrote {H_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
