/* drsc_fpe.h: the floating-point exceptions the golden tests check around every step (issue 23).
 * Part of drsc_rt/export (copied into every C export as test/drsc_fpe.h; the target and MATIEC
 * harnesses include the package's copy).
 *
 *     drsc_fpe_clear();  step ...;  raised = drsc_fpe_raised();   (DRSC_FPE_* bits, 0 = none)
 *
 * The exceptions checked are invalid operation, division by zero and overflow: what a PLC runtime or
 * an FPU trap handler stops on (inexact and underflow are the normal outcome of rounding). Where the
 * C library has <fenv.h> exceptions, through fetestexcept; on bare-metal ARM (newlib has no fenv
 * there) through the FPSCR's cumulative flags IOC, DZC, OFC. drsc_fpe_trap() additionally unmasks the
 * three as traps where the library can (glibc's feenableexcept on x86, compiled with -DDRSC_FPE_TRAP
 * and _GNU_SOURCE): a step that raises one then stops with SIGFPE at the instruction, as a PLC would.
 * DRSC_FPE_HOW names the mechanism ("" where none exists: the check is then not made). Test code,
 * not part of the library. */
#ifndef DRSC_FPE_H
#define DRSC_FPE_H

#define DRSC_FPE_INVALID 1
#define DRSC_FPE_DIVBYZERO 2
#define DRSC_FPE_OVERFLOW 4

#if defined(__arm__) && defined(__ARM_FP) && !defined(__linux__)
/* bare-metal ARM with an FPU: FPSCR bits 0 (IOC), 1 (DZC), 2 (OFC), 3 (UFC), 4 (IXC), 7 (IDC) */
#define DRSC_FPE_HOW "FPSCR flags"
static inline unsigned long drsc_fpscr(void)
{
    unsigned long v;
    __asm__ volatile("vmrs %0, fpscr" : "=r"(v));
    return v;
}
static inline void drsc_fpe_clear(void)
{
    unsigned long v = drsc_fpscr() & ~0x9Ful;
    __asm__ volatile("vmsr fpscr, %0" : : "r"(v));
}
static inline int drsc_fpe_raised(void)
{
    unsigned long v = drsc_fpscr();
    return ((v & 1ul) ? DRSC_FPE_INVALID : 0) | ((v & 2ul) ? DRSC_FPE_DIVBYZERO : 0) |
           ((v & 4ul) ? DRSC_FPE_OVERFLOW : 0);
}
static inline int drsc_fpe_trap(void)
{
    return 0;
}
#else
#include <fenv.h>
#if defined(FE_INVALID) && defined(FE_DIVBYZERO) && defined(FE_OVERFLOW)
#define DRSC_FPE_HOW "fenv flags"
#define DRSC_FPE_ALL (FE_INVALID | FE_DIVBYZERO | FE_OVERFLOW)
static inline void drsc_fpe_clear(void)
{
    feclearexcept(DRSC_FPE_ALL);
}
static inline int drsc_fpe_raised(void)
{
    int e = fetestexcept(DRSC_FPE_ALL);
    return ((e & FE_INVALID) ? DRSC_FPE_INVALID : 0) | ((e & FE_DIVBYZERO) ? DRSC_FPE_DIVBYZERO : 0) |
           ((e & FE_OVERFLOW) ? DRSC_FPE_OVERFLOW : 0);
}
/* 1 when the three exceptions now trap (SIGFPE), 0 when only their flags are checked */
static inline int drsc_fpe_trap(void)
{
#if defined(DRSC_FPE_TRAP) && defined(__GLIBC__) && (defined(__x86_64__) || defined(__i386__))
    return feenableexcept(DRSC_FPE_ALL) != -1;
#else
    return 0;
#endif
}
#else
#define DRSC_FPE_HOW ""
static inline void drsc_fpe_clear(void)
{
}
static inline int drsc_fpe_raised(void)
{
    return 0;
}
static inline int drsc_fpe_trap(void)
{
    return 0;
}
#endif
#endif

/* the names of the raised bits, for a report line */
static inline const char *drsc_fpe_name(int raised)
{
    if (raised & DRSC_FPE_INVALID)
        return "FE_INVALID";
    if (raised & DRSC_FPE_DIVBYZERO)
        return "FE_DIVBYZERO";
    return raised ? "FE_OVERFLOW" : "none";
}

#endif
