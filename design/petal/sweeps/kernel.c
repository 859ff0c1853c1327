/* Petal sweep kernel: one closed-loop run of a design with the figures `petal verify` reports
 * measured while integrating (no recorded samples). Generated per design by
 * petal.sweeps.kernel, which fills in the @...@ fields; the RK4 arithmetic is that of
 * runtime/petal_stepper.c (and so of petal.simulate), the plant parameters P are an input.
 *
 * Per level l (deepest first), with sample index k and time t_k:
 *   reach:    the last k with max_i |s_i| > band_l (the level reaches at sample last + 1);
 *   envelope: running max of V - (sqrt V0 - K t / sqrt 2)_+^2 (and of the slack-shifted form),
 *             latched at the reaching sample; sign flips of s, latched the same way;
 *   settling: the last k with ||e||_inf > tol max(1, ||e(0)||_inf) (e - F_pot/lambda with a
 *             potential);
 *   decay:    least squares of ln ||e||_2 over the first contiguous stretch after reaching
 *             where ||e||_2 > floor (restarted whenever the reaching sample moves);
 *   torque, potential rate, and the potential report's error norms.
 */
#include <math.h>

#define NR @NR@            /* robots */
#define NS @NS@            /* integrated states */
#define NZ (2 * NR)        /* components of Z */
#define NL @NL@            /* levels */
#define HAS_POTENTIAL @HAS_POTENTIAL@

static const int level_lo[NL] = {@LEVEL_LO@};
static const int level_hi[NL] = {@LEVEL_HI@};

static void stage(double t, const double x[], const double P[], double xdot[]) {
  const double t_in[1] = {t};
@STAGE_BODY@
}

static void sample(double t, const double x[], const double P[], double xdot[], double U[],
                   double X[], double e[], double s[], double fpot[], double fpotd[],
                   double tau[], double drift[]) {
  const double t_in[1] = {t};
@SAMPLE_BODY@
}

/* Layout of out[] (kept in step with petal.sweeps.kernel). */
#define G_SAMPLES 0
#define G_DMIN 1
#define G_PAIR_I 2
#define G_PAIR_J 3
#define G_K_CLOSE 4
#define G_PEAK 5
#define G_DRIFT 6
#define G_STATUS 7
#define G_STEP 8
#define N_GLOBAL 16
enum { L_LAST_ABOVE, L_VIOL_AT, L_SLACK_AT, L_FLIPS_AT, L_FLIPS, L_VIOL, L_SLACK, L_SETTLE_LAST,
       L_DEC_TOTAL, L_DEC_N, L_DEC_T0, L_DEC_T1, L_DEC_SLOPE, L_TORQUE, L_RATE, L_VEC_MAX,
       L_VEC_CLOSE, L_E_FINAL, L_FPOT_FINAL, N_LEVEL };
enum { M_BAND, M_FLOOR, M_TOL, M_SHIFT, M_KENV, M_LAMBDA, N_LIMIT };

typedef struct {
  long last_above[NL], settle_last[NL], flips[NL], flips_at[NL];
  double viol[NL], slack[NL], viol_at[NL], slack_at[NL], settle_limit[NL], sqrt_v0[NL];
  int dec_state[NL];  /* 0 not started, 1 open, 2 closed */
  long dec_total[NL], dec_n[NL];
  double dec_mt[NL], dec_my[NL], dec_ctt[NL], dec_cty[NL], dec_t0[NL], dec_t1[NL];
  double torque[NL], rate[NL], vec_max[NL], vec_close[NL], e_final[NL], fpot_final[NL];
  long comp_last[NZ];
  double s0[NZ], sign_prev[NZ];
  double dmin2, peak, drift;
  long pair_i, pair_j, k_close;
} tracker;

static double sgn(double v) { return v < 0 ? -1.0 : (v > 0 ? 1.0 : v); }

static void decay_reset(tracker *m, int l) {
  m->dec_state[l] = 0;
  m->dec_total[l] = m->dec_n[l] = 0;
  m->dec_mt[l] = m->dec_my[l] = m->dec_ctt[l] = m->dec_cty[l] = 0.0;
}

static void decay_add(tracker *m, int l, double t, double norm, double floor_) {
  if (!(norm > floor_)) {
    if (m->dec_state[l] == 1) m->dec_state[l] = 2;
    return;
  }
  m->dec_total[l] += 1;
  if (m->dec_state[l] == 2) return;
  if (m->dec_state[l] == 0) {
    m->dec_state[l] = 1;
    m->dec_t0[l] = t;
  }
  {  /* Welford's update of the means and co-moments of (t, ln norm) */
    const double y = log(norm);
    const double n = (double)(++m->dec_n[l]);
    const double dt_ = t - m->dec_mt[l], dy = y - m->dec_my[l];
    m->dec_mt[l] += dt_ / n;
    m->dec_my[l] += dy / n;
    m->dec_ctt[l] += dt_ * (t - m->dec_mt[l]);
    m->dec_cty[l] += dt_ * (y - m->dec_my[l]);
    m->dec_t1[l] = t;
  }
}

static void observe(tracker *m, long k, double t, const double U[], const double X[],
                    const double e[], const double s[], const double fpot[],
                    const double fpotd[], const double tau[], const double drift[],
                    const double lim[]) {
  int i, j, l, closer = 0;
  for (i = 0; i < NR; ++i) {
    if (drift[i] > m->drift) m->drift = drift[i];
  }
  for (i = 0; i < 2 * NR; ++i) {
    if (fabs(U[i]) > m->peak) m->peak = fabs(U[i]);
  }
  for (i = 0; i < NR; ++i) {
    for (j = i + 1; j < NR; ++j) {
      const double dx = X[2 * j] - X[2 * i], dy = X[2 * j + 1] - X[2 * i + 1];
      const double d2 = dx * dx + dy * dy;
      if (d2 < m->dmin2) {
        m->dmin2 = d2;
        m->pair_i = i;
        m->pair_j = j;
        m->k_close = k;
        closer = 1;
      }
    }
  }
  for (l = 0; l < NL; ++l) {
    const double *q = lim + l * N_LIMIT;
    const int lo = level_lo[l], hi = level_hi[l];
    double smax = 0.0, v = 0.0, einf = 0.0, e2 = 0.0, tq = 0.0, env, shifted;
    int c;
    for (c = lo; c < hi; ++c) {
      const double a = fabs(s[c]);
      double ec = e[c];
      if (a > smax) smax = a;
      if (a > q[M_BAND]) m->comp_last[c] = k;
      v += s[c] * s[c];
      if (k == 0) {
        m->s0[c] = s[c];
      } else if (sgn(s[c]) != m->sign_prev[c]) {
        m->flips[l] += 1;
      }
      m->sign_prev[c] = sgn(s[c]);
#if HAS_POTENTIAL
      ec = e[c] - fpot[c] / q[M_LAMBDA];
      if (fabs(fpotd[c]) > m->rate[l]) m->rate[l] = fabs(fpotd[c]);
#else
      (void)fpot;
      (void)fpotd;
#endif
      if (fabs(ec) > einf) einf = fabs(ec);
      e2 += ec * ec;
    }
    for (c = 0; c < 2 * NR; ++c) {
      const double a = fabs(tau[l * 2 * NR + c]);
      if (a > tq) tq = a;
    }
    if (tq > m->torque[l]) m->torque[l] = tq;
    v = 0.5 * v;
    if (k == 0) {
      m->sqrt_v0[l] = sqrt(v);
      m->settle_limit[l] = q[M_TOL] * (einf > 1.0 ? einf : 1.0);
    }
    env = m->sqrt_v0[l] - q[M_KENV] * t / sqrt(2.0);
    env = env > 0 ? env * env : 0.0;
    shifted = t - q[M_SHIFT] > 0 ? t - q[M_SHIFT] : 0.0;
    shifted = m->sqrt_v0[l] - q[M_KENV] * shifted / sqrt(2.0);
    shifted = shifted > 0 ? shifted * shifted : 0.0;
    if (k == 0 || v - env > m->viol[l]) m->viol[l] = v - env;
    if (k == 0 || v - shifted > m->slack[l]) m->slack[l] = v - shifted;
    if (einf > m->settle_limit[l]) m->settle_last[l] = k;
    if (smax > q[M_BAND]) {
      m->last_above[l] = k;
      decay_reset(m, l);
    } else {
      decay_add(m, l, t, sqrt(e2), q[M_FLOOR]);
    }
    if (m->last_above[l] == k - 1) {   /* k is (for now) the reaching sample */
      m->viol_at[l] = m->viol[l];
      m->slack_at[l] = m->slack[l];
      m->flips_at[l] = m->flips[l];
    }
#if HAS_POTENTIAL
    {
      double vec = 0.0, emax = 0.0, pmax = 0.0;
      for (c = lo; c < hi; c += 2) {
        const double w = sqrt(e[c] * e[c] + e[c + 1] * e[c + 1]);
        if (w > vec) vec = w;
      }
      for (c = lo; c < hi; ++c) {
        if (fabs(e[c]) > emax) emax = fabs(e[c]);
        if (fabs(fpot[c]) > pmax) pmax = fabs(fpot[c]);
      }
      if (vec > m->vec_max[l]) m->vec_max[l] = vec;
      if (closer) m->vec_close[l] = vec;
      m->e_final[l] = emax;      /* the last sample's values remain */
      m->fpot_final[l] = pmax;
    }
#else
    (void)closer;
#endif
  }
}

static int finite_state(const double x[]) {
  int i;
  for (i = 0; i < NS; ++i) {
    if (!isfinite(x[i])) return 0;
  }
  return 1;
}

/* Run from x (overwritten with the final state) for n_steps steps of dt, observing every
 * record_every-th step and the final state; lim holds N_LIMIT numbers per level. Returns 0,
 * or 1 when the state became non-finite (out[G_STEP] = the step). */
int petal_sweep_run(const double P[], double x[], double dt, long n_steps, long record_every,
                    const double lim[], double out[]) {
  double k1[NS], k2[NS], k3[NS], k4[NS], xs[NS];
  double U[2 * NR], X[2 * NR], e[NZ], s[NZ], fpot[NZ], fpotd[NZ], tau[NL * 2 * NR],
      drift[NR];
  const double half = dt / 2, sixth = dt / 6, two = 2;
  tracker m;
  long k, samples = 0;
  int i, l;
  for (l = 0; l < NL; ++l) {
    m.last_above[l] = m.settle_last[l] = -1;
    m.flips[l] = m.flips_at[l] = 0;
    m.viol[l] = m.slack[l] = m.viol_at[l] = m.slack_at[l] = 0.0;
    m.torque[l] = m.rate[l] = m.vec_max[l] = m.vec_close[l] = 0.0;
    m.e_final[l] = m.fpot_final[l] = 0.0;
    decay_reset(&m, l);
  }
  for (i = 0; i < NZ; ++i) m.comp_last[i] = -1;
  m.dmin2 = HUGE_VAL;
  m.peak = m.drift = 0.0;
  m.pair_i = m.pair_j = m.k_close = 0;
  out[G_STATUS] = 0;
  for (k = 0; k <= n_steps; ++k) {
    const double t = dt * (double)k;
    const int observed = k == n_steps || k % record_every == 0;
    if (observed) {
      sample(t, x, P, k1, U, X, e, s, fpot, fpotd, tau, drift);
      observe(&m, samples++, t, U, X, e, s, fpot, fpotd, tau, drift, lim);
    }
    if (k == n_steps) break;
    if (!observed) stage(t, x, P, k1);
    for (i = 0; i < NS; ++i) xs[i] = x[i] + half * k1[i];
    stage(t + half, xs, P, k2);
    for (i = 0; i < NS; ++i) xs[i] = x[i] + half * k2[i];
    stage(t + half, xs, P, k3);
    for (i = 0; i < NS; ++i) xs[i] = x[i] + dt * k3[i];
    stage(t + dt, xs, P, k4);
    for (i = 0; i < NS; ++i) x[i] = x[i] + sixth * (((k1[i] + two * k2[i]) + two * k3[i]) + k4[i]);
    if (!finite_state(x)) {
      out[G_STATUS] = 1;
      out[G_STEP] = (double)(k + 1);
      return 1;
    }
  }
  out[G_SAMPLES] = (double)samples;
  out[G_DMIN] = sqrt(m.dmin2);
  out[G_PAIR_I] = (double)m.pair_i;
  out[G_PAIR_J] = (double)m.pair_j;
  out[G_K_CLOSE] = (double)m.k_close;
  out[G_PEAK] = m.peak;
  out[G_DRIFT] = m.drift;
  for (l = 0; l < NL; ++l) {
    double *o = out + N_GLOBAL + l * N_LEVEL;
    o[L_LAST_ABOVE] = (double)m.last_above[l];
    o[L_VIOL_AT] = m.viol_at[l];
    o[L_SLACK_AT] = m.slack_at[l];
    o[L_FLIPS_AT] = (double)m.flips_at[l];
    o[L_FLIPS] = (double)m.flips[l];
    o[L_VIOL] = m.viol[l];
    o[L_SLACK] = m.slack[l];
    o[L_SETTLE_LAST] = (double)m.settle_last[l];
    o[L_DEC_TOTAL] = (double)m.dec_total[l];
    o[L_DEC_N] = (double)m.dec_n[l];
    o[L_DEC_T0] = m.dec_t0[l];
    o[L_DEC_T1] = m.dec_t1[l];
    o[L_DEC_SLOPE] = m.dec_ctt[l] > 0 ? m.dec_cty[l] / m.dec_ctt[l] : 0.0;
    o[L_TORQUE] = m.torque[l];
    o[L_RATE] = m.rate[l];
    o[L_VEC_MAX] = m.vec_max[l];
    o[L_VEC_CLOSE] = m.vec_close[l];
    o[L_E_FINAL] = m.e_final[l];
    o[L_FPOT_FINAL] = m.fpot_final[l];
  }
  for (i = 0; i < NZ; ++i) {
    out[N_GLOBAL + NL * N_LEVEL + i] = (double)m.comp_last[i];
    out[N_GLOBAL + NL * N_LEVEL + NZ + i] = m.s0[i];
  }
  return 0;
}
