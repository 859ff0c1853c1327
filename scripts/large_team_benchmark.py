"""Large teams: the structured C (``--form structured``) against the straight-line C.

For flat teams of groups of 10 and three-level trees (groups of 10 in supergroups of 10) at
n = 100, 1,000 and 10,000 robots: derive + generate seconds (the design built from its
dictionary, then :func:`petal.codegen.generate`), compile seconds (gcc -O2 -c of
``<prefix>.c``), ns per robot of one ``<prefix>_control`` call (a C loop over calls on one
fixed random state, the best of 15 batches in each of five runs of the harness, the runs of
every build interleaved), and the ratios of the two forms in the same
run. The straight-line form is compiled and timed up to ``--straight-max`` robots (default
100: at 1,000 its unrolled C did not compile within 7 minutes) and derived and generated up
to ``--straight-derive-max`` (default 1,000). ``--crossover`` times both forms on
small flat teams and prints the n from which the structured call is the faster
(:data:`petal.codegen.structured_c.CROSSOVER`).

The closed loop (:func:`closed_loop_table`): robot-steps per second of the compiled closed
loop of a host build (:func:`petal.codegen.host.build`, the runtime's RK4 with the controller
at every stage), RK4 steps × robots over the thread CPU seconds of the stepping alone, for
three-level trees with a potential within a cutoff (b = 1, c = 0.5, r_c = 2 m) at the same
sizes, structured; at 100 robots both forms of the law alone beside each other.
One ``petal verify --t-final 1`` of that design at each size (:func:`verify_row`, a new
process each: wall and CPU seconds, peak resident memory; ``--check``: 100 robots).
``--host-threshold [--potential]`` measures a cold host build plus the default run of both
forms at 10–100 robots (:data:`petal.codegen.host.HOST_STRUCTURED_FROM`). ``--check`` is the
cheap subset a test runs.

    PYTHONPATH=design python3 scripts/large_team_benchmark.py [--check] [--crossover]
    PYTHONPATH=design python3 scripts/large_team_benchmark.py --host-threshold [--potential]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from petal.codegen import CodegenOptions, generate
from petal.design import from_dict

CC = shutil.which("gcc") or shutil.which("cc")

HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include <time.h>
#include "PREFIX.h"

static double now(void) {
  struct timespec ts;
  /* CPU time: a shared machine descheduling the loop does not count */
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static PREFIX_real X[PFX_X_LEN], V[PFX_X_LEN], th[PFX_THETA_LEN], thd[PFX_THETA_LEN],
    U[PFX_U_LEN];

int main(int argc, char **argv) {
  long calls = 1, k;
  int i, batch, rc = 0;
  unsigned long s = 12345u;
  double best = 1e300, t0, sum = 0;
  (void)argc;
  for (i = 0; i < PFX_X_LEN; ++i) {
    s = s * 6364136223846793005ul + 1442695040888963407ul;
    X[i] = (PREFIX_real)(((double)(s >> 11) / 9007199254740992.0 - 0.5) * 40.0);
    s = s * 6364136223846793005ul + 1442695040888963407ul;
    V[i] = (PREFIX_real)((double)(s >> 11) / 9007199254740992.0 - 0.5);
  }
  for (i = 0; i < PFX_THETA_LEN; ++i) {
    th[i] = (PREFIX_real)(0.1 * i);
    thd[i] = (PREFIX_real)(0.01 * (i % 7));
  }
  /* calls per batch: about 0.02 s; the best of 15 batches (the machine may be shared) */
  for (;;) {
    t0 = now();
    for (k = 0; k < calls; ++k) rc |= PREFIX_control((PREFIX_real)(1e-3 * k), X, V, th, thd, U);
    if (now() - t0 > 0.02) break;
    calls *= 2;
  }
  for (batch = 0; batch < 15; ++batch) {
    t0 = now();
    for (k = 0; k < calls; ++k) rc |= PREFIX_control((PREFIX_real)(1e-3 * k), X, V, th, thd, U);
    t0 = (now() - t0) / (double)calls;
    if (t0 < best) best = t0;
  }
  rc |= PREFIX_control((PREFIX_real)0.5, X, V, th, thd, U);
  for (i = 0; i < PFX_U_LEN; ++i) sum += fabs((double)U[i]);
  printf("%.6g %d %.17g\n", best * 1e9, rc, sum);
  return argv == 0;
}
"""


def design_of(groups: list, seed: int = 0, spread: float = 8.0, potential: dict | None = None):
    """A torque design of the groups (random slots, normal with ``spread`` m per axis, a sat
    law with a wide layer; with ``potential`` its ``[potential]`` table)."""
    from petal.model.topology import build_topology

    n = build_topology(groups).n_robots
    rng = np.random.default_rng(seed)
    depth = 3 if isinstance(groups[0], list) else 2
    return from_dict({"name": "large-team", "topology": {"groups": groups},
                      "formation": {"basis": (rng.normal(size=(n, 2)) * spread).tolist()},
                      "trajectory": {"centroid": ["0.5*t", "3*sin(0.2*t)"]},
                      "gains": {"lambda": 1.0, "delta": 1.0, "epsilon": [0.3] * depth,
                                "switching": "sat", "boundary_layer": 1.0},
                      **({"potential": potential} if potential else {})})


def flat(n: int) -> list:
    return [10] * (n // 10)


def three_level(n: int) -> list:
    return [[10] * 10] * (n // 100)


def measure(groups: list, form: str, folder: Path, build: bool = True) -> dict[str, float]:
    """derive + generate [s], compile [s], ns per robot of one call, the .c's bytes, and
    Σ|U_i| at t = 0.5 (the two forms' torques on the same state, compared by :func:`ratios`);
    without ``build`` the first and the bytes only."""
    t0 = time.perf_counter()
    design = design_of(groups)
    code = generate(design, CodegenOptions(form=form))
    derive = time.perf_counter() - t0
    code.write(folder)
    p = code.prefix
    source = folder / f"{p}.c"
    if not build:
        return {"n": design.n_robots, "derive": derive, "bytes": source.stat().st_size}
    t0 = time.perf_counter()
    subprocess.run([CC, "-std=c99", "-O2", "-c", str(source), "-o", str(folder / f"{p}.o")],
                   check=True)
    compile_s = time.perf_counter() - t0
    (folder / "bench.c").write_text(HARNESS.replace("PREFIX", p).replace("PFX", p.upper()))
    subprocess.run([CC, "-std=gnu99", "-O2", f"-I{folder}", str(folder / "bench.c"),
                    str(folder / f"{p}.o"), "-lm", "-o", str(folder / "bench")], check=True)
    ns, abs_sum = run(folder / "bench")
    return {"n": design.n_robots, "derive": derive, "compile": compile_s,
            "ns_per_robot": ns / design.n_robots, "bytes": source.stat().st_size,
            "abs_sum": abs_sum, "exe": folder / "bench"}


def run(exe: Path) -> tuple[float, float]:
    """ns of one call (the harness's best batch) and Σ|U_i| of the harness ``exe``."""
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    if out[1] != "0":
        raise SystemExit(f"{exe}: control returned {out[1]}")
    return float(out[0]), float(out[2])


def table(sizes: list[int], straight_max: int, shapes: dict, derive_max: int = 0,
          rounds: int = 5) -> list[dict]:
    """Both forms at every size of every shape: the straight line built and timed up to
    ``straight_max`` robots, derived and generated only up to ``derive_max``; ns per robot
    the best of ``rounds`` interleaved runs (:func:`refine`)."""
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        tmp = Path(scratch)
        for shape, groups_of in shapes.items():
            for n in sizes:
                for form in ("structured", "straight"):
                    build = form == "structured" or n <= straight_max
                    if not build and n > derive_max:
                        continue
                    folder = Path(tmp) / f"{shape}-{n}-{form}"
                    rows.append({"shape": shape, "form": form,
                                 **measure(groups_of(n), form, folder, build)})
        refine(rows, rounds)
    for row in rows:
        timing = (f"compile {row['compile']:7.2f} s  {row['ns_per_robot']:8.2f} ns/robot"
                  if "compile" in row else "compile and call not run      ")
        print(f"{row['shape']:12s} {row['form']:10s} n={row['n']:6d}  derive+generate "
              f"{row['derive']:7.2f} s  {timing}  .c {row['bytes']:>10,d} B", flush=True)
    return rows


def refine(rows: list[dict], rounds: int) -> None:
    """Each built row's ns per robot: the best of ``rounds`` runs of its harness, every row's
    runs interleaved with the others' (a shared machine's load then hits every form)."""
    for _ in range(rounds - 1):
        for r in rows:
            if "exe" in r:
                r["ns_per_robot"] = min(r["ns_per_robot"], run(r["exe"])[0] / r["n"])


def ratios(rows: list[dict]) -> float:
    """Print the straight-line over structured ratios and the structured ns per robot at the
    largest n over the smallest; return the worst relative difference of the two forms'
    Σ|U_i| on the same state."""
    by = {(r["shape"], r["form"], r["n"]): r for r in rows}
    worst = 0.0
    for (shape, form, n), r in sorted(by.items()):
        if form != "structured":
            continue
        s = by.get((shape, "straight", n))
        if s is not None and "compile" in s:
            worst = max(worst, abs(s["abs_sum"] - r["abs_sum"]) / s["abs_sum"])
            print(f"{shape:12s} n={n:6d}  straight/structured: ns per robot "
                  f"{s['ns_per_robot'] / r['ns_per_robot']:.2f}x, derive+generate "
                  f"{s['derive'] / r['derive']:.1f}x, compile {s['compile'] / r['compile']:.1f}x")
    for shape in sorted({r["shape"] for r in rows}):
        ns = sorted((r["n"], r["ns_per_robot"]) for r in rows
                    if r["shape"] == shape and r["form"] == "structured")
        if len(ns) > 1:
            print(f"{shape:12s} structured ns per robot at n={ns[-1][0]} over n={ns[0][0]}: "
                  f"{ns[-1][1] / ns[0][1]:.2f}")
    print(f"straight vs structured, sum of |U| on the same state: {worst:.2e} relative")
    return worst


def crossover(sizes: list[int], rounds: int = 5) -> int | None:
    """The smallest measured n from which the structured call is faster at every larger
    measured n (None: never), on flat teams (one group below 10 robots)."""
    rows = table(sizes, max(sizes), {"flat": lambda n: [10] * (n // 10) if n >= 10 else [n]},
                 rounds=rounds)
    for n in sizes:
        s, line = (next(r["ns_per_robot"] for r in rows if r["n"] == n and r["form"] == f)
                   for f in ("structured", "straight"))
        print(f"n={n:4d}  best of {rounds}: structured {s:6.2f}, straight {line:6.2f} ns/robot, "
              f"straight/structured {line / s:.2f}")
    by = {(r["form"], r["n"]): r["ns_per_robot"] for r in rows}
    faster = [n for n in sizes if by[("structured", n)] < by[("straight", n)]]
    found = None
    for n in reversed(sizes):
        if n not in faster:
            break
        found = n
    print(f"crossover: structured faster from n = {found} (measured at {sizes})")
    return found


CLOSED_LOOP_POTENTIAL = {"b": 1.0, "c": 0.5, "cutoff": 2.0}
"""The closed-loop figure's potential: repulsion within r_c = 2 m (the grid pair loop)."""


def closed_loop_design(n: int, potential: dict | None = CLOSED_LOOP_POTENTIAL):
    """The closed-loop figure's design: a three-level tree of n robots (groups of 10 in
    supergroups of 10) whose slots spread with the team (0.8 √n m per axis: about the same
    neighbours within r_c at every n, which is what a cutoff is for)."""
    return design_of(three_level(n), spread=0.8 * float(np.sqrt(n)), potential=potential)


def closed_loop(design, form: str, steps: int) -> dict:
    """Robot-steps per second of the compiled closed loop of ``design`` in ``form``
    (:func:`petal.codegen.host.build`, then ``CompiledDesign.run``: the runtime's RK4, the
    controller at every stage): steps × robots over the thread CPU seconds of the stepping
    alone (not the build, which is timed apart in wall seconds), from the design's
    initial state; and the final state's finiteness."""
    from petal.codegen.host import build
    from petal.simulation.initial import initial_state

    t0 = time.perf_counter()
    lib = build(design, form=form)
    build_s = time.perf_counter() - t0
    assert lib.form == form, (lib.form, form)
    x = initial_state(design)
    dt = design.simulation.dt
    lib.run(x, dt, 2, record_every=2)   # the library's pages touched once
    c0 = time.thread_time()
    _, x_end = lib.run(x, dt, steps, record_every=steps)
    cpu = time.thread_time() - c0
    return {"n": design.n_robots, "form": form, "build": build_s, "steps": steps,
            "robot_steps_per_s": steps * design.n_robots / cpu,
            "finite": bool(np.isfinite(x_end).all())}


def closed_loop_table(sizes: list[int], straight_at: list[int],
                      robot_steps: int = 2_000_000) -> list[dict]:
    """:func:`closed_loop` of the structured form with :data:`CLOSED_LOOP_POTENTIAL` at
    ``sizes`` (about ``robot_steps`` robot-steps each, at least 20 steps), and at
    ``straight_at`` both forms of the law without the potential (the straight line's fused
    stage would hold all n(n−1)/2 pairs: at 50 robots it did not compile in 14 minutes,
    ``--host-threshold --potential``); each row printed, and the straight over structured
    ratio of robot-steps per second."""
    rows = []
    runs = [(n, "structured", CLOSED_LOOP_POTENTIAL) for n in sizes]
    runs += [(n, form, None) for n in straight_at for form in ("structured", "straight")]
    for n, form, potential in runs:
        row = closed_loop(closed_loop_design(n, potential), form, max(20, robot_steps // n))
        row["potential"] = potential is not None
        rows.append(row)
        law = "law + potential" if potential else "law alone      "
        print(f"closed loop three-level {law} {form:10s} n={n:6d}  build {row['build']:7.2f} s  "
              f"{row['steps']:6d} RK4 steps  {row['robot_steps_per_s']:12,.0f} "
              f"robot-steps/s  finite {row['finite']}", flush=True)
    by = {(r["form"], r["n"], r["potential"]): r["robot_steps_per_s"] for r in rows}
    for n in straight_at:
        print(f"closed loop three-level law alone n={n:6d}  straight/structured robot-steps/s "
              f"{by[('straight', n, False)] / by[('structured', n, False)]:.2f}")
    return rows


VERIFY_RUN = "import sys; from petal.apps.cli import main; sys.exit(main(sys.argv[1:]))"
#: A small process that runs the verify and reports its exit code, CPU seconds and peak RSS
#: (KiB) by ``wait4``: forked from this benchmark, the verify would count the pages this
#: process had mapped at the fork in its peak (Linux keeps ru_maxrss across exec).
MEASURED_CHILD = ("import json, os, subprocess, sys; p = subprocess.Popen(sys.argv[1:], "
                  "stdout=subprocess.DEVNULL); _, s, r = os.wait4(p.pid, 0); "
                  "print(json.dumps([os.waitstatus_to_exitcode(s), r.ru_utime + r.ru_stime, "
                  "r.ru_maxrss]))")


def verify_row(n: int, t_final: float = 1.0) -> dict:
    """One ``petal verify DESIGN --t-final 1`` of :func:`closed_loop_design` (three levels,
    the potential within its cut-off) in a new process: its wall seconds, CPU seconds (user +
    system) and peak resident memory (``wait4``'s ru_maxrss of that process alone), and its
    exit code (0 or 1: a verdict; the random slots are not reached in 1 s, so 1 is expected).
    The build cache is used as found (a warm one holds the library)."""
    with tempfile.TemporaryDirectory(prefix="petal-large-verify-") as folder:
        path = closed_loop_design(n).save(Path(folder) / "design.toml")
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", MEASURED_CHILD, sys.executable, "-c",
                               VERIFY_RUN, "verify", str(path), "--t-final", f"{t_final:g}",
                               "--quiet"], capture_output=True, text=True)
        wall = time.perf_counter() - t0
    try:
        code, cpu, peak_kib = json.loads(proc.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        raise SystemExit(f"petal verify of {n} robots: {proc.stderr[-400:]}") from None
    if code not in (0, 1):
        raise SystemExit(f"petal verify of {n} robots: exit {code}: {proc.stderr[-400:]}")
    row = {"n": n, "wall": wall, "cpu": cpu, "peak_gb": peak_kib * 1024 / 2**30, "rc": code}
    print(f"verify three-level + potential cutoff n={n:6d}  --t-final {t_final:g}  wall "
          f"{row['wall']:7.1f} s  CPU {row['cpu']:7.1f} s  peak {row['peak_gb']:5.2f} GiB  "
          f"exit {row['rc']}", flush=True)
    return row


def host_threshold(sizes: list[int], steps: int, potential: dict | None) -> int | None:
    """Both forms' host builds of flat groups of 10 (``potential``: with that table) at
    ``sizes``: the wall seconds of a cold build (a fresh build cache, its runtime objects
    built first), the thread CPU seconds of one RK4 step (the mean of ``steps``), and the
    total for the design's default run (t_final / dt steps); returns the smallest measured n
    from which the structured total is the smaller at every larger measured n (the figures of
    :data:`petal.codegen.host.HOST_STRUCTURED_FROM`)."""
    import os

    from petal.codegen.host import build
    from petal.simulation.initial import initial_state

    totals, per_step, per_build = {}, {}, {}
    for n in sizes:
        design = design_of(flat(n), spread=0.8 * float(np.sqrt(n)), potential=potential)
        default_steps = round(design.simulation.t_final / design.simulation.dt)
        for form in ("straight", "structured"):
            with tempfile.TemporaryDirectory() as cache:
                before = os.environ.get("PETAL_CACHE")
                os.environ["PETAL_CACHE"] = cache
                try:
                    build(design_of([3]), form="straight")   # the runtime's objects
                    t0 = time.perf_counter()
                    lib = build(design, form=form)
                    build_s = per_build[form] = time.perf_counter() - t0
                finally:
                    if before is None:
                        del os.environ["PETAL_CACHE"]
                    else:
                        os.environ["PETAL_CACHE"] = before
            x = initial_state(design)
            t0 = time.thread_time()
            lib.run(x, design.simulation.dt, steps, record_every=steps)
            step_s = (time.thread_time() - t0) / steps
            totals[form, n] = build_s + step_s * default_steps
            per_step[form, n] = step_s
            print(f"host build flat {form:10s} n={n:4d}  cold build {build_s:7.2f} s  "
                  f"{step_s * 1e6:9.2f} us/step  {default_steps} steps "
                  f"{step_s * default_steps:7.2f} s  total {totals[form, n]:7.2f} s", flush=True)
        print(f"host build flat n={n:4d}  straight/structured: cold build "
              f"{per_build['straight'] / per_build['structured']:.1f}x, step "
              f"{per_step['straight', n] / per_step['structured', n]:.2f}x, default run "
              f"{totals['straight', n] / totals['structured', n]:.2f}x", flush=True)
    found = None
    for n in reversed(sizes):
        if totals["structured", n] > totals["straight", n]:
            break
        found = n
    print(f"host threshold: structured total the smaller from n = {found} (measured at {sizes}, "
          f"potential {potential})")
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="the cheap subset a test runs")
    parser.add_argument("--crossover", action="store_true",
                        help="time both forms on small flat teams and print the crossover")
    parser.add_argument("--host-threshold", action="store_true",
                        help="cold host build + run wall time of both forms at 20-100 robots")
    parser.add_argument("--potential", action="store_true",
                        help="--host-threshold with a potential (b=1, c=0.5, cutoff=2)")
    parser.add_argument("--straight-max", type=int, default=100,
                        help="the largest team the straight-line form is compiled and timed "
                             "for (at 1,000 its gcc -O2 compile did not finish in 7 minutes)")
    parser.add_argument("--straight-derive-max", type=int, default=1000,
                        help="the largest team the straight-line form is derived and "
                             "generated for")
    parser.add_argument("--verify-only", action="store_true",
                        help="only the petal verify rows (100, 1,000, 10,000 robots)")
    args = parser.parse_args(argv)
    if args.verify_only:
        for n in [100] if args.check else [100, 1000, 10000]:
            verify_row(n)
        return 0
    if args.crossover:
        crossover([3, 5, 10, 20, 30, 50, 100] if not args.check else [10, 100])
        return 0
    if args.host_threshold:
        host_threshold([10] if args.check else [10, 20, 30, 50, 100],
                       200 if args.check else 5000,
                       CLOSED_LOOP_POTENTIAL if args.potential else None)
        return 0
    sizes = [100, 1000] if args.check else [100, 1000, 10000]
    rows = table(sizes, args.straight_max, {"flat": flat, "three-level": three_level},
                 0 if args.check else args.straight_derive_max)
    loops = (closed_loop_table(sizes, [], 200_000) if args.check else
             closed_loop_table(sizes, [100]))
    finite = all(r["finite"] for r in loops)
    for n in ([100] if args.check else sizes):
        verify_row(n)
    return 0 if ratios(rows) <= 1e-12 and finite else 1


if __name__ == "__main__":
    sys.exit(main())
