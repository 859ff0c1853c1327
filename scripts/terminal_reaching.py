"""Fixed-time reaching from starts spanning six decades (issue 33's acceptance for the
fixed-time law, docs/concepts.md, "Fixed-time reaching"): the paper's case
(``sarkar-kar-3x3``) with ``gains.switching = "fixed-time"`` verified from N starts whose
initial errors are log-uniform in [10⁻³, 10³] m, every level's reaching time against its
T_max = (1/(1 − a) + 1/(b − 1))/K_k (verify's ``reaching-fixed-time-<level>``).

    python scripts/terminal_reaching.py                 # 200 starts, continuous evaluation
    python scripts/terminal_reaching.py --check         # 10 starts; exit 1 if one is beyond
    python scripts/terminal_reaching.py --period 0.001  # sampled at T, with its allowance
    python scripts/terminal_reaching.py --json F        # and every run's figures as JSON

Start k: every robot displaced from its slot of the desired formation at t = 0 by r_k in its
own random direction (heading uniform, at rest): its initial position error is r_k m. The
first and last starts are r = 10⁻³ and 10³ m exactly, the others log-uniform, stratified
(r_k = 10^(−3 + 6 (k + u_k)/N), u_k uniform in [0, 1)) so that the N starts cover the six
decades evenly. Also reported: the initial error in Z, max_i |e_i(0)| over every level's
components of e = Z − Z_d.

What is checked: the bound is the continuous law's. By default the controller is evaluated
continuously (``simulation.control_period = 0``, every RK4 stage at dt = 1e-4 s, C backend,
measured run): verify requires each level's reaching time (the first t after which
max_i |s_k,i| stays within the band 2 K_k dt) at most T_max + 3 dt. With ``--period T`` the
loop is sampled and the limit is T_max + T + the held torque's predicted drift over the law's
rate where it acts, + 3 T (petal.verification.fixed_time). No torque limit: at 10³ m the
torques are of the order of 10⁷ N m, as the idealised law asks.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

import petal
from petal.apps.cli import load_with_overrides
from petal.design.spec import InitialState
from petal.verification import verify

LOW, HIGH = -3.0, 3.0          # log10 of the displacement range, m
T_FINAL = 4.5                  # s: the centroid's T_max = 4 s at K = 1, and the slack
RUNS, CHECK_RUNS = 200, 10


def design(period: float) -> petal.Design:
    """The paper's case with the fixed-time law, short t_final, sampled at ``period``."""
    return load_with_overrides("sarkar-kar-3x3", [
        'gains.switching="fixed-time"', f"simulation.t_final={T_FINAL}",
        f"simulation.control_period={period}"])


def starts(d: petal.Design, runs: int, seed: int):
    """(r_k, InitialState) of start k (module doc)."""
    rng = np.random.default_rng(seed)
    n = d.n_robots
    slots = d.basis + np.array([float(e.evaluate(0.0, "numpy")) for e in d.trajectory])
    for k in range(runs):
        r = 10.0 ** (LOW + (HIGH - LOW) * (k + rng.uniform()) / runs)
        if k in (0, runs - 1):   # the range's ends themselves
            r = 10.0 ** (LOW if k == 0 else HIGH)
        u = rng.normal(size=(n, 2))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        yield r, InitialState(slots + r * u, rng.uniform(-np.pi, np.pi, n), np.zeros(n),
                              np.zeros(n))


def run_figures(d: petal.Design, r: float, start: InitialState) -> dict:
    """One start's figures: its initial error and, per level, reaching time, T_max, the
    check's limit and verdict."""
    report = verify(d, backend="c", initial=start, record=d.simulation.control_period > 0,
                    certificates=False)
    surfaces = d.symbolic.surfaces(0.0, start.positions.ravel(), np.zeros(2 * d.n_robots))
    error = float(np.abs(np.array(surfaces[0])).max())
    checks = {c.name: c for c in report.checks}
    levels = {}
    for lv in report.levels:
        c = checks.get(f"reaching-fixed-time-{lv.name}")
        levels[lv.name] = {"reaching_time": lv.reaching_time, "T_max": lv.fixed_time_bound,
                           "limit": None if c is None else c.limit,
                           "passed": c is not None and c.passed}
    return {"displacement": r, "initial_error": error, "levels": levels}


def summary(rows: list[dict], period: float) -> tuple[list[str], list[str]]:
    """The printed lines and the failures (one line each)."""
    names = list(rows[0]["levels"])
    errors = [row["initial_error"] for row in rows]
    moved = [row["displacement"] for row in rows]
    how = f"sampled at T = {period:g} s" if period > 0 else "continuous evaluation, dt = 1e-4 s"
    lines = [f"{len(rows)} starts, initial position error {min(moved):.3g} to {max(moved):.3g} m "
             f"per robot (in Z: max|e(0)| {min(errors):.3g} to {max(errors):.3g} m; {how}, "
             "C backend)",
             "| level | T_max [s] | worst reaching [s] | at position error [m] | "
             "worst reach/T_max | limit [s] | within |", "|---|---|---|---|---|---|---|"]
    failures = []
    for name in names:
        per = [(row["levels"][name], row["displacement"]) for row in rows]
        bound = per[0][0]["T_max"]
        reach = [(f["reaching_time"] if f["reaching_time"] is not None else np.inf, e)
                 for f, e in per]
        worst, at = max(reach)
        within = sum(f["passed"] for f, _ in per)
        limit = max(f["limit"] for f, _ in per if f["limit"] is not None)
        lines.append(f"| {name} | {bound:.4g} | {worst:.4g} | {at:.3g} | {worst / bound:.3f} "
                     f"| ≤ {limit:.4g} | {within}/{len(rows)} |")
        failures += [f"{name}: reaching {f['reaching_time']} s beyond its limit {f['limit']} "
                     f"from position error {e:.3g} m" for f, e in per if not f["passed"]]
    return lines, failures


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=None, help=f"starts (default {RUNS})")
    p.add_argument("--check", action="store_true",
                   help=f"{CHECK_RUNS} starts; exit 1 if one reaches beyond its bound")
    p.add_argument("--period", type=float, default=0.0, help="control period T [s] (0)")
    p.add_argument("--seed", type=int, default=33)
    p.add_argument("--json", metavar="FILE", help="write every run's figures as JSON")
    args = p.parse_args(argv)
    runs = args.runs or (CHECK_RUNS if args.check else RUNS)
    if runs < 1 or args.period < 0:
        print("terminal_reaching: --runs must be ≥ 1 and --period ≥ 0", file=sys.stderr)
        return 2
    d = design(args.period)
    rows = [run_figures(d, r, start) for r, start in starts(d, runs, args.seed)]
    lines, failures = summary(rows, args.period)
    print("\n".join(lines))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    for line in failures:
        print("beyond the bound: " + line, file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
