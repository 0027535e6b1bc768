/* Start-up code of the C firmware: the Cortex-M vector table and the reset handler.
 *
 * Reset_Handler (no stack use until the stack is painted):
 * 1. paints the whole stack, __stack_limit (end of .bss) .. __stack_top (end of RAM), with
 *    0xCCCCCCCC, so that the lowest overwritten word at the end of the run marks the peak stack
 *    use of the whole run (as the Rust firmware's cortex-m-rt feature `paint-stack`);
 * 2. copies .data from flash and zeroes .bss;
 * 3. enables the FPU (CPACR: full access to CP10 and CP11) before any floating-point
 *    instruction: the firmware and the library are compiled for the hard-float ABI;
 * 4. calls main and ends the run with its return value (semihosting SYS_EXIT_EXTENDED).
 * A fault prints its name and ends the run with status 102. */
#include <stdint.h>
#include "io.h"

extern int main(void);
extern uint32_t __stack_top;

/* Exit status of a fault (distinct from the firmware's check mask and its 101 of a panic). */
#define EXIT_FAULT 102u

__attribute__((noreturn)) void fw_start(void) { sh_exit((uint32_t)main()); }

__attribute__((naked, noreturn)) void Reset_Handler(void) {
    __asm__ volatile(
        "ldr r0, =__stack_limit\n"
        "ldr r1, =__stack_top\n"
        "ldr r2, =0xCCCCCCCC\n"
        "1: cmp r0, r1\n"
        "bhs 2f\n"
        "str r2, [r0], #4\n"
        "b 1b\n"
        "2: ldr r0, =__data_start\n"
        "ldr r1, =__data_end\n"
        "ldr r2, =__data_load\n"
        "3: cmp r0, r1\n"
        "bhs 4f\n"
        "ldr r3, [r2], #4\n"
        "str r3, [r0], #4\n"
        "b 3b\n"
        "4: ldr r0, =__bss_start\n"
        "ldr r1, =__bss_end\n"
        "movs r2, #0\n"
        "5: cmp r0, r1\n"
        "bhs 6f\n"
        "str r2, [r0], #4\n"
        "b 5b\n"
        "6: ldr r0, =0xE000ED88\n" /* CPACR */
        "ldr r1, [r0]\n"
        "orr r1, r1, #(0xF << 20)\n"
        "str r1, [r0]\n"
        "dsb\n"
        "isb\n"
        "b fw_start\n");
}

static __attribute__((noreturn)) void fault(const char *what) {
    sh_write0(what);
    sh_exit(EXIT_FAULT);
}

void NMI_Handler(void) { fault("NMI\n"); }
void HardFault_Handler(void) { fault("HardFault\n"); }
void MemManage_Handler(void) { fault("MemManage fault\n"); }
void BusFault_Handler(void) { fault("BusFault\n"); }
void UsageFault_Handler(void) { fault("UsageFault\n"); }
void Default_Handler(void) { fault("unexpected exception\n"); }

typedef void (*Vector)(void);

/* Initial stack pointer, then the 15 system exceptions (no external interrupt is enabled). */
__attribute__((section(".vector_table"), used)) static const Vector vector_table[16] = {
    (Vector)(uintptr_t)&__stack_top,
    Reset_Handler,
    NMI_Handler,
    HardFault_Handler,
    MemManage_Handler,
    BusFault_Handler,
    UsageFault_Handler,
    0,
    0,
    0,
    0,
    Default_Handler, /* SVCall */
    Default_Handler, /* DebugMonitor */
    0,
    Default_Handler, /* PendSV */
    Default_Handler, /* SysTick (its interrupt is not enabled) */
};
