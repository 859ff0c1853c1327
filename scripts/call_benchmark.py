"""Benchmark: one public control call of Petal's generated C against CasADi's own C of the same
CasADi Function (``design.controller``), in one harness, double precision, gcc -O2.

    python scripts/call_benchmark.py [--design sarkar-kar-3x3] [--rounds 31] [--calls 20000]
    python scripts/call_benchmark.py --check      # a short run: both agree, the harness works

Both are compiled into one executable and timed in rotated rounds (round k runs Petal first
when k is even, CasADi first when k is odd), each round ``--calls`` calls on states that change
every call; the figures are the medians over the rounds, in ns per call, and their ratio.
Petal's call includes its guards (the inputs and the outputs finite, U written only with OK:
docs/c-abi.md); CasADi's has none. With valgrind installed it also prints the instructions of
one call of each (callgrind, inclusive of libm).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

import petal
from petal.codegen import generate
from petal.native.compiler import WARNINGS

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "%(prefix)s.h"
#include "casadi_law.h"

static double now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}
static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}
static double t0, X[%(n2)d], Xd[%(n2)d], th[%(n)d], thd[%(n)d], U[%(n2)d], V[%(n2)d];
static volatile double sink;
static double work[%(work)d];
static casadi_int iwork[%(iwork)d];

static int run_petal(long calls) {
  long k;
  for (k = 0; k < calls; ++k) {
    th[k %% %(n)d] += 1e-9;
    if (%(prefix)s_control(t0, X, Xd, th, thd, U) != 0) return 1;
    sink += U[0];
  }
  return 0;
}
static int run_casadi(long calls) {
  long k;
  const double *arg[5];
  double *res[1];
  arg[0] = &t0; arg[1] = X; arg[2] = Xd; arg[3] = th; arg[4] = thd; res[0] = V;
  for (k = 0; k < calls; ++k) {
    th[k %% %(n)d] += 1e-9;
    if (controller(arg, res, iwork, work, 0) != 0) return 1;
    sink += V[0];
  }
  return 0;
}
int main(int argc, char **argv) {
  long calls = atol(argv[1]);
  int rounds = atoi(argv[2]), r, i;
  double *a = malloc(sizeof(double) * rounds), *b = malloc(sizeof(double) * rounds), worst = 0;
  srand(1);
  t0 = 0.7;
  for (i = 0; i < %(n2)d; ++i) {
    X[i] = rand() / (double)RAND_MAX;
    Xd[i] = rand() / (double)RAND_MAX - 0.5;
  }
  for (i = 0; i < %(n)d; ++i) { th[i] = 6.0 * rand() / RAND_MAX - 3.0; thd[i] = 0.1; }
  {   /* the same state: the same torques (relative to the largest) */
    const double *arg[5];
    double *res[1], big = 0;
    arg[0] = &t0; arg[1] = X; arg[2] = Xd; arg[3] = th; arg[4] = thd; res[0] = V;
    if (%(prefix)s_control(t0, X, Xd, th, thd, U) != 0 ||
        controller(arg, res, iwork, work, 0) != 0) return 3;
    for (i = 0; i < %(n2)d; ++i) {
      double d = U[i] - V[i], m = U[i] < 0 ? -U[i] : U[i];
      d = d < 0 ? -d : d;
      worst = d > worst ? d : worst;
      big = m > big ? m : big;
    }
    worst /= big > 1 ? big : 1;
  }
  for (r = 0; r < rounds; ++r) {
    double s0, s1, s2;
    if (r %% 2 == 0) {
      s0 = now(); if (run_petal(calls)) return 3; s1 = now(); if (run_casadi(calls)) return 3;
      s2 = now(); a[r] = s1 - s0; b[r] = s2 - s1;
    } else {
      s0 = now(); if (run_casadi(calls)) return 3; s1 = now(); if (run_petal(calls)) return 3;
      s2 = now(); b[r] = s1 - s0; a[r] = s2 - s1;
    }
  }
  qsort(a, rounds, sizeof(double), cmp);
  qsort(b, rounds, sizeof(double), cmp);
  printf("%%.6g %%.6g %%.3g\n", a[rounds / 2] / calls * 1e9, b[rounds / 2] / calls * 1e9, worst);
  return 0;
}
"""

ONE_CALL = r"""
#include "%(prefix)s.h"
#include "casadi_law.h"
static double X[%(n2)d], Xd[%(n2)d], th[%(n)d], thd[%(n)d], U[%(n2)d], work[%(work)d];
static casadi_int iwork[%(iwork)d];
int main(int argc, char **argv) {
  const double *arg[5];
  double *res[1], t0 = 0.7;
  int i;
  (void)argv;
  for (i = 0; i < %(n2)d; ++i) { X[i] = 0.1 * i; Xd[i] = 0.01 * i; }
  for (i = 0; i < %(n)d; ++i) th[i] = 0.3 * i - 1.0;
  arg[0] = &t0; arg[1] = X; arg[2] = Xd; arg[3] = th; arg[4] = thd; res[0] = U;
  if (argc > 1) return controller(arg, res, iwork, work, 0);
  return %(prefix)s_control(t0, X, Xd, th, thd, U);
}
"""


def build(design, folder: Path) -> dict:
    code = generate(design)
    prefix = code.prefix
    code.write(folder)
    f = design.controller
    generator = ca.CodeGenerator("casadi_law.c", {"with_header": True})
    generator.add(f)
    generator.generate(str(folder) + "/")
    values = {"prefix": prefix, "n": design.n_robots, "n2": 2 * design.n_robots,
              "work": max(f.sz_w(), 1), "iwork": max(f.sz_iw(), 1)}
    cc = shutil.which("cc") or shutil.which("gcc")
    sources = [str(folder / f"{prefix}.c"), str(folder / "casadi_law.c")]
    for name, text in (("bench", HARNESS), ("one_call", ONE_CALL)):
        (folder / f"{name}.c").write_text(text % values)
        subprocess.run([cc, "-O2", "-I", str(folder), str(folder / f"{name}.c"), *sources,
                        "-o", str(folder / name), "-lm"], check=True, capture_output=True)
    # Petal's own file under the project's strict flags: the harness is not what is measured
    subprocess.run([cc, "-O2", "-std=c99", *WARNINGS, "-I", str(folder), "-c",
                    sources[0], "-o", str(folder / "petal.o")], check=True)
    return values


def instructions(folder: Path, casadi: bool) -> int | None:
    """Instructions of one call (callgrind, inclusive), or None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    out = folder / f"callgrind.{int(casadi)}"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                    "--toggle-collect=" + ("controller" if casadi else "*_control"),
                    str(folder / "one_call"), *(["casadi"] if casadi else [])],
                   check=True, capture_output=True)
    for line in out.read_text().splitlines():
        if line.startswith("summary:") or line.startswith("totals:"):
            return int(line.split()[1])
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", default="sarkar-kar-3x3")
    ap.add_argument("--rounds", type=int, default=31)
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--check", action="store_true", help="a short run (3 rounds of 200 calls)")
    args = ap.parse_args()
    rounds, calls = (3, 200) if args.check else (args.rounds, args.calls)
    design = petal.load(args.design)
    with tempfile.TemporaryDirectory(prefix="petal-call-bench-") as tmp:
        folder = Path(tmp)
        print(f"call benchmark {args.design}: generating and compiling both", file=sys.stderr,
              flush=True)
        build(design, folder)
        print(f"call benchmark {args.design}: {rounds} rotated rounds of {calls} calls",
              file=sys.stderr, flush=True)
        out = subprocess.run([str(folder / "bench"), str(calls), str(rounds)], check=True,
                             capture_output=True, text=True).stdout.split()
        petal_ns, casadi_ns, worst = map(float, out)
        counts = [instructions(folder, casadi) for casadi in (False, True)]
    print(f"{args.design}, double, gcc -O2, median of {rounds} rotated rounds:")
    print(f"  Petal's {design.name} control call (with its guards) {petal_ns:.1f} ns, "
          f"CasADi's own C {casadi_ns:.1f} ns: ratio {petal_ns / casadi_ns:.3f}")
    if None not in counts:
        print(f"  instructions per call (callgrind): Petal {counts[0]:,}, CasADi {counts[1]:,}"
              f" (ratio {counts[0] / counts[1]:.3f})")
    print(f"  largest |U_petal − U_casadi| / max(1, |U|∞) on one state: {worst:.3g}")
    if not np.isfinite(worst) or worst > 1e-12:
        print("call benchmark: the two calls disagree", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
