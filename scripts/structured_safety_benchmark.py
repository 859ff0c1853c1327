"""The structured C with the CBF safety filter at large n: ns per robot of one
``<prefix>_control`` call (k = 8 nearest, ``safety.neighbors = 8``) on three-level trees
(groups of 10 in supergroups of 10), the harness, design and timing of
``scripts/large_team_benchmark.py`` (imported: one construction), the same design without
the filter beside it, the stack of ``<prefix>_control`` and its callees (gcc
``-fstack-usage``), and the closed loop's robot-steps/s bound (an RK4 step calls the
controller four times; the plant's cost not counted).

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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--rounds", type=int, default=3)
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
