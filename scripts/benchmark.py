"""Benchmark: closed-loop simulation, Python (CasADi VM) backend against the compiled C backend,
measured in the same run, and generated code size against the number of robots.

    python scripts/benchmark.py [--t-final 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import petal
from petal.codegen import generate
from petal.codegen.host import build
from petal.design import from_dict
from petal.simulation import simulate
from petal.simulation.continuous import _run_casadi


def timed(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-final", type=float, default=5.0)
    args = ap.parse_args()
    design = petal.load("sarkar-kar-3x3")
    lib = build(design)  # compile once, outside the timing (cached)
    dt = design.simulation.dt
    steps = int(round(args.t_final / dt))
    plant = lib.plant
    init = design.simulation.initial
    x0 = plant.initial_state(init.positions, init.headings, init.speeds, init.turn_rates)

    class NoProgress:
        def update(self, _):
            pass

    # the integration loops alone (recording every step), then whole simulate() calls
    t_py, (_, xa) = timed(lambda: _run_casadi(design, plant, x0, dt, steps, 1, NoProgress()))
    t_c, (_, xb) = timed(lambda: lib.run(x0, dt, steps, 1))
    diff = np.abs(xa - xb).max()
    t_py_all, _ = timed(lambda: simulate(design, t_final=args.t_final), repeat=1)
    t_c_all, _ = timed(lambda: simulate(design, t_final=args.t_final, backend="c"), repeat=1)
    print(f"closed loop, sarkar-kar-3x3, {steps} RK4 steps (dt = {design.simulation.dt}):")
    print(f"  python/casadi backend {t_py:.3f} s, c backend {t_c:.3f} s, "
          f"ratio {t_py / t_c:.1f}x, max |x_py - x_c| at t_final = {diff:.3g}")
    print(f"  whole simulate() incl. surfaces and records: python {t_py_all:.3f} s, "
          f"c {t_c_all:.3f} s, ratio {t_py_all / t_c_all:.1f}x")
    print("generated controller+plant C size against robots (three-level trees):")
    rng = np.random.default_rng(0)
    base = None
    for n, groups in ((9, [[3], [3], [3]]), (100, [[10] * 5] * 2), (1000, [[10] * 10] * 10)):
        d = from_dict({"name": f"bench-{n}", "topology": {"groups": groups},
                       "formation": {"basis": (rng.normal(size=(n, 2)) * 10).tolist()},
                       "trajectory": {"centroid": ["t", "0"]},
                       "gains": {"epsilon": 0.2}})
        size = len(generate(d).files[f"bench_{n}.c"])
        base = base or size / n
        print(f"  {n:5d} robots: {size:10d} bytes, {size / n:8.0f} bytes/robot "
              f"({size / n / base:.2f}x of 9), {d.symbolic.n_operations} operations")


if __name__ == "__main__":
    main()
