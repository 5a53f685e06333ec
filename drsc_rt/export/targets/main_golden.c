/* main_golden.c: the golden test of an exported DRSC library with its data compiled in, for targets
 * without a file system (bare metal) and the same on every other target.
 *
 * Resets the instance at the exported rest state (drsc_scenario_rest_x_mm/_y_v, where the golden run
 * starts), feeds the recorded positions tick by tick
 * through drsc_instance_step and compares the commands, tau, l (their bits: a double equal to the
 * last bit, -0.0 != +0.0) and the fault bits with the numba kernel's. Prints one line per
 * mismatching tick (the first 10) and a verdict line; returns 0 only when every tick matches.
 *
 * golden_reset_tick/kind: resets at rest and fault resets before given ticks (golden_data.h);
 * golden_cmd: the motion commands given before given ticks (after the resets), their ids checked.
 * -DGOLDEN_TICKS=K runs only the first K ticks (0: init and reset only), for instruction counts.
 * -DGOLDEN_STACK_PAINT=BYTES paints that many bytes below main's stack frame before the loop and
 *   reports the deepest word the steps wrote (bare metal: the measured stack of the steps).
 * Every step is checked for the floating-point exceptions invalid, division by zero and overflow
 * (drsc_fpe.h: fenv flags on Linux, the FPSCR's cumulative flags bare metal; -DDRSC_FPE_TRAP on x86
 * glibc unmasks them too); a step that raises one fails its tick.
 * Part of drsc_rt/export/targets (not generated). */
#if defined(DRSC_FPE_TRAP) && !defined(_GNU_SOURCE)
#define _GNU_SOURCE /* feenableexcept */
#endif
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "drsc.h"
#include "drsc_fpe.h"
#include "golden_data.h"

#ifndef DRSC_GOLDEN_TAU
#define DRSC_GOLDEN_TAU(c) ((c)->state.tau_s)
#endif
#ifndef DRSC_GOLDEN_L
#define DRSC_GOLDEN_L(c) ((c)->state.l_s)
#endif

static drsc_instance inst;

static uint64_t bits(double v)
{
    uint64_t u;
    memcpy(&u, &v, sizeof u);
    return u;
}

/* one command of golden_cmd: the id the library returned */
static int64_t give_command(int j)
{
    const double *v = &golden_cmd_value[5 * j];
    switch (golden_cmd[j][1]) {
    case DRSC_MV_CMD_MOVE:
        return drsc_instance_move_absolute(&inst, v[0], v[1], v[2], v[3], v[4], golden_cmd[j][3] != 0);
    case DRSC_MV_CMD_HALT:
        return drsc_instance_halt(&inst, v[3], v[4]);
    case DRSC_MV_CMD_STOP:
        return drsc_instance_stop(&inst, v[3], v[4]);
    default:
        return drsc_instance_release_stop(&inst);
    }
}

static int report(int tick, const char *what, int axis, double got, double want, int shown)
{
    if (shown < 10)
        printf("golden: tick %d %s[%d]: got 0x%08lx%08lx want 0x%08lx%08lx\n", tick, what, axis,
               (unsigned long)(bits(got) >> 32), (unsigned long)(bits(got) & 0xffffffffu),
               (unsigned long)(bits(want) >> 32), (unsigned long)(bits(want) & 0xffffffffu));
    return 1;
}

#ifdef GOLDEN_STACK_PAINT
/* The words below paint()'s own frame are filled with a pattern; after the steps, the lowest word
 * changed marks the deepest the steps went. Reported from main's stack pointer (read with inline asm,
 * so ARM only: this option is for the bare-metal build). */
#define PAINT 0xA5C3A5C3u
static volatile uint32_t *paint_top;
static inline uintptr_t stack_pointer(void)
{
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    return sp;
}
static __attribute__((noinline)) void paint(void)
{
    paint_top = (volatile uint32_t *)(stack_pointer() - 64); /* below this frame */
    for (unsigned i = 0; i < GOLDEN_STACK_PAINT / 4; i++)
        paint_top[-(long)i] = PAINT;
}
static uintptr_t deepest_written(void)
{
    uintptr_t deepest = (uintptr_t)paint_top;
    for (unsigned i = 0; i < GOLDEN_STACK_PAINT / 4; i++)
        if (paint_top[-(long)i] != PAINT)
            deepest = (uintptr_t)&paint_top[-(long)i];
    return deepest;
}
#endif

int main(void)
{
    int n_ticks = golden_n_ticks, bad_ticks = 0, first_bad = -1, fpe_ticks = 0, trapped;
    const int n = golden_n_axes;
    double y[DRSC_N_AXES];
    if (n != DRSC_N_AXES) {
        printf("golden: FAIL: the golden data have %d axes, the library %d\n", n, DRSC_N_AXES);
        return 2;
    }
#ifdef GOLDEN_TICKS
    if (GOLDEN_TICKS < n_ticks)
        n_ticks = GOLDEN_TICKS;
#endif
    drsc_instance_init(&inst);
    drsc_instance_reset(&inst, drsc_scenario_rest_x_mm, drsc_scenario_rest_y_v); /* the golden run's start */
#ifdef GOLDEN_STACK_PAINT
    uintptr_t main_sp = stack_pointer();
    paint();
#endif
    trapped = drsc_fpe_trap();
    for (int k = 0, r = 0, j = 0; k < n_ticks; k++) {
        int64_t fault;
        int bad = 0, raised;
        for (; r < golden_n_resets && golden_reset_tick[r] == k; r++) {
            if (golden_reset_kind[r] == 1)
                drsc_instance_reset(&inst, drsc_scenario_rest_x_mm, drsc_scenario_rest_y_v);
            else
                drsc_instance_reset_fault(&inst);
        }
        drsc_fpe_clear();
        for (; j < golden_n_commands && golden_cmd[j][0] == k; j++) {
            int64_t id = give_command(j);
            if (id != golden_cmd[j][2]) {
                if (bad_ticks < 10)
                    printf("golden: tick %d command %d: id %ld, want %ld\n", k, j, (long)id, (long)golden_cmd[j][2]);
                bad = 1;
            }
        }
        fault = drsc_instance_step(&inst, &golden_x[k * n], y);
        raised = drsc_fpe_raised();
        if (raised) {
            if (bad_ticks < 10)
                printf("golden: tick %d: the step raised %s\n", k, drsc_fpe_name(raised));
            bad = 1;
            fpe_ticks++;
        }
        for (int i = 0; i < n; i++)
            if (bits(y[i]) != bits(golden_y[k * n + i]))
                bad |= report(k, "y", i, y[i], golden_y[k * n + i], bad_ticks);
        if (bits(DRSC_GOLDEN_TAU(&inst)) != bits(golden_tau[k]))
            bad |= report(k, "tau", 0, DRSC_GOLDEN_TAU(&inst), golden_tau[k], bad_ticks);
        if (bits(DRSC_GOLDEN_L(&inst)) != bits(golden_l[k]))
            bad |= report(k, "l", 0, DRSC_GOLDEN_L(&inst), golden_l[k], bad_ticks);
        if (fault != golden_fault[k]) {
            if (bad_ticks < 10)
                printf("golden: tick %d fault: got %ld want %ld\n", k, (long)fault, (long)golden_fault[k]);
            bad = 1;
        }
        if (bad && first_bad < 0)
            first_bad = k;
        bad_ticks += bad;
    }
#ifdef GOLDEN_STACK_PAINT
    printf("golden: stack below main used by the steps: %lu bytes\n", (unsigned long)(main_sp - deepest_written()));
#endif
    if (bad_ticks) {
        printf("golden: FAIL: %d of %d ticks differ (first at tick %d), %d raised a floating-point exception\n",
               bad_ticks, n_ticks, first_bad, fpe_ticks);
        return 1;
    }
    printf("golden: PASS: %d ticks, %d axes, bit-exact (commands, tau, l, fault bits)\n", n_ticks, n);
    if (golden_n_commands > 0)
        printf("golden: %d motion commands given at their ticks, every id as the Python controller's\n",
               golden_n_commands);
    if (DRSC_FPE_HOW[0] != '\0')
        printf("golden: no step raised FE_INVALID, FE_DIVBYZERO or FE_OVERFLOW (%s%s)\n", DRSC_FPE_HOW,
               trapped ? ", trapped" : "");
    return 0;
}
