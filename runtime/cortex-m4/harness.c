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
 * closed loop is the sampled one (petal_simulate_sampled).
 * With PETAL_TARGET_V_LEN > 0 (super-twisting, docs/c-abi.md) each vector ends with the
 * integral state v the call reads, "V k bits..." reports the v_{j+1} it wrote, and the closed
 * loop carries v from call to call as a firmware's main loop does (carried_control).
 * With PETAL_TARGET_ESTIMATOR > 0 (velocities estimated from positions) the closed loop's
 * controller reads, in place of the measured rates, the estimator's, stepped once per period
 * on the measured positions and headings it sees (estimated_rates): the generated
 * differentiator of each robot (1) or the difference quotient (2), the caller keeping the
 * state. The differentiator's own test rows (one robot's z0, z1 and measurement each) are
 * stepped once each: "D k rc ticks bits..." (its z0, z1 after the step), then "DSTACK bytes". */
#include <stdint.h>

#include "petal.h"
#include "petal_target.h"
#include "harness_io.h"

#define N PETAL_TARGET_N
#define NS PETAL_TARGET_NS

typedef char petal_real_is_float[sizeof(petal_real) == sizeof(float) ? 1 : -1];

#define CARRIED (PETAL_TARGET_V_LEN > 0 || PETAL_TARGET_ESTIMATOR > 0)

#if PETAL_TARGET_V_LEN > 0
/* The runtime's steppers carry no controller state (the model's control is the generated
 * P_loop_control, which refuses): the harness is the caller that owns v, zeroed before the
 * first call and passed to every period's call, each reading v_j and leaving v_{j+1}. */
static petal_real carried_v[PETAL_TARGET_V_LEN];
#define CARRIED_CALL(t, X, Xdot, theta, thetadot, U) \
  PETAL_TARGET_CONTROL(t, X, Xdot, theta, thetadot, carried_v, U)
#else
#define CARRIED_CALL PETAL_TARGET_CONTROL
#endif

#if PETAL_TARGET_ESTIMATOR > 0
/* The estimator's state, the caller's too (the runtime's stepper measures rates): started on
 * the first measurement the loop's controller sees, then stepped once per period on each. */
#if PETAL_TARGET_ESTIMATOR == 1
static PETAL_TARGET_DIFFERENTIATOR carried_estimator[N];
#else
static petal_real carried_previous[3 * N];   /* p_{j-1}: the quotient's state */
#endif
static int estimator_started;

/* [Xdot, thetadot] estimated from the positions X and headings theta seen this period. */
static int estimated_rates(const petal_real X[], const petal_real theta[], petal_real rates[],
                           petal_real heading_rates[]) {
  int i, rc = PETAL_OK;
  for (i = 0; i < N; ++i) {
    const petal_real pose[3] = {X[2 * i], X[2 * i + 1], theta[i]};
    petal_real velocity[3];
#if PETAL_TARGET_ESTIMATOR == 1
    if (!estimator_started) rc = PETAL_TARGET_DIFFERENTIATOR_INIT(&carried_estimator[i], pose);
    if (rc == PETAL_OK) {
      rc = PETAL_TARGET_DIFFERENTIATOR_STEP(&carried_estimator[i], pose, PETAL_TARGET_PERIOD,
                                            velocity);
    }
    if (rc != PETAL_OK) return rc;
#else
    int c;
    for (c = 0; c < 3; ++c) {
      petal_real *previous = &carried_previous[3 * i + c];
      if (!estimator_started) *previous = pose[c];
      velocity[c] = (pose[c] - *previous) / PETAL_TARGET_PERIOD;
      *previous = pose[c];
    }
#endif
    rates[2 * i] = velocity[0];
    rates[2 * i + 1] = velocity[1];
    heading_rates[i] = velocity[2];
  }
  estimator_started = 1;
  return rc;
}
#endif

#if CARRIED
/* The loop's control: the caller's state carried around the generated call. */
static int carried_control(petal_real t, const petal_real X[], const petal_real Xdot[],
                           const petal_real theta[], const petal_real thetadot[],
                           petal_real U[]) {
#if PETAL_TARGET_ESTIMATOR > 0
  petal_real rates[2 * N], heading_rates[N];
  int rc = estimated_rates(X, theta, rates, heading_rates);
  if (rc != PETAL_OK) return rc;
  Xdot = rates;
  thetadot = heading_rates;
#endif
  return CARRIED_CALL(t, X, Xdot, theta, thetadot, U);
}

#define LOOP_MODEL (&carried_model) /* main's copy of the model, with carried_control */
#else
#define LOOP_MODEL (&PETAL_TARGET_MODEL)
#endif

#if PETAL_TARGET_N_ESTIMATOR > 0
/* Each test row through one robot's differentiator step: "D k rc ticks z0 z1" (after the
 * step), then the step's stack high-water mark. */
static void differentiator_rows(petal_line *out) {
  uint32_t k, worst = 0, start, stop;
  for (k = 0; k < PETAL_TARGET_N_ESTIMATOR; ++k) {
    const uint32_t *row = petal_target_estimator[k];
    PETAL_TARGET_DIFFERENTIATOR state;
    petal_real p[3], velocity[3];
    uint32_t *top, sp, used;
    int rc;
    petal_unpack_floats(row, state.z0, 3);
    petal_unpack_floats(row + 3, state.z1, 3);
    petal_unpack_floats(row + 6, p, 3);
    top = petal_paint_stack();
    sp = petal_stack_pointer();
    start = petal_ticks_now();
    rc = PETAL_TARGET_DIFFERENTIATOR_STEP(&state, p, PETAL_TARGET_PERIOD, velocity);
    stop = petal_ticks_now();
    used = petal_stack_used(top, sp);
    if (used > worst) worst = used;
    petal_line_text(out, "D ");
    petal_line_uint(out, k);
    petal_line_uint(out, (uint32_t)rc);
    petal_line_uint(out, petal_ticks_elapsed(start, stop));
    petal_line_floats(out, state.z0, 3);
    petal_line_floats(out, state.z1, 3);
    petal_line_text(out, "\n");
    petal_line_flush(out);
  }
  petal_line_text(out, "DSTACK ");
  petal_line_uint(out, worst);
  petal_line_text(out, "\n");
  petal_line_flush(out);
}
#endif

int main(void) {
  petal_real t, X[2 * N], Xdot[2 * N], theta[N], thetadot[N], U[2 * N], s[2 * N];
  petal_real x[NS], work[PETAL_TARGET_WORK], dt;
#if CARRIED
  petal_model carried_model = PETAL_TARGET_MODEL;
#endif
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
#if PETAL_TARGET_V_LEN > 0
    petal_unpack_floats(v + 1 + 6 * N, carried_v, PETAL_TARGET_V_LEN);
#endif
    top = petal_paint_stack();
    sp = petal_stack_pointer();
    start = petal_ticks_now();
#if PETAL_TARGET_V_LEN > 0
    rc = PETAL_TARGET_CONTROL(t, X, Xdot, theta, thetadot, carried_v, U);
#else
    rc = PETAL_TARGET_CONTROL(t, X, Xdot, theta, thetadot, U);
#endif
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
#if PETAL_TARGET_V_LEN > 0
    petal_line_text(&out, "V ");
    petal_line_uint(&out, k);
    petal_line_floats(&out, carried_v, PETAL_TARGET_V_LEN);
    petal_line_text(&out, "\n");
    petal_line_flush(&out);
#endif
  }

#if PETAL_TARGET_N_ESTIMATOR > 0
  differentiator_rows(&out);
#endif

#if PETAL_TARGET_V_LEN > 0
  for (k = 0; k < PETAL_TARGET_V_LEN; ++k) carried_v[k] = 0;
#endif
#if CARRIED
  carried_model.control = carried_control;
  carried_model.stage = 0;
#endif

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
    rc = petal_simulate_sampled(LOOP_MODEL, dt, &sampling, 0,
                                PETAL_TARGET_LOOP_STEPS / PETAL_TARGET_STEPS_PER_PERIOD, 1, 0, x,
                                work, 0, 0, &periods_done);
    steps_done = periods_done * PETAL_TARGET_STEPS_PER_PERIOD;
  }
#else
  rc = petal_simulate(LOOP_MODEL, dt, 0, PETAL_TARGET_LOOP_STEPS, 1, 0, x, work, 0,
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
