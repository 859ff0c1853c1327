"""runtime/petal_measure.c on its own: strict C99, clean under AddressSanitizer and
UndefinedBehaviorSanitizer, the stepper's states bit for bit (the generated model's three
calls against the host model's fused stage and probe, petal.codegen.stage), its error codes; its
lanes (petal.codegen.lanes) give each lane the bits of its run alone, a failing lane alone."""

from __future__ import annotations

import shutil
import subprocess

from petal.codegen import CodegenOptions, generate
from petal.codegen.host import host_sources
from petal.codegen.lanes import LanePrinter
from petal.codegen.measuring import SIMD_FLAGS, probe_function, probe_source
from petal.codegen.stage import stage_function
from petal.model.plant import build_plant
from petal.native.compiler import WARNINGS
from petal.native.runtime_files import runtime_dir

from .real import small_design

CC = shutil.which("cc") or shutil.which("gcc")

HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "petal_measure.h"
#include "PREFIX.h"
#include "PREFIX_model.h"
extern const petal_model PREFIX_host_model;
void PREFIX_probe(petal_real t, const petal_real x[], petal_real Y[], petal_real out[],
                  petal_real xdot[]);
void PREFIX_stage_lanes(petal_real t, petal_real limit, const petal_real x[], petal_real Y[],
                        petal_real out[], petal_real xdot[], petal_real bad[]);
void PREFIX_probe_lanes(petal_real t, petal_real limit, const petal_real x[], petal_real Y[],
                        petal_real out[], petal_real xdot[], petal_real bad[]);
enum { N = PFX_N_ROBOTS, NS = PFX_N_STATES, L = LEVELS, STEPS = 400, EVERY = 3,
       ROWS = (STEPS + EVERY - 1) / EVERY + 1, PROBE = PROBE_SIZE, SLOTS = 2 * N * N };
static petal_real trace[ROWS * PETAL_TRACE_WIDTH(L)], trace_ok[ROWS * PETAL_TRACE_WIDTH(L)];
static petal_real pmin_ok[SLOTS], samples_X[ROWS * 2 * N];
static long probots_ok[2 * SLOTS], pat_ok[SLOTS], pairs_ok;
static petal_real radius;
typedef struct {
  petal_real trace[ROWS * PETAL_TRACE_WIDTH(L)], pf[PROBE], pl[PROBE], of[6 * N], ol[6 * N];
  petal_real om[6 * N], lp[2 * L], peaks[4], scale[2 * L + 1], pmin[SLOTS];
  long probots[2 * SLOTS], pat[SLOTS], above[2 * N];
} lane_out;
static lane_out lane_buf[PETAL_LANES];
static petal_real lane_work[PETAL_LANES * (6 * NS + 40 * N + 2 * PROBE + 64)];
/* the pair table against every pair's squared distance at every sample of the same run, taken
 * from a recorded run of the same states (petal_simulate's records): the pairs within R, their
 * least squares bit for bit and first samples, and none beyond R */
static int pairs_match(const petal_measures *o, const petal_real *X, long rows, petal_real R) {
  long s, count = 0, a, b, j;
  for (a = 0; a < N; ++a) {
    for (b = a + 1; b < N; ++b) {
      petal_real best = (petal_real)HUGE_VAL;
      long at = 0, found = -1;
      for (j = 0; j < rows; ++j) {
        const petal_real dx = X[j * 2 * N + 2 * b] - X[j * 2 * N + 2 * a];
        const petal_real dy = X[j * 2 * N + 2 * b + 1] - X[j * 2 * N + 2 * a + 1];
        const petal_real d2 = dx * dx + dy * dy;
        if (d2 < best) {
          best = d2;
          at = j;
        }
      }
      for (s = 0; s < o->pair_slots; ++s) {
        if (o->pair_robots[2 * s] == a && o->pair_robots[2 * s + 1] == b) found = s;
      }
      if ((best <= R * R) != (found >= 0)) return 0;
      if (found >= 0 && (o->pair_min[found] != best || o->pair_at[found] != at)) return 0;
      count += found >= 0;
    }
  }
  return count == o->pairs;
}
static void point(petal_measures *o, lane_out *b) {
  o->trace = b->trace;
  o->trace_rows = ROWS;
  o->probe_first = b->pf;
  o->probe_last = b->pl;
  o->outputs_first = b->of;
  o->outputs_last = b->ol;
  o->outputs_mid = b->om;
  o->mid_sample = ROWS / 2;
  o->level_peaks = b->lp;
  o->peaks = b->peaks;
  o->scale_peaks = b->scale;
  o->pair_radius = radius;
  o->pair_slots = SLOTS;
  o->pair_robots = b->probots;
  o->pair_min = b->pmin;
  o->pair_at = b->pat;
  o->last_above = b->above;
}
int main(void) {
  const int first[L + 1] = {FIRST};
  const petal_real band[L] = {BAND}, lam[L] = {LAMBDA}, limit[2 * N] = {LIMIT};
  petal_probe probe;
  petal_measures out;
  petal_real x0[NS], xa[NS], xb[NS], xc[NS], work[8 * N + 5 * NS + 16 * N + 2 * PROBE + 64];
  petal_real pf[PROBE], pl[PROBE], of[6 * N], ol[6 * N], om[6 * N], lp[2 * L], peaks[4];
  petal_real scale[2 * L + 1], pmin[SLOTS], record[(STEPS + 1) * 2 * N], rx[NS];
  long probots[2 * SLOTS], pat[SLOTS], above[2 * N], done = 0;
  petal_records rec;
  int i, rc;
  probe.probe = PREFIX_probe;
  probe.n_levels = L;
  probe.first = first;
  probe.band = band;
  probe.lam = lam;
  probe.potential = 1;
  probe.torque_limit = limit;
  probe.divergence_limit = (petal_real)1e6;
  out.trace = trace;
  out.trace_rows = ROWS;
  out.probe_first = pf;
  out.probe_last = pl;
  out.outputs_first = of;
  out.outputs_last = ol;
  out.outputs_mid = om;
  out.mid_sample = ROWS / 2;
  out.level_peaks = lp;
  out.peaks = peaks;
  out.scale_peaks = scale;
  out.pair_radius = radius;
  out.pair_slots = SLOTS;
  out.pair_robots = probots;
  out.pair_min = pmin;
  out.pair_at = pat;
  out.last_above = above;
  if (petal_measure_work_size(&PREFIX_model, &probe) > sizeof work / sizeof work[0]) return 1;
  if ((long)petal_probe_size(&PREFIX_model, &probe) != PROBE) return 2;
  for (i = 0; i < NS; ++i) x0[i] = (petal_real)((i * 7) % 11) - 5;
  if (!PREFIX_host_model.stage || PREFIX_model.stage) return 10;
  for (i = 0; i < NS; ++i) xa[i] = xb[i] = xc[i] = x0[i];
  rc = petal_simulate(&PREFIX_model, (petal_real)2e-3, 0, STEPS, 1, 0, xa, work, NULL, &done);
  if (rc != PETAL_OK || done != STEPS) return 3;
  rc = petal_simulate(&PREFIX_host_model, (petal_real)2e-3, 0, STEPS, 1, 0, xc, work, NULL,
                      &done);
  if (rc != PETAL_OK || done != STEPS || memcmp(xa, xc, sizeof xa) != 0) return 11;
  /* the pairs: against a recorded run's samples (steps j EVERY, then the final state, whose
   * positions are the state's first 2n: this plant's state starts with p) */
  for (i = 0; i < NS; ++i) rx[i] = x0[i];
  rec.X = record;
  rec.Xdot = rec.theta = rec.thetadot = rec.U = NULL;
  if (petal_simulate(&PREFIX_model, (petal_real)2e-3, 0, STEPS, 1, 0, rx, work, &rec, &done) !=
      PETAL_OK) return 40;
  for (i = 0; i < ROWS - 1; ++i) memcpy(samples_X + i * 2 * N, record + i * EVERY * 2 * N,
                                        2 * N * sizeof(petal_real));
  memcpy(samples_X + (ROWS - 1) * 2 * N, rx, 2 * N * sizeof(petal_real));
  /* R a hair above the least distance of the middle pair (sorted by least distance): that pair
   * is within R by 1e-12 of it, the farther half beyond: a radius or grid a shade short fails */
  {
    petal_real least[N * (N - 1) / 2], swap;
    int a, b, q = 0, k;
    long j;
    for (a = 0; a < N; ++a) {
      for (b = a + 1; b < N; ++b, ++q) {
        least[q] = (petal_real)HUGE_VAL;
        for (j = 0; j < ROWS; ++j) {
          const petal_real dx = samples_X[j * 2 * N + 2 * b] - samples_X[j * 2 * N + 2 * a];
          const petal_real dy = samples_X[j * 2 * N + 2 * b + 1] - samples_X[j * 2 * N + 2 * a + 1];
          if (dx * dx + dy * dy < least[q]) least[q] = dx * dx + dy * dy;
        }
      }
    }
    for (a = 1; a < q; ++a) {
      for (k = a; k > 0 && least[k - 1] > least[k]; --k) {
        swap = least[k];
        least[k] = least[k - 1];
        least[k - 1] = swap;
      }
    }
    radius = (petal_real)sqrt((double)least[q / 2]) * (petal_real)(1 + 1e-12);
    out.pair_radius = radius;
  }
  rc = petal_measure(&PREFIX_host_model, &probe, (petal_real)2e-3, STEPS, EVERY, xb, work,
                     &out);
  if (rc != PETAL_OK || out.samples != ROWS) return 4;
  if (memcmp(xa, xb, sizeof xa) != 0) return 5;
  memcpy(trace_ok, trace, sizeof trace);
  if (!pairs_match(&out, samples_X, ROWS, radius)) return 41;
  if (out.pairs != N * (N - 1) / 4 + 1) return 42;   /* the middle pair and the nearer half */
  memcpy(pmin_ok, pmin, sizeof pmin);
  memcpy(probots_ok, probots, sizeof probots);
  memcpy(pat_ok, pat, sizeof pat);
  pairs_ok = out.pairs;
  /* a table one pair too small is full: an error code, not a shorter table */
  out.pair_slots = 2 * (out.pairs - 1) + 1;
  for (i = 0; i < NS; ++i) xb[i] = x0[i];
  if (petal_measure(&PREFIX_host_model, &probe, (petal_real)2e-3, STEPS, EVERY, xb, work,
                    &out) != PETAL_MEASURE_PAIRS_FULL || out.pairs != pairs_ok - 1) return 43;
  out.pair_slots = SLOTS;
  out.pair_radius = -1;
  if (petal_measure(&PREFIX_host_model, &probe, (petal_real)2e-3, STEPS, EVERY, xb, work,
                    &out) != PETAL_ERR_ARGUMENT) return 44;
  out.pair_radius = radius;
  for (i = 0; i < ROWS * PETAL_TRACE_WIDTH(L); ++i) {
    if (!isfinite(trace[i]) || trace[i] < 0) return 6;
  }
  if (peaks[0] > limit[0] || peaks[1] < peaks[0]) return 7;
  out.trace_rows = ROWS - 1;
  for (i = 0; i < NS; ++i) xb[i] = x0[i];
  if (petal_measure(&PREFIX_host_model, &probe, (petal_real)2e-3, STEPS, EVERY, xb, work,
                    &out) != PETAL_ERR_ARGUMENT) return 8;
  out.trace_rows = ROWS;
  for (i = 0; i < NS; ++i) xb[i] = x0[i] * (petal_real)1e7;
  if (petal_measure(&PREFIX_host_model, &probe, (petal_real)2e-3, STEPS, EVERY, xb, work,
                    &out) != PETAL_MEASURE_DIVERGED || out.samples != 0) return 9;
  {
    /* lanes: lanes 0 and 2 run x0 (each the scalar run's bits), lane 1 runs off at 9e5 m/s
     * and fails a few samples in (as the scalar loop fails it: code, samples, state), lane 3
     * starts elsewhere; a failing lane leaves the others alone */
    petal_lanes lanes;
    petal_measures lo[PETAL_LANES];
    petal_real lx[PETAL_LANES * NS], runaway[NS];
    int lrc[PETAL_LANES], l, runaway_rc;
    long runaway_samples;
    for (i = 0; i < NS; ++i) runaway[i] = x0[i];
    for (i = 0; i < N; ++i) {
      runaway[2 * i] = (petal_real)9.9e5 + (petal_real)i;   /* p_i */
      runaway[2 * N + 2 * i] = (petal_real)9e5;            /* pdot_i along heading 0 */
      runaway[2 * N + 2 * i + 1] = 0;
      runaway[4 * N + i] = 0;                              /* theta_i */
    }
    for (i = 0; i < NS; ++i) xb[i] = runaway[i];
    runaway_rc = petal_measure(&PREFIX_host_model, &probe, (petal_real)2e-3, STEPS, EVERY, xb,
                               work, &out);
    runaway_samples = out.samples;
    if (runaway_rc == PETAL_OK || runaway_samples < 1 || runaway_samples >= ROWS) return 30;
    lanes.lanes = PETAL_LANES;
    lanes.stage = PREFIX_stage_lanes;
    lanes.probe = PREFIX_probe_lanes;
    if (petal_measure_lanes_work_size(&PREFIX_host_model, &probe, &lanes) >
        sizeof lane_work / sizeof lane_work[0]) return 20;
    for (l = 0; l < PETAL_LANES; ++l) {
      point(&lo[l], &lane_buf[l]);
      for (i = 0; i < NS; ++i) {
        lx[l * NS + i] = l == 1 ? runaway[i] : l == 3 ? x0[i] + (petal_real)0.5 : x0[i];
      }
    }
    if (petal_measure_lanes(&PREFIX_host_model, &probe, &lanes, (petal_real)2e-3, STEPS, EVERY,
                            lx, lane_work, lo, lrc) != PETAL_OK) return 21;
    if (lrc[0] != PETAL_OK || lrc[2] != PETAL_OK || lrc[3] != PETAL_OK) return 22;
    if (lrc[1] != runaway_rc || lo[1].samples != runaway_samples) return 23;
    if (memcmp(lx + NS, xb, sizeof xa) != 0) return 31;   /* the state where it failed */
    for (l = 0; l < PETAL_LANES; l += 2) {
      if (lo[l].samples != ROWS || memcmp(lx + l * NS, xa, sizeof xa) != 0) return 24;
      if (memcmp(lane_buf[l].trace, trace_ok, sizeof trace_ok) != 0) return 25;
      if (memcmp(lane_buf[l].peaks, peaks, sizeof peaks) != 0) return 26;
      if (memcmp(lane_buf[l].above, above, sizeof above) != 0) return 27;
      if (lo[l].pairs != pairs_ok || memcmp(lane_buf[l].pmin, pmin_ok, sizeof pmin_ok) != 0 ||
          memcmp(lane_buf[l].probots, probots_ok, sizeof probots_ok) != 0 ||
          memcmp(lane_buf[l].pat, pat_ok, sizeof pat_ok) != 0) return 32;
    }
    if (memcmp(lx + 3 * NS, xa, sizeof xa) == 0) return 28;
    lanes.lanes = PETAL_LANES + 1;
    if (petal_measure_lanes(&PREFIX_host_model, &probe, &lanes, (petal_real)2e-3, STEPS, EVERY,
                            lx, lane_work, lo, lrc) != PETAL_ERR_ARGUMENT) return 29;
  }
  puts("ok");
  return 0;
}
"""


def test_measure_loop_under_sanitizers(tmp_path):
    design = small_design(potential={"b": 4.0, "c": 2.0}, robot={"max_torque": 0.6})
    plant = build_plant(design.robots, design.simulation.state, design.torque_limits)
    code = generate(design, CodegenOptions(precision="double"), plant=plant)
    code.write(tmp_path)
    p = code.prefix
    (tmp_path / "probe.c").write_text(probe_source(design, p, plant))
    (tmp_path / "stage.c").write_text(host_sources(design, plant, p, "double")[f"{p}_stage.c"])
    lanes = {"stage": stage_function(design, plant), "probe": probe_function(design, plant)}
    (tmp_path / "lanes.c").write_text(LanePrinter().source(p, lanes, 2 * design.n_robots,
                                                   "petal_measure.h"))
    n, levels = design.n_robots, design.topology.levels
    gains = design.level_gains()
    values = {
        "LEVELS": str(len(levels)),
        "PROBE_SIZE": str(2 * n + 4 * 2 * n + 2 * n * len(levels) + n + 4 * 2 * n),
        "FIRST": ", ".join(str(lv.slice().start) for lv in levels) + f", {2 * n}",
        "BAND": ", ".join(repr(design.verify.reaching_band * g.reaching_rate * 2e-3)
                          for g in gains),
        "LAMBDA": ", ".join(repr(g.lam) for g in gains),
        "LIMIT": ", ".join(["0.6"] * 2 * n)}
    text = HARNESS.replace("PREFIX", p).replace("PFX", p.upper())
    for key, value in values.items():
        text = text.replace(key, value)
    (tmp_path / "harness.c").write_text(text)
    rt = runtime_dir()
    exe = tmp_path / "harness"
    subprocess.run([CC, *WARNINGS, *SIMD_FLAGS, "-O0", "-g", "-fsanitize=address,undefined",
                    "-fno-sanitize-recover=all", "-DPETAL_REAL=double", f"-I{rt}",
                    f"-I{tmp_path}", str(tmp_path / "harness.c"), str(tmp_path / "probe.c"),
                    str(tmp_path / "stage.c"), str(tmp_path / "lanes.c"),
                    str(tmp_path / f"{p}.c"), str(tmp_path / f"{p}_model.c"),
                    str(rt / "petal_stepper.c"), str(rt / "petal_measure.c"), "-lm", "-o",
                    str(exe)], check=True, capture_output=True, text=True)
    proc = subprocess.run([str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", (proc.returncode, proc.stderr)
