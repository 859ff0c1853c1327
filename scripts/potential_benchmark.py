"""Generated-C operations per robot of the collision-avoidance potential with a cut-off (the
grid pair loop, f and ḟ) and of the whole control call, from 100 to 10,000 robots at a fixed
density (the README's benchmark).

Counts machine instructions executed by one call under valgrind's callgrind, divided by the
team size, and prints them with their ratio to the smallest team: flat means O(n·k).

* pair loop: ``<prefix>_potential_eval`` of :mod:`petal.codegen.potential_c` (grid build, radius-r_c
  queries, f and ḟ of every pair within r_c);
* all pairs: the same pair arithmetic over all n(n−1)/2 pairs, the structure of the CasADi
  form (``petal.model.potential.repulsion`` and its ``jtimes`` rate);
* control call: the generated ``<prefix>_control_eval`` of a design with ``potential.cutoff``
  (pair loop, then the CasADi-emitted law given f, ḟ); its C takes minutes to compile at
  n = 1,000 and is not built beyond (``--control-up-to``). The all-pairs CasADi controller
  that the C held before is reported by its SX instruction count only (compiling it takes
  gcc more than 7 minutes and 5 GB at n = 100).

The team is drawn by a fixed xorshift in C (positions uniform in a square at the density,
velocities, headings), so the counts are deterministic.

    python scripts/potential_benchmark.py                          # Markdown table
    python scripts/potential_benchmark.py --sizes 100 1000 --control-up-to 100
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from petal.codegen.c_printer import CPrinter
from petal.codegen.potential_c import control_eval_lines, potential_c_source
from petal.codegen.safety_c import grid_c_source
from petal.design import from_dict
from petal.law.derive import law_given_potential
from petal.model.potential import PotentialSpec

DENSITY = 0.5          # robots per m², as the filter's benchmark
CUTOFF = 2.0           # r_c [m]: about π r_c² DENSITY ≈ 6 neighbours within r_c
B, C = 3.0, 2.0
COMMON = r"""
#include <math.h>
#include <stdio.h>
static unsigned long long state = 88172645463325252ULL;
static double uniform(void)
{
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return (double)(state >> 11) / 9007199254740992.0;
}
"""
PAIR_MAIN = r"""
static double X[2 * NN], V[2 * NN], f[2 * NN], fdot[2 * NN];
__attribute__((noinline)) void bench(void) { CALL; }
int main(void)
{
    int i;
    double sum = 0;
    for (i = 0; i < 2 * NN; ++i) {
        X[i] = SIDE * uniform();
        V[i] = uniform() - 0.5;
    }
    bench();
    for (i = 0; i < 2 * NN; ++i) sum += fabs(f[i]) + fabs(fdot[i]);
    printf("%.17g\n", sum);
    return 0;
}
"""
# The template's pair arithmetic over every pair i < j (no neighbour search).
ALL_PAIRS = r"""
static void all_pairs(const double X[], const double Xdot[], double f[], double fdot[])
{
    int i, j;
    for (i = 0; i < 2 * NN; ++i) f[i] = fdot[i] = 0.0;
    for (i = 0; i < NN; ++i) {
        for (j = i + 1; j < NN; ++j) {
            double dx = X[2 * i] - X[2 * j], dy = X[2 * i + 1] - X[2 * j + 1];
            double r2 = dx * dx + dy * dy;
            double q = fmax(0.0, 1.0 - r2 / RC2);
            double e = BB * exp(-(r2 / CC)), g = e * ((q * q) * q);
            double dvx = Xdot[2 * i] - Xdot[2 * j], dvy = Xdot[2 * i + 1] - Xdot[2 * j + 1];
            double s = -2.0 * (e * (q * q)) * (q / CC + 3.0 / RC2) * (dx * dvx + dy * dvy);
            f[2 * i] += g * dx;
            f[2 * i + 1] += g * dy;
            f[2 * j] -= g * dx;
            f[2 * j + 1] -= g * dy;
            fdot[2 * i] += s * dx + g * dvx;
            fdot[2 * i + 1] += s * dy + g * dvy;
            fdot[2 * j] -= s * dx + g * dvx;
            fdot[2 * j + 1] -= s * dy + g * dvy;
        }
    }
}
"""
CONTROL_MAIN = r"""
static double X[2 * NN], Xd[2 * NN], th[NN], thd[NN], U[2 * NN];
__attribute__((noinline)) void bench(void) { P_control_eval(1.0, X, Xd, th, thd, U); }
int main(void)
{
    int i;
    double sum = 0;
    for (i = 0; i < 2 * NN; ++i) {
        X[i] = SIDE * uniform();
        Xd[i] = uniform() - 0.5;
    }
    for (i = 0; i < NN; ++i) {
        th[i] = 6.283185307179586 * uniform();
        thd[i] = uniform() - 0.5;
    }
    bench();
    for (i = 0; i < 2 * NN; ++i) sum += fabs(U[i]);
    printf("%.17g\n", sum);
    return 0;
}
"""


def side(n: int) -> float:
    return (n / DENSITY) ** 0.5


def callgrind(source: str, name: str, folder: Path) -> int:
    """Instructions executed inside ``bench`` (gcc -O2, double)."""
    c, exe, out = folder / f"{name}.c", folder / name, folder / f"{name}.cg"
    c.write_text(source)
    subprocess.run(["gcc", "-std=c99", "-O2", str(c), "-o", str(exe), "-lm"], check=True)
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                    "--toggle-collect=bench", str(exe)], capture_output=True, text=True,
                   check=True)
    return int(re.search(r"^summary:\s+(\d+)", out.read_text(), re.M).group(1))


def pair_loop_source(n: int) -> str:
    spec = PotentialSpec(b=B, c=C, cutoff=CUTOFF, levels=())
    main = PAIR_MAIN.replace("CALL", "P_potential_eval(X, V, f, fdot)")
    return (COMMON + grid_c_source("P", "double", n) + potential_c_source("P", "double", spec, n)
            + main.replace("NN", str(n)).replace("SIDE", repr(side(n))))


def all_pairs_source(n: int) -> str:
    body = ALL_PAIRS.replace("RC2", repr(CUTOFF**2)).replace("BB", repr(B)).replace("CC", repr(C))
    main = PAIR_MAIN.replace("CALL", "all_pairs(X, V, f, fdot)")
    return (COMMON + body + main).replace("NN", str(n)).replace("SIDE", repr(side(n)))


def team_design(n: int):
    """A two-level team of n robots (groups of 10) with the cut-off potential on."""
    rng = np.random.default_rng(0)
    return from_dict({"name": f"bench-{n}", "topology": {"groups": [10] * (n // 10)},
                      "formation": {"basis": (rng.normal(size=(n, 2)) * 8).tolist()},
                      "trajectory": {"centroid": ["0.5*t", "3*sin(0.2*t)"]},
                      "potential": {"b": B, "c": C, "cutoff": CUTOFF}})


def control_source(n: int) -> str:
    """The generated ``<prefix>_control_eval`` of :func:`team_design` (pair loop + law)."""
    lines = control_eval_lines(team_design(n), CPrinter("double"), "P_real", "P")
    return (COMMON + "typedef double P_real;\n" + "\n".join(lines) + "\n}\n"
            + CONTROL_MAIN.replace("NN", str(n)).replace("SIDE", repr(side(n))))


def casadi_sizes(n: int) -> tuple[int, int]:
    """CasADi SX instructions of the all-pairs controller and of the law given f, ḟ."""
    design = team_design(n)
    return design.symbolic.n_operations, law_given_potential(design).n_instructions()


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000])
    p.add_argument("--all-pairs-up-to", type=int, default=1000)
    p.add_argument("--control-up-to", type=int, default=1000,
                   help="largest team of the control-call rows (its C takes minutes to compile)")
    args = p.parse_args(argv)
    if shutil.which("valgrind") is None or shutil.which("gcc") is None:
        print("potential_benchmark: needs gcc and valgrind", file=sys.stderr)
        return 2
    rows = [("pair loop, grid (f, ḟ)", pair_loop_source, None),
            ("all pairs (f, ḟ)", all_pairs_source, args.all_pairs_up_to),
            ("control call, pair loop + law", control_source, args.control_up_to)]
    print("| generated C | " + " | ".join(f"n = {n:,}" for n in args.sizes) + " |")
    print("|---|" + "---|" * len(args.sizes))
    with tempfile.TemporaryDirectory(prefix="petal-potential-bench-") as tmp:
        for k, (label, source, up_to) in enumerate(rows):
            cells, base = [], None
            for n in args.sizes:
                if up_to is not None and n > up_to:
                    cells.append("—")
                    continue
                print(f"potential_benchmark: {label}, n = {n}", file=sys.stderr, flush=True)
                per = callgrind(source(n), f"r{k}n{n}", Path(tmp)) / n
                base = base or per
                cells.append(f"{per:,.0f} ({per / base:.2f}×)")
            print(f"| {label} | " + " | ".join(cells) + " |")
    print(f"\nInstructions per robot of one call (callgrind, gcc -O2, double), random team at "
          f"{DENSITY:g} robots/m², r_c = {CUTOFF:g} m; in parentheses the ratio to "
          f"n = {args.sizes[0]:,}.")
    n = args.sizes[0]
    whole, law = casadi_sizes(n)
    print(f"For scale, the CasADi controller with all pairs (what the C held before the pair "
          f"loop) has {whole / n:,.0f} SX instructions per robot at n = {n:,}; the law given "
          f"f, ḟ has {law / n:,.0f}.")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
