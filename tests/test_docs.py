"""The user guide stays true: generated references fresh, every key and check documented."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import petal
from petal.cli import build_parser
from petal.schema import all_keys

from .conftest import make_design

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def test_generated_references_are_fresh():
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "docs.py"), "--check"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_design_file_reference_lists_exactly_the_schema_keys():
    text = (DOCS / "design-file.md").read_text()
    documented = set(re.findall(r"^\| `([A-Za-z0-9_.]+)` \|", text, flags=re.M))
    assert documented == all_keys()


def test_cli_reference_covers_every_command_and_option():
    text = (DOCS / "cli.md").read_text()
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        assert f"## `petal {name}`" in text
        for action in p._actions:
            for flag in action.option_strings:
                if flag not in ("-h", "--help"):
                    assert f"`{flag}" in text or f", {flag}" in text, (name, flag)


def _check_stems(report, levels) -> set[str]:
    out = set()
    for c in report.checks:
        name = c.name
        for lv in sorted(levels, key=len, reverse=True):
            if name.endswith("-" + lv):
                name = name[: -len(lv)] + "{level}"
                break
        out.add(name)
    return out


def test_every_check_is_documented():
    text = (DOCS / "verification.md").read_text()
    documented = set(re.findall(r"^\| `([a-z{}\-]+)` \|", text, flags=re.M))
    designs = [
        make_design([3, 3], simulation={"t_final": 0.3, "dt": 1e-3},
                    verify={"max_torque": 1e6, "min_distance": 0.1},
                    potential={"b": 1.0, "c": 1.0, "mode": "robust"}),
        make_design([3, 3], simulation={"t_final": 0.3, "dt": 1e-3},
                    potential={"b": 1.0, "c": 1.0}),
        make_design([3, 3], simulation={"t_final": 0.3, "dt": 1e-3},
                    verify={"uncertainty": {"mass": 0.1}}),
        make_design([3, 3], simulation={"t_final": 0.3, "dt": 1e-3, "control_period": 2e-3},
                    robot={"max_torque": 5.0}),
    ]
    seen = set()
    for d in designs:
        report = petal.verify(d)
        seen |= _check_stems(report, [lv.name for lv in d.topology.levels])
    assert seen - {"reaching-{level}"} <= documented, seen - documented
    for name in ("torques-within-float-bound", "control-return-codes",
                 "closed-loop-final-state", "states-compared", "control-period-budget",
                 "reaching-{level}"):
        assert name in documented


def test_guide_pages_exist_and_link():
    index = (DOCS / "README.md").read_text()
    for page in ("concepts.md", "design-file.md", "cli.md", "c-abi.md", "verification.md",
                 "errata.md"):
        assert (DOCS / page).exists() and f"({page})" in index
