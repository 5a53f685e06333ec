"""The controller a user meets: validate once, allocate once, then ``step()`` each period.

>>> ctrl = Controller({"mode": "drsc", "k": 4.0}, {"start_mm": -55.0,
...                   "move": [{"to_mm": -10.0, "duration_s": 1.0}]}, n_axes=2)
>>> ctrl.reset([-55.0, -55.0])
>>> status = ctrl.step(np.array([-55.0, -55.0]))   # returns 0 while healthy
>>> ctrl.command                                     # valve commands, V

For use from a user's own numba code, ``ctrl.kernel`` is the ``@njit`` step
function and ``ctrl.arrays`` its first five arguments:
``kernel(*ctrl.arrays, x_meas_mm, y_cmd_v)``.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from drsc_rt import _kernels
from drsc_rt.config import build_params, resolve_controller
from drsc_rt.errors import ConfigError
from drsc_rt.faults import fault_message
from drsc_rt.layout import (
    AXIS_STATE,
    CTRL_STATE,
    ILC_DL_MIN_S,
    ILC_L0_MAX_S,
    ILC_POINTS,
    MODE_MASTER_SLAVE,
    MODE_NAMES,
    REACTION_NAMES,
)
from drsc_rt.motion import MotionStatus
from drsc_rt.planner import build_segments, resolve_path

try:  # the C extension behind Controller.bind (built at install when a C compiler is there)
    from drsc_rt import _bound
except ImportError:  # pragma: no cover - depends on the install
    _bound = None

__all__ = ["Controller"]


class Controller:
    """A DRSC (or independent, or master/slave) controller for N >= 2 axes.

    Parameters
    ----------
    controller : dict
        The ``[controller]`` table (see drsc_rt.config for every key, unit and range).
    path : dict
        The ``[path]`` table (see drsc_rt.planner).
    n_axes : int
        Number of axes, >= 2.
    dt_s : float
        Fixed sample period, s (1 ms by default; any fixed period works).

    Construction validates everything and raises ConfigError with a one-line
    message; it is not RT-safe. ``step`` is RT-safe.
    """

    def __init__(self, controller: dict, path: dict, n_axes: int = 2, dt_s: float = 1e-3):
        if isinstance(n_axes, bool) or not isinstance(n_axes, int) or n_axes < 2:
            raise ConfigError(f"n_axes = {n_axes!r} must be an integer >= 2")
        self.config = resolve_controller(controller, n_axes)
        self.path = resolve_path(path)
        self.params, self.axis_params, self.segments = build_params(self.config, self.path, n_axes, dt_s)
        self.state = np.zeros(1, CTRL_STATE)
        self.axis_state = np.zeros(n_axes, AXIS_STATE)
        self.command = np.zeros(n_axes)
        self.n_axes = n_axes
        self._io_shape = (n_axes,)
        self.dt_s = float(dt_s)
        self.kernel = _kernels.step
        self._arrays = (self.params, self.axis_params, self.segments, self.state, self.axis_state)
        self._targets = [0, math.nan]  # the position of the last command given (NaN for a halt or stop)
        self.reset(np.full(n_axes, self.path["start_mm"]))

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        """(params, axis_params, segments, state, axis_state): the kernel's first five arguments."""
        return self._arrays

    @property
    def mode(self) -> str:
        return MODE_NAMES[int(self.params[0]["mode"])]

    def reset(self, x0_mm, y0_v=None) -> None:
        """Start at rest at ``x0_mm`` with the command ``y0_v`` holding the axes (bumpless). Not RT-safe."""
        x0 = np.ascontiguousarray(x0_mm, dtype=np.float64)
        y0 = np.zeros(self.n_axes) if y0_v is None else np.ascontiguousarray(y0_v, dtype=np.float64)
        if x0.shape != (self.n_axes,) or y0.shape != (self.n_axes,):
            raise ConfigError(f"reset needs {self.n_axes} positions (mm) and {self.n_axes} commands (V)")
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(y0))):
            raise ConfigError("reset positions and commands must be finite")
        _kernels.reset(*self.arrays, x0, y0)
        self.command[:] = y0

    def replan_start(self, start_mm: float) -> None:
        """Move the path's start to ``start_mm`` (the moves and their times unchanged). Not RT-safe.

        The segments are rewritten in place (their number depends on the moves only), so ``arrays`` and
        a ``bind``-ing stay valid; call ``reset`` after it. For a start where the axes are, e.g. a HIL
        run that starts from the positions the drives report (``drsc hil ... --start-from-measured``).
        """
        if isinstance(start_mm, bool) or not isinstance(start_mm, (int, float)) or not np.isfinite(start_mm):
            raise ConfigError(f"replan_start: start_mm = {start_mm!r} must be a finite number (mm)")
        path = dict(self.path, start_mm=float(start_mm))
        segments = build_segments(path["start_mm"], path["start_delay_s"], path["move"])
        self.segments[:] = segments
        self.params[0]["x_final_mm"] = segments[-1]["x1_mm"]
        self.path = path

    def step(self, x_meas_mm: np.ndarray, y_cmd_v: np.ndarray | None = None) -> int:
        """One sample period. RT-safe.

        ``x_meas_mm`` are the measured positions, mm; the valve commands (V)
        go to ``y_cmd_v`` if given, else to ``self.command``. Returns the
        latched fault bits (0 = healthy); see ``fault_message`` for the text.

        Both must be C-contiguous float64 numpy arrays, y writeable and
        separate from x. Another type raises a one-line ConfigError naming
        what is wrong (numba's dispatcher refuses the call, then the arrays are
        checked to say why; the same array passed as x and y is refused up
        front; overlapping views of one buffer are not checked here, ``bind``
        checks them). An array of another shape than (N,) is refused the
        same way before the kernel runs (nothing is stepped; the kernel
        itself, ``ctrl.kernel`` or the C library, makes arrays shorter than N
        FAULT_BAD_ARGUMENT), and whatever finite or non-finite values the
        arrays hold, the kernel never raises: bad samples are fault bits.
        """
        y = self.command if y_cmd_v is None else y_cmd_v
        if x_meas_mm is y:
            raise ConfigError("step: x_meas_mm and y_cmd_v must be separate arrays (the same array was given)")
        try:
            shaped = x_meas_mm.shape == self._io_shape and y.shape == self._io_shape
        except AttributeError:  # not an array: _check_io says so
            shaped = False
        if not shaped:
            self._check_io(x_meas_mm, y)
        try:
            return self.kernel(*self.arrays, x_meas_mm, y)
        except TypeError:  # numba found no signature for these arguments: say which and why, in one line
            self._check_io(x_meas_mm, y)
            raise

    def _check_io(self, x, y) -> None:
        """Raise the ConfigError that says why ``step`` cannot take (x, y). Not RT-safe."""
        n = self.n_axes
        for name, arr, write in (("x_meas_mm", x, False), ("y_cmd_v", y, True)):
            if not isinstance(arr, np.ndarray):
                raise ConfigError(
                    f"step: {name} must be a numpy float64 array of shape ({n},), not {type(arr).__name__}"
                )
            if arr.dtype != np.float64 or arr.shape != (n,) or not arr.flags.c_contiguous:
                raise ConfigError(
                    f"step: {name} must be a C-contiguous float64 array of shape ({n},), got {arr.dtype} "
                    f"{arr.shape}{'' if arr.flags.c_contiguous else ' non-contiguous'}"
                )
            if write and not arr.flags.writeable:
                raise ConfigError(f"step: {name} must be writeable (the commands are written into it)")
        if np.shares_memory(x, y):
            raise ConfigError("step: x_meas_mm and y_cmd_v must be separate arrays (they share memory)")

    def bind(self, x_meas_mm: np.ndarray, y_cmd_v: np.ndarray):
        """Return ``step`` bound to these two arrays: the fastest way to call the controller from Python.

        >>> step = ctrl.bind(x, y)      # once, before the loop (not RT-safe: compiles the @cfunc)
        >>> status = step()             # each period: reads x, writes y, returns the fault bits
        >>> status = step(x1, x2)       # the same, after writing the N positions (floats) into x

        It calls the kernel's ``@cfunc`` (drsc_rt._cfunc) with every argument
        converted once: through the C extension drsc_rt._bound (one vectorcall,
        about 0.1 us per call with the step), or, where that was not built (no C
        compiler at install), through cffi (about 1.4 us per call). See
        docs/benchmarks.md, figure 2. Keep ``x_meas_mm`` and ``y_cmd_v`` in
        place: refill them, do not rebind the names (the callable keeps them alive).
        """
        from drsc_rt._cfunc import step_cfunc
        from drsc_rt.export.build import step_args

        for name, arr in (("x_meas_mm", x_meas_mm), ("y_cmd_v", y_cmd_v)):
            if not (isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.flags.c_contiguous):
                raise ConfigError(f"bind: {name} must be a C-contiguous float64 numpy array")
            if not arr.flags.writeable:
                raise ConfigError(f"bind: {name} must be writeable")
            if arr.shape != (self.n_axes,):
                raise ConfigError(f"bind: {name} must have shape ({self.n_axes},), got {arr.shape}")
        x, y = x_meas_mm, y_cmd_v
        if np.shares_memory(x, y):
            raise ConfigError("bind: x_meas_mm and y_cmd_v must be separate arrays (they share memory)")
        args = step_args(self.arrays, x, y)
        keepalive = (self, *self.arrays, x, y)  # every array a pointer points into lives as long as the callable
        if _bound is not None:
            return _bound.BoundStep(step_cfunc.address, args, keepalive)
        return _CffiBoundStep(step_cfunc.address, args, x, keepalive)

    @property
    def fault(self) -> int:
        return int(self.state[0]["fault"])

    @property
    def fault_message(self) -> str | None:
        """One line describing the latched fault and the reaction, or None."""
        s = self.state[0]
        return fault_message(int(s["fault"]), int(s["fault_axis"]), int(s["fault_tick"]), self.dt_s, int(s["reaction"]))

    @property
    def reaction(self) -> str:
        """What the latched faults make the controller do: "status" (running), "hold" or "fault"."""
        return REACTION_NAMES[int(self.state[0]["reaction"])]

    @property
    def warning(self) -> int:
        """Latched bits of the checks configured status-only (drsc_rt.faults); they change no output."""
        return int(self.state[0]["warning"])

    @property
    def warning_message(self) -> str | None:
        """One line naming the status-only detections, or None."""
        return fault_message(self.warning, dt_s=self.dt_s, reaction=0)

    def set_feedforward(self, table_mm_s, l0_s: float, dl_s: float) -> None:
        """Load a learned velocity feed-forward per axis over l (drsc_rt.learning). Not RT-safe.

        ``table_mm_s`` is (n_axes, n) with 2 <= n <= layout.ILC_POINTS: axis i's inner loop adds
        table[i, k] (mm/s of demanded velocity, linearly interpolated) at l = l0_s + k dl_s, the first
        value before l0_s and the last after the table's end. In DRSC it is indexed by the delayed l,
        so it follows the path, not the clock. ``clear_feedforward`` switches it off.
        """
        tab = np.asarray(table_mm_s, dtype=np.float64)
        if tab.ndim != 2 or tab.shape[0] != self.n_axes or not 2 <= tab.shape[1] <= ILC_POINTS:
            raise ConfigError(
                f"set_feedforward: the table must be ({self.n_axes}, n) with 2 <= n <= {ILC_POINTS}, got {tab.shape}"
            )
        if not np.all(np.isfinite(tab)):
            raise ConfigError("set_feedforward: every table value must be finite (mm/s)")
        for name, v, lo, hi in (("l0_s", l0_s, -ILC_L0_MAX_S, ILC_L0_MAX_S), ("dl_s", dl_s, ILC_DL_MIN_S, np.inf)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not lo <= v <= hi:
                raise ConfigError(
                    f"set_feedforward: {name} = {v!r} must be a finite number of seconds in [{lo:g}, {hi:g}]"
                )
        self.axis_params["ilc_ff_mm_s"][:] = 0.0
        self.axis_params["ilc_ff_mm_s"][:, : tab.shape[1]] = tab
        p = self.params[0]
        p["ilc_n"] = tab.shape[1]
        p["ilc_l0_s"] = float(l0_s)
        p["ilc_dl_s"] = float(dl_s)

    def clear_feedforward(self) -> None:
        """Switch the learned feed-forward off (the table is kept, unused). Not RT-safe."""
        self.params[0]["ilc_dl_s"] = 0.0

    # ------------------------------------------------------------- commanded motion (drsc_rt.motion)

    def move_absolute(
        self,
        position_mm: float,
        velocity_mm_s: float,
        acceleration_mm_s2: float,
        deceleration_mm_s2: float,
        jerk_mm_s3: float,
        buffered: bool = False,
    ) -> int:
        """Command a jerk-limited, time-optimal move of the group to rest at ``position_mm`` (PLCopen
        MC_MoveAbsolute). RT-safe in the kernel (it writes the command into the state); takes effect at the
        next step, planned in l from the reference there, aborting the motion in progress (``buffered``:
        queued, started when the motion before it is done; at most layout.MV_QUEUE queued). Returns the
        command's id. A bad command (a limit NaN, infinite or <= 0, a target outside a stroke or the soft
        limits, while stopped or with a fault latched) is refused: ``motion.error``, ``motion.error_id``
        (drsc_rt.motion.ERRORS), the motion in progress unchanged. A non-number raises ConfigError.
        """
        args = [
            _real("move_absolute", n, v)
            for n, v in (
                ("position_mm", position_mm),
                ("velocity_mm_s", velocity_mm_s),
                ("acceleration_mm_s2", acceleration_mm_s2),
                ("deceleration_mm_s2", deceleration_mm_s2),
                ("jerk_mm_s3", jerk_mm_s3),
            )
        ]
        if not isinstance(buffered, (bool, np.bool_)):
            raise ConfigError(f"move_absolute: buffered must be True or False, got {buffered!r}")
        self._targets[1] = args[0]
        return int(_kernels.move_absolute(self.params, self.axis_params, self.state, *args, int(buffered)))

    def halt(self, deceleration_mm_s2: float, jerk_mm_s3: float) -> int:
        """Brake the group to standstill, jerk-limited (PLCopen MC_Halt); later moves are accepted. Returns its id.

        RT-safe in the kernel; takes effect at the next step. Refused (``motion.error``) while stopped, with a
        fault latched, or with a limit NaN, infinite or <= 0.
        """
        d = _real("halt", "deceleration_mm_s2", deceleration_mm_s2)
        j = _real("halt", "jerk_mm_s3", jerk_mm_s3)
        self._targets[1] = math.nan
        return int(_kernels.halt(self.state, d, j))

    def stop(self, deceleration_mm_s2: float, jerk_mm_s3: float) -> int:
        """As ``halt``, then moves and halts are refused until ``release_stop()`` (PLCopen MC_Stop). Returns its id."""
        d = _real("stop", "deceleration_mm_s2", deceleration_mm_s2)
        j = _real("stop", "jerk_mm_s3", jerk_mm_s3)
        self._targets[1] = math.nan
        return int(_kernels.stop(self.state, d, j))

    def release_stop(self) -> int:
        """Accept moves and halts again after ``stop`` (its brake runs to its end). RT-safe. Returns 0."""
        return int(_kernels.release_stop(self.state))

    def motion_status(self, cmd_id: int) -> MotionStatus:
        """The PLCopen status of command ``cmd_id`` (an id a command method returned). Not RT-safe.

        Exact for the last command and for any command on the step its state changes; an older command's
        done may read as all False (the kernel keeps the last done, aborted range and refused id only).
        """
        s = self.state[0]
        bits = int(_kernels.motion_status(self.state, int(cmd_id)))
        target = math.nan
        if cmd_id == int(s["mv_id"]) and int(s["mv_mode"]) != 0:
            target = float(s["mv_target_mm"])
        elif cmd_id == int(s["mv_last_id"]):
            target = self._targets[1]
        return MotionStatus.from_bits(int(cmd_id), bits, int(s["mv_error_id"]), target)

    @property
    def motion(self) -> MotionStatus:
        """The status of the last command given (busy, active, done, command_aborted, error, error_id, target_mm)."""
        return self.motion_status(int(self.state[0]["mv_last_id"]))

    def reference(self) -> tuple[float, float, float, float]:
        """(l_s, x_ref_mm, v_ref_mm_s, a_ref_mm_s2) of the last step: the group's reference (the master's in
        master/slave), its velocity and acceleration in time (dx/dl dl/dt, d2x/dl2 (dl/dt)^2)."""
        m = int(self.params[0]["master_axis"]) if int(self.params[0]["mode"]) == MODE_MASTER_SLAVE else 0
        a = self.axis_state[m]
        return (
            float(self.state[0]["l_s"]),
            float(a["x_ref_mm"]),
            float(a["v_ref_mm_s"]),
            float(a["a_ref_mm_s2"]),
        )

    def set_soft_limits(self, min_mm: float, max_mm: float) -> None:
        """Refuse move targets outside [min_mm, max_mm] (besides every axis's stroke). Not RT-safe."""
        lo = _real("set_soft_limits", "min_mm", min_mm)
        hi = _real("set_soft_limits", "max_mm", max_mm)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ConfigError(f"set_soft_limits: min_mm = {min_mm!r}, max_mm = {max_mm!r}: finite, min <= max")
        self.params[0]["mv_soft_min_mm"] = lo
        self.params[0]["mv_soft_max_mm"] = hi

    def reset_fault(self) -> None:
        """Clear the latched faults and warnings, and resume from the last good state. Not RT-safe.

        The path resumes from where the reference stopped (it stands still in a
        hold and in a fault), the estimators from the last measurement that
        passed the checks, the following-error and standstill counts as they
        were; delta_x and chi restart. The next step checks everything again:
        a cause that persists latches again at once. To start afresh from
        given positions, call ``reset``.
        """
        _kernels.reset_fault(*self.arrays)


def _real(method: str, name: str, v) -> float:
    """v as a float for a command (NaN and inf pass: the kernel refuses them with an error_id)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{method}: {name} must be a number, got {v!r}")
    return float(v)


def _position(i: int, v) -> float:
    """Position i as a float, by PyFloat_AsDouble's rule (what drsc_rt._bound takes): a float, or
    anything with __float__ or __index__. A TypeError names the position; other errors pass through."""
    if type(v) is float:
        return v
    if hasattr(type(v), "__float__"):
        return float(v)
    if hasattr(type(v), "__index__"):
        return float(operator.index(v))
    raise TypeError(f"bound step(): position {i} must be a real number, got {type(v).__name__}")


class _CffiBoundStep:
    """``Controller.bind`` where drsc_rt._bound was not built: the contract of drsc_rt/_bound.c, through cffi.

    About 1.4 us per call (cffi converts the 12 arguments on every call), against 0.1 us for the extension.
    """

    __slots__ = ("_call", "_x", "_keepalive", "_busy")

    def __init__(self, address: int, args: tuple, x: np.ndarray, keepalive: tuple):
        import functools

        import cffi

        ffi = cffi.FFI()
        types = ("void*", "void*", None, "void*", None, "void*", "void*", None, "double*", None, "double*", None)
        fn = ffi.cast(f"int64_t(*)({', '.join(t or 'int64_t' for t in types)})", address)
        casts = (a if t is None else ffi.cast(t, a) for t, a in zip(types, args, strict=True))
        self._call = functools.partial(fn, *casts)
        self._x = x
        self._keepalive = keepalive
        self._busy = False

    @property
    def keepalive(self) -> tuple:
        """The objects the bound pointers point into (read-only)."""
        return self._keepalive

    def __call__(self, *positions, **keywords) -> int:
        if self._busy:
            raise RuntimeError("bound step(): called again while converting its positions")
        n = self._x.shape[0]
        if keywords or (positions and len(positions) != n):
            got = f"{len(positions)}{' and keywords' if keywords else ''}"
            raise TypeError(f"bound step() takes no arguments or the {n} positions (mm) as floats; got {got}")
        if positions:
            self._busy = True
            try:  # every one converted before anything is written
                values = [_position(i, v) for i, v in enumerate(positions)]
            finally:
                self._busy = False
            for i, v in enumerate(values):
                self._x[i] = v
        return self._call()
