"""The jit policy of the package, in one place.

Every real-time kernel is compiled with:

* ``cache=True``: a second process loads machine code from ``NUMBA_CACHE_DIR``
  instead of compiling;
* ``error_model="numpy"``: a division by zero gives inf/NaN, which the kernels
  check explicitly, instead of raising ZeroDivisionError (kernels never raise);
* ``nogil=True``: a caller's other threads run while a kernel does;
* ``_nrt=False``: no numba runtime (NRT). An NRT function increfs every array
  argument on entry and decrefs it on exit, with atomic instructions, and
  numba's pruning pass does not remove them from a function with several exits
  like ``step``: with NRT, those calls were 57 % of the step's time in an njit
  loop (a perf profile, docs/benchmarks.md, figure 1). The kernels take every
  array from their caller and allocate nothing, so they need no NRT; without
  it, an allocation inside a kernel (``np.empty``, a temporary array) is a
  typing error at compile time, so "allocates nothing" is checked by the
  compiler. ``_nrt`` is a numba developer option (numba's own tests and issue
  #2350 use it); tests/test_jit_policy.py checks that it still does this.

numba's cache does not key on these options, nor on edits to a callee's
module: a cache filled before a change here (or in a kernel's callees) keeps
serving the old machine code. Clear ``NUMBA_CACHE_DIR`` after such a change;
the README says so too. (Editing a kernel's own file does invalidate its entry.)

``boundscheck`` stays off: indices are validated when a controller is
configured, never inside the loop. Callers compiled with NRT (a user's plain
``@njit`` loop) can call these kernels; they pass arrays as borrowed
references.
"""

from __future__ import annotations

from numba import njit

__all__ = ["rt_jit"]


def rt_jit(*args, **kwargs):
    """``numba.njit`` with the package's policy (see the module docstring)."""
    kwargs.setdefault("cache", True)
    kwargs.setdefault("error_model", "numpy")
    kwargs.setdefault("nogil", True)
    kwargs.setdefault("_nrt", False)
    return njit(*args, **kwargs)
