"""The structured C with the CBF safety filter at large n: ns per robot of one
``<prefix>_control`` call (k = 8 nearest, ``safety.neighbors = 8``) on three-level trees
(groups of 10 in supergroups of 10), the harness, design and timing of
``scripts/large_team_benchmark.py`` (imported: one construction), the same design without
the filter beside it, the stack of ``<prefix>_control`` and its callees (gcc
``-fstack-usage``), and the closed loop's robot-steps/s bound (an RK4 step calls the
controller four times; the plant's cost not counted). ``--closed-loop`` also times the
runtime's RK4 (``petal_simulate``, 1 ms steps, thread CPU time, the best of five runs of
``--steps`` steps) from robots spread over a square of 2 √n m side (2 m apart on average,
at rest, headings 0.1 i): robot-steps/s of the whole loop, plant included.

    PYTHONPATH=design python3 scripts/structured_safety_benchmark.py [--sizes 1000 10000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from large_team_benchmark import CC, HARNESS, design_of, run, three_level  # noqa: E402

from petal.codegen import CodegenOptions, generate  # noqa: E402

K = 8

LOOP = r"""
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include <time.h>
#include "PREFIX_model.h"

static double now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static PREFIX_real x0[PFX_N_STATES], x[PFX_N_STATES];

int main(int argc, char **argv) {
  long steps = atol(argv[1]), done = 0;
  double side = 2.0 * sqrt((double)PFX_N_ROBOTS), best = 1e300, t0;
  unsigned long s = 12345u;
  PREFIX_real *work = malloc(sizeof(PREFIX_real) * petal_work_size(&PREFIX_model));
  int i, run, rc = 0;
  (void)argc;
  for (i = 0; i < 2 * PFX_N_ROBOTS; ++i) {   /* positions: the state's first 2n entries */
    s = s * 6364136223846793005ul + 1442695040888963407ul;
    x0[i] = (PREFIX_real)(((double)(s >> 11) / 9007199254740992.0 - 0.5) * side);
  }
  for (i = 0; i < PFX_N_ROBOTS; ++i) x0[4 * PFX_N_ROBOTS + i] = (PREFIX_real)(0.1 * i);
  for (run = 0; run < 5; ++run) {
    for (i = 0; i < PFX_N_STATES; ++i) x[i] = x0[i];
    t0 = now();
    rc |= petal_simulate(&PREFIX_model, (PREFIX_real)1e-3, 0, steps, 1, 0, x, work, 0, &done);
    t0 = now() - t0;
    if (t0 < best) best = t0;
  }
  free(work);
  printf("%.6g %d %ld\n", (double)PFX_N_ROBOTS * (double)steps / best, rc, done);
  return rc;
}
"""


def build(design, folder: Path) -> tuple[Path, int]:
    """The structured folder compiled (gcc -O2, -fstack-usage) with the harness; its
    executable and the stack bytes of ``_control``'s call chain (the largest frames of the
    functions it reaches: _control, _control_eval, the filter, the grid's k-nearest query)."""
    code = generate(design, CodegenOptions(form="structured"))
    code.write(folder)
    p = code.prefix
    subprocess.run([CC, "-std=c99", "-O2", "-fstack-usage", "-c", str(folder / f"{p}.c"), "-o",
                    str(folder / f"{p}.o")], check=True, cwd=folder)
    frames = {}
    for line in (folder / f"{p}.su").read_text().splitlines():
        name, size = line.split("\t")[0].rsplit(":", 1)[-1], int(line.split("\t")[1])
        frames[name] = size
    chain = [f"{p}_control", f"{p}_control_eval", f"{p}_cbf_filter", f"{p}_grid_nearest"]
    stack = sum(frames.get(name, 0) for name in chain)
    (folder / "bench.c").write_text(HARNESS.replace("PREFIX", p).replace("PFX", p.upper()))
    subprocess.run([CC, "-std=gnu99", "-O2", f"-I{folder}", str(folder / "bench.c"),
                    str(folder / f"{p}.o"), "-lm", "-o", str(folder / "bench")], check=True)
    return folder / "bench", stack


def closed_loop(design, folder: Path, steps: int) -> float:
    """Robot-steps/s of ``petal_simulate`` (module doc) on the structured folder of
    ``design`` (a constraint-exact plant: positions first, headings from 4n)."""
    from petal.native.runtime_files import runtime_dir

    assert design.simulation.state == "constraint-exact"
    code = generate(design, CodegenOptions(form="structured"))
    code.write(folder)
    p, rt = code.prefix, runtime_dir()
    (folder / "loop.c").write_text(LOOP.replace("PREFIX", p).replace("PFX", p.upper()))
    subprocess.run([CC, "-std=gnu99", "-O2", f"-I{rt}", f"-I{folder}", str(folder / "loop.c"),
                    str(folder / f"{p}.c"), str(folder / f"{p}_model.c"),
                    str(rt / "petal_stepper.c"), "-lm", "-o", str(folder / "loop")], check=True)
    out = subprocess.run([str(folder / "loop"), str(steps)], capture_output=True,
                         text=True).stdout.split()
    if out[1] != "0" or out[2] != str(steps):
        raise SystemExit(f"{folder}: petal_simulate returned {out[1]} after {out[2]} steps")
    return float(out[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--closed-loop", action="store_true")
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            plain = design_of(three_level(n))
            filtered = plain.replace_source("safety", method="cbf", neighbors=K)
            built = {}
            for name, design in (("filter", filtered), ("no filter", plain)):
                built[name] = build(design, Path(tmp) / f"{n}-{name.replace(' ', '-')}")
            best = {name: min(run(built[name][0])[0] for _ in range(args.rounds))
                    for name in built}
            ns = best["filter"] / n
            print(f"three-level n={n:6d}  structured with the filter (k={K}) "
                  f"{ns:8.2f} ns/robot  without {best['no filter'] / n:6.2f} ns/robot  "
                  f"stack {built['filter'][1] / 1024:7.1f} kB (without "
                  f"{built['no filter'][1] / 1024:.1f} kB)  robot-steps/s bound "
                  f"(4 calls per RK4 step) {1e9 / (4 * ns):,.0f}")
            if args.closed_loop:
                rate = closed_loop(filtered, Path(tmp) / f"{n}-loop", args.steps)
                print(f"three-level n={n:6d}  closed loop (petal_simulate, RK4, the filter, "
                      f"{args.steps} steps) {rate:,.0f} robot-steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
