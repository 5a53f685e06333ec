"""The jit policy of the package, in one place.

Every real-time kernel is compiled with ``cache=True`` (a second process loads
machine code from ``NUMBA_CACHE_DIR`` instead of compiling) and
``error_model="numpy"`` (a division by zero gives inf/NaN, which the kernels
check explicitly, instead of raising ZeroDivisionError: kernels never raise).
``boundscheck`` stays off: indices are validated when a controller is
configured, never inside the loop.
"""

from __future__ import annotations

from numba import njit

__all__ = ["rt_jit"]


def rt_jit(*args, **kwargs):
    """``numba.njit`` with the package's policy (see the module docstring)."""
    kwargs.setdefault("cache", True)
    kwargs.setdefault("error_model", "numpy")
    kwargs.setdefault("nogil", True)
    return njit(*args, **kwargs)
