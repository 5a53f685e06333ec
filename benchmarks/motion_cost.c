/* Issue 20 item 7: the step's cost with commanded motion in it, and a step that plans (benchmarks/motion_cost.py
 * builds this twice: with the step of this tree and with another tree's drsc_step.c, -DOLD_STEP: no commands). */
#define _POSIX_C_SOURCE 199309L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "drsc_layout.h"

int64_t drsc_step(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap, const drsc_segment *seg,
                  int64_t n_seg, drsc_ctrl_state *state, drsc_axis_state *ax, int64_t n_ax, const double *x_meas,
                  int64_t n_x, double *y_cmd, int64_t n_y);
void drsc_reset(const drsc_ctrl_params *params, const drsc_axis_params *ap, drsc_ctrl_state *state,
                drsc_axis_state *ax, const double *x_meas, const double *y0);
#ifndef OLD_STEP
int64_t drsc_move_absolute(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap,
                           drsc_ctrl_state *state, double position_mm, double velocity_mm_s, double acceleration_mm_s2,
                           double deceleration_mm_s2, double jerk_mm_s3, int64_t buffered);
#endif

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* argv: params.bin ap.bin seg.bin n_seg x.bin n_ticks mode (0: replay, 1: a command every step) */
int main(int argc, char **argv)
{
    static drsc_ctrl_params params;
    static drsc_axis_params ap[2];
    static drsc_segment seg[64];
    static drsc_ctrl_state state;
    static drsc_axis_state ax[2];
    double *x, y[2], y0[2] = {0.0, 0.0}, t0, best = 1e30, sink = 0.0;
    int64_t n_seg, n, k, rep, mode;
    FILE *f;
    if (argc != 8)
        return 2;
    f = fopen(argv[1], "rb"); if (!f || fread(&params, sizeof params, 1, f) != 1) return 3; fclose(f);
    f = fopen(argv[2], "rb"); if (!f || fread(ap, sizeof ap[0], 2, f) != 2) return 3; fclose(f);
    n_seg = atoll(argv[4]);
    f = fopen(argv[3], "rb"); if (!f || fread(seg, sizeof seg[0], n_seg, f) != (size_t)n_seg) return 3; fclose(f);
    n = atoll(argv[6]);
    mode = atoll(argv[7]);
    x = malloc(sizeof(double) * 2 * n);
    f = fopen(argv[5], "rb"); if (!f || fread(x, sizeof(double), 2 * n, f) != (size_t)(2 * n)) return 3; fclose(f);
    for (rep = 0; rep < 7; rep++) {
        drsc_reset(&params, ap, &state, ax, x, y0);
        t0 = now_s();
        for (k = 0; k < n; k++) {
#ifndef OLD_STEP
            if (mode == 1) /* a new move every step, alternating targets: every step plans */
                drsc_move_absolute(&params, ap, 2, &state, (k & 1) ? -20.0 : -40.0, 50.0, 300.0, 250.0, 3000.0, 0);
#endif
            drsc_step(&params, ap, 2, seg, n_seg, &state, ax, 2, x + 2 * k, 2, y, 2);
            sink += y[0];
        }
        t0 = now_s() - t0;
        if (t0 < best)
            best = t0;
    }
    printf("%.6e %.17g %lld %lld\n", best / n, sink, (long long)state.reaction, (long long)state.tick);
    return 0;
}
