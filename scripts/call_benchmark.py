"""Benchmark: one public control call of Petal's generated C against CasADi's own C of the same
CasADi Function (``design.controller``), in one harness, double precision, gcc -O2; and Petal's
float call of the same design.

    python scripts/call_benchmark.py [--design sarkar-kar-3x3] [--rounds 31] [--calls 20000]
    python scripts/call_benchmark.py --check      # a short run: both agree, the harness works

Both are compiled into one executable and timed in rotated rounds (round k runs Petal first
when k is even, CasADi first when k is odd), each round ``--calls`` calls on states that change
every call; the figures are the medians over the rounds, in ns per call, and their ratio.
Rounds are timed by the thread's CPU clock, so that on a shared machine the time other
processes take the core from it is not counted (their effect on caches still is).
Each round then times Petal's float build (``float`` reals, ``sinf``…) on the same states
rounded to float. Petal's calls include their guards (the inputs and the outputs finite, U
written only with OK: docs/c-abi.md); CasADi's has none. Every file is compiled with the same
``gcc -O2 -falign-functions=64`` (the host library's own ``-O2 -fPIC -ffp-contract=off
-fno-fast-math`` give the same arithmetic here: x86-64 without FMA has nothing to contract).
The alignment puts each function at a cache line's start, so that the size of one does not
move the other's code across line and fetch-block boundaries: without it, a Petal file whose
guard sum had another shape (a few instructions apart) moved the ratio by 10 %, most of it
CasADi's own time, whose code had not changed. With valgrind installed it also prints the
instructions of one call of each (callgrind, inclusive of libm, with ``LD_BIND_NOW=1`` so that
the dynamic linker's binding of ``sincos`` on the first call, about 690 instructions, is not
counted in it).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

import petal
from petal.codegen import CodegenOptions, generate
from petal.native.compiler import WARNINGS

FLAGS = ["-O2", "-falign-functions=64"]   # every file of the harness (module doc)

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "%(prefix)s.h"
#include "%(fprefix)s.h"
#include "casadi_law.h"

static double now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);   /* not the time other processes run */
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}
static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}
static double t0, X[%(n2)d], Xd[%(n2)d], th[%(n)d], thd[%(n)d], U[%(n2)d], V[%(n2)d];
static float Xf[%(n2)d], Xdf[%(n2)d], thf[%(n)d], thdf[%(n)d], Uf[%(n2)d];
static volatile double sink;
static double work[%(work)d];
static casadi_int iwork[%(iwork)d];

static int run_float(long calls) {
  long k;
  for (k = 0; k < calls; ++k) {
    thf[k %% %(n)d] += 1e-6f;
    if (%(fprefix)s_control((float)t0, Xf, Xdf, thf, thdf, Uf) != 0) return 1;
    sink += Uf[0];
  }
  return 0;
}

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
  double *c = malloc(sizeof(double) * rounds);
  srand(1);
  t0 = 0.7;
  for (i = 0; i < %(n2)d; ++i) {
    X[i] = rand() / (double)RAND_MAX;
    Xd[i] = rand() / (double)RAND_MAX - 0.5;
  }
  for (i = 0; i < %(n)d; ++i) { th[i] = 6.0 * rand() / RAND_MAX - 3.0; thd[i] = 0.1; }
  for (i = 0; i < %(n2)d; ++i) { Xf[i] = (float)X[i]; Xdf[i] = (float)Xd[i]; }
  for (i = 0; i < %(n)d; ++i) { thf[i] = (float)th[i]; thdf[i] = (float)thd[i]; }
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
    s0 = now(); if (run_float(calls)) return 3; c[r] = now() - s0;
  }
  qsort(a, rounds, sizeof(double), cmp);
  qsort(b, rounds, sizeof(double), cmp);
  qsort(c, rounds, sizeof(double), cmp);
  printf("%%.6g %%.6g %%.3g %%.6g\n", a[rounds / 2] / calls * 1e9, b[rounds / 2] / calls * 1e9,
         worst, c[rounds / 2] / calls * 1e9);
  return 0;
}
"""

ONE_CALL = r"""
#include "%(prefix)s.h"
#include "%(fprefix)s.h"
#include "casadi_law.h"
static double X[%(n2)d], Xd[%(n2)d], th[%(n)d], thd[%(n)d], U[%(n2)d], work[%(work)d];
static float Xf[%(n2)d], Xdf[%(n2)d], thf[%(n)d], thdf[%(n)d], Uf[%(n2)d];
static casadi_int iwork[%(iwork)d];
int main(int argc, char **argv) {   /* no argument: Petal; "casadi": CasADi; "float" */
  const double *arg[5];
  double *res[1], t0 = 0.7;
  int i;
  for (i = 0; i < %(n2)d; ++i) { X[i] = 0.1 * i; Xd[i] = 0.01 * i; Xf[i] = (float)X[i]; }
  for (i = 0; i < %(n2)d; ++i) Xdf[i] = (float)Xd[i];
  for (i = 0; i < %(n)d; ++i) { th[i] = 0.3 * i - 1.0; thf[i] = (float)th[i]; }
  arg[0] = &t0; arg[1] = X; arg[2] = Xd; arg[3] = th; arg[4] = thd; res[0] = U;
  if (argc > 1 && argv[1][0] == 'c') return controller(arg, res, iwork, work, 0);
  if (argc > 1) return %(fprefix)s_control(0.7f, Xf, Xdf, thf, thdf, Uf);
  return %(prefix)s_control(t0, X, Xd, th, thd, U);
}
"""


def build(design, folder: Path) -> dict:
    code = generate(design)
    prefix = code.prefix
    code.write(folder)
    # the float build under its own prefix (the runtime files it writes are the same)
    fcode = generate(design, CodegenOptions(precision="float", prefix=f"{prefix}_f"))
    fcode.write(folder)
    f = design.controller
    generator = ca.CodeGenerator("casadi_law.c", {"with_header": True})
    generator.add(f)
    generator.generate(str(folder) + "/")
    values = {"prefix": prefix, "fprefix": fcode.prefix, "n": design.n_robots,
              "n2": 2 * design.n_robots, "work": max(f.sz_w(), 1), "iwork": max(f.sz_iw(), 1)}
    cc = shutil.which("cc") or shutil.which("gcc")
    sources = [str(folder / f"{prefix}.c"), str(folder / "casadi_law.c"),
               str(folder / f"{fcode.prefix}.c")]
    for name, text in (("bench", HARNESS), ("one_call", ONE_CALL)):
        (folder / f"{name}.c").write_text(text % values)
        subprocess.run([cc, *FLAGS, "-I", str(folder), str(folder / f"{name}.c"), *sources,
                        "-o", str(folder / name), "-lm"], check=True, capture_output=True)
    # Petal's own files under the project's strict flags: the harness is not what is measured
    for source in (sources[0], sources[2]):
        subprocess.run([cc, "-O2", "-std=c99", *WARNINGS, "-I", str(folder), "-c",
                        source, "-o", str(folder / "petal.o")], check=True)
    return values


def instructions(folder: Path, which: str, function: str) -> int | None:
    """Instructions of one call of ``function`` (callgrind, inclusive), or None without
    valgrind; ``which`` the one_call argument that makes it ("" Petal, "casadi", "float")."""
    if shutil.which("valgrind") is None:
        return None
    out = folder / f"callgrind.{which or 'petal'}"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                    f"--toggle-collect={function}", str(folder / "one_call"),
                    *([which] if which else [])], check=True, capture_output=True,
                   env={**os.environ, "LD_BIND_NOW": "1"})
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
        values = build(design, folder)
        print(f"call benchmark {args.design}: {rounds} rotated rounds of {calls} calls",
              file=sys.stderr, flush=True)
        out = subprocess.run([str(folder / "bench"), str(calls), str(rounds)], check=True,
                             capture_output=True, text=True).stdout.split()
        petal_ns, casadi_ns, worst, float_ns = map(float, out)
        counts = [instructions(folder, which, function) for which, function in
                  (("", f"{values['prefix']}_control"), ("casadi", "controller"),
                   ("float", f"{values['fprefix']}_control"))]
    print(f"{args.design}, double, gcc {' '.join(FLAGS)}, median of {rounds} rotated rounds"
          " (thread CPU time):")
    print(f"  Petal's {design.name} control call (with its guards) {petal_ns:.1f} ns, "
          f"CasADi's own C {casadi_ns:.1f} ns: ratio {petal_ns / casadi_ns:.3f}")
    print(f"  Petal's float call (with its guards) {float_ns:.1f} ns")
    if None not in counts:
        print(f"  instructions per call (callgrind): Petal {counts[0]:,}, CasADi {counts[1]:,}"
              f" (ratio {counts[0] / counts[1]:.3f}); Petal's float call {counts[2]:,}")
    print(f"  largest |U_petal − U_casadi| / max(1, |U|∞) on one state: {worst:.3g}")
    if not np.isfinite(worst) or worst > 1e-12:
        print("call benchmark: the two calls disagree", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
