/* Petal firmware harness (MPS2-AN386, Cortex-M4F): runs the host's test vectors through the
 * generated controller and a short closed loop through the runtime's stepper, and reports over
 * semihosting. Values travel as IEEE-754 bit patterns in hex, so the host comparison is exact.
 * Also measured here: the stack high-water mark of one control call (stack painting) and its
 * cost in SysTick ticks, calibrated against a loop of known instruction count (run QEMU with
 * -icount shift=0 so that virtual time counts instructions, deterministically).
 *
 * Output lines: "CALIB loops ticks", then per vector "U k rc ticks bits..." (2n torques and the
 * SysTick ticks of that control call) and "S k bits..." (the surface s, 2n), "LOOP rc steps
 * bits..." (final state), "STACK bytes", "END". With PETAL_TARGET_STEPS_PER_PERIOD > 0 the
 * closed loop is the sampled one (petal_simulate_sampled). */
#include <stdint.h>

#include "petal.h"
#include "petal_target.h"
#include "semihost.h"

#define N PETAL_TARGET_N
#define NS PETAL_TARGET_NS
#define VECTOR_WORDS (1 + 6 * N)

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define STACK_PAINT 0xA5C3E1F7u

extern uint32_t __stack_limit;

typedef union {
  petal_real f;
  uint32_t u;
} petal_bits;

typedef struct {
  char text[256];
  char *at;
} line_buffer;

static void line_flush(line_buffer *b) {
  if (b->at != b->text) petal_semihost_write0(b->text);
  b->at = b->text;
  b->text[0] = '\0';
}

static void line_text(line_buffer *b, const char *text) {
  if (b->at - b->text > 200) line_flush(b);
  b->at = petal_put_text(b->at, text);
}

static void line_uint(line_buffer *b, uint32_t v) {
  if (b->at - b->text > 200) line_flush(b);
  b->at = petal_put_text(petal_put_uint(b->at, v), " ");
}

static void line_reals(line_buffer *b, const petal_real *v, int count) {
  int i;
  for (i = 0; i < count; ++i) {
    petal_bits bits;
    bits.f = v[i];
    if (b->at - b->text > 200) line_flush(b);
    b->at = petal_put_text(petal_put_hex32(b->at, bits.u), " ");
  }
}

static void unpack(const uint32_t *words, petal_real *out, int count) {
  int i;
  for (i = 0; i < count; ++i) {
    petal_bits bits;
    bits.u = words[i];
    out[i] = bits.f;
  }
}

static uint32_t stack_pointer(void) {
  uint32_t sp;
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  return sp;
}

/* Fill the unused stack below this frame with a pattern; returns the painted top. */
static __attribute__((noinline)) uint32_t *paint_stack(void) {
  uint32_t *p = &__stack_limit, *top = (uint32_t *)(stack_pointer() - 64u);
  while (p < top) *p++ = STACK_PAINT;
  return top;
}

static uint32_t stack_used(const uint32_t *top, uint32_t caller_sp) {
  const uint32_t *p = &__stack_limit;
  while (p < top && *p == STACK_PAINT) ++p;
  return caller_sp - (uint32_t)(uintptr_t)p;
}

static __attribute__((noinline)) void known_loop(uint32_t n) {
  /* exactly 2 instructions per iteration: subs, bne */
  __asm__ volatile("1:\n\tsubs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
}

static uint32_t elapsed(uint32_t start, uint32_t stop) { return (start - stop) & 0x00FFFFFFu; }

int main(void) {
  petal_real t, X[2 * N], Xdot[2 * N], theta[N], thetadot[N], U[2 * N], s[2 * N];
  petal_real x[NS], work[PETAL_TARGET_WORK], dt;
  line_buffer out;
  uint32_t k, worst_stack = 0, start, stop;
  long steps_done = 0;
  int rc;

  out.at = out.text;
  out.text[0] = '\0';
  line_text(&out, "PETAL-TARGET 1 ");
  line_uint(&out, N);
  line_uint(&out, PETAL_TARGET_N_VECTORS);
  line_text(&out, "\n");
  line_flush(&out);

  SYST_RVR = 0x00FFFFFFu;
  SYST_CVR = 0u;
  SYST_CSR = 5u; /* enable, processor clock, no interrupt */
  start = SYST_CVR;
  known_loop(PETAL_TARGET_CALIBRATION);
  stop = SYST_CVR;
  line_text(&out, "CALIB ");
  line_uint(&out, PETAL_TARGET_CALIBRATION);
  line_uint(&out, elapsed(start, stop));
  line_text(&out, "\n");
  line_flush(&out);

  for (k = 0; k < PETAL_TARGET_N_VECTORS; ++k) {
    const uint32_t *v = petal_target_vectors[k];
    uint32_t *top, sp;
    unpack(v, &t, 1);
    unpack(v + 1, X, 2 * N);
    unpack(v + 1 + 2 * N, Xdot, 2 * N);
    unpack(v + 1 + 4 * N, theta, N);
    unpack(v + 1 + 5 * N, thetadot, N);
    top = paint_stack();
    sp = stack_pointer();
    start = SYST_CVR;
    rc = PETAL_TARGET_CONTROL(t, X, Xdot, theta, thetadot, U);
    stop = SYST_CVR;
    {
      uint32_t used = stack_used(top, sp);
      if (used > worst_stack) worst_stack = used;
    }
    line_text(&out, "U ");
    line_uint(&out, k);
    line_uint(&out, (uint32_t)rc);
    line_uint(&out, elapsed(start, stop));
    line_reals(&out, U, 2 * N);
    line_text(&out, "\n");
    line_flush(&out);
    PETAL_TARGET_SURFACE(t, X, Xdot, s);
    line_text(&out, "S ");
    line_uint(&out, k);
    line_reals(&out, s, 2 * N);
    line_text(&out, "\n");
    line_flush(&out);
  }

  unpack(petal_target_loop, &dt, 1);
  unpack(petal_target_loop + 1, x, NS);
#if PETAL_TARGET_STEPS_PER_PERIOD > 0
  { /* the sampled loop: one control call per period, torque held over its RK4 steps */
    petal_sampling sampling;
    long periods_done = 0;
    sampling.steps_per_period = PETAL_TARGET_STEPS_PER_PERIOD;
    sampling.delay = PETAL_TARGET_DELAY;
    sampling.position_quantum = PETAL_TARGET_QUANTUM;
    sampling.noise = 0;
    rc = petal_simulate_sampled(&PETAL_TARGET_MODEL, dt, &sampling, 0,
                                PETAL_TARGET_LOOP_STEPS / PETAL_TARGET_STEPS_PER_PERIOD, 1, 0, x,
                                work, 0, 0, &periods_done);
    steps_done = periods_done * PETAL_TARGET_STEPS_PER_PERIOD;
  }
#else
  rc = petal_simulate(&PETAL_TARGET_MODEL, dt, 0, PETAL_TARGET_LOOP_STEPS, 1, 0, x, work, 0,
                      &steps_done);
#endif
  line_text(&out, "LOOP ");
  line_uint(&out, (uint32_t)rc);
  line_uint(&out, (uint32_t)steps_done);
  line_reals(&out, x, NS);
  line_text(&out, "\n");
  line_flush(&out);

  line_text(&out, "STACK ");
  line_uint(&out, worst_stack);
  line_text(&out, "\n");
  line_flush(&out);

  line_text(&out, "END\n");
  line_flush(&out);
  return 0;
}
