"""Export of the controller step to C: the C99 reference and its build helper.

* ``drsc_step.c``: a C99 transcription of ``drsc_rt._kernels.step`` (and
  ``reset``) on the structs of ``drsc_layout.h``; the speed anchor of the
  benchmarks and the seed of an embedded build.
* ``drsc_layout.h``: generated from the numpy dtypes by
  ``python3 -m drsc_rt.export.header`` (with compile-time size/offset checks).
* ``build``: compile with the machine's C compiler and load through ctypes.

The numba kernel itself is exposed with the same C signature as a
``@cfunc`` in ``drsc_rt._cfunc`` (``step_cfunc.address``).

C signature shared by ``drsc_step`` and the @cfunc::

    int64_t drsc_step(const drsc_ctrl_params *params,
                      const drsc_axis_params *ap, int64_t n_ap,
                      const drsc_segment *seg, int64_t n_seg,
                      drsc_ctrl_state *state,
                      drsc_axis_state *ax, int64_t n_ax,
                      const double *x_meas, int64_t n_x,   /* mm, in  */
                      double *y_cmd, int64_t n_y);         /* V,  out */
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["EXPORT_DIR", "SOURCE_PATH", "HEADER_PATH"]

EXPORT_DIR = Path(__file__).parent
SOURCE_PATH = EXPORT_DIR / "drsc_step.c"
HEADER_PATH = EXPORT_DIR / "drsc_layout.h"
