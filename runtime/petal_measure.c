/* Petal runtime: the measuring closed loop of sweep runs (see petal_measure.h).
 *
 * One loop measures B runs at once ("lanes", B = 1 for petal_measure): every array below is
 * lane-minor, entry i of lane l at a[i * B + l], so each step's arithmetic is a loop over the
 * lanes that the compiler turns into vector instructions, and lane l computes exactly what a
 * run measured alone computes (the same operations in the same order on its own values).
 *
 * Steps: the RK4 of petal_rk4_step term by term, petal_rk4_rest of petal.h (the control at
 * (x, t_k) of stage one is the sample's commanded torque U_j, from the probe). Per sample j,
 * with Y = (X, Xdot, theta, thetadot) and P the probe's outputs (s, e, F_pot, dF_pot/dt,
 * tau), the reductions follow the numpy expressions of petal.verification term by term:
 *   trace_l = [max|s|, min|s|, 0.5 sum s*s, max|r|, sqrt(sum r*r), #sign changes, max ||e_2||],
 *   r = e - F_pot / lambda_l,  U_applied = clip(U, -limit, limit),
 *   drift = max_i |P's drift_i| (d_i thetadot_i - (-sin theta_i xdot_i + cos theta_i ydot_i)),
 *   traction = max_i P's rho_i.
 */
#include <float.h> /* DBL_EPSILON, FLT_EPSILON */
#include <math.h>  /* isfinite, sqrt */

#include "petal_measure.h"

/* The loop's functions take the lane count B and are inlined into each entry point, which
 * passes a constant (1, PETAL_LANES): each lane loop is then a fixed-length vector loop. */
#if defined(__GNUC__)
#define PETAL_LANE_INLINE static inline __attribute__((always_inline))
#else
#define PETAL_LANE_INLINE static inline
#endif
/* a loop over the lanes: with -fopenmp-simd, a vector loop of B elements */
#if defined(PETAL_OPENMP_SIMD)
#define PETAL_LANE_LOOP _Pragma("omp simd")
#else
#define PETAL_LANE_LOOP
#endif

size_t petal_probe_size(const petal_model *m, const petal_probe *p) {
  const size_t comps = (size_t)(2 * m->n_robots);
  return (size_t)(2 * m->n_robots) + (p->potential ? 4 : 2) * comps +
         (size_t)(2 * m->n_robots) * (size_t)p->n_levels + (size_t)m->n_robots + 2 * comps +
         (size_t)(4 * m->n_robots);
}

/* Offset in the probe's column of its first entry whose |max| over the run is a peak:
 * dF_pot/dt with a potential, else the level torques; the peaks run to the column's end. */
static size_t petal_peak_start(const petal_model *m, const petal_probe *p) {
  return (size_t)(p->potential ? 4 : 3) * (size_t)(2 * m->n_robots);   /* U, s, e (, F_pot) */
}

/* The signals' scratch: one lane's Y and P and the signals' values (none without signals). */
static size_t petal_signal_reals(const petal_model *m, const petal_probe *p) {
  if (p->n_signals <= 0) return 0;
  return 6 * (size_t)m->n_robots + petal_probe_size(m, p) + (size_t)p->n_signals;
}

/* The grid's buckets: the least power of two >= n (a cell's bucket is a hash of it). */
static size_t petal_grid_buckets(size_t n) {
  size_t h = 1;
  while (h < n) h *= 2;
  return h;
}

/* The grid's scratch: each bucket's first robot (H + 1), the robots by bucket (n) and each
 * robot's bucket (n); indices as reals, as the loop's other counters (exact below 2^24). */
static size_t petal_grid_reals(const petal_model *m) {
  const size_t n = (size_t)m->n_robots;
  return petal_grid_buckets(n) + 1 + 2 * n;
}

/* Reals per lane: x, k1..k4, the trial state; the stages' outputs and torques; the probe's
 * outputs Y and column P; signs, applied U now and before; the
 * running |max| of each peak entry of P and of each applied and commanded U; the last sample
 * above the band per component; the signals' and the grid's scratch. O(n): the pairs are the
 * caller's table. */
static size_t petal_lane_reals(const petal_model *m, const petal_probe *p) {
  const size_t n = (size_t)m->n_robots;
  return 6 * (size_t)m->n_states + 6 * n + 2 * n + 6 * n + petal_probe_size(m, p) + 6 * n +
         (petal_probe_size(m, p) - petal_peak_start(m, p)) + 4 * n + 2 * n +
         petal_signal_reals(m, p) + petal_grid_reals(m);
}

size_t petal_measure_work_size(const petal_model *m, const petal_probe *p) {
  return petal_lane_reals(m, p);
}

size_t petal_measure_lanes_work_size(const petal_model *m, const petal_probe *p,
                                     const petal_lanes *ln) {
  return (size_t)ln->lanes * petal_lane_reals(m, p);
}

/* The loop's state; every array lane-minor over the B lanes. */
typedef struct {
  const petal_model *m;
  const petal_probe *p;
  const petal_lanes *ln;    /* the lane functions, or 0: B = 1 on the model and the probe */
  int B, active[PETAL_LANES], *rc;
  petal_real *out_x;        /* the caller's states, lane-major (a failed lane's is kept) */
  petal_real *x, *k[4], *xs;
  petal_real *Ys, *U;        /* a stage's outputs and torques */
  petal_real *Y, *P;        /* the probe's outputs and column (U first) at the sample */
  petal_real *sign, *applied, *applied_before;
  petal_real *peak;         /* per peak entry of P: max |P_i| over the samples so far */
  petal_real *U_peak;       /* 2n max |U applied|, then 2n max |U commanded| */
  petal_real *last_above;
  petal_real *signal_Y, *signal_P, *signal_out;   /* the signals' scratch (petal_signal_reals) */
  petal_real *grid_start, *grid_order, *grid_bucket;   /* the grid's (petal_grid_reals) */
  petal_real bad[2 * PETAL_LANES];
} petal_lane_work;

/* |v| as numpy's abs (|-0| = +0), without a branch on the sign of a chattering s */
static petal_real petal_abs(petal_real v) { return (petal_real)fabs((double)v); }

/* sgn v, 0 for 0 and NaN; selects, so that a lane loop of it is a vector loop */
static petal_real petal_sign(petal_real v) {
  const petal_real one = 1, none = -1, zero = 0;
  return v > 0 ? one : (v < 0 ? none : zero);
}

/* m = max(m, v) as `if (v > m) m = v` (a NaN never wins), without a branch */
static petal_real petal_max(petal_real m, petal_real v) { return v > m ? v : m; }

/* Lane l of the lane-minor array a (count entries, B lanes) into dst. */
static void petal_lane_get(const petal_real a[], int B, int l, size_t count, petal_real dst[]) {
  size_t i;
  for (i = 0; i < count; ++i) dst[i] = a[i * (size_t)B + (size_t)l];
}

/* Lane l failed with `code`: record it and keep its state (where it failed); from now on it
 * follows an active lane (its values are ignored; a diverging state would only slow libm). */
static void petal_lane_fail(petal_lane_work *w, int l, int code) {
  const int ns = w->m->n_states, B = w->B;
  int i, other;
  w->rc[l] = code;
  w->active[l] = 0;
  petal_lane_get(w->x, B, l, (size_t)ns, w->out_x + (size_t)l * (size_t)ns);
  for (other = 0; other < B && !w->active[other]; ++other) {}
  if (other == B) return;
  for (i = 0; i < ns; ++i) w->x[i * B + l] = w->x[i * B + other];
}

static int petal_lanes_left(const petal_lane_work *w) {
  int l, left = 0;
  for (l = 0; l < w->B; ++l) left |= w->active[l];
  return left;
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

/* One stage on every lane at (xs, t): Y, U and the derivative k, with the stage's guards
 * (petal.codegen.stage): a non-finite t or output fails a lane with PETAL_ERR_NONFINITE, a
 * non-finite torque with PETAL_ERR_NONFINITE_OUTPUT, and the controller's own refusals with
 * theirs. */
PETAL_LANE_INLINE void petal_lanes_stage(petal_lane_work *w, const int B, petal_real t,
                                         const petal_real xs[], petal_real k[]) {
  const petal_model *m = w->m;
  const int n = m->n_robots;
  int l;
  if (!w->ln) {   /* B = 1: the model's stage, or its three functions (petal_field) */
    int rc;
    if (m->stage) {
      rc = m->stage(t, xs, w->Ys, w->U, k);
    } else {
      m->output(xs, w->Ys, w->Ys + 2 * n, w->Ys + 4 * n, w->Ys + 5 * n);
      rc = m->control(t, w->Ys, w->Ys + 2 * n, w->Ys + 4 * n, w->Ys + 5 * n, w->U);
      if (rc == PETAL_OK) m->rhs(xs, w->U, k);
    }
    if (rc != PETAL_OK && w->active[0]) petal_lane_fail(w, 0, rc);
    return;
  }
  w->ln->stage(t, (petal_real)DBL_MAX, xs, w->Ys, w->U, k, w->bad);
  for (l = 0; l < B; ++l) {
    if (!w->active[l]) continue;
    if (!isfinite(t) || w->bad[l] != 0) {
      petal_lane_fail(w, l, PETAL_ERR_NONFINITE);
    } else if (w->bad[B + l] != 0) {
      petal_lane_fail(w, l, PETAL_ERR_NONFINITE_OUTPUT);
    }
  }
}

/* The probe on every lane at (x, t): Y, P (U = P's first 2n) and k1 = rhs(x, U). A lane whose
 * outputs are non-finite or beyond the divergence limit has diverged; a non-finite torque is
 * refused as the generated controller refuses it. */
PETAL_LANE_INLINE void petal_lanes_probe(petal_lane_work *w, const int B, petal_real t) {
  const petal_probe *p = w->p;
  const int n = w->m->n_robots;
  int l;
  if (!w->ln) {
    int i, finite = 1;
    p->probe(t, w->x, w->Y, w->P, w->k[0]);
    if (petal_bad_outputs(w->Y, 6 * n, p->divergence_limit)) {
      petal_lane_fail(w, 0, PETAL_MEASURE_DIVERGED);
      return;
    }
    for (i = 0; i < 2 * n; ++i) finite &= isfinite(w->P[i]) != 0;
    if (!finite) petal_lane_fail(w, 0, PETAL_ERR_NONFINITE_OUTPUT);
    return;
  }
  w->ln->probe(t, isfinite(p->divergence_limit) ? p->divergence_limit : (petal_real)DBL_MAX,
               w->x, w->Y, w->P, w->k[0], w->bad);
  for (l = 0; l < B; ++l) {
    if (!w->active[l]) continue;
    if (w->bad[l] != 0) {
      petal_lane_fail(w, l, PETAL_MEASURE_DIVERGED);
    } else if (w->bad[B + l] != 0) {
      petal_lane_fail(w, l, PETAL_ERR_NONFINITE_OUTPUT);
    }
  }
}

/* The lanes' field at stages two to four (petal_rk4_rest): one stage on every lane, each
 * lane's failure recorded by the stage itself (a failed lane goes on as a copy of an active
 * one, so the step always completes). One function per lane count, so that B stays a constant
 * inside each. */
static int petal_lanes_field_1(void *context, petal_real t, const petal_real xs[],
                               petal_real k[]) {
  petal_lanes_stage((petal_lane_work *)context, 1, t, xs, k);
  return PETAL_OK;
}

static int petal_lanes_field_all(void *context, petal_real t, const petal_real xs[],
                                 petal_real k[]) {
  petal_lanes_stage((petal_lane_work *)context, PETAL_LANES, t, xs, k);
  return PETAL_OK;
}

/* Stages two to four and the update of petal_rk4_step on every lane, k[0] the first stage's
 * derivative (petal_rk4_rest of petal.h over the lanes' states). */
PETAL_LANE_INLINE void petal_lanes_rest_of_step(petal_lane_work *w, const int B, petal_real dt,
                                                long k) {
  /* x is not restrict: a lane that fails in a stage is written through w->x */
  (void)petal_rk4_rest(B == 1 ? petal_lanes_field_1 : petal_lanes_field_all, w, dt,
                       dt * (petal_real)k, w->m->n_states * B, w->x, w->k[0], w->k[1],
                       w->k[2], w->k[3], w->xs);
}

/* Level `level`'s trace of sample j on every active lane: field f of lane l is
 * o[l].trace[(first_field + f) * rows + j] (the trace is column-major). */
PETAL_LANE_INLINE void petal_level_trace(petal_lane_work *w, const int B, int level, long j,
                                         petal_measures o[]) {
  const petal_probe *p = w->p;
  const int comps = 2 * w->m->n_robots;
  /* restrict: the lane loops below are vector loops only if the compiler knows that the
   * signs and exits written do not alias the probe's column read */
  const petal_real *restrict s = w->P + comps * B, *restrict e = w->P + 2 * comps * B;
  const petal_real *restrict F = w->P + 3 * comps * B;
  petal_real *restrict sign = w->sign, *restrict last_above = w->last_above;
  const petal_real half = (petal_real)0.5;
  const petal_real band = p->band[level], lam = p->lam[level], sample = (petal_real)j;
  const int lo = p->first[level], hi = p->first[level + 1];
  petal_real smax[PETAL_LANES], smin[PETAL_LANES], sum_sq[PETAL_LANES];
  petal_real rmax[PETAL_LANES], r_sq[PETAL_LANES], flips[PETAL_LANES];
  petal_real pair_sq[PETAL_LANES];
  int i, l;
  PETAL_LANE_LOOP
  for (l = 0; l < B; ++l) {
    smax[l] = smin[l] = lo < hi ? petal_abs(s[lo * B + l]) : 0;
    sum_sq[l] = rmax[l] = r_sq[l] = flips[l] = pair_sq[l] = 0;
  }
  for (i = lo; i < hi; ++i) {
    PETAL_LANE_LOOP
    for (l = 0; l < B; ++l) {
      const int at = i * B + l;
      const petal_real a = petal_abs(s[at]), sg = petal_sign(s[at]);
      const petal_real r = p->potential ? e[at] - F[at] / lam : e[at];
      const petal_real ra = petal_abs(r);
      smax[l] = petal_max(smax[l], a);
      smin[l] = a < smin[l] ? a : smin[l];
      sum_sq[l] += s[at] * s[at];
      rmax[l] = petal_max(rmax[l], ra);
      r_sq[l] += r * r;
      flips[l] += sg != sign[at] ? 1 : 0;   /* exact; sample 0 counts none (below) */
      sign[at] = sg;
      last_above[at] = a > band ? sample : last_above[at];
    }
  }
  /* the largest ||e|| of a 2-vector: sqrt is monotone, so the root of the largest square */
  for (i = lo + 1; i < hi; i += 2) {
    PETAL_LANE_LOOP
    for (l = 0; l < B; ++l) {
      const petal_real sq = e[(i - 1) * B + l] * e[(i - 1) * B + l] + e[i * B + l] * e[i * B + l];
      pair_sq[l] = sq > pair_sq[l] ? sq : pair_sq[l];
    }
  }
  for (l = 0; l < B; ++l) {
    const long rows = o[l].trace_rows;
    petal_real *cell = o[l].trace + PETAL_TRACE_PER_LEVEL * level * rows + j;
    if (!w->active[l]) continue;
    cell[0] = smax[l];
    cell[rows] = smin[l];
    cell[2 * rows] = half * sum_sq[l];
    cell[3 * rows] = rmax[l];
    cell[4 * rows] = (petal_real)sqrt((double)r_sq[l]);
    cell[5 * rows] = j > 0 ? flips[l] : 0;
    cell[6 * rows] = (petal_real)sqrt((double)pair_sq[l]);
  }
}

/* The applied torques and, against the previous sample's (j > 0), the largest change of one;
 * 1 if a wheel is saturated; the largest traction ratio: the trace's last three fields. The
 * peaks of the run are kept per
 * entry (w->peak, w->U_peak: elementwise maxima, a vector loop) and reduced once at the end
 * (petal_finish): a maximum does not depend on the order it is taken in. */
PETAL_LANE_INLINE void petal_peaks(petal_lane_work *w, const int B, long j, petal_measures o[]) {
  const petal_probe *p = w->p;
  const int n = w->m->n_robots, width = PETAL_TRACE_WIDTH(p->n_levels);
  const size_t start = petal_peak_start(w->m, p) * (size_t)B;
  const size_t count = petal_probe_size(w->m, p) * (size_t)B - start;
  const petal_real *restrict P = w->P + start, *restrict U = w->P;
  const petal_real *restrict rho = w->P + (petal_probe_size(w->m, p) - (size_t)(2 * n)) * B;
  const petal_real *restrict before = w->applied_before;
  petal_real *restrict peak = w->peak, *restrict applied = w->applied;
  petal_real *restrict applied_peak = w->U_peak;
  petal_real *restrict commanded_peak = w->U_peak + 2 * n * B;
  petal_real change[PETAL_LANES], saturated[PETAL_LANES], traction[PETAL_LANES], *swap;
  size_t e;
  int i, l;
  for (e = 0; e < count; ++e) peak[e] = petal_max(peak[e], petal_abs(P[e]));
  for (l = 0; l < B; ++l) change[l] = saturated[l] = traction[l] = 0;
  for (i = 0; i < 2 * n; ++i) {
    const petal_real limit = p->torque_limit ? p->torque_limit[i] : 0;
    PETAL_LANE_LOOP
    for (l = 0; l < B; ++l) {
      const int at = i * B + l;
      petal_real u = U[at];
      if (p->torque_limit) {
        u = u > limit ? limit : u;
        u = u < -limit ? -limit : u;
      }
      {
        const petal_real a = petal_abs(u), c = petal_abs(U[at]), d = petal_abs(u - before[at]);
        applied[at] = u;
        applied_peak[at] = petal_max(applied_peak[at], a);
        commanded_peak[at] = petal_max(commanded_peak[at], c);
        change[l] = j > 0 && d > change[l] ? d : change[l];   /* sample 0 has no before */
        saturated[l] = c > a ? 1 : saturated[l];
        traction[l] = petal_max(traction[l], rho[at]);
      }
    }
  }
  for (l = 0; l < B; ++l) {
    const long rows = o[l].trace_rows;
    if (!w->active[l]) continue;
    o[l].trace[(width - 3) * rows + j] = change[l];
    o[l].trace[(width - 2) * rows + j] = saturated[l];
    o[l].trace[(width - 1) * rows + j] = traction[l];
  }
  swap = w->applied_before;
  w->applied_before = w->applied;
  w->applied = swap;
}

/* -- the close pairs: a uniform grid per sample, a pair table per run ----------------------
 *
 * Cells are squares of side C >= R with C covering rounding: a pair with computed
 * d^2 <= R^2 is at most R (1 + 2 eps) apart (eps of petal_real), and the cell coordinates
 * floor(x / C), taken in double, err by at most X DBL_EPSILON / C for |x| <= X; with
 * C = R (1 + 16 eps) + 4 X DBL_EPSILON two such robots' cells differ by at most one in each
 * coordinate, so the 3 x 3 cells around a robot hold every robot within R of it (|x| / C stays
 * below 2^51: the coordinates are exact integers). Robots are sorted by the bucket of their
 * cell (a counting sort, O(n + H)); each robot a meets the robots b > a of its 9 cells'
 * buckets whose cell is that cell (a bucket may hold other cells: they are skipped), so each
 * pair is met once. */

/* The bucket of cell (cx, cy) among H (a power of two). */
static size_t petal_cell_bucket(double cx, double cy, size_t H) {
  const unsigned long long ux = (unsigned long long)(long long)cx;
  const unsigned long long uy = (unsigned long long)(long long)cy;
  const unsigned long long h = ux * 0x9E3779B97F4A7C15ULL ^ (uy + 0x7F4A7C15ULL) *
                               0xC2B2AE3D27D4EB4FULL;
  return (size_t)((h ^ (h >> 29)) & (unsigned long long)(H - 1));
}

/* Pair (a, b) at squared distance d2 in sample j into o's table: a new pair takes an empty
 * slot (PETAL_MEASURE_PAIRS_FULL when the table already holds pair_slots / 2), a known one
 * keeps the smaller square and the first sample attaining it (strictly smaller: the first). */
static int petal_pair_note(petal_measures *o, long n, long a, long b, petal_real d2, long j) {
  const unsigned long long key = (unsigned long long)a * (unsigned long long)n +
                                 (unsigned long long)b;
  const unsigned long long mixed = key * 0x9E3779B97F4A7C15ULL;
  long s = (long)((mixed ^ (mixed >> 31)) % (unsigned long long)o->pair_slots);
  while (o->pair_robots[2 * s] >= 0) {
    if (o->pair_robots[2 * s] == a && o->pair_robots[2 * s + 1] == b) {
      if (d2 < o->pair_min[s]) {
        o->pair_min[s] = d2;
        o->pair_at[s] = j;
      }
      return PETAL_OK;
    }
    s = s + 1 == o->pair_slots ? 0 : s + 1;
  }
  if (o->pairs >= o->pair_slots / 2) return PETAL_MEASURE_PAIRS_FULL;
  o->pair_robots[2 * s] = a;
  o->pair_robots[2 * s + 1] = b;
  o->pair_min[s] = d2;
  o->pair_at[s] = j;
  ++o->pairs;
  return PETAL_OK;
}

/* Sample j's pairs within R of lane l into its table (module comment above). */
static int petal_lane_pairs(petal_lane_work *w, int B, int l, long j, petal_measures *o) {
  const long n = w->m->n_robots;
  const size_t H = petal_grid_buckets((size_t)n);
  const petal_real *X = w->Y, R = o->pair_radius, R2 = R * R;
  const double eps = sizeof(petal_real) < sizeof(double) ? (double)FLT_EPSILON : DBL_EPSILON;
  petal_real *start = w->grid_start, *order = w->grid_order, *bucket = w->grid_bucket;
  petal_real far = 0;
  double C;
  long a, k;
  size_t h;
#define PETAL_PX(i) X[2 * (i) * B + l]
#define PETAL_PY(i) X[(2 * (i) + 1) * B + l]
  for (a = 0; a < n; ++a) {
    far = petal_max(far, petal_abs(PETAL_PX(a)));
    far = petal_max(far, petal_abs(PETAL_PY(a)));
  }
  C = (double)R * (1 + 16 * eps) + 4 * (double)far * DBL_EPSILON;
  if (!(C > 0)) C = 1;   /* R = 0 with every robot at the origin: any cell will do */
  for (h = 0; h <= H; ++h) start[h] = 0;
  for (a = 0; a < n; ++a) {
    h = petal_cell_bucket(floor((double)PETAL_PX(a) / C), floor((double)PETAL_PY(a) / C), H);
    bucket[a] = (petal_real)h;
    start[h] += 1;
  }
  for (h = 1; h <= H; ++h) start[h] += start[h - 1];   /* start[h]: the end of bucket h */
  for (a = n - 1; a >= 0; --a) {                       /* then its first: ascending robots */
    h = (size_t)bucket[a];
    start[h] -= 1;
    order[(size_t)start[h]] = (petal_real)a;
  }
  for (a = 0; a < n; ++a) {
    const double cx = floor((double)PETAL_PX(a) / C), cy = floor((double)PETAL_PY(a) / C);
    int dx, dy;
    for (dy = -1; dy <= 1; ++dy) {
      for (dx = -1; dx <= 1; ++dx) {
        const size_t hb = petal_cell_bucket(cx + dx, cy + dy, H);
        const long end = (long)start[hb + 1];   /* start[H] = n */
        for (k = (long)start[hb]; k < end; ++k) {
          const long b = (long)order[k];
          petal_real ex, ey, d2;
          if (b <= a || floor((double)PETAL_PX(b) / C) != cx + dx ||
              floor((double)PETAL_PY(b) / C) != cy + dy) {
            continue;
          }
          ex = PETAL_PX(b) - PETAL_PX(a);
          ey = PETAL_PY(b) - PETAL_PY(a);
          d2 = ex * ex + ey * ey;
          if (d2 <= R2 && petal_pair_note(o, n, a, b, d2, j) != PETAL_OK) {
            return PETAL_MEASURE_PAIRS_FULL;
          }
        }
      }
    }
  }
#undef PETAL_PX
#undef PETAL_PY
  return PETAL_OK;
}

/* Every active lane's pairs of sample j; a lane whose table is full fails there. */
PETAL_LANE_INLINE void petal_pairs(petal_lane_work *w, const int B, long j, petal_measures o[]) {
  int l;
  for (l = 0; l < B; ++l) {
    if (w->active[l] && petal_lane_pairs(w, B, l, j, &o[l]) != PETAL_OK) {
      petal_lane_fail(w, l, PETAL_MEASURE_PAIRS_FULL);
    }
  }
}

/* An empty pair table for o. */
static void petal_pairs_start(petal_measures *o) {
  long s;
  for (s = 0; s < o->pair_slots; ++s) o->pair_robots[2 * s] = o->pair_robots[2 * s + 1] = -1;
  o->pairs = 0;
}

/* max(0, v_i) over entries [lo, hi) of lane l of the lane-minor v */
static petal_real petal_max_of(const petal_real v[], int B, int l, int lo, int hi) {
  petal_real best = 0;
  int i;
  for (i = lo; i < hi; ++i) best = petal_max(best, v[i * B + l]);
  return best;
}

/* Lane l's peaks from the per-entry maxima: max |dF_pot/dt| (0 without) and max |tau_l| per
 * level, max |U applied|, max |U commanded|, max constraint drift, max rho, max |Z|, max
 * |Zdot| per level and max |tau_drift| (the column's layout: petal_measure.h); its exits. */
static void petal_finish(const petal_lane_work *w, int l, petal_measures *o) {
  const petal_probe *p = w->p;
  const int n = w->m->n_robots, comps = 2 * n, L = p->n_levels, B = w->B;
  const petal_real *rate = w->peak, *tau = w->peak + (p->potential ? comps : 0) * B;
  const petal_real *drift = tau + L * 2 * n * B, *Z = drift + n * B, *Zdot = Z + comps * B;
  const petal_real *tau_drift = Zdot + comps * B, *rho = tau_drift + comps * B;
  int lv, i;
  for (lv = 0; lv < L; ++lv) {
    const int lo = p->first[lv], hi = p->first[lv + 1];
    o->level_peaks[2 * lv] = p->potential ? petal_max_of(rate, B, l, lo, hi) : 0;
    o->level_peaks[2 * lv + 1] = petal_max_of(tau + lv * 2 * n * B, B, l, 0, 2 * n);
    o->scale_peaks[2 * lv] = petal_max_of(Z, B, l, lo, hi);
    o->scale_peaks[2 * lv + 1] = petal_max_of(Zdot, B, l, lo, hi);
  }
  o->scale_peaks[2 * L] = petal_max_of(tau_drift, B, l, 0, comps);
  o->peaks[0] = petal_max_of(w->U_peak, B, l, 0, 2 * n);
  o->peaks[1] = petal_max_of(w->U_peak + 2 * n * B, B, l, 0, 2 * n);
  o->peaks[2] = petal_max_of(drift, B, l, 0, n);
  o->peaks[3] = petal_max_of(rho, B, l, 0, comps);
  for (i = 0; i < comps; ++i) o->last_above[i] = (long)w->last_above[i * B + l];
}

/* The requirements' signals of sample j (at time t) of lane l: one call of the compiled
 * signal function on the lane's outputs and probe column (gathered when B > 1). */
static void petal_signals(const petal_lane_work *w, int B, int l, long j, petal_real t,
                          petal_measures *o) {
  const petal_probe *p = w->p;
  const size_t n = (size_t)w->m->n_robots, size = petal_probe_size(w->m, p);
  const petal_real *Y = w->Y, *P = w->P;
  int f;
  if (B > 1) {
    petal_lane_get(w->Y, B, l, 6 * n, w->signal_Y);
    petal_lane_get(w->P, B, l, size, w->signal_P);
    Y = w->signal_Y;
    P = w->signal_P;
  }
  p->signals(t, Y, P, w->signal_out);
  for (f = 0; f < p->n_signals; ++f) o->signals[f * o->trace_rows + j] = w->signal_out[f];
}

/* Sample j of every active lane at time t (`last`: the final state's, which closes the run). */
PETAL_LANE_INLINE void petal_sample(petal_lane_work *w, const int B, long j, int last,
                                    petal_real t, petal_measures o[]) {
  const petal_model *m = w->m;
  const int n = m->n_robots;
  const size_t size = petal_probe_size(m, w->p);
  int level, l;
  for (level = 0; level < w->p->n_levels; ++level) petal_level_trace(w, B, level, j, o);
  petal_peaks(w, B, j, o);
  petal_pairs(w, B, j, o);
  for (l = 0; l < B; ++l) {
    if (!w->active[l]) continue;
    if (w->p->n_signals > 0) petal_signals(w, B, l, j, t, &o[l]);
    if (j == 0) {
      petal_lane_get(w->P, B, l, size, o[l].probe_first);
      petal_lane_get(w->Y, B, l, (size_t)(6 * n), o[l].outputs_first);
    }
    if (j == o[l].mid_sample) petal_lane_get(w->Y, B, l, (size_t)(6 * n), o[l].outputs_mid);
    if (last) {
      petal_finish(w, l, &o[l]);
      petal_lane_get(w->P, B, l, size, o[l].probe_last);
      petal_lane_get(w->Y, B, l, (size_t)(6 * n), o[l].outputs_last);
    }
    o[l].samples = j + 1;
  }
}

/* Whether the arguments of a measured run are sound for `o`. */
static int petal_measure_args(const petal_model *m, const petal_probe *p, petal_real dt,
                              long n_steps, long record_every, const petal_measures *o) {
  return o && o->trace && o->probe_first && o->probe_last && o->outputs_first &&
         o->outputs_last && o->outputs_mid && o->level_peaks && o->peaks && o->scale_peaks &&
         o->pair_robots && o->pair_min && o->pair_at && o->pair_slots >= 1 &&
         o->pair_radius >= 0 && isfinite(o->pair_radius) && o->last_above &&
         o->trace_rows >= (n_steps + record_every - 1) / record_every + 1 && m && p &&
         p->probe && p->n_levels >= 1 && p->first && p->band && p->lam && n_steps >= 1 &&
         p->n_signals >= 0 && (p->n_signals == 0 || (p->signals && o->signals)) &&
         record_every >= 1 && dt > 0 && p->first[0] == 0 &&
         p->first[p->n_levels] == 2 * m->n_robots;
}

/* Lay out w's arrays in work (petal_lane_reals per lane) and start every lane. */
static void petal_lanes_start(petal_lane_work *w, petal_real work[]) {
  const petal_model *m = w->m;
  const size_t B = (size_t)w->B, n = (size_t)m->n_robots, ns = (size_t)m->n_states;
  const size_t peaks = petal_probe_size(m, w->p) - petal_peak_start(m, w->p);
  size_t i;
  int l;
  w->x = work;
  for (i = 0; i < 4; ++i) w->k[i] = w->x + (i + 1) * ns * B;
  w->xs = w->k[3] + ns * B;
  w->Ys = w->xs + ns * B;
  w->U = w->Ys + 6 * n * B;
  w->Y = w->U + 2 * n * B;
  w->P = w->Y + 6 * n * B;
  w->sign = w->P + petal_probe_size(m, w->p) * B;
  w->applied = w->sign + 2 * n * B;
  w->applied_before = w->applied + 2 * n * B;
  w->peak = w->applied_before + 2 * n * B;
  w->U_peak = w->peak + peaks * B;
  w->last_above = w->U_peak + 4 * n * B;
  w->signal_Y = w->last_above + 2 * n * B;
  w->signal_P = w->signal_Y + 6 * n;
  w->signal_out = w->signal_P + petal_probe_size(m, w->p);
  w->grid_start = w->last_above + 2 * n * B + petal_signal_reals(m, w->p);
  w->grid_order = w->grid_start + petal_grid_buckets(n) + 1;
  w->grid_bucket = w->grid_order + n;
  for (i = 0; i < peaks * B; ++i) w->peak[i] = 0;
  for (i = 0; i < 4 * n * B; ++i) w->U_peak[i] = 0;
  for (i = 0; i < 2 * n * B; ++i) w->last_above[i] = -1;
  for (l = 0; l < w->B; ++l) {
    w->active[l] = 1;
    w->rc[l] = PETAL_OK;
    for (i = 0; i < ns; ++i) w->x[i * B + (size_t)l] = w->out_x[(size_t)l * ns + i];
  }
}

/* The measuring loop of w's lanes (the module's comment). */
PETAL_LANE_INLINE void petal_measure_loop(petal_lane_work *w, const int B, petal_real dt,
                                          long n_steps, long record_every, petal_measures o[]) {
  long k, j = 0;
  int l;
  for (k = 0; k < n_steps && petal_lanes_left(w); ++k) {
    if (k % record_every == 0) {
      petal_lanes_probe(w, B, dt * (petal_real)k);
      petal_lanes_rest_of_step(w, B, dt, k);
      petal_sample(w, B, j++, 0, dt * (petal_real)k, o);
    } else {
      petal_lanes_stage(w, B, dt * (petal_real)k, w->x, w->k[0]);
      petal_lanes_rest_of_step(w, B, dt, k);
    }
  }
  if (petal_lanes_left(w)) {
    petal_lanes_probe(w, B, dt * (petal_real)n_steps);
    petal_sample(w, B, j, 1, dt * (petal_real)n_steps, o);
  }
  for (l = 0; l < B; ++l) {
    if (w->active[l]) {
      petal_lane_get(w->x, B, l, (size_t)w->m->n_states,
                     w->out_x + (size_t)l * (size_t)w->m->n_states);
    }
  }
}

int petal_measure(const petal_model *m, const petal_probe *p, petal_real dt, long n_steps,
                  long record_every, petal_real x[], petal_real work[], petal_measures *o) {
  petal_lane_work w;
  int rc = PETAL_OK;
  if (!x || !work || !petal_measure_args(m, p, dt, n_steps, record_every, o)) {
    return PETAL_ERR_ARGUMENT;
  }
  w.m = m;
  w.p = p;
  w.ln = 0;
  w.B = 1;
  w.rc = &rc;
  w.out_x = x;
  petal_lanes_start(&w, work);
  o->samples = 0;
  petal_pairs_start(o);
  petal_measure_loop(&w, 1, dt, n_steps, record_every, o);
  return rc;
}

int petal_measure_lanes(const petal_model *m, const petal_probe *p, const petal_lanes *ln,
                        petal_real dt, long n_steps, long record_every, petal_real x[],
                        petal_real work[], petal_measures out[], int rc[]) {
  petal_lane_work w;
  int l;
  if (!ln || !ln->stage || !ln->probe || ln->lanes != PETAL_LANES || !x || !work || !out ||
      !rc) {
    return PETAL_ERR_ARGUMENT;
  }
  for (l = 0; l < ln->lanes; ++l) {
    if (!petal_measure_args(m, p, dt, n_steps, record_every, &out[l])) {
      return PETAL_ERR_ARGUMENT;
    }
    out[l].samples = 0;
    petal_pairs_start(&out[l]);
  }
  w.m = m;
  w.p = p;
  w.ln = ln;
  w.B = ln->lanes;
  w.rc = rc;
  w.out_x = x;
  petal_lanes_start(&w, work);
  petal_measure_loop(&w, PETAL_LANES, dt, n_steps, record_every, out);
  return PETAL_OK;
}
