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
#include "harness_io.h"

#define N PETAL_TARGET_N
#define NS PETAL_TARGET_NS

typedef char petal_real_is_float[sizeof(petal_real) == sizeof(float) ? 1 : -1];

int main(void) {
  petal_real t, X[2 * N], Xdot[2 * N], theta[N], thetadot[N], U[2 * N], s[2 * N];
  petal_real x[NS], work[PETAL_TARGET_WORK], dt;
  petal_line out;
  uint32_t k, worst_stack = 0, start, stop;
  long steps_done = 0;
  int rc;

  petal_line_start(&out);
  petal_line_text(&out, "PETAL-TARGET 1 ");
  petal_line_uint(&out, N);
  petal_line_uint(&out, PETAL_TARGET_N_VECTORS);
  petal_line_text(&out, "\n");
  petal_line_flush(&out);
  petal_ticks_start(&out, PETAL_TARGET_CALIBRATION);

  for (k = 0; k < PETAL_TARGET_N_VECTORS; ++k) {
    const uint32_t *v = petal_target_vectors[k];
    uint32_t *top, sp;
    petal_unpack_floats(v, &t, 1);
    petal_unpack_floats(v + 1, X, 2 * N);
    petal_unpack_floats(v + 1 + 2 * N, Xdot, 2 * N);
    petal_unpack_floats(v + 1 + 4 * N, theta, N);
    petal_unpack_floats(v + 1 + 5 * N, thetadot, N);
    top = petal_paint_stack();
    sp = petal_stack_pointer();
    start = petal_ticks_now();
    rc = PETAL_TARGET_CONTROL(t, X, Xdot, theta, thetadot, U);
    stop = petal_ticks_now();
    {
      uint32_t used = petal_stack_used(top, sp);
      if (used > worst_stack) worst_stack = used;
    }
    petal_line_text(&out, "U ");
    petal_line_uint(&out, k);
    petal_line_uint(&out, (uint32_t)rc);
    petal_line_uint(&out, petal_ticks_elapsed(start, stop));
    petal_line_floats(&out, U, 2 * N);
    petal_line_text(&out, "\n");
    petal_line_flush(&out);
    PETAL_TARGET_SURFACE(t, X, Xdot, s);
    petal_line_text(&out, "S ");
    petal_line_uint(&out, k);
    petal_line_floats(&out, s, 2 * N);
    petal_line_text(&out, "\n");
    petal_line_flush(&out);
  }

  petal_unpack_floats(petal_target_loop, &dt, 1);
  petal_unpack_floats(petal_target_loop + 1, x, NS);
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
  petal_line_text(&out, "LOOP ");
  petal_line_uint(&out, (uint32_t)rc);
  petal_line_uint(&out, (uint32_t)steps_done);
  petal_line_floats(&out, x, NS);
  petal_line_text(&out, "\n");
  petal_line_flush(&out);

  petal_line_text(&out, "STACK ");
  petal_line_uint(&out, worst_stack);
  petal_line_text(&out, "\n");
  petal_line_flush(&out);

  petal_line_text(&out, "END\n");
  petal_line_flush(&out);
  return 0;
}
