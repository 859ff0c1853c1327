"""The README's collision-avoidance comparison: the Gaussian potential, the CBF safety filter
and both, on ``crossing-groups``, ``head-on`` and ``circle-swap`` (C backend, each preset's
own t_final and dt), plus the filter without its right-hand rule.

Columns: min distance over the run, colliding pairs (centre distance below r_i + r_j), the
filter's deadlock verdict, time to formation (the slowest level's settling time), peak
torque, and generated-C operations per robot: machine instructions of one ``<prefix>_control``
call at the run's closest approach (valgrind callgrind, gcc -O2) divided by n.

    python scripts/safety_table.py            # print the Markdown table
    python scripts/safety_table.py --json F   # and the figures as JSON
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from petal.codegen import generate
from petal.design import from_dict, load
from petal.verification import verify
from petal.verification.metrics import min_pair_distance

POTENTIAL = {"b": 10.0, "c": 2.0}
VARIANTS = {"potential": (True, None), "CBF": (False, {"method": "cbf"}),
            "both": (True, {"method": "cbf"}),
            "CBF, no right-hand rule": (False, {"method": "cbf", "deadlock_resolution": False})}
HARNESS = r"""
#include "PREFIX.h"
static const double t0 = T0, X[] = {XS}, Xdot[] = {VS}, theta[] = {TH}, thetadot[] = {W};
static double U[2 * N];
__attribute__((noinline)) int bench(void)
{
    return PREFIX_control(t0, X, Xdot, theta, thetadot, U);
}
int main(void) { return bench(); }
"""


def variant(name: str, potential: bool, safety: dict | None):
    source = json.loads(json.dumps(load(name).source))
    source.pop("potential", None)
    source.pop("safety", None)
    source.get("verify", {}).pop("min_distance", None)   # the comparison is the distance itself
    if potential:
        source["potential"] = dict(POTENTIAL)
    if safety:
        source["safety"] = dict(safety)
    return from_dict(source)


def operations(design, k: int, run) -> float | None:
    """Instructions of one control call at sample k of the run, per robot (callgrind)."""
    if shutil.which("valgrind") is None:
        return None
    code = generate(design)
    arrays = {"XS": run.X[k], "VS": run.Xdot[k], "TH": run.theta[k], "W": run.thetadot[k]}
    src = HARNESS.replace("PREFIX", code.prefix).replace("2 * N", str(2 * design.n_robots))
    src = src.replace("T0", repr(float(run.t[k])))
    for key, values in arrays.items():
        src = src.replace("{" + key + "}", "{" + ", ".join(repr(float(v)) for v in values) + "}")
    with tempfile.TemporaryDirectory(prefix="petal-safety-table-") as tmp:
        folder = Path(tmp)
        for file, text in code.files.items():
            (folder / file).write_text(text)
        (folder / "bench.c").write_text(src)
        exe, out = folder / "bench", folder / "cg.out"
        subprocess.run(["gcc", "-std=c99", "-O2", "-g", "-I", str(folder), str(folder / "bench.c"),
                        str(folder / f"{code.prefix}.c"), "-o", str(exe), "-lm"], check=True)
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        "--toggle-collect=bench", str(exe)], capture_output=True, check=False)
        total = re.search(r"^summary:\s+(\d+)", out.read_text(), re.M)
    return int(total.group(1)) / design.n_robots


def row(name: str, label: str) -> dict:
    potential, safety = VARIANTS[label]
    d = variant(name, potential, safety)
    r = verify(d, backend="c")
    radii = np.array([p.radius for p in d.robots])
    _, _, near = min_pair_distance(r.run.X, radii=radii)   # R reaches every r_i + r_j
    collisions = int(np.sum(near.distance < radii[near.i] + radii[near.j]))
    settle = [lv.settling_time for lv in r.levels]
    closest = int(np.searchsorted(r.run.t, r.closest_pairs[0]["time"]))
    return {"design": name, "variant": label, "passed": r.passed,
            "failed": [c.name for c in r.failed()], "min_distance": r.min_distance,
            "collisions": collisions, "deadlock": r.deadlock if safety else None,
            "min_barrier": r.min_barrier,
            "formation_time": None if None in settle else max(settle),
            "peak_torque": r.peak_torque, "ops_per_robot": operations(d, closest, r.run)}


def markdown(rows: list[dict]) -> str:
    lines = ["| design | avoidance | min distance [m] | colliding pairs | deadlock | "
             "time to formation [s] | peak torque [N m] | C ops per robot | `petal verify` |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        dead = "—" if r["deadlock"] is None else ("**yes**" if r["deadlock"] else "no")
        form = "not formed" if r["formation_time"] is None else f"{r['formation_time']:.3g}"
        ops = "—" if r["ops_per_robot"] is None else f"{r['ops_per_robot']:,.0f}"
        verdict = "passes" if r["passed"] else "fails: " + ", ".join(r["failed"][:4])
        lines.append(f"| `{r['design']}` | {r['variant']} | {r['min_distance']:.3f} | "
                     f"{r['collisions']} | {dead} | {form} | {r['peak_torque']:.3g} | {ops} | "
                     f"{verdict} |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--designs", nargs="+", default=["crossing-groups", "head-on", "circle-swap"])
    args = p.parse_args(argv)
    rows = []
    for name in args.designs:
        for label in VARIANTS:
            print(f"safety_table: {name}, {label}", file=sys.stderr, flush=True)
            rows.append(row(name, label))
    print(markdown(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
