"""The acceptance figures of velocities from positions (docs/verification.md,
``differentiator-error``): the paper's case (``sarkar-kar-3x3``) with the implicit law at
T = 1 ms, 1 mm position noise and the velocities measured exactly, estimated by the
differentiator (L = 300 m/s², L_θ = 5000 rad/s²) or by the difference quotient, verified with
``verify.reaching_band = 50`` and ``verify.reaching_slack = 10`` (the noise widens the band the
surfaces reach and delays reaching by a few periods: stated, not hidden). Per estimator: the
largest velocity error after the settle time (and its RMS), the differentiator's bound, the
formation error RMS (every component of e in Z, t ≥ 10 s) and verify's verdict.

    python scripts/velocity_estimates.py          # the Markdown table
    python scripts/velocity_estimates.py --json F # and the figures as JSON
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from petal.apps.cli import load_with_overrides
from petal.simulation import simulate
from petal.verification import verify
from petal.verification.differentiator import error_bound, noise_bounds, true_rates

BASE = ["simulation.control_period=0.001", 'gains.switching="implicit"',
        "simulation.sensing.position_noise=0.001", "verify.reaching_band=50",
        "verify.reaching_slack=10"]
ESTIMATORS = {
    "measured": [],
    "differentiator": ['simulation.sensing.velocities="differentiator"',
                       "simulation.sensing.differentiator.lipschitz=300",
                       "simulation.sensing.differentiator.heading_lipschitz=5000"],
    "difference": ['simulation.sensing.velocities="difference"']}
SETTLE = 0.5     # s: the differentiator's stated settle time (its default)
FORMATION_FROM = 10.0


def row(name: str, t_final: float | None = None) -> dict:
    d = load_with_overrides("sarkar-kar-3x3", [*BASE, *ESTIMATORS[name]])
    run = simulate(d, backend="c", t_final=t_final)
    report = verify(d, backend="c", t_final=t_final)
    n = d.n_robots
    out = {"estimator": name, "passed": report.passed,
           "failed": [c.name for c in report.failed()]}
    late = run.t >= min(FORMATION_FROM, run.t[-1] / 2)
    out["formation_rms"] = float(np.sqrt(np.mean(run.e[late] ** 2)))
    if run.velocity_estimates is not None:
        keep, rates = true_rates(run)
        judged = keep[:len(run.velocity_estimates)] & (run.t_samples >= SETTLE)
        err = np.abs(run.velocity_estimates - rates[:len(run.velocity_estimates)])[judged]
        out["velocity_error_max"] = float(err[:, :2 * n].max())
        out["velocity_error_rms"] = float(np.sqrt(np.mean(err[:, :2 * n] ** 2)))
        out["turn_rate_error_max"] = float(err[:, 2 * n:].max())
        if name == "differentiator":
            spec = d.simulation.sensing.differentiator
            eps, _ = noise_bounds(d.simulation.sensing, n, len(run.t_samples))
            out["bound"] = float(error_bound(spec.lipschitz, eps, run.loop.period))
            out["noise_bound"] = eps
    return out


def markdown(rows: list[dict]) -> str:
    lines = ["| velocities | max \\|v̂ − ẋ\\| (RMS) [m/s] | bound [m/s] | max \\|ω̂ − θ̇\\| [rad/s] "
             "| formation error RMS [m] | verify |", "|---|---|---|---|---|---|"]
    for r in rows:
        err = (f"{r['velocity_error_max']:.3g} ({r['velocity_error_rms']:.3g})"
               if "velocity_error_max" in r else "0 (exact)")
        bound = f"{r['bound']:.3g}" if "bound" in r else "—"
        lines.append(f"| {r['estimator']} | {err} | {bound} | "
                     f"{r.get('turn_rate_error_max', 0.0):.3g} | {r['formation_rms']:.3g} | "
                     + ("passed" if r["passed"] else "failed: " + ", ".join(r["failed"]))
                     + " |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--t-final", type=float, default=None)
    args = p.parse_args(argv)
    rows = []
    for name in ESTIMATORS:
        print(f"velocity_estimates: {name}", file=sys.stderr, flush=True)
        rows.append(row(name, args.t_final))
    print(markdown(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
