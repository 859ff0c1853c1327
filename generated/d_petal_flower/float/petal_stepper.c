/* Petal runtime: closed-loop fixed-step RK4 (plant + controller), shared by the host library
 * and the embedded build. The step is petal_rk4_rest of petal.h after its first stage, the
 * arithmetic of petal.simulation.rk4.rk4_update term by term:
 *   k1 = f(x, t), k2 = f(x + (dt/2) k1, t + dt/2), k3 = f(x + (dt/2) k2, t + dt/2),
 *   k4 = f(x + dt k3, t + dt),  x+ = x + (dt/6) (((k1 + 2 k2) + 2 k3) + k4),  t = k dt,
 * so that a double build reproduces the Python (CasADi) backend bit for bit.
 * petal_simulate_sampled is the sampled-data loop of petal.simulation.sampled (one control
 * call per period, torque held over the period's RK4 steps), with the same arithmetic. */
#include "petal.h"

size_t petal_work_size(const petal_model *m) {
  /* X, Xdot (2n each), theta, thetadot (n each), U (2n), 4 stages + 1 trial state */
  return (size_t)(8 * m->n_robots + 5 * m->n_states);
}

static int petal_field(const petal_model *m, petal_real t, const petal_real x[],
                       petal_real work[], petal_real U[], petal_real xdot[]) {
  const int n = m->n_robots;
  petal_real *X = work, *Xdot = work + 2 * n, *theta = work + 4 * n, *thetadot = work + 5 * n;
  int rc;
  if (m->stage) return m->stage(t, x, X, U, xdot);   /* X, Xdot, theta, thetadot: 6n */
  m->output(x, X, Xdot, theta, thetadot);
  rc = m->control(t, X, Xdot, theta, thetadot, U);
  if (rc != PETAL_OK) return rc;
  m->rhs(x, U, xdot);
  return PETAL_OK;
}

static void petal_copy(petal_real *dst, const petal_real *src, int count) {
  int i;
  for (i = 0; i < count; ++i) dst[i] = src[i];
}

/* Row `row` of rec: the outputs (X, Xdot, theta, thetadot) that work's first 6n hold. */
static void petal_record_outputs(int n, const petal_real work[], const petal_records *rec,
                                 long row) {
  if (rec->X) petal_copy(rec->X + row * 2 * n, work, 2 * n);
  if (rec->Xdot) petal_copy(rec->Xdot + row * 2 * n, work + 2 * n, 2 * n);
  if (rec->theta) petal_copy(rec->theta + row * n, work + 4 * n, n);
  if (rec->thetadot) petal_copy(rec->thetadot + row * n, work + 5 * n, n);
}

/* The closed loop's field at stages two to four (petal_rk4_rest): the model's, its outputs
 * into the work, its control into work's U. */
typedef struct {
  const petal_model *m;
  petal_real *work;
} petal_closed_loop;

static int petal_closed_loop_field(void *context, petal_real t, const petal_real xs[],
                                   petal_real k[]) {
  const petal_closed_loop *c = (const petal_closed_loop *)context;
  return petal_field(c->m, t, xs, c->work, c->work + 6 * c->m->n_robots, k);
}

/* petal_rk4_step; with rec, row `row` gets the outputs at (x, t_k) that stage one computed. */
static int petal_step(const petal_model *m, petal_real dt, long k, petal_real x[],
                      petal_real work[], petal_real U_out[], const petal_records *rec,
                      long row) {
  const int n = m->n_robots, ns = m->n_states;
  petal_real *U = work + 6 * n;
  petal_real *k1 = work + 8 * n, *k2 = k1 + ns, *k3 = k2 + ns, *k4 = k3 + ns, *xs = k4 + ns;
  const petal_real t = dt * (petal_real)k;
  petal_closed_loop loop;
  int rc;
  /* stage 1 writes the control at (x, t) into U_out, which may alias work's U */
  rc = petal_field(m, t, x, work, U_out ? U_out : U, k1);
  if (rc != PETAL_OK) return rc;
  if (rec) petal_record_outputs(n, work, rec, row);
  loop.m = m;
  loop.work = work;
  return petal_rk4_rest(petal_closed_loop_field, &loop, dt, t, ns, x, k1, k2, k3, k4, xs);
}

int petal_rk4_step(const petal_model *m, petal_real dt, long k, petal_real x[],
                   petal_real work[], petal_real U_out[]) {
  return petal_step(m, dt, k, x, work, U_out, 0, 0);
}

int petal_simulate(const petal_model *m, petal_real dt, long k0, long n_steps,
                   long record_every, long record_phase, petal_real x[], petal_real work[],
                   const petal_records *rec, long *steps_done) {
  long j, row = 0;
  int n;
  if (!m || !x || !work || n_steps < 0 || record_every < 1 || record_phase < 0 || !(dt > 0)) {
    return PETAL_ERR_ARGUMENT;
  }
  n = m->n_robots;
  if (steps_done) *steps_done = 0;
  for (j = 0; j < n_steps; ++j) {
    petal_real *U = work + 6 * n;
    const int record = rec && j >= record_phase && (j - record_phase) % record_every == 0;
    int rc;
    /* the outputs and the control at (x, t_k) are stage one's, straight to their record (a
     * failed step's row is not counted); stages 2-4 reuse work's U */
    rc = petal_step(m, dt, k0 + j, x, work, record && rec->U ? rec->U + row * 2 * n : U,
                    record ? rec : 0, row);
    if (rc != PETAL_OK) return rc;
    if (record) ++row;
    if (steps_done) *steps_done = j + 1;
  }
  return PETAL_OK;
}

/* The plant's field with the torque held (petal_rk4_rest): the model's rhs at U. */
typedef struct {
  const petal_model *m;
  const petal_real *U;
} petal_held_plant;

static int petal_held_field(void *context, petal_real t, const petal_real xs[],
                            petal_real k[]) {
  const petal_held_plant *h = (const petal_held_plant *)context;
  (void)t;
  h->m->rhs(xs, h->U, k);
  return PETAL_OK;
}

void petal_rk4_held(const petal_model *m, petal_real dt, const petal_real U[], petal_real x[],
                    petal_real work[]) {
  const int n = m->n_robots, ns = m->n_states;
  petal_real *k1 = work + 8 * n, *k2 = k1 + ns, *k3 = k2 + ns, *k4 = k3 + ns, *xs = k4 + ns;
  petal_held_plant held;
  held.m = m;
  held.U = U;
  m->rhs(x, U, k1);
  (void)petal_rk4_rest(petal_held_field, &held, dt, 0, ns, x, k1, k2, k3, k4, xs);
}

size_t petal_sampled_work_size(const petal_model *m, long delay) {
  if (delay < 0) delay = 0;
  return petal_work_size(m) + (size_t)(6 * m->n_robots) * (size_t)(delay + 1) +
         (size_t)(2 * m->n_robots);
}

/* floor without libm (|v| < LONG_MAX), as C's floor for the values met here */
static petal_real petal_floor(petal_real v) {
  const petal_real r = (petal_real)(long)v;
  return r > v ? r - 1 : r;
}

static void petal_measure(const petal_model *m, const petal_sampling *s, long row,
                          const petal_real out[], petal_real y[]) {
  const int n = m->n_robots;
  const petal_real *noise = s->noise ? s->noise + row * 6 * n : 0;
  const petal_real half = (petal_real)0.5;
  int i;
  for (i = 0; i < 6 * n; ++i) y[i] = noise ? out[i] + noise[i] : out[i];
  if (s->position_quantum > 0) {
    for (i = 0; i < 2 * n; ++i) {
      y[i] = petal_floor(y[i] / s->position_quantum + half) * s->position_quantum;
    }
  }
}

int petal_simulate_sampled(const petal_model *m, petal_real dt, const petal_sampling *s,
                           long j0, long n_periods, long record_every, long record_phase,
                           petal_real x[], petal_real work[], const petal_records *rec,
                           petal_real U_samples[], long *periods_done) {
  long j, i, row = 0, local = 0, ring, msteps;
  int n, ny;
  petal_real *out, *ring_base, *U;
  if (!m || !s || !x || !work || j0 < 0 || n_periods < 0 || record_every < 1 ||
      record_phase < 0 || !(dt > 0) || s->steps_per_period < 1 || s->delay < 0) {
    return PETAL_ERR_ARGUMENT;
  }
  n = m->n_robots;
  ny = 6 * n;
  msteps = s->steps_per_period;
  ring = s->delay + 1;
  out = work; /* X, Xdot, theta, thetadot: the first 6n of the stepper's work */
  ring_base = work + petal_work_size(m);
  U = ring_base + ring * ny;
  if (periods_done) *periods_done = 0;
  for (j = 0; j < n_periods; ++j) {
    const long jj = j0 + j, seen = jj > s->delay ? jj - s->delay : 0;
    petal_real *y = ring_base + (jj % ring) * ny;
    const petal_real *used = ring_base + (seen % ring) * ny;
    int rc;
    m->output(x, out, out + 2 * n, out + 4 * n, out + 5 * n);
    petal_measure(m, s, j, out, y);
    rc = m->control(dt * (petal_real)(jj * msteps), used, used + 2 * n, used + 4 * n,
                    used + 5 * n, U);
    if (rc != PETAL_OK) return rc;
    if (U_samples) petal_copy(U_samples + j * 2 * n, U, 2 * n);
    for (i = 0; i < msteps; ++i, ++local) {
      if (rec && local >= record_phase && (local - record_phase) % record_every == 0) {
        m->output(x, out, out + 2 * n, out + 4 * n, out + 5 * n);
        if (rec->X) petal_copy(rec->X + row * 2 * n, out, 2 * n);
        if (rec->Xdot) petal_copy(rec->Xdot + row * 2 * n, out + 2 * n, 2 * n);
        if (rec->theta) petal_copy(rec->theta + row * n, out + 4 * n, n);
        if (rec->thetadot) petal_copy(rec->thetadot + row * n, out + 5 * n, n);
        if (rec->U) petal_copy(rec->U + row * 2 * n, U, 2 * n);
        ++row;
      }
      petal_rk4_held(m, dt, U, x, work);
    }
    if (periods_done) *periods_done = j + 1;
  }
  return PETAL_OK;
}
