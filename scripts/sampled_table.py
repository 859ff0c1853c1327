"""The sampled-loop table of the README and docs/verification.md: quasi-sliding band per level
(measured / predicted), torque chatter and peak torque for the explicit sign and sat laws and
the implicit law at T = 1, 2 and 5 ms on the paper's case (``sarkar-kar-3x3``, t_final 20 s,
dt = 1e-4, C backend).

    python scripts/sampled_table.py            # print the Markdown table
    python scripts/sampled_table.py --json F   # and the figures as JSON
"""

from __future__ import annotations

import argparse
import json
import sys

from petal.apps.cli import load_with_overrides
from petal.verification import verify

LAWS = ("sign", "sat", "implicit")
PERIODS = (1e-3, 2e-3, 5e-3)


def row(law: str, period: float, design: str = "sarkar-kar-3x3") -> dict:
    d = load_with_overrides(design, [f"simulation.control_period={period}",
                                     f'gains.switching="{law}"'])
    r = verify(d, backend="c")
    return {"law": law, "period": period, "passed": r.passed, "diverged_at": r.diverged_at,
            "failed": [c.name for c in r.failed()],
            "bands": {lv.name: [lv.quasi_sliding_band, lv.predicted_band, lv.band_window]
                      for lv in r.levels},
            "torque_chatter": r.torque_chatter, "peak_torque": r.peak_torque,
            "settling_centroid": r.levels[-1].settling_time}


def markdown(rows: list[dict]) -> str:
    names = list(rows[0]["bands"])
    head = ("| law | T | " + " | ".join(f"{n} band (predicted) [m/s]" for n in names)
            + " | torque chatter [N m] | peak torque [N m] | verify |\n|"
            + "---|" * (len(names) + 5))
    lines = [head]
    for r in rows:
        bands = " | ".join(f"{b[0]:.3g} ({b[1]:.2g})" + ("" if b[2] == "after reaching"
                                                          else " †") for b in r["bands"].values())
        verdict = ("passed" if r["passed"] else f"diverged at {r['diverged_at']:.3g} s"
                   if r["diverged_at"] is not None else "failed: " + ", ".join(r["failed"]))
        lines.append(f"| {r['law']} | {1e3 * r['period']:g} ms | {bands} | "
                     f"{r['torque_chatter']:.3g} | {r['peak_torque']:.4g} | {verdict} |")
    return "\n".join(lines) + ("\n\n† measured over the last quarter of the run (not reached).")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", metavar="FILE")
    args = p.parse_args(argv)
    rows = []
    for period in PERIODS:
        for law in LAWS:
            print(f"sampled_table: {law} at T = {period:g} s", file=sys.stderr, flush=True)
            rows.append(row(law, period))
    print(markdown(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
