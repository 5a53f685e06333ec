/* harness.c: runs the function block MATIEC's iec2c generated from `drsc export st` against the
 * golden run, bit for bit (drsc_rt/export/st_harness/run_golden.sh builds and runs it).
 *
 *   cc -std=gnu99 -ffp-contract=off -fno-fast-math -DDRSC_FB=DRSC_PATH1 -DDRSC_N_AXES=2 \
 *      -I MATIEC/lib/C -I IEC2C_OUT harness.c -lm -o harness
 *   ./harness test/golden_in.csv test/golden_out.csv [test/golden_commands.csv] [test/golden_start.csv]
 *
 * golden_commands.csv (a commanded golden, drsc_rt.export.st): from each row's tick on, the FB's move_*,
 * move2_*, halt_* and stop_* inputs, held until the next row (the FB gives commands before its step).
 * With golden_start.csv (axis,x0_mm,y0_v rows) the FB starts there: start_here TRUE, start_x_mm and
 * start_y_v from the file (the FB's bumpless start where the axes are, as C's drsc_instance_reset).
 * The optional files are told apart by name (a path containing "golden_start" is the start).
 *
 * Per tick: the positions of golden_in.csv into x_mm, enable TRUE, one call of the FB body, then
 * y_v, tau_s, l_s, fault and sync_error_mm compared with golden_out.csv as bit patterns (a NaN only equals the
 * same NaN). Prints one verdict line; exit 0 when every value matched, 1 on a mismatch, 2 on bad
 * input. Every call of the FB is also checked for the floating-point exceptions invalid, division by
 * zero and overflow (drsc_fpe.h, from drsc_rt/export/templates/test): with -DDRSC_FPE_TRAP on x86
 * glibc (st_tools.sh builds so) they trap, and a call that raises one stops with SIGFPE, as a PLC
 * runtime stops the program on it; elsewhere their flags are read after each call. */
#if defined(DRSC_FPE_TRAP) && !defined(_GNU_SOURCE)
#define _GNU_SOURCE /* feenableexcept */
#endif
#include "POUS.h"
#include "POUS.c"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "drsc_fpe.h"

TIME __CURRENT_TIME;
BOOL __DEBUG;

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define STR2(a) #a
#define STR(a) STR2(a)

#ifndef DRSC_FB
#error "define DRSC_FB (the function block's name, e.g. DRSC_PATH1)"
#endif
#ifndef DRSC_N_AXES
#error "define DRSC_N_AXES"
#endif
#define N DRSC_N_AXES
#define NCOL_OUT (N + 4) /* y_1..y_N, tau_s, l_s, fault, sync_error_mm */
#define LINE_MAX_CHARS 8192
#define N_CMD 20 /* golden_commands.csv: values after the tick (drsc_rt.export.st.COMMAND_COLUMNS) */

static uint64_t bits(double v)
{
    uint64_t u;
    memcpy(&u, &v, sizeof u);
    return u;
}

/* the numbers of one CSV row after its first column (the tick), at most max; returns how many */
static int row(char *line, double *out, int max)
{
    int n = 0;
    char *p = strchr(line, ',');
    while (p != NULL && n < max) {
        char *end;
        out[n++] = strtod(p + 1, &end); /* hex floats (C99 strtod) and decimals */
        p = strchr(end, ',');
    }
    return n;
}

int main(int argc, char **argv)
{
    static DRSC_FB fb;
    char lin[LINE_MAX_CHARS], lout[LINE_MAX_CHARS];
    double x[N], ref[NCOL_OUT];
    long ticks = 0, mismatches = 0, fpe_ticks = 0;
    double max_abs = 0.0;
    FILE *fin, *fout;
    int i, trapped;

    FILE *fcmd = NULL;
    char lcmd[LINE_MAX_CHARS];
    double cmd[N_CMD];
    long cmd_tick = -1;
    const char *cmd_path = NULL, *start_path = NULL;
    if (argc < 3 || argc > 5) {
        fprintf(stderr, "usage: %s golden_in.csv golden_out.csv [golden_commands.csv] [golden_start.csv]\n", argv[0]);
        return 2;
    }
    for (i = 3; i < argc; i++) {
        if (strstr(argv[i], "golden_start") != NULL) {
            start_path = argv[i];
        } else {
            cmd_path = argv[i];
        }
    }
    if (cmd_path != NULL) {
        fcmd = fopen(cmd_path, "r");
        if (fcmd == NULL || !fgets(lcmd, sizeof lcmd, fcmd)) {
            fprintf(stderr, "harness: cannot read %s\n", cmd_path);
            return 2;
        }
        if (fgets(lcmd, sizeof lcmd, fcmd)) {
            cmd_tick = strtol(lcmd, NULL, 10);
            if (row(lcmd, cmd, N_CMD) != N_CMD) {
                fprintf(stderr, "harness: golden_commands.csv: expected %d values after the tick\n", N_CMD);
                return 2;
            }
        }
    }
    fin = fopen(argv[1], "r");
    fout = fopen(argv[2], "r");
    if (fin == NULL || fout == NULL) {
        fprintf(stderr, "harness: cannot open the golden files\n");
        return 2;
    }
    if (!fgets(lin, sizeof lin, fin) || !fgets(lout, sizeof lout, fout)) { /* headers */
        fprintf(stderr, "harness: empty golden file\n");
        return 2;
    }
    CAT(DRSC_FB, _init__)(&fb, 0);
    if (start_path != NULL) { /* the start where the axes are: one row per axis after the header */
        FILE *fs = fopen(start_path, "r");
        double v[2];
        int rows = 0;
        if (fs == NULL || !fgets(lin, sizeof lin, fs)) {
            fprintf(stderr, "harness: cannot read %s\n", start_path);
            return 2;
        }
        while (rows < N && fgets(lin, sizeof lin, fs) && row(lin, v, 2) == 2) {
            fb.START_X_MM.value.table[rows] = v[0];
            fb.START_Y_V.value.table[rows] = v[1];
            rows++;
        }
        fclose(fs);
        if (rows != N) {
            fprintf(stderr, "harness: %s has %d axes, the FB %d\n", start_path, rows, N);
            return 2;
        }
        fb.START_HERE.value = 1;
    }
    trapped = drsc_fpe_trap();
    while (fgets(lin, sizeof lin, fin)) {
        if (!fgets(lout, sizeof lout, fout)) {
            fprintf(stderr, "harness: golden_out.csv is shorter than golden_in.csv\n");
            return 2;
        }
        if (row(lin, x, N) != N || row(lout, ref, NCOL_OUT) != NCOL_OUT) {
            fprintf(stderr, "harness: tick %ld: expected %d positions and %d outputs\n", ticks, N, NCOL_OUT);
            return 2;
        }
        for (i = 0; i < N; i++)
            fb.X_MM.value.table[i] = x[i];
        fb.ENABLE.value = 1;
        fb.RESET.value = 0;
        drsc_fpe_clear();
        if (ticks == cmd_tick) { /* the command inputs from this tick on */
            fb.MOVE_EXECUTE.value = cmd[0] != 0.0;
            fb.MOVE_POSITION_MM.value = cmd[1];
            fb.MOVE_VELOCITY_MM_S.value = cmd[2];
            fb.MOVE_ACCELERATION_MM_S2.value = cmd[3];
            fb.MOVE_DECELERATION_MM_S2.value = cmd[4];
            fb.MOVE_JERK_MM_S3.value = cmd[5];
            fb.MOVE_BUFFERED.value = cmd[6] != 0.0;
            fb.MOVE2_EXECUTE.value = cmd[7] != 0.0;
            fb.MOVE2_POSITION_MM.value = cmd[8];
            fb.MOVE2_VELOCITY_MM_S.value = cmd[9];
            fb.MOVE2_ACCELERATION_MM_S2.value = cmd[10];
            fb.MOVE2_DECELERATION_MM_S2.value = cmd[11];
            fb.MOVE2_JERK_MM_S3.value = cmd[12];
            fb.MOVE2_BUFFERED.value = cmd[13] != 0.0;
            fb.HALT_EXECUTE.value = cmd[14] != 0.0;
            fb.HALT_DECELERATION_MM_S2.value = cmd[15];
            fb.HALT_JERK_MM_S3.value = cmd[16];
            fb.STOP_EXECUTE.value = cmd[17] != 0.0;
            fb.STOP_DECELERATION_MM_S2.value = cmd[18];
            fb.STOP_JERK_MM_S3.value = cmd[19];
            cmd_tick = -1;
            if (fgets(lcmd, sizeof lcmd, fcmd)) {
                cmd_tick = strtol(lcmd, NULL, 10);
                if (row(lcmd, cmd, N_CMD) != N_CMD) {
                    fprintf(stderr, "harness: golden_commands.csv: expected %d values after the tick\n", N_CMD);
                    return 2;
                }
            }
        }
        CAT(DRSC_FB, _body__)(&fb);
        {
            int raised = drsc_fpe_raised();
            if (raised) {
                if (fpe_ticks++ < 10)
                    fprintf(stderr, "tick %ld: the FB raised %s\n", ticks, drsc_fpe_name(raised));
                mismatches++;
            }
        }
        {
            double got[NCOL_OUT];
            static const char *what[4] = {"tau_s", "l_s", "fault", "sync_error_mm"};
            for (i = 0; i < N; i++)
                got[i] = fb.Y_V.value.table[i];
            got[N] = fb.TAU_S.value;
            got[N + 1] = fb.L_S.value;
            got[N + 2] = (double)fb.FAULT.value; /* fault bits < 2^53: exact */
            got[N + 3] = fb.SYNC_ERROR_MM.value;
            for (i = 0; i < NCOL_OUT; i++) {
                if (bits(got[i]) != bits(ref[i])) {
                    double d = got[i] - ref[i];
                    if (d < 0) d = -d;
                    if (d > max_abs || d != d) max_abs = d;
                    if (mismatches < 10) {
                        if (i < N)
                            fprintf(stderr, "tick %ld: y%d_v %a, golden %a\n", ticks, i + 1, got[i], ref[i]);
                        else
                            fprintf(stderr, "tick %ld: %s %a, golden %a\n", ticks, what[i - N], got[i], ref[i]);
                    }
                    mismatches++;
                }
            }
        }
        ticks++;
    }
    if (ticks == 0) {
        fprintf(stderr, "harness: no ticks in the golden\n");
        return 2;
    }
    if (mismatches) {
        printf("golden: %s, %ld ticks x %d axes: %ld values differ (max |diff| %.3g), %ld ticks raised a "
               "floating-point exception\n", STR(DRSC_FB), ticks, N, mismatches - fpe_ticks, max_abs, fpe_ticks);
        return 1;
    }
    printf("golden: %s, %ld ticks x %d axes: bit for bit (commands, tau, l, fault bits, sync error)\n", STR(DRSC_FB), ticks, N);
    if (DRSC_FPE_HOW[0] != '\0')
        printf("golden: no call raised FE_INVALID, FE_DIVBYZERO or FE_OVERFLOW (%s%s)\n", DRSC_FPE_HOW,
               trapped ? ", trapped" : "");
    return 0;
}
