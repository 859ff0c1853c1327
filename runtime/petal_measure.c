/* Petal runtime: the measuring closed loop of a sweep run (see petal_measure.h).
 *
 * Steps: petal_rk4_step, exactly as petal_simulate calls it (the control at (x, t_k) of stage
 * one is the sample's commanded torque U_j). Per sample j, with Y = (X, Xdot, theta, thetadot)
 * and P the probe's outputs (s, e, F_pot, dF_pot/dt, tau), the reductions follow the numpy
 * expressions of petal.verification term by term:
 *   trace_l = [max|s|, min|s|, 0.5 sum s*s, max|r|, sqrt(sum r*r), #sign changes, max ||e_2||],
 *   r = e - F_pot / lambda_l,  U_applied = clip(U, -limit, limit),
 *   drift = max_i |P's drift_i| (d_i thetadot_i - (-sin theta_i xdot_i + cos theta_i ydot_i)).
 */
#include <math.h>  /* isfinite, sqrt */

#include "petal_measure.h"

size_t petal_probe_size(const petal_model *m, const petal_probe *p) {
  const size_t comps = (size_t)(2 * m->n_robots);
  return (size_t)(2 * m->n_robots) + (p->potential ? 4 : 2) * comps +
         (size_t)(2 * m->n_robots) * (size_t)p->n_levels + (size_t)m->n_robots + 2 * comps +
         (size_t)(2 * m->n_robots);
}

/* Offset in the probe's column of its first entry whose |max| over the run is a peak:
 * dF_pot/dt with a potential, else the level torques; the peaks run to the column's end. */
static size_t petal_peak_start(const petal_model *m, const petal_probe *p) {
  return (size_t)(p->potential ? 4 : 3) * (size_t)(2 * m->n_robots);   /* U, s, e (, F_pot) */
}

size_t petal_measure_work_size(const petal_model *m, const petal_probe *p) {
  /* stepper, outputs Y (6n), probe (U first), previous signs (2n), applied U now, before,
   * the running |max| of each peak entry of the probe and of each applied and commanded U */
  return petal_work_size(m) + (size_t)(6 * m->n_robots) + petal_probe_size(m, p) +
         (size_t)(6 * m->n_robots) + (petal_probe_size(m, p) - petal_peak_start(m, p)) +
         (size_t)(4 * m->n_robots);
}

/* |v| as numpy's abs (|-0| = +0), without a branch on the sign of a chattering s */
static petal_real petal_abs(petal_real v) { return (petal_real)fabs((double)v); }

static petal_real petal_sign(petal_real v) {
  return (petal_real)((v > 0) - (v < 0));
}

/* Whether an output is non-finite or beyond the limit; no early exit, so that the loop is a
 * few vector compares (a finite limit: NaN and inf fail the comparison too). */
static int petal_bad_outputs(const petal_real Y[], int count, petal_real limit) {
  int i, bad = 0;
  if (!isfinite(limit)) {
    for (i = 0; i < count; ++i) bad |= !isfinite(Y[i]);
    return bad;
  }
  for (i = 0; i < count; ++i) bad |= !(petal_abs(Y[i]) <= limit);
  return bad;
}

static void petal_copy_reals(petal_real *dst, const petal_real *src, size_t count) {
  size_t i;
  for (i = 0; i < count; ++i) dst[i] = src[i];
}

typedef struct {
  petal_real *Y, *U, *P, *sign, *applied, *applied_before;
  petal_real *peak;        /* per peak entry of P: max |P_i| over the samples so far */
  petal_real *U_peak;      /* 2n max |U applied|, then 2n max |U commanded| */
} petal_measure_work;

/* m = max(m, v) as `if (v > m) m = v` (a NaN never wins), without a branch */
static petal_real petal_max(petal_real m, petal_real v) { return v > m ? v : m; }

/* Level l's trace of sample j: cell[f * stride] is its field f (the trace is column-major). */
static void petal_level_trace(const petal_probe *p, int l, int comps, const petal_real P[],
                              petal_real sign[], long j, petal_real cell[], long stride,
                              long last_above[]) {
  const petal_real *s = P + comps, *e = P + 2 * comps, *F = P + 3 * comps;
  const petal_real half = (petal_real)0.5;
  const petal_real band = p->band[l], inv = p->lam[l];
  const int lo = p->first[l], hi = p->first[l + 1];
  const petal_real first = lo < hi ? petal_abs(s[lo]) : 0;
  petal_real smax = first, smin = first, sum_sq = 0, rmax = 0, r_sq = 0, flips = 0;
  petal_real pair_sq = 0;
  int i;
  for (i = lo; i < hi; ++i) {
    const petal_real a = petal_abs(s[i]), sg = petal_sign(s[i]);
    const petal_real r = p->potential ? e[i] - F[i] / inv : e[i];
    const petal_real ra = petal_abs(r);
    smax = petal_max(smax, a);
    smin = a < smin ? a : smin;
    sum_sq += s[i] * s[i];
    rmax = petal_max(rmax, ra);
    r_sq += r * r;
    flips += (petal_real)(j > 0 && sg != sign[i]);   /* + 0 or + 1, exact */
    sign[i] = sg;
    last_above[i] = a > band ? j : last_above[i];
  }
  /* the largest ||e|| of a 2-vector: sqrt is monotone, so the root of the largest square */
  for (i = lo + 1; i < hi; i += 2) {
    const petal_real sq = e[i - 1] * e[i - 1] + e[i] * e[i];
    if (sq > pair_sq) pair_sq = sq;
  }
  cell[0] = smax;
  cell[stride] = smin;
  cell[2 * stride] = half * sum_sq;
  cell[3 * stride] = rmax;
  cell[4 * stride] = (petal_real)sqrt((double)r_sq);
  cell[5 * stride] = flips;
  cell[6 * stride] = (petal_real)sqrt((double)pair_sq);
}

/* The applied torques and, against the previous sample's (j > 0), the largest change of
 * one (cell[0]); cell[stride] = 1 if a wheel is saturated. The peaks of the run are kept per
 * entry (w->peak, w->U_peak: elementwise maxima, a vector loop) and reduced once at the end
 * (petal_finish_peaks): a maximum does not depend on the order it is taken in. */
static void petal_peaks(const petal_model *m, const petal_probe *p, petal_measure_work *w,
                        long j, petal_real cell[], long stride) {
  const int n = m->n_robots;
  const size_t start = petal_peak_start(m, p), count = petal_probe_size(m, p) - start;
  const petal_real *P = w->P + start, *U = w->U, *before = w->applied_before;
  petal_real *peak = w->peak, *applied_peak = w->U_peak, *commanded_peak = w->U_peak + 2 * n;
  petal_real change = 0, saturated = 0;
  size_t e;
  int i;
  for (e = 0; e < count; ++e) peak[e] = petal_max(peak[e], petal_abs(P[e]));
  for (i = 0; i < 2 * n; ++i) {
    petal_real u = U[i];
    if (p->torque_limit) {
      if (u > p->torque_limit[i]) u = p->torque_limit[i];
      if (u < -p->torque_limit[i]) u = -p->torque_limit[i];
    }
    {
      const petal_real a = petal_abs(u), c = petal_abs(U[i]), d = petal_abs(u - before[i]);
      w->applied[i] = u;
      applied_peak[i] = petal_max(applied_peak[i], a);
      commanded_peak[i] = petal_max(commanded_peak[i], c);
      change = j > 0 && d > change ? d : change;   /* sample 0 has no before */
      saturated = c > a ? 1 : saturated;
    }
  }
  cell[0] = change;
  cell[stride] = saturated;
}

static petal_real petal_max_of(const petal_real v[], int lo, int hi) {
  petal_real best = 0;
  int i;
  for (i = lo; i < hi; ++i) best = petal_max(best, v[i]);
  return best;
}

/* The run's peaks from the per-entry maxima: max |dF_pot/dt| (0 without) and max |tau_l| per
 * level, max |U applied|, max |U commanded|, max constraint drift, max |Z|, max |Zdot| per
 * level and max |tau_drift| (the column's layout: petal_measure.h). */
static void petal_finish_peaks(const petal_model *m, const petal_probe *p,
                               const petal_measure_work *w, petal_measures *o) {
  const int n = m->n_robots, comps = 2 * n, L = p->n_levels;
  const petal_real *rate = w->peak, *tau = w->peak + (p->potential ? comps : 0);
  const petal_real *drift = tau + L * 2 * n, *Z = drift + n, *Zdot = Z + comps;
  const petal_real *tau_drift = Zdot + comps;
  int l;
  for (l = 0; l < L; ++l) {
    o->level_peaks[2 * l] = p->potential ? petal_max_of(rate, p->first[l], p->first[l + 1]) : 0;
    o->level_peaks[2 * l + 1] = petal_max_of(tau + l * 2 * n, 0, 2 * n);
    o->scale_peaks[2 * l] = petal_max_of(Z, p->first[l], p->first[l + 1]);
    o->scale_peaks[2 * l + 1] = petal_max_of(Zdot, p->first[l], p->first[l + 1]);
  }
  o->scale_peaks[2 * L] = petal_max_of(tau_drift, 0, comps);
  o->peaks[0] = petal_max_of(w->U_peak, 0, 2 * n);
  o->peaks[1] = petal_max_of(w->U_peak + 2 * n, 0, 2 * n);
  o->peaks[2] = petal_max_of(drift, 0, n);
}

static void petal_pairs(int n, const petal_real X[], long j, petal_measures *o) {
  petal_real *pair_min = o->pair_min;
  long *pair_at = o->pair_at;
  int a, b;
  for (a = 0; a < n; ++a) {
    const petal_real xa = X[2 * a], ya = X[2 * a + 1];
    for (b = a + 1; b < n; ++b) {
      const petal_real dx = X[2 * b] - xa, dy = X[2 * b + 1] - ya;
      const petal_real d2 = dx * dx + dy * dy;
      const int closer = j == 0 || d2 < pair_min[a * n + b];   /* selects, no branch */
      pair_min[a * n + b] = closer ? d2 : pair_min[a * n + b];
      pair_at[a * n + b] = closer ? j : pair_at[a * n + b];
    }
  }
}

static void petal_sample(const petal_model *m, const petal_probe *p, long j, int last,
                         petal_measure_work *w, petal_measures *o) {
  const int n = m->n_robots, comps = 2 * n, width = PETAL_TRACE_WIDTH(p->n_levels);
  const long stride = o->trace_rows;
  petal_real *cell = o->trace + j, *swap;
  int l;
  for (l = 0; l < p->n_levels; ++l) {
    petal_level_trace(p, l, comps, w->P, w->sign, j, cell + PETAL_TRACE_PER_LEVEL * l * stride,
                      stride, o->last_above);
  }
  petal_peaks(m, p, w, j, cell + (width - 2) * stride, stride);
  swap = w->applied_before;
  w->applied_before = w->applied;
  w->applied = swap;
  petal_pairs(n, w->Y, j, o);
  if (j == 0) {
    petal_copy_reals(o->probe_first, w->P, petal_probe_size(m, p));
    petal_copy_reals(o->outputs_first, w->Y, (size_t)(6 * n));
  }
  if (j == o->mid_sample) petal_copy_reals(o->outputs_mid, w->Y, (size_t)(6 * n));
  if (last) {
    petal_finish_peaks(m, p, w, o);
    petal_copy_reals(o->probe_last, w->P, petal_probe_size(m, p));
    petal_copy_reals(o->outputs_last, w->Y, (size_t)(6 * n));
  }
  o->samples = j + 1;
}

/* The probe at the outputs Y of x at t: P, U = P's first 2n (the controller's torque) and
 * k1 = rhs(x, U). Refuses what the generated controller refuses (and a diverged state). */
static int petal_probe_at(const petal_model *m, const petal_probe *p, petal_real t,
                          const petal_real x[], petal_measure_work *w, petal_real k1[]) {
  const int n = m->n_robots;
  int i;
  p->probe(t, x, w->Y, w->P, k1);
  if (petal_bad_outputs(w->Y, 6 * n, p->divergence_limit)) return PETAL_MEASURE_DIVERGED;
  {
    int finite = 1;
    for (i = 0; i < 2 * n; ++i) finite &= isfinite(w->P[i]) != 0;
    if (!finite) return PETAL_ERR_NONFINITE_OUTPUT;
  }
  w->U = w->P;
  return PETAL_OK;
}

int petal_measure(const petal_model *m, const petal_probe *p, petal_real dt, long n_steps,
                  long record_every, petal_real x[], petal_real work[], petal_measures *o) {
  petal_measure_work w;
  petal_real *k1;   /* stage one's derivative, written by the probe */
  long k, j = 0;
  int n, i, rc;
  if (!m || !p || !x || !work || !o || !p->probe || p->n_levels < 1 || !p->first ||
      !p->band || !p->lam || n_steps < 1 || record_every < 1 ||
      !(dt > 0) || !o->trace || !o->probe_first || !o->probe_last || !o->outputs_first ||
      !o->outputs_last || !o->outputs_mid || !o->level_peaks || !o->peaks ||
      !o->scale_peaks || !o->pair_min || !o->pair_at ||
      !o->last_above || o->trace_rows < (n_steps + record_every - 1) / record_every + 1 ||
      p->first[0] != 0 || p->first[p->n_levels] != 2 * m->n_robots) {
    return PETAL_ERR_ARGUMENT;
  }
  n = m->n_robots;
  k1 = work + 8 * n;
  w.Y = work + petal_work_size(m);
  w.P = w.Y + 6 * n;
  w.U = w.P;
  w.sign = w.P + petal_probe_size(m, p);
  w.applied = w.sign + 2 * n;
  w.applied_before = w.applied + 2 * n;
  w.peak = w.applied_before + 2 * n;
  w.U_peak = w.peak + (petal_probe_size(m, p) - petal_peak_start(m, p));
  for (i = 0; i < 2 * n; ++i) o->last_above[i] = -1;
  for (i = 0; i < 2 * p->n_levels; ++i) o->level_peaks[i] = 0;
  for (i = 0; i < 3; ++i) o->peaks[i] = 0;
  for (i = 0; i < 2 * p->n_levels + 1; ++i) o->scale_peaks[i] = 0;
  for (i = 0; i < (int)(petal_probe_size(m, p) - petal_peak_start(m, p)); ++i) w.peak[i] = 0;
  for (i = 0; i < 4 * n; ++i) w.U_peak[i] = 0;
  o->samples = 0;
  for (k = 0; k < n_steps; ++k) {
    if (k % record_every == 0) {
      rc = petal_probe_at(m, p, dt * (petal_real)k, x, &w, k1);
      if (rc != PETAL_OK) return rc;
      rc = petal_rk4_after_first_stage(m, dt, k, x, work);
      if (rc != PETAL_OK) return rc;
      petal_sample(m, p, j++, 0, &w, o);
    } else {
      rc = petal_rk4_step(m, dt, k, x, work, 0);
      if (rc != PETAL_OK) return rc;
    }
  }
  rc = petal_probe_at(m, p, dt * (petal_real)n_steps, x, &w, k1);
  if (rc != PETAL_OK) return rc;
  petal_sample(m, p, j, 1, &w, o);
  return PETAL_OK;
}
