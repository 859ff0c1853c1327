/* See harness_io.h. */
#include "harness_io.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define STACK_PAINT 0xA5C3E1F7u

extern uint32_t __stack_limit;

typedef union {
  float f;
  uint32_t u;
} petal_bits;

void petal_line_start(petal_line *b) {
  b->at = b->text;
  b->text[0] = '\0';
}

void petal_line_flush(petal_line *b) {
  if (b->at != b->text) petal_semihost_write0(b->text);
  petal_line_start(b);
}

void petal_line_text(petal_line *b, const char *text) {
  if (b->at - b->text > 200) petal_line_flush(b);
  b->at = petal_put_text(b->at, text);
}

void petal_line_uint(petal_line *b, uint32_t v) {
  if (b->at - b->text > 200) petal_line_flush(b);
  b->at = petal_put_text(petal_put_uint(b->at, v), " ");
}

void petal_line_floats(petal_line *b, const float *v, int count) {
  int i;
  for (i = 0; i < count; ++i) {
    petal_bits bits;
    bits.f = v[i];
    if (b->at - b->text > 200) petal_line_flush(b);
    b->at = petal_put_text(petal_put_hex32(b->at, bits.u), " ");
  }
}

void petal_unpack_floats(const uint32_t *words, float *out, int count) {
  int i;
  for (i = 0; i < count; ++i) {
    petal_bits bits;
    bits.u = words[i];
    out[i] = bits.f;
  }
}

uint32_t petal_stack_pointer(void) {
  uint32_t sp;
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  return sp;
}

__attribute__((noinline)) uint32_t *petal_paint_stack(void) {
  uint32_t *p = &__stack_limit, *top = (uint32_t *)(petal_stack_pointer() - 64u);
  while (p < top) *p++ = STACK_PAINT;
  return top;
}

uint32_t petal_stack_used(const uint32_t *top, uint32_t caller_sp) {
  const uint32_t *p = &__stack_limit;
  while (p < top && *p == STACK_PAINT) ++p;
  return caller_sp - (uint32_t)(uintptr_t)p;
}

static __attribute__((noinline)) void known_loop(uint32_t n) {
  /* exactly 2 instructions per iteration: subs, bne */
  __asm__ volatile("1:\n\tsubs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
}

void petal_ticks_start(petal_line *b, uint32_t calibration_loops) {
  uint32_t start, stop;
  SYST_RVR = 0x00FFFFFFu;
  PETAL_SYST_CVR = 0u;
  SYST_CSR = 5u; /* enable, processor clock, no interrupt */
  start = PETAL_SYST_CVR;
  known_loop(calibration_loops);
  stop = PETAL_SYST_CVR;
  petal_line_text(b, "CALIB ");
  petal_line_uint(b, calibration_loops);
  petal_line_uint(b, petal_ticks_elapsed(start, stop));
  petal_line_text(b, "\n");
  petal_line_flush(b);
}

uint32_t petal_ticks_elapsed(uint32_t start, uint32_t stop) {
  return (start - stop) & 0x00FFFFFFu;
}
