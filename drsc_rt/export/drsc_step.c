/* drsc_step.c: the DRSC controller step in C99, GENERATED from drsc_rt/_kernels.py by
 * `python3 -m drsc_rt.export.translate`; do not edit: change the kernel and regenerate.
 *
 * The specification is the kernel's docstrings (drsc_rt/_kernels.py::step). The translator keeps the
 * order of every floating-point operation (each one parenthesised as Python parsed it), so with IEEE
 * double, no -ffast-math and no FMA contraction (-ffp-contract=off) it gives the numba kernel's results
 * to the last bit: tests/test_export.py. The flag is needed wherever the target has a fused multiply-add
 * (aarch64, ARMv7 VFPv4/ARMv8, Cortex-M7's fpv5, x86 with -mfma or -march=native): gcc contracts a*b+c
 * by default in its GNU modes (-std=gnu99, its default; -std=c99 alone turns it off in gcc), clang in
 * every mode, -std=c99 too (clang 14: 34 fused operations here on aarch64 and x86 haswell without it).
 *
 * RT-safe: no allocation, no I/O, no libc beyond <math.h> (sqrt, fabs, isfinite). The structs are
 * drsc_layout.h, generated from the numpy dtypes (drsc_rt.layout), so a numpy structured array's
 * buffer is an array of these structs.
 *
 * Build (what drsc_rt.export.build does):
 *     cc -O2 -std=c99 -fno-fast-math -ffp-contract=off -fPIC -shared drsc_step.c -o libdrsc_step.so -lm
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "drsc_layout.h"
#include "drsc_step.h" /* the prototypes of the public functions below, generated with them */


/* _clip */
static double clip(double v, double lo, double hi)
{
    return ((v < lo) ? lo : ((v > hi) ? hi : v));
}

/* path_eval: Return (segment index, x_ref(l), dx_ref/dl, d2x_ref/dl2) of the path ``seg``. */
static int64_t path_eval(const drsc_segment *seg, int64_t n_segments, int64_t idx, double l_s, double *out1, double *out2, double *out3)
{
    const drsc_segment *s = NULL;
    double u = 0.0;
    double T = 0.0;
    double x = 0.0;
    double r = 0.0;
    while ((idx < (n_segments - 1)) && (l_s >= seg[idx].l1_s)) {
        idx += 1;
    }
    s = &seg[idx];
    if (l_s <= s->l0_s) {
        *out1 = s->x0_mm;
        *out2 = 0.0;
        *out3 = 0.0;
        return idx;
    }
    if (l_s >= s->l1_s) {
        *out1 = s->x1_mm;
        *out2 = 0.0;
        *out3 = 0.0;
        return idx;
    }
    u = (l_s - s->l0_s);
    T = (s->l1_s - s->l0_s);
    if (u < s->ta_s) { /* accelerating */
        *out1 = (s->x0_mm + (((0.5 * s->acc_mm_s2) * u) * u));
        *out2 = (s->acc_mm_s2 * u);
        *out3 = s->acc_mm_s2;
        return idx;
    }
    if (u <= (T - s->ta_s)) { /* cruising */
        x = ((s->x0_mm + (((0.5 * s->acc_mm_s2) * s->ta_s) * s->ta_s)) + (s->v_peak_mm_s * (u - s->ta_s)));
        *out1 = x;
        *out2 = s->v_peak_mm_s;
        *out3 = 0.0;
        return idx;
    }
    r = (T - u); /* decelerating, written from the end so x(l1) = x1 exactly */
    *out1 = (s->x1_mm - (((0.5 * s->acc_mm_s2) * r) * r));
    *out2 = (s->acc_mm_s2 * r);
    *out3 = (-s->acc_mm_s2);
    return idx;
}

/* _schedule: omega_p(x) / omega_p(0) from the nominal hydraulics (eq. 11, with V_A, V_B separate). */
static double schedule(const drsc_axis_params *p, double x_mm)
{
    double s = 0.0;
    double va = 0.0;
    double vb = 0.0;
    double w2 = 0.0;
    s = (x_mm + (0.5 * p->stroke_mm)); /* distance from the retracted end */
    va = (p->dead_vol_a_mm3 + (p->area_a_mm2 * clip(s, 0.0, p->stroke_mm)));
    vb = (p->dead_vol_b_mm3 + (p->area_b_mm2 * (p->stroke_mm - clip(s, 0.0, p->stroke_mm))));
    w2 = (((p->area_a_mm2 * p->area_a_mm2) / va) + ((p->area_b_mm2 * p->area_b_mm2) / vb));
    return clip(sqrt((w2 / p->omega2_mid)), 0.5, 2.0);
}

/* _kvy: Nominal valve gain k_vy for the sign of the command (ratioed gains), mm/s per V. */
static double kvy(const drsc_axis_params *p, double y_v)
{
    return ((y_v >= 0.0) ? p->kvy_ext_mm_s_per_v : p->kvy_ret_mm_s_per_v);
}

/* _trip: Latch fault ``bit`` (first axis and tick kept) with ``reaction``; REACTION_NONE only warns. */
static void trip(drsc_ctrl_state *state, int64_t bit, int64_t axis, int64_t reaction)
{
    drsc_ctrl_state *cs = NULL;
    cs = &state[0];
    if (reaction == DRSC_REACTION_NONE) {
        cs->warning |= bit;
        return;
    }
    if (cs->fault == 0) {
        cs->fault_axis = axis;
        cs->fault_tick = cs->tick;
    }
    cs->fault |= bit;
    if (reaction > cs->reaction) {
        cs->reaction = reaction;
    }
}

/* _clear_faults: Unlatch every fault and warning, and restart the outer loop's rate (reset and reset_fault). */
static void clear_faults(drsc_ctrl_state *state)
{
    drsc_ctrl_state *cs = NULL;
    cs = &state[0];
    cs->fault = 0;
    cs->fault_axis = (-1);
    cs->fault_tick = (-1);
    cs->reaction = DRSC_REACTION_NONE;
    cs->warning = 0;
    cs->tau_rate_count = 0;
    cs->chi = 0.0;
    cs->chi_raw = 0.0;
}

/* _measurement_ok */
static bool measurement_ok(const drsc_axis_params *p, double x)
{
    return (isfinite(x) && ((p->x_min_mm <= x) && (x <= p->x_max_mm)));
}

/* _mv_advance: The state (x, v, a) after t (s of l) at constant jerk j (mm/s^3). */
static double mv_advance(double x, double v, double a, double j, double t, double *out1, double *out2)
{
    double x1 = 0.0;
    double v1 = 0.0;
    double a1 = 0.0;
    x1 = (x + (t * (v + (t * ((0.5 * a) + (t * (j / 6.0)))))));
    v1 = (v + (t * (a + ((0.5 * j) * t))));
    a1 = (a + (j * t));
    *out1 = v1;
    *out2 = a1;
    return x1;
}

/* _mv_phase: One phase of t seconds at jerk j from (x, v, a): stored in the profile if write, and the end state. */
static double mv_phase(drsc_ctrl_state *state, int64_t write, double x, double v, double a, double j, double t, double *out1, double *out2)
{
    drsc_ctrl_state *cs = NULL;
    int64_t k = 0;
    double x1 = 0.0;
    double v1 = 0.0;
    double a1 = 0.0;
    if (t <= 0.0) {
        *out1 = v;
        *out2 = a;
        return x;
    }
    if (write != 0) {
        cs = &state[0];
        k = cs->mv_n;
        if (k < DRSC_MV_PHASES) {
            cs->mv_t_s[k] = cs->mv_dur_s;
            cs->mv_x_mm[k] = x;
            cs->mv_v_mm_s[k] = v;
            cs->mv_a_mm_s2[k] = a;
            cs->mv_j_mm_s3[k] = j;
            cs->mv_n = (k + 1);
            cs->mv_dur_s = (cs->mv_dur_s + t);
        }
    }
    x1 = mv_advance(x, v, a, j, t, &v1, &a1);
    *out1 = v1;
    *out2 = a1;
    return x1;
}

/* _mv_vel_change: Time-optimal jerk-limited change from (v, a) to (vt, 0) with |a| <= amax; returns the end state. */
static double mv_vel_change(drsc_ctrl_state *state, int64_t write, double x, double v, double a, double vt, double amax, double jmax, double *out1, double *out2)
{
    double vz = 0.0;
    double sgn = 0.0;
    double w = 0.0;
    double b = 0.0;
    double ap2 = 0.0;
    double ap = 0.0;
    double t2 = 0.0;
    double t1 = 0.0;
    if (a > amax) {
        x = mv_phase(state, write, x, v, a, (-jmax), ((a - amax) / jmax), &v, &a);
        a = amax;
    } else if (a < (-amax)) {
        x = mv_phase(state, write, x, v, a, jmax, (((-amax) - a) / jmax), &v, &a);
        a = (-amax);
    }
    vz = (v + ((a * fabs(a)) / (2.0 * jmax))); /* the velocity when a is ramped straight to 0 */
    sgn = ((vt >= vz) ? 1.0 : (-1.0));
    w = (sgn * (vt - v)); /* velocity to gain in the direction sgn */
    b = (sgn * a);
    ap2 = ((jmax * w) + ((0.5 * b) * b));
    ap = ((ap2 > 0.0) ? sqrt(ap2) : 0.0);
    t2 = 0.0;
    if (ap > amax) {
        ap = amax;
        t2 = ((w - (((ap * ap) - ((0.5 * b) * b)) / jmax)) / ap);
        if (t2 < 0.0) {
            t2 = 0.0;
        }
    }
    t1 = ((ap - b) / jmax);
    if (t1 < 0.0) {
        t1 = 0.0;
    }
    x = mv_phase(state, write, x, v, a, (sgn * jmax), t1, &v, &a);
    a = (sgn * ap);
    x = mv_phase(state, write, x, v, a, 0.0, t2, &v, &a);
    x = mv_phase(state, write, x, v, a, ((-sgn) * jmax), (ap / jmax), &v, &a);
    *out1 = vt;
    *out2 = 0.0;
    return x;
}

/* _mv_member: End position of the family's member sigma (see above), stored in the profile if write. */
static double mv_member(drsc_ctrl_state *state, int64_t write, double x, double v, double a, double dirn, double sigma, double vlo, double vmax, double amax, double dmax, double jmax, double cruise_s)
{
    double w = 0.0;
    double b = 0.0;
    double vp = 0.0;
    double lim = 0.0;
    w = (dirn * v);
    b = (dirn * a);
    if (sigma < 1.0) { /* already braking: raise a toward 0 by sigma of the way, then brake */
        x = mv_phase(state, write, x, v, a, (dirn * jmax), ((sigma * (-b)) / jmax), &v, &a);
        x = mv_vel_change(state, write, x, v, a, 0.0, dmax, jmax, &v, &a);
        return x;
    }
    vp = ((sigma >= 2.0) ? vmax : (vlo + ((sigma - 1.0) * (vmax - vlo))));
    lim = ((dmax < amax) ? dmax : amax); /* a velocity change through 0 (a reversal): the lower of the two */
    if (w >= 0.0) {
        lim = ((vp >= w) ? amax : dmax);
    }
    x = mv_vel_change(state, write, x, v, a, (dirn * vp), lim, jmax, &v, &a);
    x = mv_phase(state, write, x, v, a, 0.0, cruise_s, &v, &a);
    x = mv_vel_change(state, write, x, v, a, 0.0, dmax, jmax, &v, &a);
    return x;
}

/* _mv_plan: Plan the time-optimal profile from (x, v, a) at l to rest at xt into the state's profile. RT-safe. */
static void mv_plan(drsc_ctrl_state *state, double l_s, double x, double v, double a, double xt, double vmax, double amax, double dmax, double jmax)
{
    drsc_ctrl_state *cs = NULL;
    double xs = 0.0;
    double vs = 0.0;
    double a_s = 0.0;
    double dirn = 0.0;
    double w = 0.0;
    double b = 0.0;
    double vz = 0.0;
    double vlo = 0.0;
    double lo = 0.0;
    double hi = 0.0;
    double dist = 0.0;
    double cruise = 0.0;
    double d_hi = 0.0;
    double sigma = 0.0;
    int64_t it = 0;
    double s_mid = 0.0;
    double d = 0.0;
    double vp = 0.0;
    double d_lo = 0.0;
    double xe = 0.0;
    cs = &state[0];
    cs->mv_n = 0;
    cs->mv_dur_s = 0.0;
    cs->mv_l0_s = l_s;
    cs->mv_target_mm = xt;
    xs = mv_vel_change(state, 0, x, v, a, 0.0, dmax, jmax, &vs, &a_s); /* where a brake would stop */
    dirn = ((xt > xs) ? 1.0 : (-1.0));
    w = (dirn * v);
    b = (dirn * a);
    vz = (w + ((b * fabs(b)) / (2.0 * jmax)));
    vlo = ((vz > 0.0) ? vz : 0.0);
    lo = (((b < 0.0) && (vz > 0.0)) ? 0.0 : 1.0);
    hi = 2.0;
    dist = (dirn * (xt - x));
    cruise = 0.0;
    d_hi = (dirn * (mv_member(state, 0, x, v, a, dirn, hi, vlo, vmax, amax, dmax, jmax, 0.0) - x));
    if (d_hi <= dist) {
        sigma = hi;
        cruise = ((dist - d_hi) / vmax);
    } else {
        for (it = 0; it < DRSC_MV_BISECT; it++) { /* noqa: B007 (a fixed count; the translator needs a named loop variable) */
            s_mid = (0.5 * (lo + hi));
            d = (dirn * (mv_member(state, 0, x, v, a, dirn, s_mid, vlo, vmax, amax, dmax, jmax, 0.0) - x));
            if (d <= dist) {
                lo = s_mid;
            } else {
                hi = s_mid;
            }
        }
        sigma = lo;
        if (sigma >= 1.0) {
            vp = (vlo + ((sigma - 1.0) * (vmax - vlo)));
            if (vp > 0.0) {
                d_lo = (dirn * (mv_member(state, 0, x, v, a, dirn, sigma, vlo, vmax, amax, dmax, jmax, 0.0) - x));
                if (dist > d_lo) {
                    cruise = ((dist - d_lo) / vp);
                }
            }
        }
    }
    xe = mv_member(state, 1, x, v, a, dirn, sigma, vlo, vmax, amax, dmax, jmax, cruise);
    if (!(isfinite(xe) && isfinite(cs->mv_dur_s))) { /* never with checked limits; no NaN ever leaves */
        cs->mv_n = 0;
        cs->mv_dur_s = 0.0;
        cs->mv_target_mm = x;
    }
}

/* _mv_brake: Plan the time-optimal brake from (x, v, a) at l to standstill (halt, stop). RT-safe. */
static void mv_brake(drsc_ctrl_state *state, double l_s, double x, double v, double a, double dmax, double jmax)
{
    drsc_ctrl_state *cs = NULL;
    double xs = 0.0;
    double vs = 0.0;
    double a_s = 0.0;
    cs = &state[0];
    cs->mv_n = 0;
    cs->mv_dur_s = 0.0;
    cs->mv_l0_s = l_s;
    xs = mv_vel_change(state, 1, x, v, a, 0.0, dmax, jmax, &vs, &a_s);
    cs->mv_target_mm = xs;
}

/* _mv_eval: (x_ref, dx_ref/dl, d2x_ref/dl2) of the commanded profile at l: the start state before it, the target after. */
static double mv_eval(drsc_ctrl_state *state, double l_s, double *out1, double *out2)
{
    drsc_ctrl_state *cs = NULL;
    int64_t n = 0;
    double u = 0.0;
    int64_t k = 0;
    int64_t i = 0;
    double j = 0.0;
    double r = 0.0;
    double x = 0.0;
    double v = 0.0;
    double a = 0.0;
    cs = &state[0];
    n = cs->mv_n;
    u = (l_s - cs->mv_l0_s);
    if ((n == 0) || (u >= cs->mv_dur_s)) {
        *out1 = 0.0;
        *out2 = 0.0;
        return cs->mv_target_mm;
    }
    if (u <= 0.0) {
        *out1 = cs->mv_v_mm_s[0];
        *out2 = cs->mv_a_mm_s2[0];
        return cs->mv_x_mm[0];
    }
    k = 0;
    for (i = 1; i < DRSC_MV_PHASES; i++) {
        if ((i < n) && (u >= cs->mv_t_s[i])) {
            k = i;
        }
    }
    j = cs->mv_j_mm_s3[k];
    if (k == (n - 1)) { /* the last phase, written from its end (at rest): x_ref ends at the target exactly */
        r = (cs->mv_dur_s - u);
        *out1 = (((0.5 * j) * r) * r);
        *out2 = ((-j) * r);
        return (cs->mv_target_mm - ((r * r) * (r * (j / 6.0))));
    }
    x = mv_advance(cs->mv_x_mm[k], cs->mv_v_mm_s[k], cs->mv_a_mm_s2[k], j, (u - cs->mv_t_s[k]), &v, &a);
    *out1 = v;
    *out2 = a;
    return x;
}

/* _mv_clear: No command waiting, queued or in control: the pre-planned path has the reference (reset). */
static void mv_clear(drsc_ctrl_state *state)
{
    drsc_ctrl_state *cs = NULL;
    cs = &state[0];
    cs->mv_cmd = DRSC_MV_CMD_NONE;
    cs->mv_mode = 0;
    cs->mv_id = 0;
    cs->mv_kind = DRSC_MV_CMD_NONE;
    cs->mv_n = 0;
    cs->mv_q_n = 0;
    cs->mv_stopped = 0;
}

/* _mv_refuse */
static void mv_refuse(drsc_ctrl_state *state, int64_t cmd_id, int64_t error_id)
{
    drsc_ctrl_state *cs = NULL;
    cs = &state[0];
    cs->mv_error_cmd_id = cmd_id;
    cs->mv_error_id = error_id;
}

/* _mv_limit_ok */
static bool mv_limit_ok(double v)
{
    return (isfinite(v) && (v >= 1e-06) && (v <= 1000000000000.0));
}

/* _mv_new_id */
static int64_t mv_new_id(drsc_ctrl_state *state)
{
    drsc_ctrl_state *cs = NULL;
    cs = &state[0];
    cs->mv_last_id += 1;
    return cs->mv_last_id;
}

/* _mv_post: Put a command in the mailbox for the next step; a command still waiting there is aborted unstarted. */
static void mv_post(drsc_ctrl_state *state, int64_t kind, int64_t cmd_id, double pos, double vel, double acc, double dec, double jerk)
{
    drsc_ctrl_state *cs = NULL;
    cs = &state[0];
    if (cs->mv_cmd != DRSC_MV_CMD_NONE) {
        cs->mv_abort_from_id = cs->mv_cmd_id;
        cs->mv_abort_to_id = cs->mv_cmd_id;
    }
    cs->mv_cmd = kind;
    cs->mv_cmd_id = cmd_id;
    cs->mv_cmd_pos_mm = pos;
    cs->mv_cmd_vel_mm_s = vel;
    cs->mv_cmd_acc_mm_s2 = acc;
    cs->mv_cmd_dec_mm_s2 = dec;
    cs->mv_cmd_jerk_mm_s3 = jerk;
}

/* _mv_reference: (x, dx/dl, d2x/dl2) to plan from at l: the commanded profile's, or the pre-planned path's with d2x/dl2 = 0. */
static double mv_reference(const drsc_ctrl_params *params, const drsc_segment *seg, drsc_ctrl_state *state, double l_s, double *out1, double *out2)
{
    double x = 0.0;
    double v = 0.0;
    double a = 0.0;
    int64_t idx = 0;
    if (state[0].mv_mode != 0) {
        x = mv_eval(state, l_s, &v, &a);
        *out1 = v;
        *out2 = a;
        return x;
    }
    idx = path_eval(seg, params[0].n_segments, state[0].seg_idx, l_s, &x, &v, &a);
    state[0].seg_idx = idx; /* (l_s is never before the step's l: the index stays where the step put it) */
    *out1 = v;
    *out2 = 0.0;
    return x;
}

/* _mv_queue_move: Copy queue entry src to dst. */
static void mv_queue_move(drsc_ctrl_state *state, int64_t dst, int64_t src)
{
    drsc_ctrl_state *cs = NULL;
    cs = &state[0];
    cs->mv_q_id[dst] = cs->mv_q_id[src];
    cs->mv_q_pos_mm[dst] = cs->mv_q_pos_mm[src];
    cs->mv_q_vel_mm_s[dst] = cs->mv_q_vel_mm_s[src];
    cs->mv_q_acc_mm_s2[dst] = cs->mv_q_acc_mm_s2[src];
    cs->mv_q_dec_mm_s2[dst] = cs->mv_q_dec_mm_s2[src];
    cs->mv_q_jerk_mm_s3[dst] = cs->mv_q_jerk_mm_s3[src];
}

/* _mv_take: Step's part of commanded motion at l (RT-safe): the profile's end, the next queued move, the mailbox. */
static void mv_take(const drsc_ctrl_params *params, const drsc_segment *seg, drsc_ctrl_state *state, double l_s)
{
    const drsc_ctrl_params *cp = NULL;
    drsc_ctrl_state *cs = NULL;
    double l_end = 0.0;
    bool over = false;
    double x = 0.0;
    double v = 0.0;
    double a = 0.0;
    int64_t first = 0;
    int64_t kept = 0;
    int64_t k = 0;
    int64_t kind = 0;
    cp = &params[0];
    cs = &state[0];
    /* the motion in control is over: the profile (or the pre-planned path) has ended at rest */
    if (cs->mv_mode != 0) {
        l_end = (cs->mv_l0_s + cs->mv_dur_s);
        over = ((l_s - cs->mv_l0_s) >= cs->mv_dur_s);
        if (over && (cs->mv_id > 0) && (cs->mv_done_id != cs->mv_id)) {
            cs->mv_done_id = cs->mv_id; /* done (an aborted one never gets here: mv_id moved on) */
        }
    } else {
        l_end = cp->path_end_s;
        over = (l_s >= cp->path_end_s);
    }
    if ((cs->mv_cmd == DRSC_MV_CMD_NONE) && (!(over && (cs->mv_q_n > 0)))) {
        return;
    }
    if (cs->mv_cmd != DRSC_MV_CMD_NONE) {
        /* a new command takes over from where the reference is now, aborting the motion and the queue */
        x = mv_reference(params, seg, state, l_s, &v, &a);
        first = cs->mv_cmd_id;
        if ((cs->mv_mode != 0) && (cs->mv_id > 0) && (!over)) {
            first = cs->mv_id;
        } else if (cs->mv_q_n > 0) {
            first = cs->mv_q_id[0];
        }
        if (first != cs->mv_cmd_id) {
            cs->mv_abort_from_id = first;
            cs->mv_abort_to_id = (cs->mv_cmd_id - 1);
        }
        /* the queue loses the moves given before this command; those given after it (buffered behind it) stay */
        kept = 0;
        for (k = 0; k < DRSC_MV_QUEUE; k++) {
            if ((k < cs->mv_q_n) && (cs->mv_q_id[k] > cs->mv_cmd_id)) {
                mv_queue_move(state, kept, k);
                kept += 1;
            }
        }
        cs->mv_q_n = kept;
        kind = cs->mv_cmd;
        cs->mv_cmd = DRSC_MV_CMD_NONE;
        cs->mv_mode = 1;
        cs->mv_id = cs->mv_cmd_id;
        cs->mv_kind = kind;
        if (kind == DRSC_MV_CMD_MOVE) {
            mv_plan(state, l_s, x, v, a, cs->mv_cmd_pos_mm, cs->mv_cmd_vel_mm_s, cs->mv_cmd_acc_mm_s2, cs->mv_cmd_dec_mm_s2, cs->mv_cmd_jerk_mm_s3);
        } else {
            mv_brake(state, l_s, x, v, a, cs->mv_cmd_dec_mm_s2, cs->mv_cmd_jerk_mm_s3);
        }
        return;
    }
    /* the next buffered move, from the end (at rest) of the motion before it */
    x = mv_reference(params, seg, state, l_end, &v, &a);
    cs->mv_mode = 1;
    cs->mv_id = cs->mv_q_id[0];
    cs->mv_kind = DRSC_MV_CMD_MOVE;
    mv_plan(state, l_end, x, 0.0, 0.0, cs->mv_q_pos_mm[0], cs->mv_q_vel_mm_s[0], cs->mv_q_acc_mm_s2[0], cs->mv_q_dec_mm_s2[0], cs->mv_q_jerk_mm_s3[0]);
    for (k = 0; k < (DRSC_MV_QUEUE - 1); k++) {
        mv_queue_move(state, k, (k + 1));
    }
    cs->mv_q_n -= 1;
}

/* move_absolute: Command a jerk-limited move to rest at position_mm (PLCopen MC_MoveAbsolute). RT-safe. Returns its id. */
DRSC_API int64_t drsc_move_absolute(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap, drsc_ctrl_state *state, double position_mm, double velocity_mm_s, double acceleration_mm_s2, double deceleration_mm_s2, double jerk_mm_s3, int64_t buffered)
{
    drsc_ctrl_state *cs = NULL;
    int64_t cmd_id = 0;
    int64_t n = 0;
    int64_t err = 0;
    int64_t i = 0;
    int64_t k = 0;
    cs = &state[0];
    cmd_id = mv_new_id(state);
    n = params[0].n_axes;
    err = DRSC_MV_ERROR_NONE;
    if (n_ap < n) {
        err = DRSC_MV_ERROR_LIMIT; /* arrays too short to check the strokes: refused, nothing read */
    } else if (cs->reaction != DRSC_REACTION_NONE) {
        err = DRSC_MV_ERROR_FAULT;
    } else if (cs->mv_stopped != 0) {
        err = DRSC_MV_ERROR_STOPPED;
    } else if (!(mv_limit_ok(velocity_mm_s) && mv_limit_ok(acceleration_mm_s2) && mv_limit_ok(deceleration_mm_s2) && mv_limit_ok(jerk_mm_s3))) {
        err = DRSC_MV_ERROR_LIMIT;
    } else if (!isfinite(position_mm)) {
        err = DRSC_MV_ERROR_POSITION;
    } else {
        for (i = 0; i < n; i++) {
            if ((position_mm < ((-0.5) * ap[i].stroke_mm)) || (position_mm > (0.5 * ap[i].stroke_mm))) {
                err = DRSC_MV_ERROR_STROKE;
            }
        }
        if ((err == DRSC_MV_ERROR_NONE) && ((position_mm < params[0].mv_soft_min_mm) || (position_mm > params[0].mv_soft_max_mm))) {
            err = DRSC_MV_ERROR_SOFT_LIMIT;
        }
    }
    if ((err == DRSC_MV_ERROR_NONE) && (buffered != 0)) {
        k = cs->mv_q_n;
        if (k >= DRSC_MV_QUEUE) {
            err = DRSC_MV_ERROR_QUEUE_FULL;
        } else {
            cs->mv_q_id[k] = cmd_id;
            cs->mv_q_pos_mm[k] = position_mm;
            cs->mv_q_vel_mm_s[k] = velocity_mm_s;
            cs->mv_q_acc_mm_s2[k] = acceleration_mm_s2;
            cs->mv_q_dec_mm_s2[k] = deceleration_mm_s2;
            cs->mv_q_jerk_mm_s3[k] = jerk_mm_s3;
            cs->mv_q_n = (k + 1);
            return cmd_id;
        }
    }
    if (err != DRSC_MV_ERROR_NONE) {
        mv_refuse(state, cmd_id, err);
        return cmd_id;
    }
    mv_post(state, DRSC_MV_CMD_MOVE, cmd_id, position_mm, velocity_mm_s, acceleration_mm_s2, deceleration_mm_s2, jerk_mm_s3);
    return cmd_id;
}

/* halt: Command a jerk-limited brake to standstill (PLCopen MC_Halt): moves stay accepted. RT-safe. Returns its id. */
DRSC_API int64_t drsc_halt(drsc_ctrl_state *state, double deceleration_mm_s2, double jerk_mm_s3)
{
    drsc_ctrl_state *cs = NULL;
    int64_t cmd_id = 0;
    cs = &state[0];
    cmd_id = mv_new_id(state);
    if (cs->reaction != DRSC_REACTION_NONE) {
        mv_refuse(state, cmd_id, DRSC_MV_ERROR_FAULT);
    } else if (cs->mv_stopped != 0) {
        mv_refuse(state, cmd_id, DRSC_MV_ERROR_STOPPED);
    } else if (!(mv_limit_ok(deceleration_mm_s2) && mv_limit_ok(jerk_mm_s3))) {
        mv_refuse(state, cmd_id, DRSC_MV_ERROR_LIMIT);
    } else {
        mv_post(state, DRSC_MV_CMD_HALT, cmd_id, 0.0, 0.0, 0.0, deceleration_mm_s2, jerk_mm_s3);
    }
    return cmd_id;
}

/* stop: Command a brake to standstill, then refuse moves and halts until release_stop (PLCopen MC_Stop). RT-safe. */
DRSC_API int64_t drsc_stop(drsc_ctrl_state *state, double deceleration_mm_s2, double jerk_mm_s3)
{
    drsc_ctrl_state *cs = NULL;
    int64_t cmd_id = 0;
    cs = &state[0];
    cmd_id = mv_new_id(state);
    if (cs->reaction != DRSC_REACTION_NONE) {
        mv_refuse(state, cmd_id, DRSC_MV_ERROR_FAULT);
    } else if (!(mv_limit_ok(deceleration_mm_s2) && mv_limit_ok(jerk_mm_s3))) {
        mv_refuse(state, cmd_id, DRSC_MV_ERROR_LIMIT);
    } else {
        cs->mv_stopped = 1;
        mv_post(state, DRSC_MV_CMD_STOP, cmd_id, 0.0, 0.0, 0.0, deceleration_mm_s2, jerk_mm_s3);
    }
    return cmd_id;
}

/* release_stop: Accept moves and halts again after a stop (the stop's brake runs to its end). RT-safe. Returns 0. */
DRSC_API int64_t drsc_release_stop(drsc_ctrl_state *state)
{
    drsc_ctrl_state *cs = NULL;
    cs = &state[0];
    cs->mv_stopped = 0;
    return 0;
}

/* motion_status: The status bits of command cmd_id (MV_STATUS_*: busy, active, done, aborted, error; 0 = unknown). RT-safe. */
DRSC_API int64_t drsc_motion_status_bits(const drsc_ctrl_state *state, int64_t cmd_id)
{
    const drsc_ctrl_state *cs = NULL;
    int64_t k = 0;
    cs = &state[0];
    if ((cmd_id <= 0) || (cmd_id > cs->mv_last_id)) {
        return 0;
    }
    if (cmd_id == cs->mv_error_cmd_id) {
        return DRSC_MV_STATUS_ERROR;
    }
    if ((cs->mv_abort_from_id <= cmd_id) && (cmd_id <= cs->mv_abort_to_id)) {
        return DRSC_MV_STATUS_ABORTED;
    }
    if (cmd_id == cs->mv_done_id) {
        return DRSC_MV_STATUS_DONE;
    }
    if ((cmd_id == cs->mv_id) && (cs->mv_mode != 0)) {
        return (DRSC_MV_STATUS_BUSY | DRSC_MV_STATUS_ACTIVE);
    }
    if ((cmd_id == cs->mv_cmd_id) && (cs->mv_cmd != DRSC_MV_CMD_NONE)) {
        return DRSC_MV_STATUS_BUSY;
    }
    for (k = 0; k < DRSC_MV_QUEUE; k++) {
        if ((k < cs->mv_q_n) && (cs->mv_q_id[k] == cmd_id)) {
            return DRSC_MV_STATUS_BUSY;
        }
    }
    return 0;
}

/* reset: Initialise the state for a start at rest at positions ``x_meas`` (mm). */
DRSC_API void drsc_reset(const drsc_ctrl_params *params, const drsc_axis_params *ap, drsc_ctrl_state *state, drsc_axis_state *ax, const double *x_meas, const double *y0)
{
    drsc_ctrl_state *cs = NULL;
    int64_t i = 0;
    const drsc_axis_params *p = NULL;
    drsc_axis_state *a = NULL;
    cs = &state[0];
    cs->tick = 0;
    cs->t_s = 0.0;
    cs->tau_s = 0.0;
    cs->hold_s = 0.0;
    cs->l_s = 0.0;
    cs->seg_idx = 0;
    cs->sync_error_mm = 0.0;
    clear_faults(state);
    cs->seg_idx_ahead = 0;
    cs->ilc_idx = 0;
    mv_clear(state);
    for (i = 0; i < params[0].n_axes; i++) {
        p = &ap[i];
        a = &ax[i];
        a->x_mm = x_meas[i];
        a->x_ref_mm = x_meas[i];
        a->v_ref_mm_s = 0.0;
        a->a_ref_mm_s2 = 0.0;
        a->e_mm = 0.0;
        a->v_hat_mm_s = 0.0;
        a->a_hat_mm_s2 = 0.0;
        a->filt_z1 = x_meas[i];
        a->filt_z2 = 0.0;
        a->integral_mm_s = clip((kvy(p, y0[i]) * y0[i]), (-p->integral_limit_mm_s), p->integral_limit_mm_s);
        a->y_hat_v = y0[i];
        a->ydot_hat_v_s = 0.0;
        a->delta_x_mm = 0.0;
        a->y_cmd_v = y0[i];
        a->saturated = 0;
        a->ferr_count = 0;
        a->standstill_count = 0;
        a->standstill_anchor_mm = x_meas[i];
        a->vg_theta = 1.0;
        a->vg_p = 1.0;
        a->dob_mm_s = 0.0;
        a->cc_integral_mm_s = 0.0;
    }
}

/* reset_fault: Clear the latched faults and warnings and resume from the last good state. Not RT-safe in spirit. */
DRSC_API void drsc_reset_fault(const drsc_ctrl_params *params, drsc_ctrl_state *state, drsc_axis_state *ax, int64_t n_ax)
{
    int64_t n = 0;
    int64_t i = 0;
    clear_faults(state);
    n = params[0].n_axes;
    if (n_ax < n) {
        return;
    }
    for (i = 0; i < n; i++) {
        ax[i].delta_x_mm = 0.0;
    }
}

/* step: One sample period of the DRSC controller. RT-safe. Returns the fault bits. */
DRSC_API int64_t drsc_step(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap, const drsc_segment *seg, int64_t n_seg, drsc_ctrl_state *state, drsc_axis_state *ax, int64_t n_ax, const double *x_meas, int64_t n_x, double *y_cmd, int64_t n_y)
{
    const drsc_ctrl_params *cp = NULL;
    drsc_ctrl_state *cs = NULL;
    int64_t n = 0;
    double dt = 0.0;
    bool short_ = false;
    int64_t i = 0;
    double x = 0.0;
    const drsc_axis_params *p = NULL;
    drsc_axis_state *a = NULL;
    bool good = false;
    double y_prev = 0.0;
    double u = 0.0;
    double y1 = 0.0;
    double y2 = 0.0;
    double v_model = 0.0;
    double flow = 0.0;
    double theta = 0.0;
    double dx = 0.0;
    double phi = 0.0;
    double z = 0.0;
    double pv = 0.0;
    double gain = 0.0;
    double z1 = 0.0;
    double z2 = 0.0;
    double deficit = 0.0;
    bool held = false;
    double l_s = 0.0;
    double ilc_frac = 0.0;
    double r = 0.0;
    double q = 0.0;
    int64_t k = 0;
    int64_t idx = 0;
    double xr = 0.0;
    double dxr = 0.0;
    double ddxr = 0.0;
    bool path_at_rest = false;
    double dl_dt = 0.0;
    double d2l_dt2 = 0.0;
    double dirn = 0.0;
    const drsc_segment *s = NULL;
    double chi_raw = 0.0;
    double e = 0.0;
    double et = 0.0;
    double d = 0.0;
    double chi_c = 0.0;
    int64_t ia = 0;
    double xa = 0.0;
    double dxa = 0.0;
    double ddxa = 0.0;
    bool ahead = false;
    bool here = false;
    double chi = 0.0;
    bool ms = false;
    int64_t m = 0;
    double u_master = 0.0;
    bool cc = false;
    double x_sum = 0.0;
    int64_t j = 0;
    double g = 0.0;
    double ffv = 0.0;
    int64_t i_prev = 0;
    int64_t i_next = 0;
    double es = 0.0;
    double y = 0.0;
    int64_t sat = 0;
    bool moving = false;
    double x_hi = 0.0;
    double x_lo = 0.0;
    double emax = 0.0;
    cp = &params[0];
    cs = &state[0];
    n = cp->n_axes;
    dt = cp->dt_s;
    short_ = ((n_x < n) || (n_y < n) || (n_ap < n) || (n_ax < n));
    /* a learned table's grid: 2 to ILC_POINTS points, dl >= 1e-6 s and |l0| <= 1e6 s (layout.ILC_DL_MIN_S, */
    /* ILC_L0_MAX_S), within which the cell computed from l below is the exact one and (l - l0) / dl is finite */
    short_ = (short_ || ((cp->ilc_dl_s > 0.0) && ((cp->ilc_n < 2) || (cp->ilc_n > DRSC_ILC_POINTS) || (cp->ilc_dl_s < 1e-06) || (fabs(cp->ilc_l0_s) > 1000000.0))));
    if (short_ || (cp->n_segments < 1) || (n_seg < cp->n_segments)) {
        /* arrays too short to touch safely: nothing is read or written */
        cs->fault |= DRSC_FAULT_BAD_ARGUMENT;
        cs->reaction = DRSC_REACTION_SAFE;
        return cs->fault;
    }
    cs->t_s = (((double)cs->tick) * dt);
    /* 1. measurement checks (always a fault: nothing can be held on a bad sample) */
    if (cs->reaction != DRSC_REACTION_SAFE) {
        for (i = 0; i < n; i++) {
            x = x_meas[i];
            if (!isfinite(x)) {
                trip(state, DRSC_FAULT_NONFINITE_MEASUREMENT, i, DRSC_REACTION_SAFE);
            } else if ((x < ap[i].x_min_mm) || (x > ap[i].x_max_mm)) {
                trip(state, DRSC_FAULT_OUT_OF_STROKE, i, DRSC_REACTION_SAFE);
            }
        }
    }
    /* a command waiting while a fault or a hold is latched is refused (the motion, frozen, stays as it was) */
    if ((cs->reaction != DRSC_REACTION_NONE) && (cs->mv_cmd != DRSC_MV_CMD_NONE)) {
        mv_refuse(state, cs->mv_cmd_id, DRSC_MV_ERROR_FAULT);
        cs->mv_cmd = DRSC_MV_CMD_NONE;
    }
    /* 2. estimators (these run in a fault too, so the valve model stays true) */
    for (i = 0; i < n; i++) {
        p = &ap[i];
        a = &ax[i];
        x = x_meas[i];
        good = measurement_ok(p, x);
        if (!good) {
            x = a->x_mm; /* hold the last good value for the estimators (NaN, inf and out of stroke alike) */
        }
        /* servovalve model over the last period with the command held */
        y_prev = a->y_hat_v;
        u = a->y_cmd_v;
        y1 = (((p->valve_phi11 * a->y_hat_v) + (p->valve_phi12 * a->ydot_hat_v_s)) + (p->valve_gam1 * u));
        y2 = (((p->valve_phi21 * a->y_hat_v) + (p->valve_phi22 * a->ydot_hat_v_s)) + (p->valve_gam2 * u));
        y2 = clip(y2, (-p->valve_rate_max_v_s), p->valve_rate_max_v_s);
        if ((y1 > p->y_max_v) || (y1 < (-p->y_max_v))) {
            y1 = clip(y1, (-p->y_max_v), p->y_max_v);
            y2 = 0.0;
        }
        a->y_hat_v = y1;
        a->ydot_hat_v_s = y2;
        /* disturbance estimate, eq. 24 (trapezoidal integral of k_vy y_hat), the model's motion scaled by */
        /* the estimated valve-gain ratio theta (1 unless the estimate is on) */
        v_model = (kvy(p, y1) * y1); /* the modelled valve velocity now, mm/s */
        flow = (0.5 * ((kvy(p, y_prev) * y_prev) + v_model));
        theta = a->vg_theta;
        dx = (((cp->delta_x_decay * a->delta_x_mm) + ((theta * flow) * dt)) - (x - a->x_mm));
        a->delta_x_mm = clip(dx, (-cp->delta_x_limit_mm), cp->delta_x_limit_mm);
        /* valve-gain estimate: scalar recursive least squares of the measured motion on the modelled one, */
        /* with forgetting, a prior of 1 (its covariance never grows past the prior's) and bounds */
        if ((cp->vg_forget > 0.0) && good) {
            phi = ((flow * dt) * p->vg_norm_per_mm);
            z = ((x - a->x_mm) * p->vg_norm_per_mm);
            pv = a->vg_p;
            gain = ((pv * phi) / (cp->vg_forget + ((phi * pv) * phi)));
            a->vg_theta = clip((theta + (gain * (z - (theta * phi)))), cp->vg_min, cp->vg_max);
            a->vg_p = ((1.0 < ((pv - ((gain * phi) * pv)) / cp->vg_forget)) ? 1.0 : ((pv - ((gain * phi) * pv)) / cp->vg_forget));
        }
        /* state-variable filter: z1 -> x, z2 = dz1/dt; a_hat is the backward */
        /* difference of z2 (unbiased on ramps, half a sample late) */
        z1 = a->filt_z1;
        z2 = a->filt_z2;
        a->filt_z1 = (((p->filt_phi11 * z1) + (p->filt_phi12 * z2)) + (p->filt_gam1 * x));
        a->filt_z2 = (((p->filt_phi21 * z1) + (p->filt_phi22 * z2)) + (p->filt_gam2 * x));
        a->v_hat_mm_s = a->filt_z2;
        a->a_hat_mm_s2 = ((a->filt_z2 - z2) / dt);
        a->x_mm = x;
        /* disturbance observer: low-pass of the velocity deficit, modelled valve velocity minus measured */
        if (cp->dob_gain > 0.0) {
            deficit = (v_model - a->v_hat_mm_s);
            a->dob_mm_s = clip((a->dob_mm_s + (cp->dob_gain * (deficit - a->dob_mm_s))), (-p->integral_limit_mm_s), p->integral_limit_mm_s);
        }
    }
    if (cs->reaction == DRSC_REACTION_SAFE) {
        for (i = 0; i < n; i++) {
            y_cmd[i] = ap[i].safe_command_v;
            ax[i].y_cmd_v = ap[i].safe_command_v;
            ax[i].saturated = 0;
        }
        cs->chi = 0.0;
        cs->hold_s = ((cs->t_s - cs->tau_s) - cs->l_s); /* the reference stands still while faulted */
        cs->tick += 1;
        return cs->fault;
    }
    /* 3. outer loop: the reference of every axis */
    held = (cs->reaction == DRSC_REACTION_HOLD);
    if (held) {
        l_s = cs->l_s; /* the reference stands still */
        cs->hold_s = ((cs->t_s - cs->tau_s) - l_s);
    } else {
        l_s = ((cs->t_s - cs->tau_s) - cs->hold_s); /* tau = 0 outside DRSC; hold_s = 0 until a hold or a fault */
    }
    cs->l_s = l_s;
    /* learned feed-forward: the table cell [k, k + 1] that holds l, and where l lies in it. The cell is */
    /* computed from l in constant time: k = floor((l - l0) / dl) within [0, n - 2], then one check against */
    /* each neighbouring grid point l0 + k dl as the table defines it (rounding can put k one cell off at a */
    /* grid point, never more: with dl >= 1e-6 s and |l0| <= 1e6 s a grid point's rounding is below 2^-12 */
    /* of a cell), and never behind the last tick's cell (l never decreases, though an ulp of rounding might); */
    /* the cell of the forward walk this replaced, bit for bit (tests/test_export.py) */
    ilc_frac = 0.0;
    if (cp->ilc_dl_s > 0.0) {
        r = ((l_s - cp->ilc_l0_s) / cp->ilc_dl_s); /* l in cells from l0 */
        q = clip(r, 0.0, (((double)cp->ilc_n) - 2.0));
        k = ((int64_t)(q));
        if (((double)k) > q) {
            k -= 1; /* a conversion that rounds (IEC's LREAL_TO_LINT) instead of truncating (C, numba) */
        }
        if ((k > cs->ilc_idx) && (l_s < (cp->ilc_l0_s + (((double)k) * cp->ilc_dl_s)))) {
            k -= 1;
        }
        if ((k < (cp->ilc_n - 2)) && (l_s >= (cp->ilc_l0_s + (((double)(k + 1)) * cp->ilc_dl_s)))) {
            k += 1;
        }
        cs->ilc_idx = ((k > cs->ilc_idx) ? k : cs->ilc_idx);
        ilc_frac = clip((r - ((double)cs->ilc_idx)), 0.0, 1.0);
    }
    idx = path_eval(seg, cp->n_segments, cs->seg_idx, l_s, &xr, &dxr, &ddxr);
    cs->seg_idx = idx;
    /* commanded motion: a new command, the end of a profile or the next queued move; once a command has */
    /* taken over, the reference is its profile (drsc_rt.motion) */
    if ((cs->mv_cmd != DRSC_MV_CMD_NONE) || (cs->mv_mode != 0) || (cs->mv_q_n > 0)) {
        mv_take(params, seg, state, l_s);
        if (cs->mv_mode != 0) {
            xr = mv_eval(state, l_s, &dxr, &ddxr);
        }
    }
    path_at_rest = ((dxr == 0.0) && (ddxr == 0.0));
    if (path_at_rest) {
        for (i = 0; i < n; i++) {
            ax[i].delta_x_mm = 0.0;
        }
    }
    dl_dt = 1.0;
    d2l_dt2 = 0.0;
    if (held) {
        dl_dt = 0.0;
        cs->chi_raw = 0.0;
        cs->chi = 0.0;
    } else if (cp->mode == DRSC_MODE_DRSC) {
        /* sign-aware: the direction of motion of the current segment (0 in a dwell) */
        dirn = 0.0;
        if ((cp->sign_aware != 0) && (cs->mv_mode != 0)) {
            dirn = ((dxr > 0.0) ? 1.0 : ((dxr < 0.0) ? (-1.0) : 0.0)); /* a profile: the sign of its velocity */
        } else if (cp->sign_aware != 0) {
            s = &seg[idx];
            dirn = ((s->x1_mm > s->x0_mm) ? 1.0 : ((s->x1_mm < s->x0_mm) ? (-1.0) : 0.0));
        }
        chi_raw = 0.0;
        for (i = 0; i < n; i++) {
            e = (xr - ax[i].x_mm);
            if (e > cp->deadband_mm) {
                et = (e - cp->deadband_mm);
            } else if (e < (-cp->deadband_mm)) {
                et = (e + cp->deadband_mm);
            } else {
                et = 0.0;
            }
            d = ax[i].delta_x_mm;
            if (cp->sign_aware != 0) {
                if ((et * dirn) < 0.0) {
                    et = 0.0; /* ahead of the reference: no reason to wait */
                }
                if ((d * dirn) < 0.0) {
                    d = 0.0; /* moving faster than modelled: no lag to wait for */
                }
            }
            chi_raw += (d * et);
        }
        chi_raw *= cp->k_drsc;
        chi_c = ((isfinite(chi_raw)) ? clip(chi_raw, 0.0, 1.0) : 1.0);
        /* look-ahead: slow down to slow_zone_rate where x_ref(l) or x_ref(l + lead) lies in the zone */
        if (cp->slow_zone_rate < 1.0) {
            ia = path_eval(seg, cp->n_segments, cs->seg_idx_ahead, (l_s + cp->slow_zone_lead_s), &xa, &dxa, &ddxa);
            cs->seg_idx_ahead = ia;
            if (cs->mv_mode != 0) {
                xa = mv_eval(state, (l_s + cp->slow_zone_lead_s), &dxa, &ddxa);
            }
            ahead = ((dxa != 0.0) && ((cp->slow_zone_lo_mm <= xa) && (xa <= cp->slow_zone_hi_mm)));
            here = ((dxr != 0.0) && ((cp->slow_zone_lo_mm <= xr) && (xr <= cp->slow_zone_hi_mm)));
            if (ahead || here) {
                chi_c = (((1.0 - cp->slow_zone_rate) > chi_c) ? (1.0 - cp->slow_zone_rate) : chi_c);
            }
        }
        chi = (cs->chi + (cp->chi_filter_gain * (chi_c - cs->chi)));
        /* smooth delay rate: |d2l/dt2| <= chi_rate_step / dt, so a stop is a planned deceleration */
        if (cp->chi_rate_step > 0.0) {
            chi = (cs->chi + clip((chi - cs->chi), (-cp->chi_rate_step), cp->chi_rate_step));
            d2l_dt2 = ((cs->chi - chi) / dt);
        }
        cs->chi_raw = chi_raw;
        cs->chi = chi;
        dl_dt = (1.0 - chi);
        cs->tau_s += (chi * dt);
    } else {
        cs->chi_raw = 0.0;
        cs->chi = 0.0;
    }
    /* 4. inner loops; in master/slave the master goes first, because each */
    /* slave tracks the master's measured x with the master's velocity */
    /* demand u_m as its feed-forward (electronic gearing to the master) */
    ms = (cp->mode == DRSC_MODE_MASTER_SLAVE);
    m = ((ms) ? cp->master_axis : 0);
    u_master = 0.0;
    cc = (cp->mode == DRSC_MODE_CROSS_COUPLED);
    x_sum = 0.0;
    if (cc) {
        for (i = 0; i < n; i++) {
            x_sum += ax[i].x_mm;
        }
    }
    for (j = 0; j < n; j++) {
        i = (m + j); /* (m + j) mod n, without a division (a 64-bit one costs ~110 instructions on a Cortex-M7) */
        if (i >= n) {
            i -= n;
        }
        p = &ap[i];
        a = &ax[i];
        if (ms && (i != m)) {
            a->x_ref_mm = ax[m].x_mm;
            a->v_ref_mm_s = u_master;
            a->a_ref_mm_s2 = ax[m].a_ref_mm_s2;
        } else {
            a->x_ref_mm = xr;
            a->v_ref_mm_s = (dxr * dl_dt);
            a->a_ref_mm_s2 = ((ddxr * dl_dt) * dl_dt);
            if (cp->chi_rate_step > 0.0) {
                a->a_ref_mm_s2 += (dxr * d2l_dt2); /* bounded now, so kept in the feed-forward */
            }
        }
        e = (a->x_ref_mm - a->x_mm);
        a->e_mm = e;
        g = ((p->gain_schedule != 0) ? schedule(p, a->x_mm) : 1.0);
        ffv = (p->kffv * a->v_ref_mm_s);
        if (cp->load_feedforward != 0) {
            ffv = (ffv / a->vg_theta); /* theta >= vg_min > 0: the feed-forward the valve needs under this load */
        }
        u = ((((((p->kp_per_s * g) * e) + ((p->ka_s / g) * (a->a_ref_mm_s2 - a->a_hat_mm_s2))) + a->integral_mm_s) + ffv) + (p->kffa_s * a->a_ref_mm_s2));
        if (cp->dob_gain > 0.0) {
            u += a->dob_mm_s;
        }
        if (cp->ilc_dl_s > 0.0) {
            k = cs->ilc_idx;
            u += (p->ilc_ff_mm_s[k] + (ilc_frac * (p->ilc_ff_mm_s[(k + 1)] - p->ilc_ff_mm_s[k])));
        }
        if (cc) {
            /* synchronisation error of axis i: the mean of the others minus x_i, or of its two ring neighbours */
            if (cp->cc_adjacent != 0) {
                i_prev = ((i > 0) ? (i - 1) : (n - 1));
                i_next = ((i < (n - 1)) ? (i + 1) : 0);
                es = (0.5 * ((ax[i_prev].x_mm - a->x_mm) + (ax[i_next].x_mm - a->x_mm)));
            } else {
                es = (((x_sum - a->x_mm) / ((double)(n - 1))) - a->x_mm);
            }
            a->cc_integral_mm_s = clip((a->cc_integral_mm_s + ((cp->cc_ki_per_s2 * es) * dt)), (-p->integral_limit_mm_s), p->integral_limit_mm_s);
            u += ((cp->cc_kp_per_s * es) + a->cc_integral_mm_s);
        }
        if (i == m) {
            u_master = u;
        }
        y = (u / kvy(p, u));
        sat = 0;
        if (y > p->y_max_v) {
            y = p->y_max_v;
            sat = 1;
        } else if (y < (-p->y_max_v)) {
            y = (-p->y_max_v);
            sat = (-1);
        }
        /* conditional integration (anti-windup): freeze while pushing into the limit */
        if (!(((sat > 0) && (e > 0.0)) || ((sat < 0) && (e < 0.0)))) {
            a->integral_mm_s = clip((a->integral_mm_s + ((p->ki_per_s2 * e) * dt)), (-p->integral_limit_mm_s), p->integral_limit_mm_s);
        }
        if (!isfinite(y)) {
            trip(state, DRSC_FAULT_NONFINITE_INTERNAL, i, DRSC_REACTION_SAFE);
            y = p->safe_command_v;
        }
        a->y_cmd_v = y;
        a->saturated = ((sat != 0) ? 1 : 0);
        y_cmd[i] = y;
    }
    /* 5. supervision of the outcome, per axis: following error, standstill */
    for (i = 0; i < n; i++) {
        a = &ax[i];
        if (cp->ferr_ticks > 0) {
            a->ferr_count = ((fabs(a->e_mm) > cp->ferr_limit_mm) ? (a->ferr_count + 1) : 0);
            if (a->ferr_count >= cp->ferr_ticks) {
                trip(state, DRSC_FAULT_FOLLOWING_ERROR, i, cp->ferr_reaction);
            }
        }
        if (cp->standstill_ticks > 0) {
            moving = (fabs((a->x_mm - a->standstill_anchor_mm)) >= cp->standstill_motion_mm);
            if ((fabs(a->y_cmd_v) >= cp->standstill_command_v) && (!moving)) {
                a->standstill_count += 1;
            } else {
                a->standstill_count = 0;
                a->standstill_anchor_mm = a->x_mm;
            }
            if (a->standstill_count >= cp->standstill_ticks) {
                trip(state, DRSC_FAULT_STANDSTILL, i, cp->standstill_reaction);
            }
        }
    }
    /* and of the delay (DRSC): its size, and a rate that stays at the stop */
    if ((cp->mode == DRSC_MODE_DRSC) && (!held)) {
        if ((cp->tau_limit_s > 0.0) && (cs->tau_s > cp->tau_limit_s)) {
            trip(state, DRSC_FAULT_TAU_LIMIT, (-1), cp->tau_limit_reaction);
        }
        if (cp->tau_rate_ticks > 0) {
            cs->tau_rate_count = ((cs->chi >= cp->tau_rate_limit) ? (cs->tau_rate_count + 1) : 0);
            if (cs->tau_rate_count >= cp->tau_rate_ticks) {
                trip(state, DRSC_FAULT_TAU_RATE, (-1), cp->tau_rate_reaction);
            }
        }
    }
    /* 6. synchronisation check */
    /* the largest pairwise |x_i - x_j| is max(x) - min(x): O(N), same value */
    x_hi = ax[0].x_mm;
    x_lo = ax[0].x_mm;
    for (i = 1; i < n; i++) {
        x_hi = ((ax[i].x_mm > x_hi) ? ax[i].x_mm : x_hi);
        x_lo = ((ax[i].x_mm < x_lo) ? ax[i].x_mm : x_lo);
    }
    emax = (x_hi - x_lo);
    cs->sync_error_mm = emax;
    if (emax > cp->sync_error_limit_mm) {
        trip(state, DRSC_FAULT_SYNC_ERROR, (-1), DRSC_REACTION_SAFE);
    }
    if (!isfinite(cs->tau_s)) {
        trip(state, DRSC_FAULT_NONFINITE_INTERNAL, (-1), DRSC_REACTION_SAFE);
    }
    if (cs->reaction == DRSC_REACTION_SAFE) {
        for (i = 0; i < n; i++) {
            y_cmd[i] = ap[i].safe_command_v;
            ax[i].y_cmd_v = ap[i].safe_command_v;
        }
    }
    cs->tick += 1;
    return cs->fault;
}

/* n_ticks steps in a row: row k of x_series (n_ticks x n_axes, C order) in,
 * row k of y_series out. Returns the OR of the fault bits. The speed anchor
 * of the benchmarks (the loop runs in C, no call overhead per sample). */
DRSC_API int64_t drsc_run(const drsc_ctrl_params *params, const drsc_axis_params *ap, int64_t n_ap,
                          const drsc_segment *seg, int64_t n_seg, drsc_ctrl_state *state, drsc_axis_state *ax,
                          int64_t n_ax, const double *x_series, double *y_series, int64_t n_ticks, int64_t stride)
{
    int64_t status = 0;
    for (int64_t k = 0; k < n_ticks; k++) {
        status |= drsc_step(params, ap, n_ap, seg, n_seg, state, ax, n_ax, x_series + (k * stride), stride,
                            y_series + (k * stride), stride);
    }
    return status;
}

/* sizeof and offsetof of every struct field (see drsc_layout.h); returns how many were written */
DRSC_API int64_t drsc_layout_offsets(int64_t *out)
{
    drsc_layout_offsets_fill(out);
    return DRSC_LAYOUT_N_OFFSETS;
}
