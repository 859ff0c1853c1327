"""Benchmark: the CPU time of building the plant (petal.model.plant.build_plant) of a 1,000-robot
team of identical robots (sarkar-kar-3x3 scaled, petal.target.onboard_resources.scaled_team), in
each integrated state, best of 3.

    python scripts/plant_benchmark.py [--robots 1000]
"""

from __future__ import annotations

import argparse
import time

import petal
from petal.model.lagrangian import acceleration_model
from petal.model.plant import build_plant
from petal.target.onboard_resources import scaled_team


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=1000)
    args = ap.parse_args()
    acceleration_model()   # the Lagrangian's trees, read once (not what is timed)
    design = scaled_team(petal.load("sarkar-kar-3x3"), args.robots)
    for state in ("constraint-exact", "six-state", "wheel-axis"):
        times = []
        for _ in range(3):
            started = time.process_time()
            build_plant(design.robots, state)
            times.append(time.process_time() - started)
        print(f"{design.n_robots} robots, {state}: build_plant {min(times):.2f} s CPU "
              "(best of 3)")


if __name__ == "__main__":
    main()
