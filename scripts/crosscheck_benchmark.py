"""Benchmark: the closed loop of a 50-robot team for 10 s at a 1 ms step, on the MuJoCo plant
(petal.engine) and on Petal's Lagrangian plant (the compiled sampled loop), in the same run,
with the ratio of their wall times.

    python scripts/crosscheck_benchmark.py [--robots 50] [--t-final 10] [--dt 1e-3]

The team: groups of 10 robots on a grid 4 m apart, each starting within 0.5 m of its slot,
headed along the trajectory and cruising at its speed, gains within traction (the engine's
wheels roll; the run's slip is printed). Both loops run the compiled controller once per
1 ms step (zero-order hold); each is timed from its first step to its last (the builds are
cached and loaded before), the best of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import petal
from petal.codegen.host import build
from petal.engine.loop import simulate_engine
from petal.simulation import simulate


def team(n: int, t_final: float, dt: float):
    """n robots (groups of 10), near their slots, moving off with the trajectory."""
    rng = np.random.default_rng(0)
    per, groups = 10, [10] * (n // 10) + ([n % 10] if n % 10 else [])
    basis = np.array([[4.0 * (i % per), 4.0 * (i // per)] for i in range(n)])
    basis -= basis.mean(axis=0)
    start = basis + rng.uniform(-0.5, 0.5, basis.shape)
    return petal.new_design(
        f"bench-{n}", groups, basis, ("0.5*t", "0"),
        gains={"lambda": 1.0, "delta": [0.05, 0.1, 0.1], "epsilon": [0.3, 0.3],
               "switching": "implicit"},
        simulation={"t_final": t_final, "dt": dt, "control_period": dt, "record_every": 10,
                    "initial": {"positions": start.tolist(), "headings": [0.0] * n,
                                "speeds": [0.5] * n}})


def best(fn, repeat: int):
    times, out = [], None
    for _ in range(repeat):
        out = fn()
        times.append(out.wall_time)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=50)
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    design = team(args.robots, args.t_final, args.dt)
    started = time.perf_counter()
    build(design)   # generate and compile once (cached), outside the timing
    print(f"{design.name}: {design.n_robots} robots, {len(design.topology.levels)} levels; "
          f"controller built in {time.perf_counter() - started:.1f} s")
    steps = round(args.t_final / args.dt)
    t_engine, engine = best(lambda: simulate_engine(design, progress=True), args.repeat)
    t_petal, lagrangian = best(lambda: simulate(design, backend="c", progress=True), args.repeat)
    slip = engine.meta["engine"]
    gap = np.abs(engine.X - lagrangian.X).max()
    robot_steps = design.n_robots * steps
    print(f"{design.n_robots} robots x {args.t_final:g} s at dt = {args.dt:g} s "
          f"({steps} steps, control every step):")
    print(f"  MuJoCo plant          {t_engine:8.2f} s  ({robot_steps / t_engine:,.0f} "
          f"robot-steps/s; diverged: {engine.diverged_at})")
    print(f"  Petal's plant (C)     {t_petal:8.2f} s  ({robot_steps / t_petal:,.0f} "
          f"robot-steps/s)")
    print(f"  ratio MuJoCo / Petal  {t_engine / t_petal:8.1f} x")
    print(f"  engine wheel slip: peak {slip['peak']:.3g} m/s, "
          f"{100 * slip['slipping_fraction']:.3g} % of the samples over "
          f"{slip['threshold']:g} m/s; largest position difference {gap:.3g} m")


if __name__ == "__main__":
    main()
