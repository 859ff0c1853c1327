"""The falsifier against uniform random search, and the paper's proof-bound suite, timed.

    python scripts/falsify_benchmark.py                # both parts (--part falsifier|suite)
    python scripts/falsify_benchmark.py --seeds 3      # fewer optimiser seeds

Part 1 (the falsification competition's figures). Three known failures on designs built
here, each searched by ``petal falsify`` (random start, then a local and a wide CMA-ES in
turn: the default), by its local CMA-ES and differential-evolution methods (``--methods``)
and by a uniform random search of the same budget, with 10 seeds each: the rate of seeds that
found a counterexample within the budget, and the median number of simulations to the first
one (the budget where none was found):

* ``out-of-order``: a start whose centroid level reaches its surface before the inter-group
  level (:func:`in_order`: ``always(surface(centroid) > B_c or 100*surface(inter) < 100*B_i)``,
  B the reaching bands);
  the trajectory moves off at 3 m/s, so the centroid's surface starts near zero only when the
  team starts about 3 m ahead of the desired centroid, an unlikely draw in a 10 m box;
* ``close-pass``: two robots passing within 3 mm (``always(min_pair_distance >= 0.003)``) in a
  crossing of two pairs, without a potential;
* ``divergence``: the sampled loop at a long control period (``[sweep] vary`` over the periods
  1–20 ms), where about one start in 40 diverges, at 19 and 20 ms only
  (``always[2, 4.9](surface(intra) <= 50)``: bounded sliding variables; a diverged run has
  robustness −∞; 4.9 s is within the last whole period of every period).

Part 2: the whole proof-bound suite of the paper's case (``sarkar-kar-3x3``) on the machine's
cores: the certificates (symbolic per level, interval for ±2 % mass and inertia), 100 tested
runs (``petal sweep``, measured on lanes, with the requirements' verdict per run) and one
falsification (budget 100, two workers), each timed, and their total.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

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


def out_of_order():
    base = dict(gains={"epsilon": [0.1, 0.3], "lambda": 1.0, "delta": 1.0},
                simulation={"t_final": 8.0, "dt": DT, "record_every": 5,
                            "initial": {"seed": 0, "box": [10.0, 10.0]}})
    d = petal.new_design("out-of-order", [2, 2], [[-2, 0], [2, 0], [0, -2], [0, 2]],
                         ("3*t", "0"), **base)
    b = _bands(d)
    return petal.new_design(
        "out-of-order", [2, 2], [[-2, 0], [2, 0], [0, -2], [0, 2]], ("3*t", "0"), **base,
        requirements={"in_order": in_order(b)}), "in_order"


def in_order(bands: dict) -> str:
    """The centroid stays off its band while the inter level is off its own. The inter term
    is weighted by 100 (the same Boolean meaning): the robustness is then the centroid's
    surface when the inter level lands, K_c × the time between them, not the inter level's
    chatter in its band, which would cap it at about one band on every in-order run."""
    return (f"always(surface(centroid) > {bands['centroid']!r} or "
            f"100*surface(inter) < {100 * bands['inter']!r})")


def close_pass():
    return petal.new_design(
        "close-pass", [2, 2], [[-3, 0], [3, 0], [0, -3], [0, 3]], ("0", "0"),
        gains={"epsilon": [0.3, 0.3], "lambda": 1.0, "delta": 1.0},
        simulation={"t_final": 6.0, "dt": DT, "record_every": 1,
                    "initial": {"seed": 0, "box": [16.0, 16.0]}},
        requirements={"apart": "always(min_pair_distance >= 0.003)"}), "apart"


def divergence():
    periods = [round(0.001 * k, 3) for k in range(1, 21)]
    return petal.new_design(
        "divergence", [2, 2], [[-2, 0], [2, 0], [0, -2], [0, 2]], ("0.5*t", "0"),
        gains={"epsilon": [0.1, 0.3], "lambda": 1.0, "delta": 0.8},
        simulation={"t_final": 5.0, "dt": 1e-3, "record_every": 10, "control_period": 0.001,
                    "initial": {"seed": 0, "box": [10.0, 10.0]}},
        sweep={"vary": {"simulation.control_period": {"choice": periods}}},
        requirements={"bounded": "always[2, 4.9](surface(intra) <= 50)"}), "bounded"


CASES = {"out-of-order": out_of_order, "close-pass": close_pass, "divergence": divergence}


def part_falsifier(seeds: int, budget: int, workers: int, methods: list[str]) -> None:
    print(f"Part 1: the falsifier's methods against uniform random search, budget {budget} "
          f"simulations, {seeds} seeds, {workers} worker(s)\n")
    rows = []
    for name, build in CASES.items():
        design, requirement = build()
        found = {}
        for method in methods:
            firsts, started = [], time.perf_counter()
            for seed in range(seeds):
                r = falsify(design, requirement=requirement, budget=budget, seed=seed,
                            method=method, workers=workers)
                firsts.append(r.first_counterexample)
                print(f"  {name} {method} seed {seed}: "
                      + (f"counterexample at simulation {r.first_counterexample}"
                         if r.falsified else f"none in {r.simulations}")
                      + f" (least robustness {r.best.value:.4g})", flush=True)
            found[method] = (firsts, time.perf_counter() - started)
        rows.append((name, found))
    print("\n| failure | " + " | ".join(
        f"{METHODS[m]} found | median simulations to the first" for m in methods)
        + " | wall time (" + " / ".join(METHODS[m] for m in methods) + ") |")
    print("|---|" + "---|---|" * len(methods) + "---|")
    for name, found in rows:
        cells = []
        for method in methods:
            firsts, _ = found[method]
            hits = [f for f in firsts if f is not None]
            median = statistics.median([f if f is not None else budget for f in firsts])
            cells += [f"{len(hits)}/{len(firsts)}", f"{median:g}"]
        wall = " / ".join(f"{found[m][1]:.0f} s" for m in methods)
        print(f"| {name} | " + " | ".join(cells) + f" | {wall} |")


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
    parser.add_argument("--methods", default=",".join(METHODS),
                        help=f"comma-separated subset of {', '.join(METHODS)}")
    args = parser.parse_args()
    if args.part in ("falsifier", "both"):
        methods = [m.strip() for m in args.methods.split(",")]
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            parser.error(f"--methods: unknown {unknown[0]!r}")
        part_falsifier(args.seeds, args.budget, 1, methods)
    if args.part in ("suite", "both"):
        part_suite(args.workers)


if __name__ == "__main__":
    main()
