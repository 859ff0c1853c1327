/* Start-up for the MPS2-AN386 (Cortex-M4F): vector table, reset handler, fault handler.
 * Reset: enable the FPU (CP10/CP11 full access in CPACR) before any float instruction, copy
 * .data from flash, zero .bss, run main(), report its return value by semihosting SYS_EXIT. */
#include <stdint.h>

#include "semihost.h"

extern uint32_t __data_load, __data_start, __data_end, __bss_start, __bss_end, __stack_top;
int main(void);
void petal_reset_handler(void);
void petal_fault_handler(void);

#define CPACR (*(volatile uint32_t *)0xE000ED88u)

__attribute__((section(".vectors"), used)) static void (*const petal_vectors[16])(void) = {
    (void (*)(void))(uintptr_t)&__stack_top,                    /* initial SP */
    petal_reset_handler,                                        /* reset */
    petal_fault_handler, petal_fault_handler, petal_fault_handler, /* NMI, HardFault, MemManage */
    petal_fault_handler, petal_fault_handler,                   /* BusFault, UsageFault */
    0, 0, 0, 0,
    petal_fault_handler, petal_fault_handler, 0,                /* SVC, DebugMon */
    petal_fault_handler, petal_fault_handler};                  /* PendSV, SysTick */

void petal_reset_handler(void) {
  const uint32_t *src = &__data_load;
  uint32_t *dst;
  CPACR |= (0xFu << 20);
  __asm__ volatile("dsb\n\tisb" ::: "memory");
  for (dst = &__data_start; dst < &__data_end;) *dst++ = *src++;
  for (dst = &__bss_start; dst < &__bss_end;) *dst++ = 0;
  petal_semihost_exit(main());
}

void petal_fault_handler(void) {
  petal_semihost_write0("PETAL-FAULT\n");
  petal_semihost_exit(3);
}
