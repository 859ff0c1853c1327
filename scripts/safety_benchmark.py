"""Generated-C operations per robot of the CBF safety filter with its grid neighbour search,
from 100 to 10,000 robots at a fixed density (the README's benchmark).

Counts machine instructions executed by one call of the generated filter (grid build,
neighbour queries, rows, Hildreth sweeps) under valgrind's callgrind, divided by the team
size, and prints them with their ratio to the smallest team: flat means O(n·k). For contrast
it counts the all-pairs filter (k = n − 1, the CasADi form's structure) up to 1,000 robots.
Instruction counts are deterministic (no timing): the team is drawn by a fixed xorshift in C.

    python scripts/safety_benchmark.py                 # Markdown table
    python scripts/safety_benchmark.py --sizes 100 1000
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from petal.codegen.safety_c import cbf_c_source, grid_c_source
from petal.law.barrier import SafetySpec

DENSITY = 0.5          # robots per m² (mean spacing about 1.4 m against D = 0.42 m)
HARNESS = r"""
#include <stdio.h>
static double X[2 * N], V[2 * N], A[2 * N], a[2 * N], d[4];
static unsigned long long state = 88172645463325252ULL;
static double uniform(void)
{
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return (double)(state >> 11) / 9007199254740992.0;
}
__attribute__((noinline)) int bench_filter(void) { return P_cbf_filter(X, V, A, a, d); }
int main(void)
{
    int i;
    for (i = 0; i < 2 * N; ++i) {
        X[i] = SIDE * uniform();
        V[i] = uniform() - 0.5;
        A[i] = 4.0 * (uniform() - 0.5);
    }
    bench_filter();
    printf("%g %g %g %g\n", d[0], d[1], d[2], d[3]);
    return 0;
}
"""


def instructions(n: int, neighbors, folder: Path) -> tuple[int, str]:
    """(instructions of one bench_filter call, its diag line) for n robots."""
    spec = SafetySpec(radii=(0.2,) * n, max_acceleration=1.0, gain=1000.0, neighbors=neighbors)
    side = (n / DENSITY) ** 0.5
    source = (grid_c_source("P", "double", n) + cbf_c_source("P", "double", spec, n)
              + HARNESS.replace("2 * N", f"{2 * n}").replace("SIDE", repr(side)))
    c, exe, out = folder / f"b{n}.c", folder / f"b{n}", folder / f"cg{n}.out"
    c.write_text(source)
    subprocess.run(["gcc", "-std=c99", "-O2", "-g", str(c), "-o", str(exe), "-lm"], check=True)
    run = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                          "--toggle-collect=bench_filter", str(exe)], capture_output=True,
                         text=True, check=True)
    total = re.search(r"^summary:\s+(\d+)", out.read_text(), re.M)
    return int(total.group(1)), run.stdout.strip()


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000])
    p.add_argument("--k", type=int, default=8, help="k nearest (default 8)")
    p.add_argument("--radius", type=float, default=2.0, help="radius variant [m] (default 2)")
    p.add_argument("--all-pairs-up-to", type=int, default=1000)
    args = p.parse_args(argv)
    if shutil.which("valgrind") is None or shutil.which("gcc") is None:
        print("safety_benchmark: needs gcc and valgrind", file=sys.stderr)
        return 2
    variants = [(f"k = {args.k} nearest", lambda n: args.k),
                (f"radius {args.radius:g} m", lambda n: float(args.radius)),
                ("all pairs (k = n − 1)", lambda n: n - 1)]
    print("| neighbours | " + " | ".join(f"n = {n:,}" for n in args.sizes) + " |")
    print("|---|" + "---|" * len(args.sizes))
    with tempfile.TemporaryDirectory(prefix="petal-safety-bench-") as tmp:
        for label, neighbors in variants:
            cells, base = [], None
            for n in args.sizes:
                if label.startswith("all") and n > args.all_pairs_up_to:
                    cells.append("—")
                    continue
                print(f"safety_benchmark: {label}, n = {n}", file=sys.stderr, flush=True)
                count, _ = instructions(n, neighbors(n), Path(tmp))
                per = count / n
                base = base or per
                cells.append(f"{per:,.0f} ({per / base:.2f}×)")
            print(f"| {label} | " + " | ".join(cells) + " |")
    print(f"\nInstructions per robot of one filter call (callgrind, gcc -O2, double), random "
          f"team at {DENSITY:g} robots/m²; in parentheses the ratio to n = {args.sizes[0]:,}.")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
