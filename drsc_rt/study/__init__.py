"""Studies of many closed-loop runs: sweeps and Monte Carlo (issue 11). Not RT-safe.

    from drsc_rt.study import evaluate, plan, parse_vary, PoolBackend, DaskBackend

    base = resolve_base("path1")
    runs = plan(base, [parse_vary("controller.k=log:0.1:10:15")])        # [{"controller.k": 0.1}, ...]
    with PoolBackend() as backend:                                      # all CPUs; or DaskBackend(client=c)
        rows = evaluate(base, runs, backend=backend)                    # one dict per run, by index

* drsc_rt.study.spec: dotted keys, the SPEC grammar (lists, grids, log
  grids, normal/uniform/pct distributions), ``plan`` (grids as a product,
  distributions by a seeded Latin hypercube);
* drsc_rt.study.engine: ``evaluate`` (validates every variant before any
  run, batches the runs, returns rows sorted by index), the memory check;
* drsc_rt.study.backends: SerialBackend, PoolBackend (concurrent.futures,
  fork where safe, else spawn), DaskBackend (dask.distributed);
* drsc_rt.study.outputs: the table (CSV, Parquet), summary.json, plots of
  ``drsc sweep --out``.

A tuner calls ``evaluate`` with its trials' assignments on one backend it
keeps open. The names below load on first use (PEP 562): importing
drsc_rt.study imports neither Dask nor scipy; the ``study`` extra
installs them.
"""

from __future__ import annotations

import importlib

__all__ = [
    "evaluate",
    "build_variants",
    "resolve_base",
    "plan",
    "parse_vary",
    "parse_spec",
    "Spec",
    "Backend",
    "SerialBackend",
    "PoolBackend",
    "DaskBackend",
    "make_backend",
]

_WHERE = {
    "evaluate": "drsc_rt.study.engine",
    "build_variants": "drsc_rt.study.engine",
    "resolve_base": "drsc_rt.study.engine",
    "plan": "drsc_rt.study.spec",
    "parse_vary": "drsc_rt.study.spec",
    "parse_spec": "drsc_rt.study.spec",
    "Spec": "drsc_rt.study.spec",
    "Backend": "drsc_rt.study.backends",
    "SerialBackend": "drsc_rt.study.backends",
    "PoolBackend": "drsc_rt.study.backends",
    "DaskBackend": "drsc_rt.study.backends",
    "make_backend": "drsc_rt.study.backends",
}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'drsc_rt.study' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
