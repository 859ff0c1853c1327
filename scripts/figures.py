"""The README's figures that are not one run's `petal verify --plot` output.

    python scripts/figures.py [OUT_DIR]     # default docs/img

Writes ``crossing-groups-potential.png``: the crossing preset without and with the potential.
"""

from __future__ import annotations

import sys
from pathlib import Path

import petal
from petal.plots import compare_runs, save


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else Path(__file__).resolve().parents[1] / "docs" / "img"
    design = petal.load("crossing-groups")
    off = design.replace_source("potential", enabled=False)
    runs = {"potential off": petal.simulate(off, progress=True, record_every=20),
            "potential on": petal.simulate(design, progress=True, record_every=20)}
    path = save(compare_runs(runs, design.verify.min_distance),
                out / "crossing-groups-potential.png")
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
