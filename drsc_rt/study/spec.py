"""Variations of a scenario: dotted keys, the SPEC grammar, the plan of runs. Not RT-safe; no Dask here.

A key is a scenario value by its dotted TOML path in the *resolved*
scenario (every default explicit, ``drsc scenario show``):
``controller.k``, ``controller.axis1.kp_per_s``,
``plant.axis2.air_fraction_percent``, ``path.move.0.duration_s`` (a
number indexes an array of tables, from 0), ``scenario.seed``.

SPEC, the values a key takes (``parse_spec``):

    0.25,1,4            a list (numbers; true/false; any other word is text, e.g. a mode)
    0.1:10:20           a grid: 20 points from 0.1 to 10, both ends included
    log:0.1:10:20       a geometric grid: 20 points, log-spaced
    normal:MEAN:SD      Monte Carlo: a normal distribution
    uniform:LO:HI       Monte Carlo: uniform on [LO, HI]
    pct:P               Monte Carlo: uniform within +/- P % of the scenario's value

Lists and grids combine as a product (the first key varies slowest);
distributions are sampled ``samples`` times together, by a Latin hypercube
(scipy.stats.qmc.LatinHypercube, seeded) whose uniform quantiles are mapped
through each distribution's inverse CDF; the product of the grids is run for
every sample. ``plan`` returns one assignment ``{key: value}`` per run, in
run-index order: grid point outer, sample inner.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass

import numpy as np

from drsc_rt.errors import ConfigError

__all__ = ["Spec", "parse_spec", "parse_vary", "check_key", "get_key", "set_key", "plan", "MAX_RUNS", "MAX_POINTS"]

#: Most runs one study may plan (a row is about 2 KB in memory: 10^7 rows are 20 GB).
MAX_RUNS = 10_000_000
#: Most points of one grid.
MAX_POINTS = 1_000_000
#: Longest key or SPEC repeated in a message.
ECHO_MAX = 40

_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.([A-Za-z_][A-Za-z0-9_]*|[0-9]+))+")
DISTRIBUTIONS = ("normal", "uniform", "pct")


def _echo(text: str) -> str:
    return repr(text) if len(text) <= ECHO_MAX else repr(text[:ECHO_MAX]) + f"... ({len(text)} characters)"


@dataclass(frozen=True)
class Spec:
    """The values of one key: ``kind`` "list" or "grid" (``values``), or a distribution ("normal", "uniform",
    "pct") with its two (or one) parameters in ``params``. ``text`` is the SPEC as given."""

    kind: str
    values: tuple = ()
    params: tuple[float, ...] = ()
    text: str = ""
    log: bool = False

    @property
    def is_distribution(self) -> bool:
        return self.kind in DISTRIBUTIONS

    def sample(self, u: np.ndarray, base_value) -> list[float]:
        """The values at the uniform quantiles ``u`` (in (0, 1)); ``base_value``: the scenario's (for pct)."""
        if self.kind == "normal":
            from scipy.stats import norm

            mean, sd = self.params
            return [float(v) for v in norm.ppf(u, loc=mean, scale=sd)]
        if self.kind == "uniform":
            lo, hi = self.params
        else:  # pct
            if isinstance(base_value, bool) or not isinstance(base_value, (int, float)):
                raise ConfigError(f"pct:{self.params[0]:g} needs a number, the scenario's value is {base_value!r}")
            half = abs(base_value) * self.params[0] / 100.0
            lo, hi = base_value - half, base_value + half
        return [float(lo + (hi - lo) * v) for v in u]


def _number(text: str, what: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"SPEC {_echo(spec)}: {what} {_echo(text)} is not a number") from None
    if not math.isfinite(v):
        raise ConfigError(f"SPEC {_echo(spec)}: {what} must be finite, got {_echo(text)}")
    return v


def _count(text: str, spec: str) -> int:
    try:
        n = int(text, 10)
    except ValueError:
        raise ConfigError(f"SPEC {_echo(spec)}: the number of points {_echo(text)} is not an integer") from None
    if not 1 <= n <= MAX_POINTS:
        raise ConfigError(f"SPEC {_echo(spec)}: the number of points must be 1 to {MAX_POINTS}, got {n}")
    return n


def _item(text: str):
    """One list item as TOML would read it: an int or float, true/false, else the text itself."""
    low = text.strip()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(low, 10)
    except ValueError:
        pass
    try:
        return float(low)
    except ValueError:
        return low


def parse_spec(spec: str) -> Spec:
    """SPEC text -> Spec (see the module docstring); ConfigError, one line naming what is wrong."""
    if spec == "" or spec.strip() == "":
        raise ConfigError("an empty SPEC (give a list 1,2,3, a grid LO:HI:N, log:LO:HI:N, normal:M:SD, ...)")
    parts = spec.split(":")
    head = parts[0].strip().lower()
    if len(parts) == 1:
        items = spec.split(",")
        if len(items) > MAX_POINTS:
            raise ConfigError(f"SPEC {_echo(spec)}: {len(items)} list items, at most {MAX_POINTS}")
        if any(i.strip() == "" for i in items):
            raise ConfigError(f"SPEC {_echo(spec)}: an empty list item")
        return Spec("list", tuple(_item(i) for i in items), text=spec)
    if head == "log":
        if len(parts) != 4:
            raise ConfigError(f"SPEC {_echo(spec)}: a log grid is log:LO:HI:N")
        lo, hi = (_number(p, w, spec) for p, w in zip(parts[1:3], ("LO", "HI"), strict=True))
        if lo <= 0 or hi <= 0:
            raise ConfigError(f"SPEC {_echo(spec)}: a log grid needs LO > 0 and HI > 0")
        n = _count(parts[3], spec)
        values = [lo] if n == 1 else list(np.geomspace(lo, hi, n))
        return Spec("grid", tuple(float(v) for v in values), text=spec, log=True)
    if head in ("normal", "uniform"):
        if len(parts) != 3:
            raise ConfigError(f"SPEC {_echo(spec)}: {'normal:MEAN:SD' if head == 'normal' else 'uniform:LO:HI'}")
        a, b = (_number(p, w, spec) for p, w in zip(parts[1:], ("first parameter", "second parameter"), strict=True))
        if head == "normal" and not b > 0:
            raise ConfigError(f"SPEC {_echo(spec)}: the standard deviation must be > 0")
        if head == "uniform" and not a < b:
            raise ConfigError(f"SPEC {_echo(spec)}: uniform needs LO < HI")
        return Spec(head, params=(a, b), text=spec)
    if head == "pct":
        if len(parts) != 2:
            raise ConfigError(f"SPEC {_echo(spec)}: pct:P is +/- P % around the scenario's value")
        p = _number(parts[1], "P", spec)
        if not 0 < p <= 100:
            raise ConfigError(f"SPEC {_echo(spec)}: pct:P needs 0 < P <= 100, got {p:g}")
        return Spec("pct", params=(p,), text=spec)
    if len(parts) == 3 and not head.isidentifier():  # a linear grid LO:HI:N (a word there: an unknown kind)
        lo, hi = (_number(p, w, spec) for p, w in zip(parts[:2], ("LO", "HI"), strict=True))
        n = _count(parts[2], spec)
        values = [lo] if n == 1 else list(np.linspace(lo, hi, n))
        return Spec("grid", tuple(float(v) for v in values), text=spec)
    raise ConfigError(
        f"SPEC {_echo(spec)} is not a list (1,2,3), a grid (LO:HI:N, log:LO:HI:N) or a distribution "
        "(normal:MEAN:SD, uniform:LO:HI, pct:P)"
    )


def parse_vary(text: str) -> tuple[str, Spec]:
    """``KEY=SPEC`` -> (key, Spec); the key's syntax only (``check_key`` checks it against a scenario)."""
    key, sep, spec = text.partition("=")
    key = key.strip()
    if not sep:
        raise ConfigError(f"{_echo(text)} is not KEY=SPEC (e.g. controller.k=log:0.1:10:15)")
    if not _KEY.fullmatch(key):
        raise ConfigError(f"key {_echo(key)} is not a dotted scenario key (e.g. plant.axis2.air_fraction_percent)")
    return key, parse_spec(spec)


def _walk(resolved: dict, key: str):
    """(container, last part) of ``key`` in ``resolved``; ConfigError naming the first part not found."""
    parts = key.split(".")
    node = resolved
    for depth, part in enumerate(parts[:-1]):
        node = _child(node, part, ".".join(parts[: depth + 1]), key)
        if not isinstance(node, (dict, list)):
            raise ConfigError(f"unknown key {_echo(key)}: {'.'.join(parts[: depth + 1])} is a value, not a table")
    _child(node, parts[-1], key, key)  # exists
    return node, parts[-1]


def _child(node, part: str, where: str, key: str):
    if isinstance(node, list):
        if not part.isdigit():
            raise ConfigError(f"unknown key {_echo(key)}: {where} needs an index 0..{len(node) - 1}")
        if int(part) >= len(node):
            raise ConfigError(f"unknown key {_echo(key)}: {where}: the array has {len(node)} entries (0..)")
        return node[int(part)]
    if part not in node:
        have = ", ".join(sorted(map(str, node)))
        if len(have) > 160:
            have = have[:157] + "..."
        raise ConfigError(f"unknown key {_echo(key)}: no {where} in the scenario (there: {have})")
    return node[part]


def check_key(resolved: dict, key: str) -> None:
    """Refuse (ConfigError) a key that does not name one value of the resolved scenario."""
    node, last = _walk(resolved, key)
    value = node[int(last)] if isinstance(node, list) else node[last]
    if isinstance(value, (dict, list)):
        raise ConfigError(f"key {_echo(key)} is a table, not a value: name one of its keys")
    if key.split(".")[0] == "scenario" and last in ("name", "description"):
        raise ConfigError(f"key {_echo(key)} is a text of the run, not a value to vary")


def get_key(resolved: dict, key: str):
    node, last = _walk(resolved, key)
    return node[int(last)] if isinstance(node, list) else node[last]


def set_key(resolved: dict, key: str, value) -> None:
    """Set ``key`` in place (the scenario is resolved again afterwards: ``engine.build_variants``)."""
    node, last = _walk(resolved, key)
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def plan(resolved: dict, varies: list[tuple[str, Spec]], samples: int = 100, seed: int = 0) -> list[dict]:
    """One assignment ``{key: value}`` per run (module docstring: grid product outer, LHS samples inner).

    Refuses (ConfigError) a key given twice, an unknown key, more than
    MAX_RUNS runs; ``samples`` and ``seed`` only matter with a distribution.
    """
    seen = set()
    for key, _ in varies:
        if key in seen:
            raise ConfigError(f"key {_echo(key)} is varied twice; give it one SPEC")
        seen.add(key)
        check_key(resolved, key)
    grids = [(k, s) for k, s in varies if not s.is_distribution]
    dists = [(k, s) for k, s in varies if s.is_distribution]
    n_grid = math.prod(len(s.values) for _, s in grids)
    n_samples = samples if dists else 1
    if n_grid * n_samples > MAX_RUNS:
        raise ConfigError(f"the study has {n_grid * n_samples} runs, at most {MAX_RUNS}")
    columns: list[list] = []
    if dists:
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=len(dists), rng=np.random.default_rng(seed)).random(n_samples)
        columns = [s.sample(u[:, j], get_key(resolved, k)) for j, (k, s) in enumerate(dists)]
    out = []
    for point in itertools.product(*(s.values for _, s in grids)):
        fixed = dict(zip((k for k, _ in grids), point, strict=True))
        for i in range(n_samples):
            out.append({**fixed, **{k: columns[j][i] for j, (k, _) in enumerate(dists)}})
    return out
