"""Benchmark: the wall time of a warm `petal verify` (the build cache holds the design's
libraries), each run a new process, as a user re-running it would see it.

    python scripts/warm_verify_benchmark.py [--robots 9] [--t-final 1] [--repeat 3]

The design is ``sarkar-kar-3x3-scaled`` (9 robots) or, with ``--robots N``, that design scaled
to N robots (:func:`petal.target.onboard_resources.scaled_team`). One run first fills the
cache (its wall time printed, a cold run's if the cache was cold), then ``--repeat`` warm
runs; the best and the median of their wall and CPU (user + system) times are printed.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import petal
from petal.target.onboard_resources import scaled_team

RUN = "import sys; from petal.apps.cli import main; sys.exit(main(sys.argv[1:]))"


def timed(args: list[str]) -> tuple[float, float]:
    """(wall, CPU) seconds of one `petal` run in a new process (the CPU time, user and system,
    is less disturbed than the wall time by other work on the machine)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", RUN, *args], capture_output=True, text=True)
    wall = time.perf_counter() - started
    if proc.returncode not in (0, 1):   # 1: the design fails some check, a valid run
        raise SystemExit(proc.stderr or proc.stdout)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=9)
    ap.add_argument("--t-final", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    base = petal.load("sarkar-kar-3x3-scaled")
    design = base if args.robots == base.n_robots else scaled_team(base, args.robots)
    with tempfile.TemporaryDirectory(prefix="petal-warm-") as folder:
        path = design.save(Path(folder) / "design.toml")
        cli = ["verify", str(path), "--t-final", str(args.t_final), "--quiet"]
        first = timed(cli)
        warm = [timed(cli) for _ in range(args.repeat)]
    print(f"{design.name}: {design.n_robots} robots, petal verify --t-final {args.t_final:g} "
          f"(petal {petal.__version__} from {Path(petal.__file__).parent})")
    walls, cpus = [w for w, _ in warm], [c for _, c in warm]
    print(f"  first run {first[0]:.2f} s; warm over {len(warm)} runs: wall best "
          f"{min(walls):.2f} s, median {statistics.median(walls):.2f} s; CPU best "
          f"{min(cpus):.2f} s, median {statistics.median(cpus):.2f} s")


if __name__ == "__main__":
    main()
