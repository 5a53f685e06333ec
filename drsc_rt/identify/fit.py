"""Grey-box fit of a scenario's plant tables to a logged run (issue 24). Not RT-safe.

The model is the scenario's own nonlinear plant (plant.model, the numba RK4
kernel), driven by the logged commands: ``_replay.replay`` advances one axis
sample by sample with command_k held, as the closed loop did. The axes of
the plant are mechanically independent (each has its cylinder, valve and
environment), so the fit is one problem per axis, and the axes run in
parallel on the study engine's backends (``fit(..., backend=...)``).

Objective, per axis: the prediction error of the position (and of the two
chamber pressures where logged), weighted by POSITION_SCALE_MM and
PRESSURE_SCALE_BAR in a first pass, then each signal by its own residual RMS
of that pass in a second (from the first's optimum), with a prediction horizon: every ``horizon_s`` the
model's position is re-initialised to the logged one (a quadratic fitted over
RESET_SMOOTHING samples each side), so an integrating axis whose velocity is
a little off does not drift the objective over the whole log; velocity,
pressures and spool carry on (they are not integrating). The optimiser is
scipy.optimize.least_squares (trust-region reflective, bounds), over
theta = log(value / BASE's) for positive parameters (so a leakage moves in
decades and a relative step is the same for every key) and value / scale
for those that may be 0 (Coulomb friction), started from BASE.

What it reports: each value with a 95 % interval from a forward-difference
Jacobian at the optimum, cov = A^-1 B A^-1 (``_covariance``: A the
information with each signal weighted by its own residual variance, B its
Newey-West estimate from the scores with residual correlation up to
HAC_LAG_S, so a prediction error that is not white widens the interval
instead of being counted as independent samples). The half-width is the projection of the joint 95 % confidence
ellipsoid of the axis's parameters (``_joint_z``: chi-square with p degrees
of freedom), so the intervals of an axis hold together, not each alone. A
direction of the parameters the log does not inform gets an infinite
variance (never a pseudo-inverse's 0). Also the correlation matrix, with the
pairs above CORRELATION_LIMIT named. A parameter whose interval is wider
than IDENTIFIED_FACTOR on either side (linear keys: IDENTIFIED_LINEAR_FRACTION
of their scale), or whose estimate sits on a bound, is "not identified": it
is kept at BASE's value and the others are fitted again without it, so
RIG.toml never holds a precise-looking wrong number.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass

import numpy as np

from drsc_rt.errors import ConfigError
from drsc_rt.identify import _replay
from drsc_rt.identify.logs import Log
from plant.layout import PLANT_PARAMS, PLANT_STATE
from plant.model import AXIS_FIELDS, RK4_STEP_BOUND, axis_params, fastest_rate

__all__ = [
    "DEFAULT_FIT",
    "parse_fit_keys",
    "fit",
    "predict",
    "apply",
    "AxisFit",
    "FitResult",
    "DEFAULT_HORIZON_S",
    "CORRELATION_LIMIT",
]

#: The default fitted set, per axis: what nobody knows on a rig and what decides the synchronisation error.
DEFAULT_FIT = (
    "air_fraction_percent",
    "internal_leakage_lpm_per_bar",
    "external_leakage_a_lpm_per_bar",
    "external_leakage_b_lpm_per_bar",
    "viscous_friction_n_s_per_m",
    "coulomb_friction_n",
    "max_velocity_mm_s",
    "supply_pressure_bar",
)
#: Plant keys the fit refuses: the sensor's noise model is not a prediction of the position.
NOT_FITTABLE = ("sensor_resolution_mm", "sensor_noise_mm")
#: Keys fitted on a linear scale (they may be 0): value = theta * scale; (scale, upper bound) in their unit.
LINEAR_KEYS = {"coulomb_friction_n": (100.0, 5000.0)}
#: Bounds of the log-scaled keys: BASE's value divided and multiplied by this (within the field's range).
LOG_RANGE = {
    "supply_pressure_bar": 2.0,
    "max_velocity_mm_s": 3.0,
    "moving_mass_kg": 5.0,
}
LOG_RANGE_DEFAULT = 30.0

DEFAULT_HORIZON_S = 0.5
RESET_SMOOTHING = 5  # samples each side of a horizon's start fitted (a quadratic) for its initial position
POSITION_SCALE_MM = 0.01  # first pass's residual weights: 10 um of position counts as 1 bar of pressure
PRESSURE_SCALE_BAR = 1.0
SCALE_FLOOR = (1e-6, 1e-5)  # smallest weight scale of the second pass: position mm, pressure bar
CORRELATION_LIMIT = 0.9
HAC_LAG_S = 0.1  # the Newey-West meat counts residual correlation up to this lag, s
IDENTIFIED_FACTOR = 1.5  # 95 % interval within [value / 1.5, value * 1.5]
IDENTIFIED_LINEAR_FRACTION = 0.5  # linear keys: 95 % half-width within half their scale
LINEAR_START = 0.1  # a linear key at its lower bound starts this far above it (theta, in its scale)
PENALTY = 1e4  # residual of every sample when a candidate cannot be simulated (no rest state, non-finite)
DIFF_STEP = 1e-3  # finite-difference step in theta: 0.1 % of a log-scaled value, 0.1 N of Coulomb friction
MAX_NFEV = 60  # evaluations per parameter and stage


def parse_fit_keys(text: str | None, n_axes: int) -> list[tuple[int, str]]:
    """``--fit`` -> [(axis index from 0, plant key)]; ConfigError naming a bad key.

    A comma-separated list of ``default`` (DEFAULT_FIT on every axis),
    ``KEY`` or ``plant.axis.KEY`` (that key of every axis) and
    ``plant.axisN.KEY`` (one axis); KEY is a key of [plant.axisN]
    (plant.model.AXIS_FIELDS). None: ``default``.
    """
    items = ["default"] if text is None else [t.strip() for t in text.split(",")]
    out: list[tuple[int, str]] = []
    for item in items:
        if not item:
            raise ConfigError("--fit: an empty key in the list (KEY[,KEY...])")
        if item == "default":
            pairs = [(i, k) for k in DEFAULT_FIT for i in range(n_axes)]
        else:
            parts = item.split(".")
            if len(parts) == 1:
                axes, key = list(range(n_axes)), parts[0]
            elif len(parts) == 3 and parts[0] == "plant" and parts[1] == "axis":
                axes, key = list(range(n_axes)), parts[2]
            elif len(parts) == 3 and parts[0] == "plant" and parts[1].startswith("axis") and parts[1][4:].isdigit():
                a = int(parts[1][4:])
                if not 1 <= a <= n_axes:
                    raise ConfigError(f"--fit {item[:60]}: the scenario has axes 1 to {n_axes}")
                axes, key = [a - 1], parts[2]
            else:
                raise ConfigError(
                    f"--fit {item[:60]!r}: allowed: default, KEY, plant.axis.KEY or plant.axisN.KEY with KEY a "
                    "[plant.axisN] key (the fit replays the logged commands on the plant: controller and path keys "
                    "do not change its prediction)"
                )
            if key not in AXIS_FIELDS:
                raise ConfigError(
                    f"--fit {item[:60]}: unknown plant key {key[:40]!r}; allowed: {', '.join(AXIS_FIELDS)}"
                )
            if key in NOT_FITTABLE:
                raise ConfigError(f"--fit {item[:60]}: {key} is the sensor model, not fitted (set it in the scenario)")
            pairs = [(i, key) for i in axes]
        out += [p for p in pairs if p not in out]
    return out


@dataclass
class _Param:
    key: str
    base: float
    linear: bool
    scale: float  # linear: value = theta * scale; log: value = base * exp(theta)
    lo: float  # bounds of theta
    hi: float

    def value(self, theta: float) -> float:
        return theta * self.scale if self.linear else self.ref * math.exp(theta)

    def theta(self, value: float) -> float:
        return value / self.scale if self.linear else math.log(value / self.ref)

    @property
    def ref(self) -> float:
        return self.scale


def _param(key: str, base: float) -> _Param:
    f = AXIS_FIELDS[key]
    if key in LINEAR_KEYS or f.lo < 0.0:
        scale, top = LINEAR_KEYS.get(key, (max(abs(base), 1.0), None))
        lo_v = max(f.lo, 0.0) if key in LINEAR_KEYS else max(f.lo, base - 10.0 * scale)
        hi_v = min(f.hi, top if top is not None else base + 10.0 * scale)
        return _Param(key, base, True, scale, lo_v / scale, hi_v / scale)
    ref = base if base > 0.0 else (f.default if f.default > 0.0 else 1.0)
    factor = LOG_RANGE.get(key, LOG_RANGE_DEFAULT)
    lo_v = max(ref / factor, f.lo * (1.0 + 1e-9) if f.lo > 0 else ref / factor)
    hi_v = min(ref * factor, f.hi)
    p = _Param(key, base, False, ref, 0.0, 0.0)
    p.lo, p.hi = p.theta(lo_v), p.theta(hi_v)
    return p


def _smoothed(x_m: np.ndarray, w: int) -> np.ndarray:
    """The position at each sample from a quadratic fitted over 2w+1 samples around it (Savitzky-Golay):
    the noise averaged, and no bias while the axis accelerates (a moving average lags by a dt^2 w^2 / 6)."""
    from scipy.signal import savgol_filter

    if len(x_m) < 2 * w + 1:
        return x_m.copy()
    return savgol_filter(x_m, 2 * w + 1, 2, mode="interp")


class _AxisModel:
    """One axis's replay: the logged signals, BASE's table, and the residual of a parameter vector."""

    def __init__(self, axis: int, table: dict, log_cols: dict, dt_s: float, substeps: int, horizon: int):
        self.axis = axis
        self.table = dict(table)
        self.x_mm = log_cols["x_mm"]
        self.u = np.ascontiguousarray(log_cols["command_v"], dtype=np.float64)
        self.pa = log_cols.get("pa_bar_abs")
        self.pb = log_cols.get("pb_bar_abs")
        self.dt_s = dt_s
        self.substeps = substeps
        self.horizon = horizon
        self.x_start_m = np.ascontiguousarray(_smoothed(self.x_mm * 1e-3, RESET_SMOOTHING))
        n = len(self.u)
        self._x = np.zeros(n)
        self._pa = np.zeros(n)
        self._pb = np.zeros(n)
        self._ubuf = np.zeros(1)
        self._pp = np.zeros(1, PLANT_PARAMS)
        self._ps = np.zeros(1, PLANT_STATE)
        self._rest = np.zeros(3)  # p_A, p_B, y of the rest state at the log's start
        self.runs = 0  # replays of the whole log (function and Jacobian evaluations)
        self.scales = [POSITION_SCALE_MM] + [PRESSURE_SCALE_BAR] * (self.n_signals - 1)  # per signal, its unit

    @property
    def n_signals(self) -> int:
        return 1 + (self.pa is not None) + (self.pb is not None)

    def simulate(self, table: dict):
        """(x_mm, pa_bar, pb_bar) predicted with ``table``, or None when it cannot be simulated."""
        try:
            rec = axis_params(f"plant.axis{self.axis + 1}", table)
        except ConfigError:
            return None
        self.runs += 1
        self._pp[0] = rec
        # plant.model.equilibrium's rest state, the same numbers in numba (17 ms of Python a call there)
        if not _replay.rest_state(self._pp, float(self.x_start_m[0]), self._rest):
            return None
        self._ps[0] = (self.x_start_m[0], 0.0, self._rest[0], self._rest[1], self._rest[2], 0.0)
        n_sub = max(self.substeps, math.ceil(self.dt_s * fastest_rate(rec)[0] / RK4_STEP_BOUND))
        k = _replay.replay(
            self._pp, self._ps, self.u, self.x_start_m, self.horizon, self.dt_s, n_sub, self._ubuf,
            self._x, self._pa, self._pb,
        )  # fmt: skip
        if k < len(self.u):
            return None
        return self._x.copy(), self._pa / 1e5, self._pb / 1e5

    def signals(self, pred) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
        """[(name, measured, predicted, weight scale)] of the signals this log has."""
        x, pa, pb = pred
        out = [(f"x{self.axis + 1}_mm", self.x_mm, x, self.scales[0])]
        if self.pa is not None:
            out.append((f"pa{self.axis + 1}_bar_abs", self.pa, pa, self.scales[1]))
        if self.pb is not None:
            out.append((f"pb{self.axis + 1}_bar_abs", self.pb, pb, self.scales[-1]))
        return out

    def _position_error(self, x_pred: np.ndarray, x_meas: np.ndarray) -> np.ndarray:
        """x_pred - x_meas less its mean over each horizon: the horizon's initial position is a free offset.

        The reset position is the smoothed log, a few um off the true one; kept, that offset would
        last the whole horizon and the fit would bend the parameters to explain it. The best offset
        of each horizon (its mean error) is eliminated in closed form (variable projection), which
        is multiple shooting with a free initial position per horizon.
        """
        e = x_pred - x_meas
        h = self.horizon
        n = len(e)
        full = n - n % h
        out = np.empty_like(e)
        out[:full] = (e[:full].reshape(-1, h) - e[:full].reshape(-1, h).mean(axis=1, keepdims=True)).ravel()
        if full < n:
            out[full:] = e[full:] - e[full:].mean()
        return out

    def residuals(self, table: dict) -> np.ndarray:
        pred = self.simulate(table)
        m = len(self.u) * self.n_signals
        if pred is None:
            return np.full(m, PENALTY)
        sig = self.signals(pred)
        r = np.concatenate(
            [self._position_error(sig[0][2], sig[0][1]) / sig[0][3]] + [(p - m) / sc for _, m, p, sc in sig[1:]]
        )
        return np.where(np.isfinite(r), np.clip(r, -PENALTY, PENALTY), PENALTY)


def _table_with(base: dict, params: list[_Param], theta: np.ndarray) -> dict:
    table = dict(base)
    for p, t in zip(params, theta, strict=True):
        table[p.key] = p.value(float(t))
    return table


def _covariance(jac: np.ndarray, resid: np.ndarray, model: _AxisModel) -> np.ndarray:
    """cov(theta): the sandwich A^-1 B A^-1 with a Newey-West (Bartlett, HAC_LAG_S) meat; see the module docstring.

    A = sum_g J_g^T J_g / var_g is the information with each signal g weighted by its own residual
    variance; B = sum_|k|<=L w_k sum_t S_t S_t+k^T over the scores S_t = sum_g J_g[t] r_g[t] / var_g,
    w_k = 1 - |k| / (L + 1). With white residuals B = A and this is the textbook (J^T W J)^-1; a
    residual correlated over time (a prediction error that is not only the sensor's noise) widens it.
    """
    n = len(model.u)
    p = jac.shape[1]
    info = np.zeros((p, p))
    scores = np.zeros((n, p))
    for g in range(model.n_signals):
        sl = slice(g * n, (g + 1) * n)
        r = resid[sl]
        var = max(float(np.mean(r * r)), 1e-30)
        info += jac[sl].T @ jac[sl] / var
        scores += jac[sl] * (r / var)[:, None]
    lag = max(1, min(n // 10, int(round(HAC_LAG_S / model.dt_s))))
    meat = scores.T @ scores
    for k in range(1, lag + 1):
        c = scores[:-k].T @ scores[k:]
        meat += (1.0 - k / (lag + 1.0)) * (c + c.T)
    # A^-1 by its eigenvectors; a direction the log does not inform (eigenvalue ~ 0) has an infinite
    # variance, never the 0 a pseudo-inverse would give it (a "precise" unidentified parameter)
    try:
        lam, vec = np.linalg.eigh(info)
    except np.linalg.LinAlgError:
        return np.full(info.shape, np.inf)
    flat = lam <= max(float(lam.max()), 0.0) * 1e-12
    inv = np.where(flat, 0.0, 1.0 / np.where(flat, 1.0, lam))
    a_inv = (vec * inv) @ vec.T
    cov = a_inv @ meat @ a_inv
    blind = (vec[:, flat] ** 2).sum(axis=1) > 1e-9  # parameters with a share in an uninformed direction
    cov[blind, :] = np.where(np.eye(p, dtype=bool)[blind, :], np.inf, cov[blind, :])
    return cov


@dataclass
class AxisFit:
    """The fit of one axis: per key BASE's and the fitted value with its 95 % interval; figures."""

    axis: int  # from 1
    keys: list[str]
    base: dict[str, float]
    value: dict[str, float]  # what RIG.toml holds (BASE's where not identified)
    estimate: dict[str, float]  # the first stage's estimate of every key
    interval: dict[str, tuple[float, float]]  # 95 %, of the estimate
    identified: dict[str, bool]
    at_bound: dict[str, bool]
    correlation: np.ndarray  # of the first stage's theta, keys' order
    rms_before: dict[str, float]  # per signal, unit of the signal
    rms_after: dict[str, float]
    cost_before: float
    cost_after: float
    converged: bool
    message: str
    nfev: int
    runs: int  # replays of the whole log, the Jacobian's included
    seconds: float

    def correlated_pairs(self, limit: float = CORRELATION_LIMIT) -> list[tuple[str, str, float]]:
        out = []
        for a in range(len(self.keys)):
            for b in range(a + 1, len(self.keys)):
                c = float(self.correlation[a, b])
                if math.isfinite(c) and abs(c) > limit:
                    out.append((self.keys[a], self.keys[b], c))
        return out

    def as_dict(self) -> dict:
        return {
            "axis": self.axis,
            "parameters": [
                {
                    "key": f"plant.axis{self.axis}.{k}",
                    "base": self.base[k],
                    "estimate": self.estimate[k],
                    "value": self.value[k],
                    "interval_95": list(self.interval[k]),
                    "identified": self.identified[k],
                    "at_bound": self.at_bound[k],
                }
                for k in self.keys
            ],
            "correlation": {"keys": self.keys, "matrix": np.round(self.correlation, 4).tolist()},
            "correlated_pairs": [
                {"keys": [f"plant.axis{self.axis}.{a}", f"plant.axis{self.axis}.{b}"], "correlation": round(c, 4)}
                for a, b, c in self.correlated_pairs()
            ],
            "rms_before": self.rms_before,
            "rms_after": self.rms_after,
            "cost_before": self.cost_before,
            "cost_after": self.cost_after,
            "converged": self.converged,
            "message": self.message,
            "evaluations": self.nfev,
            "replays": self.runs,
            "seconds": self.seconds,
        }


def _rms(model: _AxisModel, table: dict) -> dict[str, float]:
    pred = model.simulate(table)
    if pred is None:
        return {name: math.inf for name, *_ in model.signals((model.x_mm, model.x_mm, model.x_mm))}
    sig = model.signals(pred)
    out = {sig[0][0]: float(np.sqrt(np.mean(model._position_error(sig[0][2], sig[0][1]) ** 2)))}
    out.update({name: float(np.sqrt(np.mean((p - meas) ** 2))) for name, meas, p, _ in sig[1:]})
    return out


def _least_squares(model: _AxisModel, params: list[_Param], base: dict, theta0: np.ndarray | None = None):

    if theta0 is not None:
        theta0 = np.clip(theta0, [p.lo + 1e-9 for p in params], [p.hi - 1e-9 for p in params])
        return _solve(model, params, base, theta0)

    # from BASE's value; inside the bounds by a little (trust-region reflective stalls on a start at a bound,
    # e.g. BASE's Coulomb friction 0: started at LINEAR_START of its scale)
    theta0 = []
    for p in params:
        t = p.theta(p.base) if (p.linear or p.base > 0) else 0.0
        if p.linear:
            t = max(t, p.lo + LINEAR_START)
        theta0.append(min(max(t, p.lo + 1e-6), p.hi - 1e-6))
    return _solve(model, params, base, np.array(theta0))


def _solve(model: _AxisModel, params: list[_Param], base: dict, theta0: np.ndarray):
    from scipy.optimize import least_squares

    return least_squares(
        lambda th: model.residuals(_table_with(base, params, th)),
        theta0,
        bounds=(np.array([p.lo for p in params]), np.array([p.hi for p in params])),
        method="trf",
        x_scale=1.0,
        diff_step=DIFF_STEP,
        max_nfev=max(1, int(MAX_NFEV * len(params))),
    )


def _jacobian(model: _AxisModel, params: list[_Param], base: dict, theta: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """Forward differences of the residual at ``theta`` (step DIFF_STEP in theta, inward at an upper bound).

    Not least_squares' ``jac``: for a parameter on an active bound trust-region reflective returns a
    column scaled by its bound handling (measured: 4.3e6 against 187 for a Coulomb friction at 0), which
    would make that parameter look identified to 1e-4 N.
    """
    jac = np.empty((len(r0), len(params)))
    for j, p in enumerate(params):
        h = DIFF_STEP if theta[j] + DIFF_STEP <= p.hi else -DIFF_STEP
        t = theta.copy()
        t[j] += h
        jac[:, j] = (model.residuals(_table_with(base, params, t)) - r0) / h
    return jac


def _joint_z(n_params: int) -> float:
    """Half-width of the intervals in standard deviations: the projection of the joint 95 % confidence
    ellipsoid (chi-square with ``n_params`` degrees of freedom), so every interval of the axis holds at once
    with 95 %, not each one alone (1.96 for one parameter, 4.11 for nine)."""
    from scipy.stats import chi2

    return float(math.sqrt(chi2.ppf(0.95, n_params)))


def fit_axis(task: dict) -> AxisFit:
    """Fit one axis (a task of ``fit``: picklable, so a pool or Dask worker runs it)."""
    start = time.perf_counter()
    model = _AxisModel(task["axis"], task["table"], task["log"], task["dt_s"], task["substeps"], task["horizon"])
    base = dict(task["table"])
    keys = list(task["keys"])
    params = [_param(k, base[k]) for k in keys]
    first = _least_squares(model, params, base)  # with the fixed scales
    # then each signal weighted by its own residual RMS (the efficient weights, and the ones the intervals assume)
    n = len(model.u)
    model.scales = [
        max(float(np.sqrt(np.mean(first.fun[g * n : (g + 1) * n] ** 2))) * model.scales[g], SCALE_FLOOR[g > 0])
        for g in range(model.n_signals)
    ]
    sol = _least_squares(model, params, base, first.x)
    r0 = model.residuals(base)
    cost_before = 0.5 * float(r0 @ r0)
    cov = _covariance(_jacobian(model, params, base, sol.x, sol.fun), sol.fun, model)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    estimate, interval, identified, at_bound = {}, {}, {}, {}
    z = _joint_z(len(params))
    for j, p in enumerate(params):
        t = float(sol.x[j])
        estimate[p.key] = p.value(t)
        half = z * float(sd[j])
        if p.linear:
            lo_field = AXIS_FIELDS[p.key].lo
            interval[p.key] = (max(p.value(t - half), lo_field), p.value(t + half))
            identified[p.key] = bool(half * p.scale <= IDENTIFIED_LINEAR_FRACTION * p.scale)
        else:
            interval[p.key] = (p.value(t - half), p.value(t + half)) if math.isfinite(half) else (0.0, math.inf)
            identified[p.key] = bool(half <= math.log(IDENTIFIED_FACTOR))
        at_bound[p.key] = bool(min(t - p.lo, p.hi - t) < 1e-6)
        if at_bound[p.key] and not (p.linear and t - p.lo < 1e-6 and identified[p.key]):
            identified[p.key] = False  # on a bound the interval means nothing (a linear key at 0 may be "0")
    final = sol
    kept = [p for p in params if identified[p.key]]
    value = {p.key: p.base for p in params}
    if kept and len(kept) < len(params):  # refit with the others at BASE's
        final = _least_squares(model, kept, base, np.array([sol.x[params.index(p)] for p in kept]))
        value.update({p.key: p.value(float(t)) for p, t in zip(kept, final.x, strict=True)})
    elif kept:
        value.update(estimate)
    fitted = dict(base, **value)
    r1 = model.residuals(fitted)
    return AxisFit(
        axis=task["axis"] + 1,
        keys=keys,
        base={k: base[k] for k in keys},
        value=value,
        estimate=estimate,
        interval=interval,
        identified=identified,
        at_bound=at_bound,
        correlation=corr,
        rms_before=_rms(model, base),
        rms_after=_rms(model, fitted),
        cost_before=cost_before,
        cost_after=0.5 * float(r1 @ r1),
        converged=bool(first.status > 0 and sol.status > 0 and final.status > 0),
        message=str(final.message if final.status <= 0 else sol.message),
        nfev=int(first.nfev + sol.nfev + (final.nfev if final is not sol else 0)),
        runs=model.runs,
        seconds=time.perf_counter() - start,
    )


@dataclass
class FitResult:
    """The fit of every axis, and the scenario with the fitted values."""

    axes: list[AxisFit]
    resolved: dict  # BASE with the fitted plant values
    horizon_s: float
    pressures_used: bool
    seconds: float

    @property
    def converged(self) -> bool:
        return all(a.converged for a in self.axes)

    @property
    def cost_before(self) -> float:
        return sum(a.cost_before for a in self.axes)

    @property
    def cost_after(self) -> float:
        return sum(a.cost_after for a in self.axes)


def _tasks(base_resolved: dict, log: Log, keys: list[tuple[int, str]], horizon_s: float, tables=None) -> list[dict]:
    dt = log.dt_s
    horizon = max(1, int(round(horizon_s / dt)))
    substeps = int(base_resolved["scenario"]["substeps"])
    substeps = max(1, math.ceil(substeps * dt / base_resolved["scenario"]["dt_s"]))
    tasks = []
    for i in range(log.n_axes):
        cols = {"x_mm": np.ascontiguousarray(log.x_mm[:, i]), "command_v": np.ascontiguousarray(log.command_v[:, i])}
        if log.pa_bar_abs is not None:
            cols["pa_bar_abs"] = np.ascontiguousarray(log.pa_bar_abs[:, i])
        if log.pb_bar_abs is not None:
            cols["pb_bar_abs"] = np.ascontiguousarray(log.pb_bar_abs[:, i])
        table = (tables or base_resolved["plant"])[f"axis{i + 1}"]
        tasks.append(
            {
                "axis": i,
                "table": dict(table),
                "log": cols,
                "dt_s": dt,
                "substeps": substeps,
                "horizon": horizon,
                "keys": [k for a, k in keys if a == i],
            }
        )
    return tasks


def apply(base_resolved: dict, axes: list[AxisFit]) -> dict:
    """BASE with each axis's fitted values (a deep copy)."""
    out = copy.deepcopy(base_resolved)
    for a in axes:
        out["plant"][f"axis{a.axis}"].update(a.value)
    return out


def fit(base_resolved: dict, log: Log, keys: list[tuple[int, str]], *, horizon_s: float = DEFAULT_HORIZON_S,
        backend=None) -> FitResult:  # fmt: skip
    """Fit ``keys`` ([(axis from 0, plant key)], ``parse_fit_keys``) of BASE to ``log``; one task per axis
    on ``backend`` (drsc_rt.study.backends; None: in this process)."""
    start = time.perf_counter()
    tasks = _tasks(base_resolved, log, keys, horizon_s)
    tasks = [t for t in tasks if t["keys"]]
    if backend is None or len(tasks) < 2:
        axes = [fit_axis(t) for t in tasks]
    else:
        axes = backend.map(fit_axis, tasks)
    return FitResult(
        axes=axes,
        resolved=apply(base_resolved, axes),
        horizon_s=horizon_s,
        pressures_used=log.pa_bar_abs is not None or log.pb_bar_abs is not None,
        seconds=time.perf_counter() - start,
    )


def predict(resolved: dict, log: Log, *, horizon_s: float = DEFAULT_HORIZON_S) -> dict[str, float]:
    """RMS prediction error per signal of ``resolved``'s plant on ``log`` (the fit's horizon): a validation."""
    out = {}
    for t in _tasks(resolved, log, [], horizon_s):
        model = _AxisModel(t["axis"], t["table"], t["log"], t["dt_s"], t["substeps"], t["horizon"])
        out.update(_rms(model, t["table"]))
    return out


def prediction(resolved: dict, log: Log, *, horizon_s: float = DEFAULT_HORIZON_S) -> list[list[tuple]]:
    """Per axis, [(signal name, measured, predicted, error)] of ``resolved``'s plant on ``log`` (for the plots);
    the position's error is the one the fit minimises (less each horizon's mean). None for an axis that cannot
    be simulated."""
    out = []
    for t in _tasks(resolved, log, [], horizon_s):
        model = _AxisModel(t["axis"], t["table"], t["log"], t["dt_s"], t["substeps"], t["horizon"])
        pred = model.simulate(t["table"])
        if pred is None:
            out.append(None)
            continue
        sig = model.signals(pred)
        rows = [(sig[0][0], sig[0][1], sig[0][2], model._position_error(sig[0][2], sig[0][1]))]
        rows += [(name, meas, p, p - meas) for name, meas, p, _ in sig[1:]]
        out.append(rows)
    return out
