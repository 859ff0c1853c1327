"""Petal's compiled controller on seeded Robotarium scenarios, on the Robotarium's simulator.

    python scripts/robotarium_scenarios.py                    # scenarios 0-99 (--first, --count)
    python scripts/robotarium_scenarios.py --check            # scenarios 0-5 (the tests')

Each scenario (:func:`petal.clients.scenarios.draw`: 2 to 20 GRITSbots in 1 to 5 groups, slots
on polygons, a grid or at random, a still or waving centroid, a seeded start) runs 90 s on the
simulator (:func:`petal.clients.robotarium.run`). A line per scenario gives the simulator's
error counts and the final world-frame formation error; the summary counts the runs with a
simulator error (the filter's promise: none) and the runs that formed (final error < 1 cm).
Exit 1 if any run has a simulator error, or, with ``--check``, if fewer than
``--min-formed`` of the runs formed; the figures are in docs/robotarium.md.
"""

from __future__ import annotations

import argparse
import sys
import time

from petal.clients import robotarium as rc
from petal.clients.scenarios import draw


def run_scenarios(first: int, count: int, out=print) -> tuple[int, int]:
    """(runs with a simulator error, runs that formed) of scenarios first … first + count − 1."""
    with_errors = formed = 0
    for seed in range(first, first + count):
        scenario = draw(seed)
        design = scenario.design()
        started = time.perf_counter()
        run = rc.run(design, poses=rc.arena_start(design, scenario.start_seed))
        errors = sum(run.errors.values())
        with_errors += errors > 0
        formed += run.passed
        out(f"scenario {seed:3d}: {design.n_robots:2d} robots, {scenario.describe()}: simulator "
            f"errors {errors}, final formation error {run.final_formation_error:.2g} m"
            f"{'' if run.passed else '  (not formed)'}  [{time.perf_counter() - started:.1f} s]")
    return with_errors, formed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--check", action="store_true", help="scenarios 0-5, at least 5 formed")
    parser.add_argument("--min-formed", type=int, default=None)
    args = parser.parse_args(argv)
    first, count = (0, 6) if args.check else (args.first, args.count)
    if first < 0 or not 1 <= count <= 10_000:
        print("--first must be ≥ 0 and --count in 1 … 10000", file=sys.stderr)
        return 2
    with_errors, formed = run_scenarios(first, count, out=lambda line: print(line, flush=True))
    print(f"{count} scenarios: {with_errors} with a simulator error, {formed} formed "
          f"(final formation error < {rc.FORMATION_TOLERANCE:g} m)")
    min_formed = args.min_formed if args.min_formed is not None else (5 if args.check else 0)
    return 1 if with_errors or formed < min_formed else 0


if __name__ == "__main__":
    sys.exit(main())
