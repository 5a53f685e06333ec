"""Which code steps the controller in a HIL run: ``numba`` (the kernel), ``c:DIR`` (an export's C library)
or ``st:DIR`` (an ST export compiled by MATIEC's iec2c).

    ctrl.kernel = kernel("c:out/c")      # drsc_step.c of `drsc export c ... --out out/c`, through ctypes
    ctrl.kernel = kernel("st:out/st", ctrl.arrays)   # DRSC_STEP of `drsc export st ... --out out/st`

``c:DIR`` compiles DIR/drsc_step.c (the artifact a target is flashed with, drsc_step.h and drsc_layout.h
beside it) into a shared library with drsc_rt.export.build's flags (-O2 -std=c99 -ffp-contract=off
-fno-fast-math) and calls its ``drsc_step`` on the controller's own arrays (the scenario's parameters,
path and state, the layout drsc_layout.h declares: checked against this drsc_rt's before the run).
Commands (move_absolute, halt, ...) and resets still write those arrays through the Python controller;
every step is the C library's. Not RT-safe to set up; each step is one ctypes call.

``st:DIR`` steps iec2c's C of DIR's ``FUNCTION DRSC_STEP`` (the function the exported FB calls once per
cycle, generated from _kernels.py as drsc_step.c is), built with the ST golden's flags by
drsc_rt.export.st_lib into the export cache (DIR is only read) and called through a shim on the same
arrays: its structs are checked to be drsc_rt.layout's bytes before the run, and an export of another
number of axes or path segments than the scenario is refused. Commands, resets and state stay in the
Python controller exactly as for c:, so the three backends' figures compare. What st: does not step is
the FB's own body around DRSC_STEP (its enable, reset, start and move/halt inputs, DRSC_MV_COMMAND and
DRSC_RESET): that part is proven by the ST golden (st_harness/st_tools.sh golden DIR). MATIEC's iec2c
runs a FOR loop whose start equals its end zero times (IEC: once), so with two axes the st: step's
sync_error_mm stays 0 (``FOR i := 1 TO n - 1``); positions, commands, tau, l and faults are numba's
bit for bit (tests/test_hil_backend.py, python -m hil.compare_backends).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drsc_rt.errors import ConfigError

__all__ = ["BACKENDS", "parse", "kernel"]

#: the --backend values
BACKENDS = ("numba", "c:DIR", "st:DIR")


def parse(spec: str) -> tuple[str, Path | None]:
    """("numba", None), ("c", DIR) or ("st", DIR); a ConfigError line for anything else."""
    kind, sep, folder = str(spec).partition(":")
    if spec == "numba":
        return "numba", None
    if kind == "c" and sep and folder:
        path = Path(folder)
        if not path.is_dir():
            raise ConfigError(f"--backend {spec}: {folder} is not a folder (one `drsc export c ... --out DIR` wrote)")
        return "c", path
    if kind == "st" and sep and folder:
        from drsc_rt.export.st_lib import find_st

        path = Path(folder)
        find_st(path, f"--backend {spec}")
        return "st", path
    raise ConfigError(
        f"--backend {spec!r}: allowed: numba, c:DIR (a folder `drsc export c` wrote), st:DIR (`drsc export st`)"
    )


def kernel(spec: str, arrays=None):
    """The step for ``spec``: numba's ``_kernels.step`` or a callable with its signature over DIR's library.

    ``arrays`` (the controller's, for st:): the export's axes and segments must be theirs."""
    from drsc_rt import _kernels
    from drsc_rt.export import build, header

    kind, folder = parse(spec)
    if kind == "numba":
        return _kernels.step
    if kind == "st":
        return _st_kernel(spec, folder, arrays)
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


def _st_kernel(spec: str, folder: Path, arrays):
    from drsc_rt.export import build, st_lib

    what = f"--backend {spec}"
    lib = st_lib.load(folder, what)
    n_axes, n_seg = lib.dims
    if arrays is not None and (arrays[1].shape[0], arrays[2].shape[0]) != (n_axes, n_seg):
        raise ConfigError(
            f"{what}: the export has {n_axes} axes and {n_seg} path segments, the scenario "
            f"{arrays[1].shape[0]} and {arrays[2].shape[0]}: export this scenario"
        )

    def step(params, ap, seg, state, ax, x_meas, y_cmd):
        return int(lib.drsc_st_step(*build.step_args((params, ap, seg, state, ax), x_meas, y_cmd)))

    step.lib = lib  # kept alive with the callable
    return step
