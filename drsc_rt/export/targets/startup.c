/* startup.c: bare-metal start for a Cortex-M7 with a double-precision FPU (qemu machine mps2-an500).
 *
 * Reset: copy .data from flash to RAM, zero .bss, enable the FPU (CP10/CP11 full access in CPACR)
 * before any floating-point instruction, initialise newlib's semihosting (rdimon: printf goes to
 * the debugger/qemu console), run main(), and hand main's status back to the host through
 * semihosting SYS_EXIT_EXTENDED (exit() -> _exit below), so `qemu-system-arm -semihosting` exits with that status.
 *
 * Build with: arm-none-eabi-gcc -mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb
 *             --specs=rdimon.specs -nostartfiles -T link.ld startup.c ...
 * Part of drsc_rt/export/targets (not generated). */
#include <stdint.h>
#include <stdlib.h>

extern int main(int argc, char **argv); /* main(void) works too: AAPCS, the arguments go unread */
extern void initialise_monitor_handles(void);

extern uint32_t __stack_top__;   /* link.ld: top of RAM */
extern uint32_t __data_load__, __data_start__, __data_end__;
extern uint32_t __bss_start__, __bss_end__;

void Reset_Handler(void);
void Default_Handler(void);
void _exit(int status);

/* The semihosting call: operation in r0, parameter block in r1, result in r0. */
static int semihost(int op, void *arg)
{
    register int r0 __asm__("r0") = op;
    register void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATIONEXIT 0x20026

/* Replaces rdimon's _exit (which reports only success/failure): qemu exits with `status`. */
void _exit(int status)
{
    volatile uint32_t block[2] = {ADP_STOPPED_APPLICATIONEXIT, (uint32_t)status};
    for (;;)
        semihost(SYS_EXIT_EXTENDED, (void *)block);
}

void Reset_Handler(void)
{
    uint32_t *src = &__data_load__, *dst = &__data_start__;
    while (dst < &__data_end__)
        *dst++ = *src++;
    for (dst = &__bss_start__; dst < &__bss_end__;)
        *dst++ = 0;

    /* CPACR (0xE000ED88): CP10 and CP11 full access (bits 20-23), then barriers. */
    *(volatile uint32_t *)0xE000ED88u |= (0xFu << 20);
    __asm__ volatile("dsb\n\tisb" ::: "memory");

    initialise_monitor_handles();
    static char name[] = "golden", *argv[] = {name, 0};
    exit(main(1, argv)); /* no arguments: a program's default paths (semihosting opens them relative to
                            qemu's working directory); exit flushes stdio (the verdict), then _exit */
}

/* newlib's exit() runs __libc_fini_array, which calls _fini (crti.o's, left out by -nostartfiles). */
void _init(void) {}
void _fini(void) {}

void Default_Handler(void)
{
    _exit(128 + 1); /* an unexpected exception (HardFault, ...): a distinct failing status */
}

/* The vector table, first in flash (link.ld keeps .vectors at 0x0): initial SP, reset, then the
 * core exceptions (NMI, HardFault, MemManage, BusFault, UsageFault, reserved x4, SVC, DebugMon,
 * reserved, PendSV, SysTick). No device interrupts are used. */
#define V(f) ((uintptr_t)(f))
__attribute__((section(".vectors"), used)) const uintptr_t drsc_vectors[16] = {
    V(&__stack_top__),  V(Reset_Handler),   V(Default_Handler), V(Default_Handler),
    V(Default_Handler), V(Default_Handler), V(Default_Handler), 0,
    0,                  0,                  0,                  V(Default_Handler),
    V(Default_Handler), 0,                  V(Default_Handler), V(Default_Handler),
};
