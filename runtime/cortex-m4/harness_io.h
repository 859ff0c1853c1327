/* What Petal's test firmwares (harness.c, robot_harness.c) share: a semihosting line buffer that
 * writes numbers and IEEE-754 bit patterns in hex, float words from the compiled-in tables,
 * stack painting for a call's high-water mark, and SysTick ticks calibrated against a loop of
 * known instruction count (QEMU -icount shift=0: virtual time counts instructions). */
#ifndef PETAL_HARNESS_IO_H
#define PETAL_HARNESS_IO_H

#include <stdint.h>

#include "semihost.h"

typedef struct {
  char text[256];
  char *at;
} petal_line;

void petal_line_start(petal_line *b);
void petal_line_flush(petal_line *b);
void petal_line_text(petal_line *b, const char *text);
void petal_line_uint(petal_line *b, uint32_t v);
/* count floats as "xxxxxxxx " bit patterns */
void petal_line_floats(petal_line *b, const float *v, int count);
/* count floats from their bit patterns */
void petal_unpack_floats(const uint32_t *words, float *out, int count);

uint32_t petal_stack_pointer(void);
/* Fill the unused stack below the caller's frame with a pattern; returns the painted top. */
uint32_t *petal_paint_stack(void);
/* Bytes below caller_sp that the last call wrote (the pattern gone). */
uint32_t petal_stack_used(const uint32_t *top, uint32_t caller_sp);

/* SysTick free-running, processor clock; "CALIB loops ticks" written on b. */
void petal_ticks_start(petal_line *b, uint32_t calibration_loops);
/* SysTick's current value (counting down), read inline so a measured call has no extra call */
#define PETAL_SYST_CVR (*(volatile uint32_t *)0xE000E018u)
static inline uint32_t petal_ticks_now(void) { return PETAL_SYST_CVR; }
uint32_t petal_ticks_elapsed(uint32_t start, uint32_t stop);

#endif /* PETAL_HARNESS_IO_H */
