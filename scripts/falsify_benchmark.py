"""The falsifier against uniform random search, and the paper's proof-bound suite, timed.

    python scripts/falsify_benchmark.py                # both parts (--part falsifier|suite)
    python scripts/falsify_benchmark.py --seeds 3      # fewer optimiser seeds

    python scripts/falsify_benchmark.py --check        # the small version (the tests')

Part 1 (the falsification competition's figures). Three known failures, each on designs
generated from a seed (:func:`out_of_order`, :func:`close_pass`, :func:`divergence`: the team's
size and ring of slots, the trajectory's speed and direction, the box and the record's
spacing drawn from it), each searched by ``petal falsify`` (the default portfolio) and by a
uniform random search of the same budget (``--methods`` adds its local CMA-ES and
differential evolution), with 10 optimiser seeds each: the rate of seeds that found a
counterexample within the budget, and the median number of simulations to the first one
(the budget where none was found). The falsifier was tuned on the designs of seeds 0–5; the
figures are on :data:`BENCHMARK_DESIGNS`, the check and the tests on :data:`CHECK_DESIGNS`:

* ``out-of-order``: a start whose centroid level reaches its surface before the inter-group
  level (:func:`in_order`: ``always(surface(centroid) > B_c or 100*surface(inter) < 100*B_i)``,
  B the reaching bands);
* ``close-pass``: two robots passing within 3 mm (``always(min_pair_distance >= 0.003)``)
  on their way to their slots, without a potential;
* ``divergence``: the sampled loop at a long control period (``[sweep] vary`` over the periods
  1–20 ms), where some starts diverge at the longest periods only.

Part 2: the whole proof-bound suite of the paper's case (``sarkar-kar-3x3``) on the machine's
cores: the certificates (symbolic per level, interval for ±2 % mass and inertia), 100 tested
runs (``petal sweep``, measured on lanes, with the requirements' verdict per run) and one
falsification (budget 100, two workers), each timed, and their total.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "design"))

import petal  # noqa: E402
from petal.falsification import falsify  # noqa: E402

BUDGET = 300
DT = 2e-3
METHODS = {"portfolio": "falsifier (portfolio)", "cma": "local CMA-ES", "de": "differential "
           "evolution", "random": "uniform random"}


def _bands(design) -> dict[str, float]:
    return {g.name: design.verify.reaching_band * g.reaching_rate * design.simulation.dt
            for g in design.level_gains()}


def _team(rng, sizes: list, radius: tuple[float, float]) -> tuple[list, list]:
    """Groups of ``sizes`` robots on a ring of a radius drawn in ``radius`` [m], each slot's
    angle jittered by up to a fifth of the spacing, consecutive slots in one group."""
    n = sum(sizes)
    r = rng.uniform(*radius)
    angles = 2 * math.pi * (np.arange(n) + rng.uniform(-0.2, 0.2, n)) / n + rng.uniform(0, 7)
    basis = [[round(r * math.cos(a), 3), round(r * math.sin(a), 3)] for a in angles]
    return list(sizes), basis


def _number(x: float) -> str:
    return f"{x:.4g}"


def out_of_order(seed: int):
    """A team moving off at 2.5–3.5 m/s in a random direction: the centroid's surface starts
    near zero only when the team starts about 3 m ahead of the desired centroid, an unlikely
    draw in a 9–11 m box. Requirement: the centroid does not land before the inter level."""
    rng = np.random.default_rng([31, 1, seed])
    groups, basis = _team(rng, [[2, 2], [2, 3], [3, 2]][rng.integers(3)], (1.5, 2.5))
    speed, heading = rng.uniform(2.5, 3.5), rng.uniform(0, 2 * math.pi)
    box = round(float(rng.uniform(9.0, 11.0)), 2)
    base = dict(gains={"epsilon": [0.1, 0.3], "lambda": 1.0, "delta": 1.0},
                simulation={"t_final": 8.0, "dt": DT, "record_every": 5,
                            "initial": {"seed": 0, "box": [box, box]}})
    trajectory = (f"{_number(speed * math.cos(heading))}*t",
                  f"{_number(speed * math.sin(heading))}*t")
    d = petal.new_design(f"out-of-order-{seed}", groups, basis, trajectory, **base)
    return petal.new_design(f"out-of-order-{seed}", groups, basis, trajectory, **base,
                            requirements={"in_order": in_order(_bands(d))}), "in_order"


def in_order(bands: dict) -> str:
    """The centroid stays off its band while the inter level is off its own. The inter term
    is weighted by 100 (the same Boolean meaning): the robustness is then the centroid's
    surface when the inter level lands, K_c × the time between them, not the inter level's
    chatter in its band, which would cap it at about one band on every in-order run."""
    return (f"always(surface(centroid) > {bands['centroid']!r} or "
            f"100*surface(inter) < {100 * bands['inter']!r})")


def close_pass(seed: int):
    """Robots crossing a 14–18 m box to their slots on a ring around a fixed centroid, without
    a potential; the samples 2 or 4 ms apart. Requirement: no two pass within 3 mm."""
    rng = np.random.default_rng([31, 2, seed])
    groups, basis = _team(rng, [[2, 2], [2, 3], [3, 3]][rng.integers(3)], (2.5, 3.5))
    box = round(float(rng.uniform(14.0, 18.0)), 2)
    return petal.new_design(
        f"close-pass-{seed}", groups, basis, ("0", "0"),
        gains={"epsilon": [0.3, 0.3], "lambda": 1.0, "delta": 1.0},
        simulation={"t_final": 6.0, "dt": DT, "record_every": int(rng.integers(1, 3)),
                    "initial": {"seed": 0, "box": [box, box]}},
        requirements={"apart": "always(min_pair_distance >= 0.003)"}), "apart"


def divergence(seed: int):
    """The sampled loop of a team tracking 0.3–0.7 m/s, its control period varied over 1–20
    ms (``[sweep] vary``): at the longest periods some starts diverge. Requirement: the
    sliding variables stay bounded, ``always[2, 4.9](surface(intra) <= 50)`` (a diverged run
    has robustness −∞; 4.9 s is within the last whole period of every period)."""
    rng = np.random.default_rng([31, 3, seed])
    groups, basis = _team(rng, [2, 2], (1.6, 2.4))
    speed, heading = rng.uniform(0.3, 0.7), rng.uniform(0, 2 * math.pi)
    periods = [round(0.001 * k, 3) for k in range(1, 21)]
    return petal.new_design(
        f"divergence-{seed}", groups, basis,
        (f"{_number(speed * math.cos(heading))}*t", f"{_number(speed * math.sin(heading))}*t"),
        gains={"epsilon": [0.1, 0.3], "lambda": 1.0, "delta": 0.8},
        simulation={"t_final": 5.0, "dt": 1e-3, "record_every": 10, "control_period": 0.001,
                    "initial": {"seed": 0, "box": [10.0, 10.0]}},
        sweep={"vary": {"simulation.control_period": {"choice": periods}}},
        requirements={"bounded": "always[2, 4.9](surface(intra) <= 50)"}), "bounded"


CASES = {"out-of-order": out_of_order, "close-pass": close_pass, "divergence": divergence}


def part_falsifier(seeds: int, budget: int, workers: int, methods: list[str],
                   designs: list[int], cases: list[str] | None = None) -> list[tuple]:
    """Each failure class (of ``cases``, default all) on the designs of seeds ``designs``,
    each by ``methods`` with
    optimiser seeds 0 … ``seeds`` − 1; print a line per search and the table; return its
    rows (class, design seed, {method: first counterexample per seed})."""
    print(f"Part 1: the falsifier's methods against uniform random search, budget {budget} "
          f"simulations, designs of seeds {', '.join(map(str, designs))}, {seeds} optimiser "
          f"seeds each, {workers} worker(s)\n")
    rows = []
    for name in cases or CASES:
        for design_seed in designs:
            build = CASES[name]
            design, requirement = build(design_seed)
            found = {}
            for method in methods:
                firsts = []
                for seed in range(seeds):
                    r = falsify(design, requirement=requirement, budget=budget, seed=seed,
                                method=method, workers=workers)
                    firsts.append(r.first_counterexample)
                    print(f"  {design.name} ({design.n_robots} robots) {method} seed {seed}: "
                          + (f"counterexample at simulation {r.first_counterexample}"
                             if r.falsified else f"none in {r.simulations}")
                          + f" (least robustness {r.best.value:.4g})", flush=True)
                found[method] = firsts
            rows.append((name, design_seed, found))
    print("\n| failure | design seed | " + " | ".join(
        f"{METHODS[m]} found | median simulations to the first" for m in methods) + " |")
    print("|---|---|" + "---|---|" * len(methods))
    for name, design_seed, found in rows:
        cells = []
        for method in methods:
            firsts = found[method]
            hits = [f for f in firsts if f is not None]
            median = statistics.median([f if f is not None else budget for f in firsts])
            cells += [f"{len(hits)}/{len(firsts)}", f"{median:g}"]
        print(f"| {name} | {design_seed} | " + " | ".join(cells) + " |")
    return rows


def check(budget: int, cases: list[str] | None = None) -> int:
    """The small version (``--check``): each class on a design of :data:`CHECK_DESIGNS`
    (seeds neither the tuning nor the benchmark used), the falsifier with
    :data:`CHECK_SEEDS` optimiser seeds; 0 when every search found its failure within the
    budget, as the documented 10 of 10 says, 1 otherwise."""
    rows = part_falsifier(CHECK_SEEDS, budget, 1, ["portfolio"], list(CHECK_DESIGNS), cases)
    missed = [(name, d) for name, d, found in rows if None in found["portfolio"]]
    for name, d in missed:
        print(f"check: the falsifier missed {name} on the design of seed {d}")
    return 1 if missed else 0


#: design seeds: tuned on 0–5; the benchmark's figures (docs/verdicts.md) on BENCHMARK_DESIGNS;
#: the check and the tests on CHECK_DESIGNS
BENCHMARK_DESIGNS = (100, 101)
CHECK_DESIGNS = (200,)
CHECK_SEEDS = 2


def part_suite(workers: int) -> None:
    from petal.certificates.report import design_certificates
    from petal.sweeps import run_sweep

    print(f"\nPart 2: the proof-bound suite of sarkar-kar-3x3 on {os.cpu_count()} cores\n")
    paper = petal.load("sarkar-kar-3x3")
    source = dict(paper.source)
    source["certificate"] = {"mass": 0.02, "inertia": 0.02, "turn_rate": [-2.0, 2.0],
                             "speed": [-3.0, 3.0], "acceleration": 10.0, "margin": 0.05}
    b = _bands(paper)
    source["requirements"] = {
        "in_order": in_order(b),
        "separation": "always(min_pair_distance >= 0.45)"}
    design = paper.rebuild(source)
    times = {}
    started = time.perf_counter()
    certificates = design_certificates(design)
    times["certificates"] = time.perf_counter() - started
    for c in certificates:
        extra = (f", margin {c['margin']:.3g} m/s², {c['boxes']} boxes"
                 if c["name"].startswith("interval") else "")
        print(f"  {c['name']}: {c['verdict']}{extra}")
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        result = run_sweep(design, runs=100, out=Path(folder) / "sweep", workers=workers,
                           quiet=True)
    times["100 tested runs"] = time.perf_counter() - started
    checks = result.summary["checks"]
    for name in ("reaching-order", "collision"):
        c = checks[name]
        print(f"  sweep {name}: {c['failed']} of {c['runs']} failed, Wilson 95 % upper "
              f"{c['wilson95'][1]:.3g}")
    started = time.perf_counter()
    r = falsify(design, requirement="in_order", budget=100, seed=0, workers=workers)
    times["one falsification"] = time.perf_counter() - started
    found = (f"counterexample at simulation {r.first_counterexample}" if r.falsified
             else "none")
    print(f"  falsify in_order: {found} of {r.simulations} (least robustness "
          f"{r.best.value:.4g} m/s)")
    print("\n| step | wall time [s] |\n|---|---|")
    for step, seconds in times.items():
        print(f"| {step} | {seconds:.1f} |")
    print(f"| total | {sum(times.values()):.1f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=["falsifier", "suite", "both"], default="both")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--budget", type=int, default=BUDGET)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--methods", default="portfolio,random",
                        help=f"comma-separated subset of {', '.join(METHODS)}")
    parser.add_argument("--designs", default=",".join(map(str, BENCHMARK_DESIGNS)),
                        help="comma-separated design seeds of the generated designs")
    parser.add_argument("--check", action="store_true",
                        help="the small version on held-out designs; exit 1 if the falsifier "
                             "missed a failure")
    args = parser.parse_args()
    if args.check:
        sys.exit(check(args.budget))
    if args.part in ("falsifier", "both"):
        methods = [m.strip() for m in args.methods.split(",")]
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            parser.error(f"--methods: unknown {unknown[0]!r}")
        part_falsifier(args.seeds, args.budget, 1, methods,
                       [int(d) for d in args.designs.split(",")])
    if args.part in ("suite", "both"):
        part_suite(args.workers)


if __name__ == "__main__":
    main()
