"""The multi-objective tuner of ``drsc tune`` (issue 11, item 4): a Pareto front of sync error against added
move time, on the batch engine. Not RT-safe.

    from drsc_rt.study.tune import Tuner, parse_params

    tuner = Tuner("path1", controller="drsc", params=parse_params("k,deadband_mm", "drsc"), trials=200, seed=0)
    with PoolBackend() as backend:
        result = tuner.run(backend)            # result["front"]: the non-dominated feasible trials

The study (Optuna, ask/tell):

* **objectives**, both minimised: the max sync error of the move
  (``max_sync_error_mm``) and the added move time (``added_time_s``, the
  settle time of the axes minus that of the undelayed reference:
  drsc_rt.scenario.summary);
* **feasible** when no run of the trial latched a fault, every run settled
  (an added time exists) and no axis's command sat at its limit for longer
  than SATURATION_SHARE (10 %) of the move (the sum of the path's move
  durations: 40 ms of path1's 0.4 s move). A short saturation while a
  transient is caught up is tolerated; a longer one means the move relies on
  a valve at full opening, which leaves no authority to keep the axes
  together, and a real rig with another load or a warmer oil loses it. The
  constraint is Optuna's ``constraints_func`` (values <= 0 feasible) over the
  trial's user attribute ``constraints``;
* **sampler**: TPE with its multi-objective support (MOTPE, ``tpe``, the
  default), or NSGA-II (``nsga2``). TPE because the budgets here are small
  (the issue's 200 trials): TPE models every trial told so far, while
  NSGA-II learns only through selection between generations, and 200 trials
  are four generations of 50; TPE's ``constant_liar`` keeps the trials of one
  asked batch apart. benchmarks/bench_tune.py measures both;
* **batches**: ``batch`` trials are asked, evaluated in one
  drsc_rt.study.engine.evaluate call on the backend (a pool or a Dask
  cluster works on them at once), and told; the batch size is fixed (16 by
  default), never taken from the number of workers, so a seed gives the same
  study on any backend;
* **robust** (``robust_pct``): each trial runs on the nominal plant and on
  ``robust_samples`` variants with +/- P % on each axis's air fraction,
  internal and external leakages and supply pressure (a seeded Latin
  hypercube, drsc_rt.study.spec.plan; the same set for every trial), and
  both objectives become the 95th percentile (ROBUST_QUANTILE, numpy's
  linear interpolation) over the set; feasibility holds on every variant.

The parameter table PARAMS gives each tunable name's default range, unit and
reason. A name is a key of ``[controller]`` (``k``) or ``axis.KEY``: that key
of every axis (``axis.kp_per_s`` sets controller.axis1.kp_per_s,
controller.axis2.kp_per_s, ... to the same value). ``NAME=LO:HI`` or
``NAME=log:LO:HI`` overrides the range (and tunes a numeric key without a
default range). Both ends of every range are validated as scenario variants
before anything runs.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drsc_rt import scenario
from drsc_rt.errors import ConfigError
from drsc_rt.study import engine
from drsc_rt.study import spec as _spec
from drsc_rt.study.backends import Backend, SerialBackend
from drsc_rt.vocabulary import DEFAULT_BATCH, SAMPLERS  # trials asked together; Optuna's samplers

__all__ = [
    "Param",
    "PARAMS",
    "DEFAULT_PARAMS",
    "TuneParam",
    "parse_params",
    "parse_robust",
    "Tuner",
    "pareto_front",
    "dominates",
    "hypervolume",
    "best_within",
    "SATURATION_SHARE",
    "ROBUST_QUANTILE",
    "ROBUST_PLANT_KEYS",
    "PAPER_GAINS",
    "PAPER_SCENARIOS",
    "BOUND_WARNING_SHARE",
    "bound_warnings",
    "point_header",
    "SAMPLERS",
]

#: Longest saturation of a command allowed in a feasible trial, as a share of the move's duration.
SATURATION_SHARE = 0.10
#: The quantile of a robust trial's objectives over its Monte Carlo set (95th percentile).
ROBUST_QUANTILE = 0.95
#: Plant keys of every axis a robust study varies by +/- P % (plant.model.AXIS_FIELDS).
ROBUST_PLANT_KEYS = (
    "air_fraction_percent",
    "internal_leakage_lpm_per_bar",
    "external_leakage_a_lpm_per_bar",
    "external_leakage_b_lpm_per_bar",
    "supply_pressure_bar",
)
#: The paper's three DRSC gains k, 1/(mm^2 s) (section 4, Figs. 7-10), marked on the plot.
PAPER_GAINS = (0.25, 1.0, 4.0)
#: The shipped scenarios of the paper's two tests: their rigs get the paper's gains as reference points
PAPER_SCENARIOS = ("path1", "path2")
#: A tuned value this close to an end of its range (a share of the range; of its logarithm for a log range)
#: is reported: the optimum may lie outside the range
BOUND_WARNING_SHARE = 0.02
ECHO_MAX = 40


@dataclass(frozen=True)
class Param:
    """A tunable name's default range: [lo, hi] in ``unit``, sampled on a log scale with ``log``."""

    lo: float
    hi: float
    log: bool
    unit: str
    reason: str
    #: the controller modes the key acts in (None: every mode); ``also_with``: a [controller] switch of the
    #: scenario with which it acts in every mode (valve_gain_memory_s feeds load_feedforward's estimate)
    modes: tuple[str, ...] | None = None
    also_with: str | None = None

    @property
    def drsc_only(self) -> bool:
        return self.modes == ("drsc",)

    def acts_in(self, controller: str, ctrl: dict | None = None) -> bool:
        """Whether the key does anything in ``controller`` (with the switches of ``ctrl``, a [controller] table,
        when given; without it a key acting through a switch is allowed)."""
        if self.modes is None or controller in self.modes:
            return True
        return self.also_with is not None and (ctrl is None or bool(ctrl.get(self.also_with)))


DRSC = ("drsc",)
CROSS_COUPLED = ("cross-coupled",)

#: name -> default range (the module docstring says how a name maps to scenario keys). The options beyond
#: the paper (issue 12, docs/options.md) follow the paper's; each is off at the scenario's value, and a
#: range starts at off where off is a number of the range (dob_hz 0, slow_zone_rate 1). The switches
#: (sign_aware, load_feedforward) and the slow zone's positions are not sampled: set them in the scenario
#: (the positions are the rig's, e.g. its known contact), or give NAME=LO:HI.
PARAMS: dict[str, Param] = {
    "k": Param(
        0.01,
        100.0,
        True,
        "1/(mm^2 s)",
        "the paper's 0.25 to 4 with more than a decade either side; log: its effect is multiplicative",
        modes=DRSC,
    ),
    "deadband_mm": Param(
        0.0,
        0.5,
        False,
        "mm",
        "0 (none) to 10x the 0.05 mm default, about the max sync error of path1: a wider band ignores it",
        modes=DRSC,
    ),
    "chi_filter_s": Param(
        0.0,
        0.1,
        False,
        "s",
        "0 (the paper's law) to 10x the 0.01 s default; 0.1 s is path1's acceleration phase, a slower "
        "filter acts after the error it should correct",
        modes=DRSC,
    ),
    "delta_x_forget_s": Param(
        0.05, 5.0, True, "s", "a decade either side of the 0.5 s default; log: a time constant", modes=DRSC
    ),
    "axis.kp_per_s": Param(
        5.0,
        100.0,
        True,
        "1/s",
        "the 25/s default divided by 5 to times 4; log: a loop gain (bandwidth)",
    ),
    "axis.ki_per_s2": Param(
        0.0,
        1000.0,
        False,
        "1/s^2",
        "0 (no integral action) to 12x the 80/s^2 default",
    ),
    "axis.ka_s": Param(0.0, 0.001, False, "s", "0 to 10x the 1e-4 s default acceleration feedback"),
    "axis.kffv": Param(
        0.8, 1.2, False, "1", "+/- 20 % around the nominal valve gain: a valve's tolerance and the oil's warming"
    ),
    "axis.kffa_s": Param(0.0, 0.01, False, "s", "0 to about 3x the 0.003 s default acceleration feed-forward"),
    # ---- beyond the paper (issue 12, items 1-3)
    "dob_hz": Param(
        0.0,
        20.0,
        False,
        "Hz",
        "0 (off) to 4x issue 12's 5 Hz; measured on path1 (independent axes): 20 Hz already doubles the "
        "command's saturation (0.16 s), 40 Hz triples it, 100 Hz never settles: the inner loop's velocity "
        "estimate is too slow for a faster observer. An inner-loop option: every mode",
    ),
    "valve_gain_memory_s": Param(
        0.02,
        1.0,
        True,
        "s",
        "20 samples (shorter follows the sensor's noise, not the load) to 1 s, twice path1's move (longer "
        "averages free motion into contact, where the gain falls from 1.07 to 0.52 of nominal); issue 12's "
        "100 ms inside; log: a time constant. 0 (off) is not on a log range: leave the key out to keep it off. "
        "It scales DRSC's delta_x; in the other modes it acts only through load_feedforward",
        modes=DRSC,
        also_with="load_feedforward",
    ),
    "delay_accel_limit_per_s": Param(
        1.0,
        1000.0,
        True,
        "1/s",
        "1/s (a stop of the reference from full speed takes 1 s, longer than path1's 0.4 s move) to 1000/s "
        "(dl/dt may change by 1 in one 1 ms sample: as good as the unlimited 0, which a log range cannot "
        "hold); log: a rate",
        modes=DRSC,
    ),
    "slow_zone_rate": Param(
        0.1,
        1.0,
        False,
        "s/s",
        "issue 12's pinned-timing bound (10 % of full speed where x_ref >= -31 mm: 0.17 mm for 1.6 s) to 1 "
        "(off); acts where slow_zone_from_mm..slow_zone_to_mm (set them: the rig's contact) says",
        modes=DRSC,
    ),
    "cross_coupling_kp_per_s": Param(
        1.0,
        200.0,
        True,
        "1/s",
        "1/25 of the 25/s default to 8x; measured on path1: 50/s 0.45 mm, 100/s already saturates 0.23 s "
        "(3.7 mm), 250/s never settles; log: a loop gain",
        modes=CROSS_COUPLED,
    ),
    "cross_coupling_ki_per_s2": Param(
        0.0,
        2000.0,
        False,
        "1/s^2",
        "0 (the default, P only) to 25x the inner loop's 80/s^2; measured on path1 at kp 50/s: 1000/s^2 "
        "0.37 mm, 10000/s^2 saturates 0.24 s (4.9 mm)",
        modes=CROSS_COUPLED,
    ),
}

#: The parameters tuned without --params, per controller. For DRSC the paper's two (k, the dead-band) and
#: the inner loop's position and integral gains: with k and the dead-band alone path1's added move time
#: stays above 1.1 s (the axes' slow creep into the 0.05 mm band is the inner loop's; measured: 32 trials
#: reach 1.14 s at best, the paper's k 1.47 to 2.27 s), with the inner gains it comes down to about
#: 0.2 s. For master-slave and independent the inner gains only (k and the dead-band do nothing there);
#: for cross-coupled its coupling gains and the inner ones. The options beyond the paper are not among
#: the defaults (the paper's law stays what `drsc tune` tunes): name them, as the trade study's DRSC+
#: does (drsc_rt.reproduce.trade.DRSC_PLUS_PARAMS).
DEFAULT_PARAMS = {
    "drsc": ("k", "deadband_mm", "axis.kp_per_s", "axis.ki_per_s2"),
    "master-slave": ("axis.kp_per_s", "axis.ki_per_s2"),
    "independent": ("axis.kp_per_s", "axis.ki_per_s2"),
    # Koren's coupling gains and the inner ones: four, as DRSC's, so the two get the same kind of budget
    "cross-coupled": ("cross_coupling_kp_per_s", "cross_coupling_ki_per_s2", "axis.kp_per_s", "axis.ki_per_s2"),
}


def _modes_text(p: Param) -> str:
    modes = " or ".join(p.modes or ())
    return f"{modes} controller" + (f" (or with {p.also_with} on)" if p.also_with else "")


def _echo(text: str) -> str:
    return repr(text) if len(text) <= ECHO_MAX else repr(text[:ECHO_MAX]) + f"... ({len(text)} characters)"


@dataclass(frozen=True)
class TuneParam:
    """One tuned name: its range and whether it is sampled on a log scale (the scenario keys: ``keys``)."""

    name: str
    lo: float
    hi: float
    log: bool

    def keys(self, n_axes: int) -> list[str]:
        if self.name.startswith("axis."):
            key = self.name[len("axis.") :]
            return [f"controller.axis{i}.{key}" for i in range(1, n_axes + 1)]
        return [f"controller.{self.name}"]

    @property
    def text(self) -> str:
        return f"{self.name}={'log:' if self.log else ''}{self.lo:g}:{self.hi:g}"


def _range(name: str, text: str) -> tuple[float, float, bool]:
    parts = text.split(":")
    log = parts[0].strip().lower() == "log"
    if log:
        parts = parts[1:]
    if len(parts) != 2:
        raise ConfigError(f"--params {_echo(name)}: the range {_echo(text)} is not LO:HI or log:LO:HI")
    values = []
    for part, what in zip(parts, ("LO", "HI"), strict=True):
        try:
            v = float(part)
        except ValueError:
            raise ConfigError(f"--params {_echo(name)}: {what} {_echo(part)} is not a number") from None
        if not math.isfinite(v):
            raise ConfigError(f"--params {_echo(name)}: {what} must be finite, got {_echo(part)}")
        values.append(v)
    lo, hi = values
    if not lo < hi:
        raise ConfigError(f"--params {_echo(name)}: the range needs LO < HI, got {lo:g}:{hi:g}")
    if log and lo <= 0:
        raise ConfigError(f"--params {_echo(name)}: a log range needs LO > 0, got {lo:g}")
    return lo, hi, log


def parse_params(text: str | None, controller: str) -> list[TuneParam]:
    """``k,deadband_mm=0:0.2,axis.ki_per_s2`` -> TuneParams (the syntax and the table only: ``Tuner`` checks
    the names against the scenario and both ends of every range as variants). None: DEFAULT_PARAMS."""
    if text is None and controller not in DEFAULT_PARAMS:
        raise ConfigError(f"no default --params for the controller {_echo(controller)}; name them with --params")
    items = DEFAULT_PARAMS[controller] if text is None else [i.strip() for i in text.split(",")]
    if len(items) > len(PARAMS) + 50:
        raise ConfigError(f"--params: {len(items)} names, more than any scenario has")
    out: list[TuneParam] = []
    for item in items:
        if item == "":
            raise ConfigError("--params: an empty name (comma-separated names, e.g. k,deadband_mm)")
        name, sep, rng = item.partition("=")
        name = name.strip()
        if not (name.isidentifier() or (name.startswith("axis.") and name[len("axis.") :].isidentifier())):
            raise ConfigError(f"--params: {_echo(name)} is not a [controller] key or axis.KEY (e.g. k, axis.kp_per_s)")
        if any(p.name == name for p in out):
            raise ConfigError(f"--params: {_echo(name)} is given twice")
        default = PARAMS.get(name)
        if default is not None and not default.acts_in(controller):
            raise ConfigError(f"--params: {name} acts only in the {_modes_text(default)}, not in {controller}")
        if sep:
            lo, hi, log = _range(name, rng)
        elif default is not None:
            lo, hi, log = default.lo, default.hi, default.log
        else:
            known = ", ".join(PARAMS)
            raise ConfigError(
                f"--params: no default range for {_echo(name)} (those with one: {known}); give NAME=LO:HI"
            )
        out.append(TuneParam(name, lo, hi, log))
    return out


def parse_robust(text: str | None) -> float | None:
    """``pct:P`` -> P (0 < P <= 100), None -> None; ConfigError for anything else."""
    if text is None:
        return None
    try:
        s = _spec.parse_spec(text)
    except ConfigError as exc:
        raise ConfigError(f"--robust: {exc}") from None
    if s.kind != "pct":
        raise ConfigError(f"--robust {_echo(text)}: give pct:P, +/- P % on air fraction, leakage and supply")
    return float(s.params[0])


def dominates(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """``a`` is no worse than ``b`` in both objectives and better in one (both minimised)."""
    return a[0] <= b[0] and a[1] <= b[1] and (a[0] < b[0] or a[1] < b[1])


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points, sorted by the first objective; of equal points, the first."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1], i))
    front: list[int] = []
    best_second = math.inf
    for i in order:  # sorted by the first objective: a point is on the front when its second beats all before
        if points[i][1] < best_second:
            front.append(i)
            best_second = points[i][1]
    return front


def hypervolume(points: list[tuple[float, float]], reference: tuple[float, float]) -> float:
    """The area dominated by ``points`` and bounded by ``reference`` (both objectives minimised), 2-D."""
    inside = [p for p in points if p[0] < reference[0] and p[1] < reference[1]]
    area = 0.0
    ceiling = reference[1]
    for i in pareto_front(inside):
        e, a = inside[i]
        area += (reference[0] - e) * (ceiling - a)
        ceiling = a
    return area


def best_within(points: list[dict], limits_s=(0.1, 0.2, 0.5), *, error="error_mm", added="added_time_s") -> dict:
    """Per limit, the point of least ``error`` among those whose ``added`` is at most the limit (None: none)."""
    out = {}
    for limit in limits_s:
        ok = [p for p in points if p[added] is not None and p[added] <= limit + 1e-12]
        out[f"{limit:g}"] = min(ok, key=lambda p: p[error]) if ok else None
    return out


def _is_paper_rig(resolved: dict) -> bool:
    """True for the paper's rigs: a shipped paper scenario's plant and path, whatever else was changed."""
    name = resolved["scenario"]["name"]
    if name not in PAPER_SCENARIOS:
        return False
    shipped = scenario.resolve(scenario.load(name))
    return shipped["plant"] == resolved["plant"] and shipped["path"] == resolved["path"]


def bound_warnings(params: list, front: list[dict]) -> list[dict]:
    """Each front point's tuned value within BOUND_WARNING_SHARE of an end of its range."""
    out = []
    for i, t in enumerate(front):
        for p in params:
            v = t["params"][p.name]
            if p.log:
                u = (math.log(v) - math.log(p.lo)) / (math.log(p.hi) - math.log(p.lo))
            else:
                u = (v - p.lo) / (p.hi - p.lo)
            if u <= BOUND_WARNING_SHARE or u >= 1.0 - BOUND_WARNING_SHARE:
                low = u <= BOUND_WARNING_SHARE
                out.append(
                    {
                        "point": i,
                        "trial": t["trial"],
                        "name": p.name,
                        "value": v,
                        "bound": "lower" if low else "upper",
                        "bound_value": p.lo if low else p.hi,
                    }
                )
    return out


def _whole_trials(progress: Callable[[int], None], runs_per_trial: int) -> Callable[[int], None]:
    """A runs-finished callback that reports whole trials: ``progress(k)`` once k more trials' worth of runs are
    in (a bar then counts 3/200 trials, never 191.82/200)."""
    done = [0, 0]  # runs, trials reported

    def update(runs: int) -> None:
        done[0] += runs
        trials = done[0] // runs_per_trial
        if trials > done[1]:
            progress(trials - done[1])
            done[1] = trials

    return update


def _quantile(values: list[float], q: float) -> float:
    return float(np.quantile(np.asarray(values, dtype=float), q)) if len(values) > 1 else float(values[0])


class Tuner:
    """A tuning study of one scenario and controller (module docstring). ``run(backend)`` does the work.

    Everything is checked in the constructor, before any run: the
    scenario, the parameter names against it, both ends of every range as
    variants (the scenario's own field ranges), the Monte Carlo set, the
    memory of a batch, the storage URL. ConfigError, one line, otherwise.
    """

    def __init__(
        self,
        base,
        *,
        controller: str | None = None,
        params: list[TuneParam] | None = None,
        trials: int = 100,
        batch: int = DEFAULT_BATCH,
        seed: int = 0,
        robust_pct: float | None = None,
        robust_samples: int = 16,
        sampler: str = "tpe",
        storage: str | None = None,
        settle_tolerance_mm: float = scenario.SETTLE_TOLERANCE_MM,
        paper_references: bool | None = None,
        study_name: str | None = None,
    ):
        raw = scenario.load(base) if isinstance(base, str) else base
        resolved = engine.resolve_base(raw)
        if controller is not None:
            resolved["controller"]["mode"] = controller
            resolved = engine.resolve_base(resolved)
        self.base = resolved
        self.controller = resolved["controller"]["mode"]
        self.params = params if params is not None else parse_params(None, self.controller)
        if not self.params:
            raise ConfigError("--params: no parameter to tune")
        if sampler not in SAMPLERS:
            raise ConfigError(f"unknown sampler {sampler!r}; allowed: {', '.join(SAMPLERS)}")
        self.sampler_name = sampler
        self.trials = int(trials)
        self.batch = int(batch)
        self.seed = int(seed)
        self.settle_tolerance_mm = float(settle_tolerance_mm)
        # the paper's k = 0.25 / 1 / 4 are reference points of the paper's rigs only (None: decide from the base)
        self.paper_references = _is_paper_rig(resolved) if paper_references is None else bool(paper_references)
        self.n_axes = len(resolved["plant"])
        self.move_s = float(sum(m["duration_s"] for m in resolved["path"]["move"]))
        # the share as a division by its whole reciprocal: 10 % of 0.4 s is written 0.04, not 0.04000000000000001
        self.saturation_limit_s = self.move_s / round(1 / SATURATION_SHARE)
        self._check_params()
        self.robust_pct = robust_pct
        self.robust_samples = int(robust_samples) if robust_pct is not None else 0
        self.variants = self._monte_carlo_set()
        self.storage = self._check_storage(storage)
        if study_name is not None and (not isinstance(study_name, str) or not study_name.strip()):
            raise ConfigError(f"--study-name {study_name!r}: give a non-empty name")
        self.study_name = study_name if study_name is not None else self.default_study_name()
        probe = [self._assignment({p.name: p.lo for p in self.params}, v) for v in self.variants]
        engine.check_study_memory(engine.build_variants(self.base, probe * self.batch), 1)

    # ------------------------------------------------------------------ checks

    def _check_params(self) -> None:
        for p in self.params:
            default = PARAMS.get(p.name)
            if default is not None and not default.acts_in(self.controller, self.base["controller"]):
                raise ConfigError(
                    f"--params: {p.name} acts only in the {_modes_text(default)}, not in {self.controller}"
                )
            for key in p.keys(self.n_axes):
                try:
                    _spec.check_key(self.base, key)
                except ConfigError:
                    raise ConfigError(
                        f"--params: {p.name} is not a key of the scenario's [controller]"
                        + (" axes" if p.name.startswith("axis.") else "")
                    ) from None
                value = _spec.get_key(self.base, key)
                if isinstance(value, bool) or not isinstance(value, float):
                    raise ConfigError(f"--params: {p.name} is {value!r}, not a number to tune")
            for end in (p.lo, p.hi):
                try:
                    engine.build_variants(self.base, [{k: end for k in p.keys(self.n_axes)}])
                except ConfigError as exc:
                    text = str(exc).split(": ", 1)[-1]
                    raise ConfigError(f"--params {p.text}: the end {end:g} is refused: {text}") from None

    def _monte_carlo_set(self) -> list[dict]:
        """The plant variants every trial runs on: the nominal one ({}) first, then the robust samples."""
        if self.robust_pct is None:
            return [{}]
        pct = _spec.Spec("pct", params=(self.robust_pct,), text=f"pct:{self.robust_pct:g}")
        keys = [f"plant.axis{i}.{k}" for i in range(1, self.n_axes + 1) for k in ROBUST_PLANT_KEYS]
        samples = _spec.plan(self.base, [(k, pct) for k in keys], samples=self.robust_samples, seed=self.seed)
        try:
            for resolved in engine.build_variants(self.base, samples):
                scenario.build(resolved)  # the rest equilibrium too (a plant's check that resolve does not make)
        except ConfigError as exc:
            raise ConfigError(f"--robust pct:{self.robust_pct:g}: a plant variant is refused: {exc}") from None
        return [{}, *samples]

    @staticmethod
    def _check_storage(storage: str | None) -> str | None:
        if storage is None:
            return None
        from pathlib import Path

        prefix = "sqlite:///"
        if not storage.startswith(prefix) or len(storage) == len(prefix):
            raise ConfigError(f"--storage {_echo(storage)}: give sqlite:///FILE (an SQLite file Optuna keeps)")
        folder = Path(storage[len(prefix) :]).parent
        if not folder.is_dir():
            raise ConfigError(f"--storage: the folder {_echo(str(folder))} does not exist")
        return storage

    def default_study_name(self) -> str:
        """``drsc-tune-NAME-CONTROLLER-DIGEST``: DIGEST hashes what the objectives depend on (the resolved
        scenario, the tuned names and ranges, the Monte Carlo set, the settle band), so two rigs copied from
        one scenario (same ``name``) never resume each other's study, while more trials of the same study do."""
        import hashlib
        import json

        what = {
            "base": self.base,
            "params": [(p.name, p.lo, p.hi, p.log) for p in self.params],
            "robust": [self.robust_pct, self.robust_samples],
            "settle_tolerance_mm": self.settle_tolerance_mm,
        }
        digest = hashlib.sha256(json.dumps(what, sort_keys=True, default=str).encode()).hexdigest()[:10]
        return f"drsc-tune-{self.base['scenario']['name']}-{self.controller}-{digest}"

    # ------------------------------------------------------------------ the study

    def _assignment(self, values: dict, variant: dict) -> dict:
        """``{name: value}`` (tuned names, or ``k`` of a paper-gain reference) and a plant variant -> dotted keys."""
        out = {}
        for name, value in values.items():
            for key in TuneParam(name, 0.0, 1.0, False).keys(self.n_axes):
                out[key] = float(value)
        return {**out, **variant}

    def scenario_of(self, values: dict) -> dict:
        """The resolved nominal scenario of a point (``{name: value}``): what its front TOML holds."""
        return engine.build_variants(self.base, [self._assignment(values, {})])[0]

    def _score(self, rows: list[dict]) -> dict:
        """One trial's objectives, constraints and nominal figures from its rows (nominal first)."""
        duration = self.base["scenario"]["duration_s"]
        limit = self.base["controller"]["sync_error_limit_mm"]
        errors = [r["max_sync_error_mm"] if math.isfinite(r["max_sync_error_mm"]) else limit for r in rows]
        added = [duration if r["added_time_s"] is None else r["added_time_s"] for r in rows]
        faulted = sum(1 for r in rows if r["fault"])
        unsettled = sum(1 for r in rows if r["added_time_s"] is None)
        saturated = max(r["saturated_time_s"] for r in rows)
        q = ROBUST_QUANTILE if len(rows) > 1 else None
        nominal = rows[0]
        return {
            "error_mm": _quantile(errors, q) if q else errors[0],
            "added_time_s": _quantile(added, q) if q else added[0],
            "feasible": faulted == 0 and unsettled == 0 and saturated <= self.saturation_limit_s,
            "constraints": [float(faulted), float(unsettled), saturated - self.saturation_limit_s],
            "faulted_runs": faulted,
            "unsettled_runs": unsettled,
            "max_saturated_time_s": saturated,
            "nominal": {
                k: nominal[k]
                for k in (
                    "max_sync_error_mm",
                    "added_time_s",
                    "settle_time_s",
                    "final_delay_s",
                    "max_abs_command_v",
                    "saturated_time_s",
                    "fault",
                )
            },
        }

    def evaluate_points(self, points: list[dict], backend: Backend, progress: Callable[[int], None] | None = None):
        """Score each point (``{name: value}``) on the Monte Carlo set, in one engine call on ``backend``."""
        assignments = [self._assignment(p, v) for p in points for v in self.variants]
        m = len(self.variants)
        try:
            rows = engine.evaluate(
                self.base,
                assignments,
                backend=backend,
                settle_tolerance_mm=self.settle_tolerance_mm,
                extra=("saturated_time_s",),
                progress=_whole_trials(progress, m) if progress else None,
            )
        except KeyboardInterrupt as exc:  # keep the points whose every run finished: (point index, score)
            done: dict[int, list] = {}
            for r in getattr(exc, "rows", []):
                done.setdefault(r["index"] // m, []).append(r)
            exc.scores = [
                (i, self._score(sorted(g, key=lambda r: r["index"]))) for i, g in sorted(done.items()) if len(g) == m
            ]
            raise
        return [self._score(rows[i * m : (i + 1) * m]) for i in range(len(points))]

    def references(self) -> list[tuple[str, dict]]:
        """(label, point) of the untuned defaults and, for DRSC, the paper's gains (other values: the scenario's;
        none with ``paper_references`` off, for a base whose other values are not the paper's law)."""
        defaults = {p.name: _spec.get_key(self.base, p.keys(self.n_axes)[0]) for p in self.params}
        out = [("defaults", defaults)]
        if self.controller == "drsc" and self.paper_references:
            out += [(f"paper k = {k:g}", {**defaults, "k": k}) for k in PAPER_GAINS]
        return out

    def _sampler(self):
        import optuna

        def constraints(trial):
            return trial.user_attrs["constraints"]

        with warnings.catch_warnings():  # multivariate, constant_liar, constraints_func: "experimental" in Optuna
            warnings.simplefilter("ignore")
            if self.sampler_name == "nsga2":
                return optuna.samplers.NSGAIISampler(
                    population_size=max(self.batch, 4), seed=self.seed, constraints_func=constraints
                )
            return optuna.samplers.TPESampler(
                seed=self.seed,
                multivariate=True,
                constant_liar=True,
                n_startup_trials=min(self.batch, max(4, self.trials // 5)),
                constraints_func=constraints,
                warn_independent_sampling=False,
            )

    def run(
        self,
        backend: Backend | None = None,
        progress: Callable[[float], None] | None = None,
        on_resume: Callable[[str, int], None] | None = None,
    ) -> dict:
        """The study on ``backend`` (default: serial): every trial, the front, the references; see ``result``.

        ``self.trials`` new trials are run. A study of the same name already in ``storage`` is resumed:
        ``on_resume(study_name, trials already there)`` is called first, and the result (front, trials)
        covers every finished trial of the study, the earlier ones included. Interrupted (SIGINT, or SIGTERM
        as drsc_rt._interrupt.Terminated), the trials asked and not finished are told FAIL, and the
        exception carries the result of the finished ones as ``exc.result`` (``"interrupted": true``, no
        reference points) before it propagates.
        """
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        backend = backend if backend is not None else SerialBackend()
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study = optuna.create_study(
                directions=["minimize", "minimize"],
                sampler=self._sampler(),
                storage=self.storage,
                study_name=self.study_name,
                load_if_exists=True,
            )
            dists = {p.name: optuna.distributions.FloatDistribution(p.lo, p.hi, log=p.log) for p in self.params}
            names = [p.name for p in self.params]
            trials: list[dict] = [
                {"trial": t.number, "params": {n: t.params[n] for n in names}, **t.user_attrs["score"]}
                for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
                if "score" in t.user_attrs and all(n in t.params for n in names)
            ]
            resumed = len(trials)
            if resumed and on_resume is not None:
                on_resume(self.study_name, resumed)
            asked: list = []
            scores: list | None = None  # the scores of the batch in hand, once evaluated
            told: set[int] = set()

            def record(t, score) -> None:
                point = {p.name: t.params[p.name] for p in self.params}
                t.set_user_attr("constraints", score["constraints"])
                t.set_user_attr("score", score)  # what a resumed study reads back
                study.tell(t, [score["error_mm"], score["added_time_s"]])
                told.add(t.number)
                trials.append({"trial": t.number, "params": point, **score})

            try:
                while len(trials) - resumed < self.trials:
                    scores = None
                    asked = [study.ask(dists) for _ in range(min(self.batch, self.trials - (len(trials) - resumed)))]
                    points = [{p.name: t.params[p.name] for p in self.params} for t in asked]
                    scores = self.evaluate_points(points, backend, progress)
                    for t, score in zip(asked, scores, strict=True):
                        record(t, score)
                    asked = []
            except KeyboardInterrupt as exc:
                # the points of the batch whose every run had finished: all of them when the signal came after
                # the evaluation (while the batch was being told), else those the interrupted engine kept
                finished = dict(enumerate(scores)) if scores is not None else dict(getattr(exc, "scores", []))
                for i, t in enumerate(asked):
                    if t.number in told:
                        continue
                    try:
                        if i in finished:
                            record(t, finished[i])
                        else:  # asked, never finished: not left RUNNING in the storage
                            study.tell(t, state=optuna.trial.TrialState.FAIL)
                    except Exception:  # noqa: BLE001 - an interrupted tell must not hide the interruption
                        if i in finished and t.number not in told:  # told before the signal, not yet listed
                            told.add(t.number)
                            point = {p.name: t.params[p.name] for p in self.params}
                            trials.append({"trial": t.number, "params": point, **finished[i]})
                exc.result = self._finish(trials, [], start, backend, resumed, interrupted=True)
                raise
        references = self.references()
        ref_scores = self.evaluate_points([p for _, p in references], backend)
        refs = [{"label": label, "params": p, **s} for (label, p), s in zip(references, ref_scores, strict=True)]
        return self._finish(trials, refs, start, backend, resumed)

    def _finish(self, trials, refs, start: float, backend: Backend, resumed: int, interrupted: bool = False) -> dict:
        feasible = [t for t in trials if t["feasible"]]
        front = [feasible[i] for i in pareto_front([(t["error_mm"], t["added_time_s"]) for t in feasible])]
        out = self.result(trials, front, refs, time.perf_counter() - start, backend)
        out.update(study_name=self.study_name, trials_resumed=resumed, trials_run=len(trials) - resumed)
        out["bound_warnings"] = bound_warnings(self.params, front)
        if interrupted:
            out.update(interrupted=True, trials_planned=resumed + self.trials)
        return out

    def result(self, trials, front, refs, elapsed_s: float, backend: Backend) -> dict:
        duration = self.base["scenario"]["duration_s"]
        worst = (max(t["error_mm"] for t in trials) if trials else 1.0, duration)
        return {
            "scenario": self.base["scenario"]["name"],
            "controller": self.controller,
            "params": [
                {
                    "name": p.name,
                    "lo": p.lo,
                    "hi": p.hi,
                    "log": p.log,
                    "keys": p.keys(self.n_axes),
                    "unit": PARAMS[p.name].unit if p.name in PARAMS else None,
                }
                for p in self.params
            ],
            "trials": len(trials),
            "batch": self.batch,
            "sampler": self.sampler_name,
            "seed": self.seed,
            "robust_pct": self.robust_pct,
            "robust_samples": self.robust_samples,
            "robust_quantile": ROBUST_QUANTILE if self.robust_pct is not None else None,
            "runs_per_trial": len(self.variants),
            "saturation_share": SATURATION_SHARE,
            "saturation_limit_s": self.saturation_limit_s,
            "settle_tolerance_mm": self.settle_tolerance_mm,
            "storage": self.storage,
            "backend": backend.describe(),
            "elapsed_s": elapsed_s,
            "feasible_trials": sum(1 for t in trials if t["feasible"]),
            "hypervolume": hypervolume([(t["error_mm"], t["added_time_s"]) for t in front], worst),
            "hypervolume_reference": list(worst),
            "front": front,
            "references": refs,
            "best_within": {
                "front": best_within(front),
                **{r["label"]: best_within([r]) if r["feasible"] else None for r in refs},
            },
            "all_trials": trials,
        }


def point_header(tuner: Tuner, result: dict, i: int, command: str | None = None) -> str:
    """The comment lines a front TOML starts with: where it came from (trial, objectives, command, version)."""
    from drsc_rt import __version__

    t = result["front"][i]
    how = (
        f"the {100 * ROBUST_QUANTILE:g}th percentile of {result['runs_per_trial']} runs (nominal and "
        f"+/-{result['robust_pct']:g} % plants)"
        if result["robust_pct"]
        else "the nominal plant"
    )
    lines = [
        f"drsc tune: point {i:02d} of {len(result['front'])} on the front (front/point_{i:02d}.toml), "
        f"trial {t['trial']} of study {tuner.study_name!r}",
        f"objectives ({how}): max sync error {t['error_mm']:.6g} mm, added move time {t['added_time_s']:.6g} s",
        "tuned: " + ", ".join(f"{p.name} = {t['params'][p.name]!r}" for p in tuner.params),
    ]
    if command:
        lines.append(f"command: {command}")
    lines.append(f"drsc_rt {__version__}")
    return "".join(f"# {line}\n" for line in lines) + "\n"


def write_outputs(tuner: Tuner, result: dict, out_dir, fmt: str = "png", command: str | None = None) -> list:
    """front.csv, front.json, trials.csv, the plot and front/point_NN.toml in ``out_dir``; front.json last.

    Each point's TOML starts with ``point_header`` (``command``: the command line that ran the study)."""
    import csv
    import io
    from pathlib import Path

    from drsc_rt._atomic import atomic_write
    from drsc_rt.output import files as output_files

    out_dir = Path(out_dir)
    names = [p.name for p in tuner.params]
    cols = [
        "trial",
        *names,
        "error_mm",
        "added_time_s",
        "feasible",
        "faulted_runs",
        "unsettled_runs",
        "max_saturated_time_s",
        "max_sync_error_mm",
        "nominal_added_time_s",
        "settle_time_s",
        "final_delay_s",
    ]

    def table(points: list[dict], path: Path, toml: bool) -> Path:
        text = io.StringIO()
        w = csv.writer(text, lineterminator="\n")
        w.writerow([*cols, "toml"] if toml else cols)
        for t in points:
            n = t["nominal"]
            row = [
                t["trial"],
                *(repr(t["params"][k]) for k in names),
                repr(t["error_mm"]),
                repr(t["added_time_s"]),
                t["feasible"],
                t["faulted_runs"],
                t["unsettled_runs"],
                repr(t["max_saturated_time_s"]),
                repr(n["max_sync_error_mm"]),
                "" if n["added_time_s"] is None else repr(n["added_time_s"]),
                "" if n["settle_time_s"] is None else repr(n["settle_time_s"]),
                repr(n["final_delay_s"]),
            ]
            w.writerow([*row, t.get("toml", "")] if toml else row)
        with atomic_write(path, newline="") as f:
            f.write(text.getvalue())
        return path

    def others() -> list[Path]:
        paths = []
        folder = out_dir / "front"
        folder.mkdir(exist_ok=True)
        for i, t in enumerate(result["front"]):
            name = f"front/point_{i:02d}.toml"
            t["toml"] = name
            with atomic_write(out_dir / name) as f:
                f.write(point_header(tuner, result, i, command) + scenario.dumps(tuner.scenario_of(t["params"])))
            paths.append(out_dir / name)
        paths.append(table(result["front"], out_dir / "front.csv", toml=True))
        paths.append(table(result["all_trials"], out_dir / "trials.csv", toml=False))
        paths.append(plot(result, out_dir / f"front.{fmt}"))
        return paths

    summary = {k: v for k, v in result.items() if k != "all_trials"}
    return output_files.write_outputs(summary, out_dir / "front.json", others)


def plot(result: dict, path) -> object:
    """Error against added time: every trial (feasible dots, infeasible crosses), the front, the references."""
    from drsc_rt.output.figures import new_figure, save

    fig, (ax,) = new_figure(1, height_in=4.5)
    trials = result["all_trials"]
    ok = [t for t in trials if t["feasible"]]
    bad = [t for t in trials if not t["feasible"]]
    if ok:
        ax.plot(
            [t["added_time_s"] for t in ok],
            [t["error_mm"] for t in ok],
            ".",
            color="0.6",
            ms=4,
            label=f"feasible trials ({len(ok)})",
        )
    if bad:
        ax.plot(
            [t["added_time_s"] for t in bad],
            [t["error_mm"] for t in bad],
            "x",
            color="0.8",
            ms=4,
            label=f"infeasible trials ({len(bad)})",
        )
    front = result["front"]
    if front:
        ax.step(
            [t["added_time_s"] for t in front],
            [t["error_mm"] for t in front],
            "-o",
            where="post",
            color="C3",
            ms=5,
            label=f"Pareto front ({len(front)})",
        )
    colours = iter(("C1", "C2", "C4", "C5", "C6"))  # C3 is the front's
    for r in sorted(result["references"], key=lambda r: r["label"] == "defaults"):  # the defaults on top
        star = r["label"] == "defaults"
        c = "k" if star else next(colours)
        ax.plot(
            [r["added_time_s"]],
            [r["error_mm"]],
            "*" if star else "D",
            color=c,
            ms=12 if star else 7,
            mfc=c if r["feasible"] else "none",
            zorder=4 if star else 3,
            label=r["label"] + ("" if r["feasible"] else " (infeasible)"),
        )
    shown = [t["error_mm"] for t in ok] + [r["error_mm"] for r in result["references"]]
    if ok:  # infeasible trials far above would squash the front: the axis ends above the feasible ones
        ax.set_ylim(0.0, 1.1 * max(shown))
    q = " (95th percentile)" if result["robust_pct"] is not None else ""
    robust = f", robust +/-{result['robust_pct']:g} %" if result["robust_pct"] is not None else ""
    ax.set(
        ylabel=f"max sync error{q} (mm)",
        title=f"{result['scenario']} {result['controller']}: {result['trials']} trials over "
        f"{', '.join(p['name'] for p in result['params'])}{robust}",
    )
    return save(fig, path, f"added move time{q} (s)")
