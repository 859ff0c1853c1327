"""The README's figures that are not one run's `petal verify --plot` output.

    python scripts/figures.py [OUT_DIR]        # default docs/img
    python scripts/figures.py --resources      # re-measure docs/resources.json on the M4F (QEMU)
    python scripts/figures.py --target-check   # re-measure docs/target-check.json
    python scripts/figures.py --onboard-resources   # re-measure docs/onboard-resources.json

The first writes ``crossing-groups-potential.png``: the crossing preset without and with the
potential. The second runs ``petal resources`` (flash, RAM, stack, instructions per control
call under ``qemu-system-arm -icount``) on :data:`RESOURCE_DESIGNS` and writes the figures,
with the toolchain that measured them, to ``docs/resources.json``; ``python scripts/docs.py``
then writes README's resource table and sentences from that file (``--check`` fails when they
differ), and ``tests/target/test_figures.py`` re-measures a design and compares. The third
runs ``petal target-check`` on :data:`TARGET_CHECK_DESIGNS` for README's target-check table
(``tests/target/test_target.py`` compares its own runs with the file). The fourth runs
``petal resources --onboard`` on :data:`ONBOARD_DESIGNS` (one robot's step for the design and
teams of 9, 50 and 200) for README's onboard table (``tests/target/test_onboard_target.py``
compares its own run with the file).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import petal
from petal.apps.plots import compare_runs, save

DOCS = Path(__file__).resolve().parents[1] / "docs"
RESOURCES = DOCS / "resources.json"
#: (label, preset, --set overrides) of every design whose resources the README quotes.
RESOURCE_DESIGNS = (
    ("sarkar-kar-3x3", "sarkar-kar-3x3", ()),
    ("petal-flower", "petal-flower", ()),
    ("sarkar-kar-3x3-avoid", "sarkar-kar-3x3-avoid", ()),
    ("crossing-groups", "crossing-groups", ()),
    ("head-on", "head-on", ()),
    ("sarkar-kar-3x3-implicit-1ms", "sarkar-kar-3x3",
     ("simulation.control_period=0.001", 'gains.switching="implicit"')),
    ("sarkar-kar-3x3-super-twisting-1ms", "sarkar-kar-3x3",
     ("simulation.control_period=0.001", 'gains.switching="super-twisting"')),
    ("sarkar-kar-3x3-implicit-super-twisting-1ms", "sarkar-kar-3x3",
     ("simulation.control_period=0.001", 'gains.switching="implicit-super-twisting"')),
)
#: Figures of a resources row that the README does not use (long lists).
UNQUOTED = ("reachable_from_control",)
TARGET_CHECK = DOCS / "target-check.json"
ONBOARD_RESOURCES = DOCS / "onboard-resources.json"
#: (label, preset, --set overrides) of README's onboard table: the paper's team, and the
#: avoidance preset with a cut-off (the grid's pair loop) and without (every pair summed).
ONBOARD_DESIGNS = (
    ("sarkar-kar-3x3", "sarkar-kar-3x3", ()),
    ("sarkar-kar-3x3-avoid-cutoff-3", "sarkar-kar-3x3-avoid", ("potential.cutoff=3.0",)),
    ("sarkar-kar-3x3-avoid", "sarkar-kar-3x3-avoid", ()),
)
TARGET_CHECK_DESIGNS = ("sarkar-kar-3x3", "petal-flower", "sarkar-kar-3x3-avoid",
                        "crossing-groups", "head-on")


def _first_line(cmd: list[str]) -> str:
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return out.splitlines()[0].strip()


def measure_resources(designs=RESOURCE_DESIGNS) -> dict:
    """``petal resources`` of each design, as docs/resources.json holds them."""
    from petal.apps.cli import load_with_overrides
    from petal.target import resources

    entries = []
    for label, preset, overrides in designs:
        print(f"resources {label}: building and running the firmware", file=sys.stderr,
              flush=True)
        row = resources(load_with_overrides(preset, list(overrides)))
        entries.append({"label": label, "preset": preset, "set": list(overrides),
                        "resources": {k: v for k, v in row.items() if k not in UNQUOTED}})
    return {"command": "python scripts/figures.py --resources", "petal": petal.__version__,
            "toolchain": _toolchain(), "designs": entries}


def _toolchain() -> dict:
    from petal.target import find_toolchain

    tc = find_toolchain()
    return {"gcc": _first_line([tc.gcc, "--version"]), "qemu": _first_line([tc.qemu, "--version"])}


def measure_target_checks(designs=TARGET_CHECK_DESIGNS) -> dict:
    """``petal target-check`` of each preset (its report without the per-state lists)."""
    from petal.target import target_check

    entries = []
    for name in designs:
        report = target_check(petal.load(name), progress=True).to_dict()
        entries.append({k: v for k, v in report.items()
                        if k not in ("error_per_state", "bound_per_state")})
    return {"command": "python scripts/figures.py --target-check", "petal": petal.__version__,
            "toolchain": _toolchain(), "designs": entries}


def measure_onboard_resources(designs=ONBOARD_DESIGNS) -> dict:
    """``petal resources --onboard`` of each design."""
    from petal.apps.cli import load_with_overrides
    from petal.target.onboard_resources import onboard_resources

    entries = []
    for label, preset, overrides in designs:
        row = onboard_resources(load_with_overrides(preset, list(overrides)), progress=True)
        entries.append({"label": label, "preset": preset, "set": list(overrides), **row})
    return {"command": "python scripts/figures.py --onboard-resources",
            "petal": petal.__version__, "toolchain": _toolchain(), "designs": entries}


def crossing_figure(out: Path) -> Path:
    design = petal.load("crossing-groups")
    off = design.replace_source("potential", enabled=False)
    runs = {"potential off": petal.simulate(off, progress=True, record_every=20),
            "potential on": petal.simulate(design, progress=True, record_every=20)}
    return save(compare_runs(runs, design.verify.min_distance),
                out / "crossing-groups-potential.png")


def main(argv: list[str]) -> int:
    measures = {"--resources": (RESOURCES, measure_resources),
                "--target-check": (TARGET_CHECK, measure_target_checks),
                "--onboard-resources": (ONBOARD_RESOURCES, measure_onboard_resources)}
    if argv[:1] and argv[0] in measures:
        from petal._io import atomic_write_text, dumps_json

        path, measure = measures[argv[0]]
        print(atomic_write_text(path, dumps_json(measure()) + "\n"))
        print("now run: python scripts/docs.py", file=sys.stderr)
        return 0
    print(crossing_figure(Path(argv[0]) if argv else DOCS / "img"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
