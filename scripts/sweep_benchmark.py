"""What one sweep run costs, against one ``petal verify`` of the same design, in the same run.

    python scripts/sweep_benchmark.py                           # 1,000 runs of the paper's case
    python scripts/sweep_benchmark.py --runs 100 --design swap-pairs --workers 2

Four commands run one after the other, each in its own process (so each pays its own
``import petal``), with ``time.perf_counter`` around each:

1. ``petal verify DESIGN --quiet`` (the default: the C backend, measured while it integrates;
   once to warm the builds, once timed, with its peak memory) and ``petal verify DESIGN
   --backend casadi --quiet`` (CasADi's VM, every step recorded);
2. ``petal sweep DESIGN --runs N --out DIR --workers K --quiet`` into a fresh folder (the
   compile of the controller included, unless the build cache holds it);
3. the same ``petal sweep`` again, which finds every run done and computes nothing.

Then, in this process (builds warm, best of ``--repeat``): the C integration alone (the
stepper, no records), one measured sweep run (:func:`petal.sweeps.measured_rows.run_measured`,
on the CPU-tuned build that a sweep of 200 runs or more uses), four measured on the lanes of
one loop as a sweep measures them (:func:`~petal.sweeps.measured_rows.run_measured_many`,
:mod:`petal.codegen.lanes`; per run) and one ``verify(design, backend="c")`` recorded and measured,
so the per-run costs compare within one run.

It prints a Markdown table: wall times, the sweep's wall time per run, the ratio of one
``petal verify`` to one sweep run, and the in-process costs. The machine's load during the run
is printed too: on a shared machine every figure scales with it.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def petal(*args: str) -> tuple[float, int]:
    """Wall time and exit code of ``petal ARGS`` in a fresh interpreter."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT / "design"), os.environ.get("PYTHONPATH", "")) if p)}
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "petal.apps.cli", *args], env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - start
    if proc.returncode not in (0, 1):
        sys.exit(f"petal {' '.join(args)} failed ({proc.returncode}): {proc.stderr.strip()}")
    return wall, proc.returncode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--design", default="sarkar-kar-3x3", help="preset or design file")
    parser.add_argument("--runs", type=int, default=1000, help="runs of the sweep (1000)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="sweep worker processes (default: one per CPU)")
    parser.add_argument("--out", help="sweep folder (default: a fresh temporary one)")
    parser.add_argument("--repeat", type=int, default=3, help="in-process repetitions (3)")
    args = parser.parse_args()
    load_before = os.getloadavg()[0]
    petal("verify", args.design, "--quiet")   # builds warm, as every figure below
    verify_wall, verify_code = petal("verify", args.design, "--quiet")
    verify_rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    verify_c_wall, _ = petal("verify", args.design, "--backend", "casadi", "--quiet")
    with tempfile.TemporaryDirectory(prefix="petal-sweep-benchmark-") as tmp:
        out = args.out or str(Path(tmp) / "sweep")
        sweep = ["sweep", args.design, "--runs", str(args.runs), "--out", out,
                 "--workers", str(args.workers), "--quiet"]
        sweep_wall, _ = petal(*sweep)
        again_wall, _ = petal(*sweep)
    per_run = sweep_wall / args.runs
    costs = in_process_costs(args.design, args.repeat)
    print(f"design {args.design}, {args.runs} runs, {args.workers} workers, "
          f"{os.cpu_count()} CPUs, load average {load_before:.1f} before / "
          f"{os.getloadavg()[0]:.1f} after")
    print()
    print("| what | wall time |")
    print("|---|---:|")
    print(f"| one `petal verify {args.design}` (C, measured; exit {verify_code}; peak "
          f"{verify_rss:.0f} MB) | {verify_wall:.1f} s |")
    print(f"| one `petal verify {args.design} --backend casadi` (recorded) "
          f"| {verify_c_wall:.1f} s |")
    print(f"| `petal sweep --runs {args.runs} --workers {args.workers}` | {sweep_wall:.1f} s |")
    print(f"| per sweep run (wall / runs) | {per_run:.3f} s |")
    print(f"| ratio: one verify / one sweep run | {verify_wall / per_run:.1f} × |")
    print(f"| ratio: one verify --backend casadi / one sweep run "
          f"| {verify_c_wall / per_run:.0f} × |")
    print(f"| the same sweep again (complete: nothing computed) | {again_wall:.1f} s |")
    print(f"| in one process, best of {args.repeat}: the C integration alone "
          f"| {costs['integration']:.3f} s |")
    print(f"| … one measured sweep run (integration + figures + checks) "
          f"| {costs['measured']:.3f} s |")
    print(f"| … per run of {costs['lanes-count']:.0f} measured at once on lanes (as a sweep "
          f"measures them) | {costs['lanes']:.3f} s |")
    print(f"| … one `verify(design, backend=\"c\")` (recorded) | {costs['verify']:.3f} s |")
    print(f"| … one `verify(design, backend=\"c\", record=False)` (measured) "
          f"| {costs['verify-measured']:.3f} s |")
    print(f"| … ratio: verify / measured run | {costs['verify'] / costs['measured']:.1f} × |")


def in_process_costs(name: str, repeat: int) -> dict[str, float]:
    """Best-of-``repeat`` wall times in this process, every build warm: the stepper alone over
    the run's steps (no records), one measured run, one verify on the C backend."""
    sys.path.insert(0, str(ROOT / "design"))
    import petal as petal_package
    from petal.codegen.host import build
    from petal.native.abi import LANES
    from petal.simulation.initial import default_initial
    from petal.sweeps.measure import prepare
    from petal.sweeps.measured_rows import run_measured, run_measured_many
    from petal.verification import verify

    design = petal_package.load(name)
    prepare(design, tuned=True, lanes=True)
    lib = build(design)
    spec = design.simulation
    start = spec.initial or default_initial(design)
    x0 = lib.plant.initial_state(start.positions, start.headings, start.speeds,
                                 start.turn_rates)
    steps = int(round(spec.t_final / spec.dt))
    jobs = {"integration": lambda: lib.run(x0, spec.dt, steps, record_every=steps),
            "measured": lambda: run_measured(design, None, None, tuned=True),
            "lanes": lambda: run_measured_many([(design, None, None)] * LANES, tuned=True,
                                               lanes=True),
            "verify": lambda: verify(design, backend="c"),
            "verify-measured": lambda: verify(design, backend="c", record=False)}
    best = {}
    for what, job in jobs.items():
        times = []
        for _ in range(repeat):
            began = time.perf_counter()
            job()
            times.append(time.perf_counter() - began)
        best[what] = min(times)
    best["lanes"] /= LANES   # per run
    best["lanes-count"] = LANES
    return best


if __name__ == "__main__":
    main()
