/* bare_loop.c: the host's own timing floor for a periodic loop, measured next to the HIL.
 *
 *     cc -O2 -std=c99 -o bare_loop bare_loop.c
 *     ./bare_loop PERIOD_US DURATION_S [PRIORITY [SPIN_US [WORK_US]]]
 *
 * Runs an empty cyclic loop on the absolute grid t_k = t_0 + k * period
 * (CLOCK_MONOTONIC, the clock of Python's time.perf_counter on Linux): each
 * cycle sleeps with clock_nanosleep(TIMER_ABSTIME) to t_k - SPIN_US, spins
 * the rest (SPIN_US = 0: sleep to t_k, no spin), then records the lateness
 * now - t_k. A late cycle does not move the grid: after a stall the loop
 * catches up, as hil.controller.ControllerNode's loop does, so "cycles over
 * 1 ms late" counts the same thing in both. WORK_US > 0: after the deadline
 * each cycle also spins WORK_US (a stand-in for a cycle's work, to see what
 * the host does to a loop that keeps the CPU as busy as the HIL's does).
 *
 * PRIORITY > 0: mlockall(MCL_CURRENT | MCL_FUTURE) and SCHED_FIFO PRIORITY,
 * each when permitted; when not, the loop runs anyway under SCHED_OTHER and
 * the JSON says so ("sched_fifo": false and the reason). PRIORITY 0: SCHED_OTHER.
 *
 * Prints one JSON object on stdout: lateness p50, p99, p99.9 (linear
 * interpolation between order statistics, as numpy.percentile) and max in
 * us, the cycles more than 1 ms and more than one period late, the stalls
 * (runs of consecutive cycles more than 1 ms late: one host stall makes one
 * run, however many cycles the catch-up takes; the first MAX_STALLS listed
 * with the CLOCK_MONOTONIC time of their deadline, s, their first cycle and
 * their worst lateness, us), and the scheduling actually in force. Exit status 2 on bad arguments or no memory.
 * C99 + POSIX.1-2008; nothing is allocated in the loop.
 */
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#define NS_PER_S 1000000000LL
#define MAX_STALLS 256

static long long now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * NS_PER_S + ts.tv_nsec;
}

static struct timespec to_timespec(long long ns)
{
    struct timespec ts;
    ts.tv_sec = (time_t)(ns / NS_PER_S);
    ts.tv_nsec = (long)(ns % NS_PER_S);
    return ts;
}

static int cmp_ll(const void *a, const void *b)
{
    long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

/* numpy.percentile's default ("linear"): sorted[(n - 1) q / 100], interpolated; in us */
static double percentile_us(const long long *sorted, long n, double q)
{
    double pos = (double)(n - 1) * q / 100.0;
    long lo = (long)pos;
    long hi = lo + 1 < n ? lo + 1 : lo;
    double frac = pos - (double)lo;
    return ((double)sorted[lo] + ((double)sorted[hi] - (double)sorted[lo]) * frac) / 1e3;
}

static void json_string(const char *s)
{
    putchar('"');
    for (; *s; s++) {
        if (*s == '"' || *s == '\\')
            putchar('\\');
        putchar(*s);
    }
    putchar('"');
}

int main(int argc, char **argv)
{
    if (argc < 3 || argc > 6) {
        fprintf(stderr, "usage: %s PERIOD_US DURATION_S [PRIORITY [SPIN_US [WORK_US]]]\n", argv[0]);
        return 2;
    }
    long period_us = strtol(argv[1], NULL, 10);
    double duration_s = strtod(argv[2], NULL);
    int priority = argc > 3 ? (int)strtol(argv[3], NULL, 10) : 0;
    long spin_us = argc > 4 ? strtol(argv[4], NULL, 10) : 0;
    long work_us = argc > 5 ? strtol(argv[5], NULL, 10) : 0;
    if (period_us <= 0 || duration_s <= 0.0 || priority < 0 || spin_us < 0 || spin_us >= period_us || work_us < 0) {
        fprintf(stderr, "bare_loop: need PERIOD_US > 0, DURATION_S > 0, PRIORITY >= 0, 0 <= SPIN_US < PERIOD_US, "
                        "WORK_US >= 0\n");
        return 2;
    }
    long n = (long)(duration_s * 1e6 / (double)period_us + 0.5);
    if (n < 1)
        n = 1;
    long long *late_ns = malloc((size_t)n * sizeof *late_ns);
    if (late_ns == NULL) {
        fprintf(stderr, "bare_loop: no memory for %ld samples\n", n);
        return 2;
    }

    int locked = 0, fifo = 0;
    char why[160] = "";
    if (priority > 0) {
        if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0)
            locked = 1;
        else
            snprintf(why, sizeof why, "mlockall: %s", strerror(errno));
        struct sched_param sp;
        memset(&sp, 0, sizeof sp);
        sp.sched_priority = priority;
        if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0)
            fifo = 1;
        else
            snprintf(why + strlen(why), sizeof why - strlen(why), "%ssched_setscheduler(SCHED_FIFO, %d): %s",
                     why[0] ? "; " : "", priority, strerror(errno));
    }
    memset(late_ns, 0, (size_t)n * sizeof *late_ns); /* touch every page before the loop */

    const long long period_ns = (long long)period_us * 1000LL;
    const long long spin_ns = (long long)spin_us * 1000LL;
    const long long work_ns = (long long)work_us * 1000LL;
    const long long t0 = now_ns() + period_ns;
    for (long k = 0; k < n; k++) {
        long long t_k = t0 + (long long)k * period_ns;
        long long wake = t_k - spin_ns;
        if (now_ns() < wake) {
            struct timespec ts = to_timespec(wake);
            while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
            }
        }
        long long t = now_ns();
        while (t < t_k)
            t = now_ns();
        late_ns[k] = t - t_k;
        if (work_ns > 0) {
            long long end = t + work_ns;
            while (now_ns() < end) {
            }
        }
    }

    long over_1ms = 0, over_period = 0, n_stalls = 0;
    long stall_k[MAX_STALLS];
    long long stall_max[MAX_STALLS];
    for (long k = 0; k < n; k++) {
        int over = late_ns[k] > 1000000LL;
        over_1ms += over;
        over_period += late_ns[k] > period_ns;
        if (over && (k == 0 || late_ns[k - 1] <= 1000000LL)) {
            if (n_stalls < MAX_STALLS) {
                stall_k[n_stalls] = k;
                stall_max[n_stalls] = 0;
            }
            n_stalls++;
        }
        if (over && n_stalls <= MAX_STALLS && late_ns[k] > stall_max[n_stalls - 1])
            stall_max[n_stalls - 1] = late_ns[k];
    }
    qsort(late_ns, (size_t)n, sizeof *late_ns, cmp_ll);
    printf("{\"period_us\": %ld, \"duration_s\": %g, \"cycles\": %ld, \"spin_us\": %ld, \"work_us\": %ld, ", period_us,
           duration_s, n, spin_us, work_us);
    printf("\"priority\": %d, \"sched_fifo\": %s, \"mlockall\": %s, \"policy\": \"%s\", \"not_permitted\": ", priority,
           fifo ? "true" : "false", locked ? "true" : "false", fifo ? "SCHED_FIFO" : "SCHED_OTHER");
    if (why[0])
        json_string(why);
    else
        fputs("null", stdout);
    printf(", \"lateness_us\": {\"p50\": %.3f, \"p99\": %.3f, \"p99.9\": %.3f, \"max\": %.3f, ",
           percentile_us(late_ns, n, 50.0), percentile_us(late_ns, n, 99.0), percentile_us(late_ns, n, 99.9),
           (double)late_ns[n - 1] / 1e3);
    printf("\"over_1ms\": %ld, \"over_period\": %ld}, \"stalls\": %ld, \"first_stalls\": [", over_1ms, over_period,
           n_stalls);
    for (long i = 0; i < n_stalls && i < MAX_STALLS; i++)
        printf("%s[%.6f, %ld, %.1f]", i ? ", " : "", (double)(t0 + (long long)stall_k[i] * period_ns) / 1e9, stall_k[i],
               (double)stall_max[i] / 1e3);
    printf("]}\n");
    free(late_ns);
    return 0;
}
