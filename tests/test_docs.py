"""The user guide stays true: generated references fresh, every key and check documented."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import petal
from petal.apps.cli import build_parser
from petal.design.schema import all_keys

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


README = ROOT / "README.md"
VENV = "python3 -m venv .venv && . .venv/bin/activate && "


def _section(text: str, title: str) -> str:
    start = text.index(title)
    end = text.find("\n## ", start + len(title))
    return text[start:end if end >= 0 else None]


def test_readme_python_snippet_runs_as_printed(tmp_path):
    """Issue 25 item 13: README's Python block is a program: run as printed (in a fresh
    folder, where its `mine.save` writes), it verifies the paper's case and saves the design."""
    text = _section(README.read_text(), "## Using it")
    code = text[text.index("```python\n") + 10:text.index("```\n", text.index("```python"))]
    env = {**__import__("os").environ, "MPLBACKEND": "Agg",
           "PYTHONPATH": str(ROOT / "design")}
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "petal verify sarkar-kar-3x3: PASSED" in proc.stdout
    assert petal.load(str(tmp_path / "two-squads.toml")).n_robots == 12


def test_readme_commands_are_what_ci_runs():
    """README's two commands make and enter a virtual environment first; the test command
    after it is the line `.ci/run` runs, the other runs scripts/main.sh."""
    text = _section(README.read_text(), "## Two commands")
    commands = [line.strip() for line in text.splitlines() if line.startswith("    python3")]
    assert len(commands) == 2 and all(c.startswith(VENV) for c in commands), commands
    main, tests = (c.removeprefix(VENV) for c in commands)
    assert main == "bash scripts/main.sh" and (ROOT / "scripts" / "main.sh").exists()
    assert tests in (ROOT / ".ci" / "run").read_text().splitlines()
    assert "pip wheel --no-deps ." in text
