"""``petal sweep DESIGN --runs N --out DIR``: the command line of :func:`petal.sweeps.run_sweep`.

Exit codes: 0 the sweep is complete (and every ``[sweep] require`` holds), 1 a required check's
upper 95 % Wilson bound exceeds its limit, 2 bad input (raised as a DesignError for the CLI's
``main`` to print).
"""

from __future__ import annotations

import argparse
import shlex
from collections.abc import Sequence
from typing import Any

from .._escape import one_line
from ..design.loader import load_with_overrides as load_design
from .runner import SweepResult, run_sweep


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``sweep`` on the ``petal`` command's subparsers; its handler is
    :func:`run_command` (``set_defaults(func=…)``)."""
    p = subparsers.add_parser(
        "sweep", help="run a design many times (initial states, plant errors, sampled keys) "
                      "and report failure rates; exit 1 if a [sweep] require fails")
    p.add_argument("design", help="preset name or path to a TOML design file")
    p.add_argument("--runs", type=int, metavar="N", help="number of runs (overrides sweep.runs)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="sweep folder: sweep.json, runs.parquet, summary.json, plots/")
    p.add_argument("--workers", type=int, metavar="K",
                   help="worker processes (default: one per CPU; 1 runs in this process)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run on Dask: 'local' starts a LocalCluster of K workers, or a "
                        "scheduler address such as tcp://host:8786 (needs petal[dask])")
    p.add_argument("--resume", action="store_true",
                   help="finish the sweep in DIR (the default: runs already there are kept)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--junit", metavar="FILE",
                   help="write JUnit XML, one test case per required check")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a design-file key first, as for verify (checked before any "
                        "run; part of the sweep: a folder of the same sweep with other values "
                        "is refused); repeatable")
    p.set_defaults(func=run_command)
    return p


def run_command(args: argparse.Namespace, *, run_function=None) -> int:
    """Run ``petal sweep`` for parsed ``args``; print the summary; return the exit code.
    ``run_function`` replaces the simulation (tests)."""
    design = load_design(args.design, args.set)
    result = run_sweep(design, runs=args.runs, out=args.out, workers=args.workers,
                       dask=args.dask, resume=True, quiet=args.quiet, junit=args.junit,
                       run_function=run_function)
    print(summary_text(result, args.set))
    return result.exit_code


def summary_text(result: SweepResult, sets: Sequence[str] = ()) -> str:
    """The text ``petal sweep`` prints: runs passed, each check's failures, rate, Wilson
    interval and limit, the verdict and where the files are; the replay hint repeats the
    sweep's ``--set`` overrides (``sets``), without which its folder is another sweep's."""
    s: dict[str, Any] = result.summary
    lines = [f"sweep {one_line(s['design'])}: {s['passed']} of {s['runs']} runs passed "
             f"({result.computed} computed now)"]
    if s["checks"]:
        width = max(len(name) for name in s["checks"]) + 2
        lines.append(f"  {'check':<{width}}{'failed':>8}  {'rate':<10}{'95 % Wilson':<24}limit")
        for name, c in s["checks"].items():
            lo, hi = c["wilson95"]
            rate = "n/a" if c["rate"] is None else f"{c['rate']:.4g}"
            req = s["require"].get(name)
            limit = "" if req is None else (f"{req['limit']:.4g} "
                                            f"{'ok' if req['passed'] else 'EXCEEDED'}")
            lines.append(f"  {one_line(name):<{width}}{c['failed']:>8}  {rate:<10}"
                         f"{f'[{lo:.4g}, {hi:.4g}]':<24}{limit}")
    falsified = [(name, c["first_failed_run"]) for name, c in s["checks"].items()
                 if c.get("verdict") == "falsified"]
    tested = sum(1 for c in s["checks"].values() if c.get("verdict") == "tested")
    lines.append(f"verdicts (docs/verdicts.md): tested {tested}, falsified {len(falsified)}"
                 + (f"; replay the first failure of {one_line(falsified[0][0])} with petal "
                    f"verify DESIGN{''.join(' --set ' + shlex.quote(one_line(v)) for v in sets)}"
                    f" --sweep-run {result.directory} {falsified[0][1]}"
                    if falsified else ""))
    lines.append(f"verdict: {s['verdict']}  ({result.directory}/runs.parquet, summary.json, "
                 "plots/)")
    return "\n".join(line.rstrip() for line in lines)
