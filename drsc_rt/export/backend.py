"""Which code steps the controller in a HIL run: ``numba`` (the kernel) or ``c:DIR`` (an export's C library).

    ctrl.kernel = kernel("c:out/c")      # drsc_step.c of `drsc export c ... --out out/c`, through ctypes

``c:DIR`` compiles DIR/drsc_step.c (the artifact a target is flashed with, drsc_step.h and drsc_layout.h
beside it) into a shared library with drsc_rt.export.build's flags (-O2 -std=c99 -ffp-contract=off
-fno-fast-math) and calls its ``drsc_step`` on the controller's own arrays (the scenario's parameters,
path and state, the layout drsc_layout.h declares: checked against this drsc_rt's before the run).
Commands (move_absolute, halt, ...) and resets still write those arrays through the Python controller;
every step is the C library's. Not RT-safe to set up; each step is one ctypes call.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drsc_rt.errors import ConfigError

__all__ = ["BACKENDS", "parse", "kernel"]

#: the --backend values: numba, c:DIR (st:DIR, the iec2c-compiled ST as a library, is not built yet)
BACKENDS = ("numba", "c:DIR")


def parse(spec: str) -> tuple[str, Path | None]:
    """("numba", None) or ("c", DIR); a ConfigError line for anything else."""
    kind, sep, folder = str(spec).partition(":")
    if spec == "numba":
        return "numba", None
    if kind == "c" and sep and folder:
        path = Path(folder)
        if not path.is_dir():
            raise ConfigError(f"--backend {spec}: {folder} is not a folder (one `drsc export c ... --out DIR` wrote)")
        return "c", path
    if kind == "st":
        raise ConfigError(f"--backend {spec}: the ST backend is not available yet; allowed: numba, c:DIR")
    raise ConfigError(f"--backend {spec!r}: allowed: numba, c:DIR (a folder `drsc export c` wrote)")


def kernel(spec: str):
    """The step for ``spec``: numba's ``_kernels.step`` or a callable with its signature over DIR's C library."""
    from drsc_rt import _kernels
    from drsc_rt.export import build, header

    kind, folder = parse(spec)
    if kind == "numba":
        return _kernels.step
    lib = build.load(source_dir=folder)
    out = np.zeros(4096, dtype=np.int64)  # the layout's 165 entries, room for far more
    n = lib.drsc_layout_offsets(out.ctypes.data)
    if list(out[:n]) != header.layout_offsets():
        raise ConfigError(
            f"--backend {spec}: {folder}/drsc_layout.h is not this drsc_rt's layout (an export of another "
            "version): export it again with this drsc_rt"
        )

    def step(params, ap, seg, state, ax, x_meas, y_cmd):
        return int(build.step_ctypes(lib, (params, ap, seg, state, ax), x_meas, y_cmd))

    step.lib = lib  # kept alive with the callable
    return step
