"""The numba step kernel as a C function (``@cfunc``), for a C host that calls it through a pointer.

    from drsc_rt._cfunc import step_cfunc
    step_cfunc.address      # int: a function pointer with the C signature below
    step_cfunc.ctypes       # the same, callable through ctypes

C signature (the same as the C reference's ``drsc_step``, drsc_rt/export)::

    int64_t step(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap,
                 const drsc_segment *seg, int64_t n_seg, drsc_ctrl_state *state,
                 drsc_axis_state *ax, int64_t n_ax, const double *x_meas, int64_t n_x,
                 double *y_cmd, int64_t n_y);

The structs are those of drsc_rt/export/drsc_layout.h (the numpy dtypes of
drsc_rt.layout). The body wraps each pointer in an array view
(``numba.carray``, no copy, no allocation) and calls ``_kernels.step``, so
the machine code is the kernel's. RT-safe once compiled. Importing this
module compiles it (eagerly, explicit signature, cached in NUMBA_CACHE_DIR
like the kernels); the package does not import it by itself. The wrapper keeps
numba's runtime (``numba.carray`` needs it); its views have no meminfo, and
the step it calls is compiled without NRT (drsc_rt/_jit.py).
"""

from __future__ import annotations

import numba
from numba import types

from drsc_rt import _kernels
from drsc_rt.layout import AXIS_PARAMS, AXIS_STATE, CTRL_PARAMS, CTRL_STATE, SEGMENT

__all__ = ["STEP_C_SIGNATURE", "step_cfunc"]


def _ptr(dtype):
    return types.CPointer(numba.from_dtype(dtype))


STEP_C_SIGNATURE = types.int64(
    _ptr(CTRL_PARAMS),
    _ptr(AXIS_PARAMS),
    types.int64,
    _ptr(SEGMENT),
    types.int64,
    _ptr(CTRL_STATE),
    _ptr(AXIS_STATE),
    types.int64,
    types.CPointer(types.float64),
    types.int64,
    types.CPointer(types.float64),
    types.int64,
)


# same policy as drsc_rt._jit.rt_jit (cache, numpy error model); nogil has no meaning for a cfunc
@numba.cfunc(STEP_C_SIGNATURE, cache=True, error_model="numpy")
def step_cfunc(params, ap, n_ap, seg, n_seg, state, ax, n_ax, x_meas, n_x, y_cmd, n_y):  # pragma: no cover - numba
    return _kernels.step(
        numba.carray(params, 1),
        numba.carray(ap, n_ap),
        numba.carray(seg, n_seg),
        numba.carray(state, 1),
        numba.carray(ax, n_ax),
        numba.carray(x_meas, n_x),
        numba.carray(y_cmd, n_y),
    )
