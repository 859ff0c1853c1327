/* Petal runtime: the measuring closed loop of a sweep run (petal.simulation.measured).
 *
 * petal_measure runs the RK4 steps of petal_simulate (the same arithmetic, so the same states
 * bit for bit) and, at every recorded sample j (steps k = j * record_every, then the final
 * state at t_final), evaluates the design's probe at the outputs (X, Xdot, theta, thetadot) of x
 *   probe(t, X, Xdot, theta, thetadot)
 *     -> [U (2n), s (m), e (m), F_pot (m), dF_pot/dt (m), tau (L 2n), drift (n),
 *         Z (m), Zdot (m), tau_drift (2n), rho (2n)]
 * (U the controller's torque, from the same operations as the generated controller, used as
 * the step's stage-one control; m = 2n sliding components in Z order, level l owning
 * [first[l], first[l+1]); F_pot and its rate only with a potential; tau_l the wheel torques
 * of level l's share of F; drift_i the plant's constraint residual
 * d_i thetadot_i - (-sin theta_i xdot_i + cos theta_i ydot_i); Z, Zdot the team in Z
 * coordinates; tau_drift the wheel torques of the share that cancels the robots' own
 * dynamics; rho each wheel's traction ratio, its ground force over what friction gives,
 * petal.verification.traction) and reduces it:
 * no per-step record but a trace of PETAL_TRACE_WIDTH(L) reals per sample, per-component
 * extremes and the close pairs: every pair (i < j) whose distance ||p_i - p_j|| came within the
 * caller's radius R at a sample, found by a uniform grid of cells a shade wider than R
 * (O(n + pairs) per sample, never all n (n - 1) / 2 pairs), with its least squared distance
 * (p_j - p_i)_x^2 + (p_j - p_i)_y^2 and the first sample attaining it; a pair never within R
 * is not in the table ("beyond R"). No heap, no static state: every buffer is the caller's.
 */
#ifndef PETAL_MEASURE_H
#define PETAL_MEASURE_H

#include "petal.h"

#define PETAL_MEASURE_DIVERGED 4  /* a sample's state is non-finite or beyond the limit */
#define PETAL_MEASURE_PAIRS_FULL 6 /* more pairs came within R than the pair table holds */

/* probe(t, x, Y, out, xdot): Y = (X, Xdot, theta, thetadot) = output(x) (6n), out the probe
 * at (t, Y) and xdot = rhs(x, U) with U = out's first 2n (the step's first RK4 stage), in one
 * evaluation with the arithmetic of the three calls. */
typedef void (*petal_probe_fn)(petal_real t, const petal_real x[], petal_real Y[],
                               petal_real out[], petal_real xdot[]);

/* Per level, the trace holds (in this order): max_i |s_i|, min_i |s_i|, V = 1/2 sum s_i^2,
 * max_i |r_i|, ||r||_2 with r = e - F_pot / lambda (e without a potential), the number of
 * components whose sign(s_i) changed since the previous sample, and the largest ||e|| of one
 * 2-vector of e; then, once per sample, max_i |U_i - U_i(previous sample)| of the applied
 * torques, 1 if a wheel is saturated (|commanded| > |applied|), else 0, and max_i rho_i. */
#define PETAL_TRACE_PER_LEVEL 7
#define PETAL_TRACE_WIDTH(levels) (PETAL_TRACE_PER_LEVEL * (levels) + 3)

/* signals(t, Y, P, out): the n_signals scalar signals the design's requirements name
 * (petal.requirements.signals) at a sample, from its outputs Y (6n) and probe column P. */
typedef void (*petal_signals_fn)(petal_real t, const petal_real Y[], const petal_real P[],
                                 petal_real out[]);

typedef struct {
  petal_probe_fn probe;
  int n_levels;                 /* L >= 1 */
  const int *first;             /* L + 1 component offsets, first[0] = 0, first[L] = m */
  const petal_real *band;       /* L reaching bands: |s_i| > band is "above" */
  const petal_real *lam;        /* L gains lambda_l (F_pot / lambda) */
  int potential;                /* nonzero: the probe has F_pot and its rate */
  const petal_real *torque_limit; /* 2n limits of |U| (applied = clipped), or NULL */
  petal_real divergence_limit;  /* |state| beyond it has diverged (petal.simulation.result) */
  petal_signals_fn signals;     /* the requirements' signals, or NULL (n_signals = 0) */
  int n_signals;                /* >= 0 */
} petal_probe;

/* Outputs of a measured run (every pointer required). */
typedef struct {
  petal_real *trace;        /* column-major: PETAL_TRACE_WIDTH(L) columns of trace_rows reals,
                               sample j of field f at trace[f * trace_rows + j] */
  long trace_rows;          /* capacity of trace in samples (the length of a column) */
  petal_real *probe_first, *probe_last;     /* the probe's outputs at the first and last sample */
  petal_real *outputs_first, *outputs_last; /* X, Xdot, theta, thetadot (6n) at them */
  petal_real *outputs_mid;  /* the same at sample mid_sample (the linearisation point) */
  long mid_sample;          /* in: the sample whose outputs go to outputs_mid */
  petal_real *level_peaks;  /* 2L: max |dF_pot/dt| (0 without), max |tau_l| per level */
  petal_real *peaks;        /* 4: max |U applied|, max |U commanded|, max constraint drift,
                               max rho */
  petal_real *scale_peaks;  /* 2L + 1: max |Z|, max |Zdot| per level, then max |tau_drift| */
  petal_real pair_radius;   /* in: R >= 0 (finite): the pairs within it at a sample are kept */
  long pair_slots;          /* in: the pair table's slots (>= 1); it holds at most
                               pair_slots / 2 pairs (an open-addressing table, half empty) */
  long *pair_robots;        /* 2 pair_slots: slot s holds pair (i, j), i < j, at [2 s] and
                               [2 s + 1]; i = -1 for an empty slot */
  petal_real *pair_min;     /* pair_slots: slot s's min over samples of ||p_i - p_j||^2 */
  long *pair_at;            /* pair_slots: the first sample attaining it */
  long *last_above;         /* m: the last sample with |s_i| > its band, -1 if none */
  long samples;             /* out: samples measured */
  long pairs;               /* out: the pairs in the table */
  petal_real *signals;      /* column-major: n_signals columns of trace_rows reals, signal f of
                               sample j at signals[f * trace_rows + j] (NULL if n_signals = 0) */
} petal_measures;

/* Number of petal_real petal_measure needs in `work`. */
size_t petal_measure_work_size(const petal_model *model, const petal_probe *probe);

/* Number of reals the probe writes: 2n + 2m (4m with a potential) + 2n L + n + 2m + 4n. */
size_t petal_probe_size(const petal_model *model, const petal_probe *probe);

/* Run n_steps RK4 steps of size dt from x (step 0, t = 0) and measure every record_every-th
 * step and the final state. Returns PETAL_OK, an error of petal_simulate (a non-finite probe
 * torque is PETAL_ERR_NONFINITE_OUTPUT), PETAL_ERR_ARGUMENT (also for too few trace rows) or
 * PETAL_MEASURE_DIVERGED (out->samples good samples) or PETAL_MEASURE_PAIRS_FULL (a pair
 * within R found no room in the table: the caller measures again with more slots; no pair is
 * dropped silently). The exits and peaks are written only when it returns PETAL_OK; the pair
 * table is the run's only then (else the pairs up to where it stopped). */
int petal_measure(const petal_model *model, const petal_probe *probe, petal_real dt,
                  long n_steps, long record_every, petal_real x[], petal_real work[],
                  petal_measures *out);

/* Lanes: `lanes` runs of one compiled closed loop at once (petal.codegen.lanes), each operation
 * on a vector of runs. A lane function takes lane-minor arrays (entry i of lane l at
 * a[i * lanes + l]) and the time shared by all lanes, and reports each lane's guards:
 *   f(t, limit, x, Y, out, xdot, bad)
 * bad[l] = 1 if an output Y_i of lane l has !(|Y_i| <= limit) (non-finite, or beyond it),
 * bad[lanes + l] = 1 if one of out's first 2n entries (the torques) is non-finite, else 0.
 *   stage: Y, out = U, xdot as the model's stage (petal_stage_fn) on every lane;
 *   probe: Y, out, xdot as petal_probe_fn on every lane. */
#define PETAL_LANES 4   /* the lane count of every lane function (petal.native.abi.LANES) */
typedef void (*petal_lanes_fn)(petal_real t, petal_real limit, const petal_real x[],
                               petal_real Y[], petal_real out[], petal_real xdot[],
                               petal_real bad[]);
typedef struct {
  int lanes;                    /* PETAL_LANES: the functions' stride (checked) */
  petal_lanes_fn stage;
  petal_lanes_fn probe;
} petal_lanes;

/* Number of petal_real petal_measure_lanes needs in `work`. */
size_t petal_measure_lanes_work_size(const petal_model *model, const petal_probe *probe,
                                     const petal_lanes *lanes);

/* petal_measure of PETAL_LANES runs at once: x holds lane l's state at x[l * n_states ...]
 * (and gets its final state, or its state where it failed), out[l] and rc[l] are lane l's
 * measures and petal_measure's return code for that run; each lane's results are the bits
 * petal_measure gives for its run. A lane that fails stops being measured (its
 * out[l].samples are its good samples); the others go on. A run's exits and peaks are written
 * and its pair table complete when it ends well (petal_measure's too); each lane has its own
 * radius and table (out[l].pair_radius, out[l].pair_slots). Returns PETAL_ERR_ARGUMENT for
 * bad arguments (lanes != PETAL_LANES among them; then no rc is set), else PETAL_OK. */
int petal_measure_lanes(const petal_model *model, const petal_probe *probe,
                        const petal_lanes *lanes, petal_real dt, long n_steps,
                        long record_every, petal_real x[], petal_real work[],
                        petal_measures out[], int rc[]);

#endif /* PETAL_MEASURE_H */
