"""Compile drsc_step.c with the machine's C compiler and load it through ctypes. Not RT-safe.

    lib = load()                       # compiles once into a cache folder, then loads
    status = step_ctypes(lib, ctrl.arrays, x, y)

The library is built with ``-O2 -std=c99 -fno-fast-math`` (no FMA
contraction without -mfma on x86-64: the C reference must round exactly as
the numba kernel does) into ``DRSC_EXPORT_CACHE`` or a per-user folder under
the system temp dir, named by a hash of the sources, the compiler and the
flags, so an edit of the C file or the header rebuilds it.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from drsc_rt.errors import DrscError

__all__ = [
    "CFLAGS",
    "SOURCE_PATH",
    "STEP_ARGTYPES",
    "STEP_PROTOTYPE",
    "default_cache_dir",
    "ExportBuildError",
    "find_compiler",
    "build",
    "load",
    "step_args",
    "step_ctypes",
    "run_ctypes",
    "reset_ctypes",
]

SOURCE_PATH = Path(__file__).with_name("drsc_step.c")
HEADER_PATH = Path(__file__).with_name("drsc_layout.h")
CFLAGS = (
    "-O2",
    "-std=c99",
    "-fno-fast-math",
    "-ffp-contract=off",  # no a*b+c -> FMA: bit-exact with numba on every target (aarch64 gcc contracts by default)
    "-fPIC",
    "-shared",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
)


class ExportBuildError(DrscError):
    """The C reference could not be compiled (no compiler, or it rejected the source)."""


def find_compiler() -> str | None:
    """The C compiler to use: ``$CC``, else cc, gcc or clang on PATH; None if there is none."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def default_cache_dir() -> Path:
    """The folder compiled libraries are cached in: $DRSC_EXPORT_CACHE, else drsc_export_UID in the temp folder."""
    d = os.environ.get("DRSC_EXPORT_CACHE")
    if d:
        return Path(d)
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"drsc_export_{uid}"


def build(cache_dir: str | os.PathLike | None = None, source_dir: str | os.PathLike | None = None) -> Path:
    """Path of the compiled shared library (compiled now if not cached). Raises ExportBuildError.

    ``source_dir``: a folder with drsc_step.c, drsc_step.h and drsc_layout.h (an export of `drsc export c`)
    instead of this package's."""
    cc = find_compiler()
    if cc is None:
        raise ExportBuildError("no C compiler found (set CC or install gcc/clang) to build drsc_step.c")
    source, layout_h = SOURCE_PATH, HEADER_PATH
    if source_dir is not None:
        source, layout_h = Path(source_dir) / SOURCE_PATH.name, Path(source_dir) / HEADER_PATH.name
        for f in (source, source.with_suffix(".h"), layout_h):
            if not f.is_file():
                raise ExportBuildError(f"{source_dir} has no {f.name} (a folder `drsc export c` wrote is needed)")
    digest = hashlib.sha256()
    step_h = source.with_suffix(".h").read_bytes()
    for part in (source.read_bytes(), step_h, layout_h.read_bytes(), cc.encode(), " ".join(CFLAGS).encode()):
        digest.update(part)
    out_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    suffix = ".dll" if sys.platform == "win32" else (".dylib" if sys.platform == "darwin" else ".so")
    lib = out_dir / f"libdrsc_step_{digest.hexdigest()[:16]}{suffix}"
    if lib.exists():
        return lib
    tmp = lib.with_name(f"{lib.stem}.{os.getpid()}.tmp{suffix}")
    cmd = [cc, *CFLAGS, "-I", str(layout_h.parent), str(source), "-o", str(tmp), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ExportBuildError(f"{' '.join(cmd)} failed:\n{proc.stderr.strip()}")
    os.replace(tmp, lib)  # atomic: a concurrent build never loads a half-written file
    return lib


_P = ctypes.c_void_p
_I = ctypes.c_int64
STEP_ARGTYPES = [_P, _P, _I, _P, _I, _P, _P, _I, _P, _I, _P, _I]

#: ctypes prototype of the shared step signature (C reference and numba @cfunc):
#: ``STEP_PROTOTYPE(address)`` is a callable taking the integers of ``step_args``
STEP_PROTOTYPE = ctypes.CFUNCTYPE(_I, *STEP_ARGTYPES)


def load(cache_dir: str | os.PathLike | None = None, source_dir: str | os.PathLike | None = None) -> ctypes.CDLL:
    """The compiled C reference (or ``source_dir``'s drsc_step.c: see build) with its argument types set."""
    lib = ctypes.CDLL(str(build(cache_dir, source_dir)))
    lib.drsc_step.argtypes = STEP_ARGTYPES
    lib.drsc_step.restype = _I
    lib.drsc_run.argtypes = [_P, _P, _I, _P, _I, _P, _P, _I, _P, _P, _I, _I]
    lib.drsc_run.restype = _I
    lib.drsc_reset.argtypes = [_P, _P, _P, _P, _P, _P]
    lib.drsc_reset.restype = None
    lib.drsc_reset_fault.argtypes = [_P, _P, _P, _I]
    lib.drsc_reset_fault.restype = None
    lib.drsc_layout_offsets.argtypes = [_P]
    lib.drsc_layout_offsets.restype = _I
    return lib


def _check(arrays) -> None:
    for a in arrays:
        if not (isinstance(a, np.ndarray) and a.flags.c_contiguous):
            raise TypeError("the C reference needs C-contiguous numpy arrays")


def _struct_args(arrays) -> tuple:
    """The leading C arguments shared by ``drsc_step`` and ``drsc_run``: struct pointers and lengths."""
    params, ap, seg, state, ax = arrays
    return (
        params.ctypes.data,
        ap.ctypes.data,
        ap.shape[0],
        seg.ctypes.data,
        seg.shape[0],
        state.ctypes.data,
        ax.ctypes.data,
        ax.shape[0],
    )


def step_args(arrays, x_meas: np.ndarray, y_cmd: np.ndarray) -> tuple:
    """The C argument tuple of ``drsc_step`` (and of the numba @cfunc) for the kernel's arrays."""
    _check((*arrays, x_meas, y_cmd))
    return (
        *_struct_args(arrays),
        x_meas.ctypes.data,
        x_meas.shape[0],
        y_cmd.ctypes.data,
        y_cmd.shape[0],
    )


def step_ctypes(lib: ctypes.CDLL, arrays, x_meas: np.ndarray, y_cmd: np.ndarray) -> int:
    """One ``drsc_step`` through ctypes on the kernel's arrays (same meaning as ``_kernels.step``)."""
    return lib.drsc_step(*step_args(arrays, x_meas, y_cmd))


def run_ctypes(lib: ctypes.CDLL, arrays, x_series: np.ndarray, y_series: np.ndarray) -> int:
    """``drsc_run``: every row of x_series (n_ticks, N) through the C step, in C."""
    _check((*arrays, x_series, y_series))
    if x_series.shape != y_series.shape or x_series.ndim != 2:
        raise ValueError("x_series and y_series must both be (n_ticks, n_axes)")
    return lib.drsc_run(
        *_struct_args(arrays),
        x_series.ctypes.data,
        y_series.ctypes.data,
        x_series.shape[0],
        x_series.shape[1],
    )


def reset_ctypes(lib: ctypes.CDLL, arrays, x0: np.ndarray, y0: np.ndarray) -> None:
    """``drsc_reset`` (same meaning as ``_kernels.reset``)."""
    params, ap, seg, state, ax = arrays
    _check((*arrays, x0, y0))
    lib.drsc_reset(
        params.ctypes.data, ap.ctypes.data, state.ctypes.data, ax.ctypes.data, x0.ctypes.data, y0.ctypes.data
    )


def reset_fault_ctypes(lib: ctypes.CDLL, arrays) -> None:
    """``drsc_reset_fault`` (same meaning as ``_kernels.reset_fault``)."""
    params, ap, seg, state, ax = arrays
    _check(arrays)
    lib.drsc_reset_fault(params.ctypes.data, state.ctypes.data, ax.ctypes.data, ax.shape[0])
