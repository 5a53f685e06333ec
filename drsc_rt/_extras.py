"""The optional dependencies (pyproject.toml's extras) and what this install has; not RT-safe.

    require(module, what)   import ``module`` or raise MissingExtraError: "WHAT needs MODULE: pip install ..."
    extra_of(exc)           ``(module, extra)`` for an ImportError about an extra's module, or None
    missing_extra_message(exc, what)   the same one line for such an ImportError, or None
    bind_fast_path()        which call path Controller.bind has here (C extension or cffi)
    c_compiler()            the C compiler the export would use (drsc_rt.export.build.find_compiler)
    version_text()          what ``drsc --version`` prints

The core install (numpy, numba, python-can, cffi, tomlkit) runs the controller, the
plant and ``drsc simulate`` without ``--out``; the extras add:

    plot   matplotlib                   figures: drsc simulate --out, drsc reproduce, drsc hil ... --out
    hil    canopen, cantools, msgpack   drsc hil (CANopen stack; DBC decoding; python-can's udp_multicast)
    study  pandas, dask[distributed],   SimResult.to_pandas(); drsc sweep (drsc_rt.study): the Dask backend,
           scipy, tqdm, optuna          Latin hypercube sampling, the progress bar; optuna for the tuner
"""

from __future__ import annotations

import importlib
import importlib.metadata
import platform

from drsc_rt.errors import DrscError

__all__ = [
    "EXTRAS",
    "MissingExtraError",
    "require",
    "extra_of",
    "missing_extra_message",
    "bind_fast_path",
    "c_compiler",
    "version_text",
]

#: top-level module -> the extra of pyproject.toml that installs it
EXTRAS = {
    "matplotlib": "plot",
    "canopen": "hil",
    "cantools": "hil",
    "msgpack": "hil",
    "pandas": "study",
    "dask": "study",
    "distributed": "study",
    "scipy": "study",
    "tqdm": "study",
    "optuna": "study",
}


class MissingExtraError(DrscError, ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def _message(what: str, module: str) -> str:
    extra = EXTRAS[module]
    return f"{what} needs {module}, which is not installed: pip install 'drsc_rt[{extra}]'"


def require(module: str, what: str) -> None:
    """Import ``module`` (a key of EXTRAS) now, or raise MissingExtraError naming its extra.

    ``what`` is what needs it, as the user typed it (e.g. "drsc reproduce").
    A module that is installed but fails to import (a broken dependency of
    its own) is reported the same way: reinstalling the extra is the fix.
    """
    try:
        importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(_message(what, module)) from None


def extra_of(exc: ImportError) -> tuple[str, str] | None:
    """``(module, extra)`` when ``exc`` is about a module of EXTRAS (or a submodule of one), else None."""
    name = getattr(exc, "name", None) or ""
    top = name.partition(".")[0]
    return (top, EXTRAS[top]) if top in EXTRAS else None


def missing_extra_message(exc: ImportError, what: str) -> str | None:
    """The one-line message for an ImportError of an extra's module, or None for any other ImportError."""
    found = extra_of(exc)
    return None if found is None else _message(what, found[0])


def bind_fast_path() -> str:
    """Which path ``Controller.bind`` takes in this install, decided as drsc_rt.controller decides it."""
    try:  # the same import as drsc_rt.controller's; cheap (no numba)
        from drsc_rt import _bound  # noqa: F401
    except ImportError:
        try:
            import cffi  # noqa: F401
        except ImportError:
            return "none: drsc_rt._bound was not built and cffi is not installed (pip install cffi)"
        return "cffi fallback (drsc_rt._bound was not built at install; about 1.4 us per call)"
    return "C extension drsc_rt._bound (about 0.1 us per call)"


def c_compiler() -> str | None:
    """Path of the C compiler drsc_rt.export.build would use ($CC, cc, gcc, clang), or None."""
    from drsc_rt.export.build import find_compiler

    return find_compiler()


def _installed(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def version_text() -> str:
    """``drsc --version``: the version, Python and numba, bind's fast path, the C compiler, the extras present."""
    from drsc_rt import __version__

    numba = _installed("numba") or "not installed"
    cc = c_compiler()
    extras = []
    for extra in ("plot", "hil", "study"):
        modules = [m for m, e in EXTRAS.items() if e == extra]
        missing = [m for m in modules if _installed(m) is None]
        extras.append(f"{extra} ({'installed' if not missing else 'missing ' + ', '.join(missing)})")
    return "\n".join(
        [
            f"drsc {__version__} (Python {platform.python_version()}, numba {numba})",
            f"Controller.bind: {bind_fast_path()}",
            f"C compiler: {cc if cc else 'none found (set CC or install gcc/clang; needed by drsc_rt.export)'}",
            f"extras: {', '.join(extras)}",
        ]
    )
