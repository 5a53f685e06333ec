/* drsc_step.h: the prototypes of drsc_step.c's public functions, GENERATED with it from
 * drsc_rt/_kernels.py by `python3 -m drsc_rt.export.translate`; do not edit. drsc_step.c includes it, so a
 * prototype that differs from its definition is a compile error; drsc.h includes it for the API.
 * Contracts: drsc.h and the kernel's docstrings (drsc_rt/_kernels.py). */
#ifndef DRSC_STEP_H
#define DRSC_STEP_H

#include <stdint.h>

#include "drsc_layout.h"

#ifndef DRSC_API /* define it (empty, or your toolchain's export attribute) to override */
#if defined(_WIN32)
#define DRSC_API __declspec(dllexport)
#elif defined(__GNUC__) || defined(__clang__)
#define DRSC_API __attribute__((visibility("default")))
#else
#define DRSC_API
#endif
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* move_absolute: Command a jerk-limited move to rest at position_mm (PLCopen MC_MoveAbsolute). RT-safe. Returns its id. */
DRSC_API int64_t drsc_move_absolute(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap, drsc_ctrl_state *state, double position_mm, double velocity_mm_s, double acceleration_mm_s2, double deceleration_mm_s2, double jerk_mm_s3, int64_t buffered);

/* halt: Command a jerk-limited brake to standstill (PLCopen MC_Halt): moves stay accepted. RT-safe. Returns its id. */
DRSC_API int64_t drsc_halt(drsc_ctrl_state *state, double deceleration_mm_s2, double jerk_mm_s3);

/* stop: Command a brake to standstill, then refuse moves and halts until release_stop (PLCopen MC_Stop). RT-safe. */
DRSC_API int64_t drsc_stop(drsc_ctrl_state *state, double deceleration_mm_s2, double jerk_mm_s3);

/* release_stop: Accept moves and halts again after a stop (the stop's brake runs to its end). RT-safe. Returns 0. */
DRSC_API int64_t drsc_release_stop(drsc_ctrl_state *state);

/* motion_status: The status bits of command cmd_id (MV_STATUS_*: busy, active, done, aborted, error; 0 = unknown). RT-safe. */
DRSC_API int64_t drsc_motion_status_bits(const drsc_ctrl_state *state, int64_t cmd_id);

/* reset: Initialise the state for a start at rest at positions ``x_meas`` (mm). */
DRSC_API void drsc_reset(const drsc_ctrl_params *params, const drsc_axis_params *ap, drsc_ctrl_state *state, drsc_axis_state *ax, const double *x_meas, const double *y0);

/* reset_fault: Clear the latched faults and warnings and resume from the last good state. Not RT-safe in spirit. */
DRSC_API void drsc_reset_fault(const drsc_ctrl_params *params, drsc_ctrl_state *state, drsc_axis_state *ax, int64_t n_ax);

/* step: One sample period of the DRSC controller. RT-safe. Returns the fault bits. */
DRSC_API int64_t drsc_step(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap, const drsc_segment *seg, int64_t n_seg, drsc_ctrl_state *state, drsc_axis_state *ax, int64_t n_ax, const double *x_meas, int64_t n_x, double *y_cmd, int64_t n_y);


/* n_ticks steps in a row (drsc_step.c's drsc_run) */
DRSC_API int64_t drsc_run(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap,
                          const drsc_segment *seg, int64_t n_seg, drsc_ctrl_state *state, drsc_axis_state *ax,
                          int64_t n_ax, const double *x_series, double *y_series, int64_t n_ticks, int64_t stride);

/* sizeof and offsetof of every struct field (drsc_layout.h) */
DRSC_API int64_t drsc_layout_offsets(int64_t *out);

#ifdef __cplusplus
}
#endif

#endif /* DRSC_STEP_H */
