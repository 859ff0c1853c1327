"""``petal falsify DESIGN --budget N``: the command line of
:func:`petal.falsification.falsify`.

Exit codes: 0 no counterexample within the budget, 1 a counterexample was found (written as
a design file that ``petal verify FILE`` replays bit for bit), 2 bad input.
"""

from __future__ import annotations

import argparse
import shlex

from .._escape import one_line
from .._io import atomic_write_text, dumps_json


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``falsify`` on the ``petal`` command's subparsers."""
    p = subparsers.add_parser(
        "falsify", help="search the declared uncertainty for a run that violates a "
                        "requirement; exit 1 with a replayable counterexample if one is found")
    p.add_argument("design", help="preset name or path to a TOML design file")
    p.add_argument("--requirement", metavar="NAME",
                   help="the requirement to falsify (default: any of [requirements])")
    p.add_argument("--budget", type=int, required=True, metavar="N",
                   help="most simulations")
    p.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    p.add_argument("--method", choices=["portfolio", "cma", "de", "hybrid", "random"],
                   default="portfolio",
                   help="after a random start: portfolio, a local and a wide CMA-ES and new "
                        "starts at the worst parameters in turn (default); cma, a local "
                        "CMA-ES alone; de, differential evolution; "
                        "hybrid, differential evolution then the local CMA-ES; random: uniform "
                        "random search of the same budget")
    p.add_argument("--workers", type=int, metavar="K", default=1,
                   help="worker processes (default 1: this process)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run on Dask: 'local' (a LocalCluster of K workers) or a scheduler "
                        "address such as tcp://host:8786")
    p.add_argument("--out", metavar="DIR", default="counterexample",
                   help="folder for counterexample.toml and falsify.json (default "
                        "./counterexample; only a new, empty or previous counterexample "
                        "folder is written)")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty --out folder that is not a previous "
                        "counterexample (only Petal's own files are written)")
    p.add_argument("--json", metavar="FILE",
                   help="write {verdict, simulations, robustness, counterexample} as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress line per batch")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a design-file key first, as for verify (the counterexample "
                        "file keeps it); repeatable")
    p.set_defaults(func=run_command)
    return p


def run_command(args: argparse.Namespace) -> int:
    from ..design.loader import load_with_overrides
    from .counterexample import write_counterexample
    from .search import falsify

    design = load_with_overrides(args.design, args.set)
    result = falsify(design, requirement=args.requirement, budget=args.budget,
                     seed=args.seed, workers=args.workers, dask=args.dask,
                     method=args.method, progress=not args.quiet)
    best = result.best
    report = {"design": design.name, "requirements": list(result.requirements),
              "verdict": "falsified" if result.falsified else "tested",
              "simulations": result.simulations,
              "first_counterexample": result.first_counterexample,
              "robustness": best.value, "per_requirement": best.values,
              "method": result.method, "seed": args.seed, "wall_time": result.wall_time,
              "counterexample": None}
    if not result.falsified:
        # tested: the budget's runs are not a uniform sample, so no failure-rate bound
        report["note"] = (f"no counterexample in {result.simulations} simulations (a search, "
                          "not a random sample: no failure-rate bound is implied)")
    else:
        path = write_counterexample(design, best.inputs, args.out, {}, force=args.force)
        report["counterexample"] = str(path)
        report["replay"] = shlex.join(["petal", "verify", str(path)])
        write_counterexample(design, best.inputs, args.out, report, force=True)
    print(summary(report))
    if args.json:
        atomic_write_text(args.json, dumps_json(report))
    return 1 if result.falsified else 0


def summary(report: dict) -> str:
    lines = [f"falsify {one_line(report['design'])}: {report['verdict'].upper()} after "
             f"{report['simulations']} simulations ({report['method']}), least robustness "
             f"{report['robustness']:.6g}"]
    if report["counterexample"]:
        lines.append(f"  first counterexample at simulation {report['first_counterexample']}; "
                     f"replay: {report['replay']}")
    else:
        lines.append("  " + report["note"])
    return "\n".join(lines)
