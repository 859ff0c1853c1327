/* Petal runtime ABI: the closed-loop stepper that generated models link against.
 *
 * A generated design provides `const petal_model <prefix>_model` (in <prefix>_model.c).
 * Build the runtime with the real type of the generated code: -DPETAL_REAL=float or double,
 * or, without it, from the petal_config.h that `petal generate` writes next to the code
 * (the folder's precision). That petal_config.h also renames the functions below to
 * <prefix>_petal_*, so that the runtimes of two generated folders link into one program;
 * the names used here then stand for the folder's own. No heap, no mutable static state:
 * every buffer is the caller's.
 */
#ifndef PETAL_H
#define PETAL_H

#include <stddef.h>

#ifndef PETAL_REAL
#include "petal_config.h"
#endif
typedef PETAL_REAL petal_real;

#define PETAL_OK 0
#define PETAL_ERR_NONFINITE 1  /* the controller saw a NaN/inf input; stepping stopped */
#define PETAL_ERR_ARGUMENT 2   /* a NULL buffer, n_steps < 0, record_every < 1, dt <= 0,
                                  steps_per_period < 1, delay < 0 */
#define PETAL_ERR_NONFINITE_OUTPUT 3  /* finite inputs gave a non-finite torque; stopped */

typedef int (*petal_control_fn)(petal_real t, const petal_real X[], const petal_real Xdot[],
                                const petal_real theta[], const petal_real thetadot[],
                                petal_real U[]);
typedef void (*petal_output_fn)(const petal_real x[], petal_real X[], petal_real Xdot[],
                                petal_real theta[], petal_real thetadot[]);
typedef void (*petal_rhs_fn)(const petal_real x[], const petal_real U[], petal_real xdot[]);
/* One fused stage: Y = [X, Xdot, theta, thetadot] = output(x) (6n), U = control(t, Y) and
 * xdot = rhs(x, U), the same arithmetic as the three calls, with control's return codes (U and
 * xdot are written only with PETAL_OK). Host builds link one (petal.codegen.stage); may be NULL. */
typedef int (*petal_stage_fn)(petal_real t, const petal_real x[], petal_real Y[],
                              petal_real U[], petal_real xdot[]);

typedef struct {
  int n_robots;  /* n */
  int n_states;  /* size of the integrated state x */
  petal_control_fn control;
  petal_output_fn output;
  petal_rhs_fn rhs;
  petal_stage_fn stage;  /* NULL: the stepper calls output, control and rhs */
} petal_model;

/* One RK4 step after its first stage, written once for every loop of the runtime (the closed
 * loop and the plant with the torque held in petal_stepper.c, the measuring loop in
 * petal_measure.c) and term by term the arithmetic of petal.simulation.rk4.rk4_update:
 *   k2 = f(x + (dt/2) k1, t + dt/2), k3 = f(x + (dt/2) k2, t + dt/2), k4 = f(x + dt k3, t + dt),
 *   x+ = x + (dt/6) (((k1 + 2 k2) + 2 k3) + k4)
 * over `count` reals. field(context, t, xs, k) writes the derivative at (xs, t) into k and
 * returns PETAL_OK, or an error code that ends the step there (x is then left as it was). */
typedef int (*petal_field_fn)(void *context, petal_real t, const petal_real xs[],
                              petal_real k[]);
static inline int petal_rk4_rest(petal_field_fn field, void *context, petal_real dt,
                                 petal_real t, int count, petal_real x[],
                                 const petal_real *restrict k1, petal_real *restrict k2,
                                 petal_real *restrict k3, petal_real *restrict k4,
                                 petal_real *restrict xs) {
  const petal_real half = dt / 2, sixth = dt / 6, two = 2;
  int i, rc;
  for (i = 0; i < count; ++i) xs[i] = x[i] + half * k1[i];
  rc = field(context, t + half, xs, k2);
  if (rc != PETAL_OK) return rc;
  for (i = 0; i < count; ++i) xs[i] = x[i] + half * k2[i];
  rc = field(context, t + half, xs, k3);
  if (rc != PETAL_OK) return rc;
  for (i = 0; i < count; ++i) xs[i] = x[i] + dt * k3[i];
  rc = field(context, t + dt, xs, k4);
  if (rc != PETAL_OK) return rc;
  for (i = 0; i < count; ++i) x[i] = x[i] + sixth * (((k1[i] + two * k2[i]) + two * k3[i]) + k4[i]);
  return PETAL_OK;
}

/* Number of petal_real the stepper needs in `work`. */
size_t petal_work_size(const petal_model *model);

/* Records of a run; any pointer may be NULL. Each holds n_records rows of
 * X, Xdot, U (2n each), theta, thetadot (n each), row-major. */
typedef struct {
  petal_real *X, *Xdot, *theta, *thetadot, *U;
} petal_records;

/* Advance x by n_steps fixed RK4 steps of size dt from step index k0 (time t_k = k dt),
 * recording the outputs and the control at every step k with (k - k0_rec) % record_every == 0,
 * where rows are counted from record_offset. Returns PETAL_OK or an error code; on error, x
 * holds the state at the failing step and *steps_done how many steps completed. */
int petal_simulate(const petal_model *model, petal_real dt, long k0, long n_steps,
                   long record_every, long record_phase, petal_real x[], petal_real work[],
                   const petal_records *records, long *steps_done);

/* One RK4 step at step index k; U receives the control at (x, t_k). */
int petal_rk4_step(const petal_model *model, petal_real dt, long k, petal_real x[],
                   petal_real work[], petal_real outputs_U[]);

/* Sampled-data closed loop (docs/c-abi.md, "The runtime"): the controller runs once per
 * control period T = steps_per_period * dt, at t_j = j T, on the measurement
 * y_{max(j - delay, 0)}; its torque is held (zero-order hold) over the period's
 * steps_per_period RK4 steps of the plant.
 * The measurement of period j is y_j = [q(X + nX), Xdot + nXd, theta + nth, thetadot + nthd]
 * with the additive errors n of row j of `noise` (6n per row, in that order; NULL: none) and
 * q(v) = quantum * floor(v / quantum + 1/2) (quantum 0: none). */
typedef struct {
  long steps_per_period;          /* m = T / dt >= 1 */
  long delay;                     /* whole periods of measurement delay, >= 0 */
  petal_real position_quantum;    /* > 0 rounds measured positions; 0 leaves them */
  const petal_real *noise;        /* rows of 6n errors from period j0 on, or NULL */
} petal_sampling;

/* Number of petal_real petal_simulate_sampled needs in `work` (the stepper's, a ring of
 * delay + 1 measurements and the held torque). Keep `work` between calls of one run. */
size_t petal_sampled_work_size(const petal_model *model, long delay);

/* Advance x by n_periods control periods from period index j0 (j0 = 0 starts a run; later
 * calls continue it with the same work). Records as petal_simulate, counted in RK4 steps of
 * this call (U: the held torque); U_samples (may be NULL) receives the controller's torque of
 * every period (n_periods rows of 2n). On error *periods_done periods completed. */
int petal_simulate_sampled(const petal_model *model, petal_real dt, const petal_sampling *s,
                           long j0, long n_periods, long record_every, long record_phase,
                           petal_real x[], petal_real work[], const petal_records *records,
                           petal_real U_samples[], long *periods_done);

/* One RK4 step of the plant alone with the torque U held. */
void petal_rk4_held(const petal_model *model, petal_real dt, const petal_real U[],
                    petal_real x[], petal_real work[]);

#endif /* PETAL_H */
