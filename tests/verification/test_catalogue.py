"""The catalogue of check names (petal.verification.catalogue) is the code's: every check the
verification code constructs is in it, and nothing else is."""

import ast
from pathlib import Path

import petal
from petal.verification import verify
from petal.verification.catalogue import LEVEL_CHECKS, TEAM_CHECKS, check_names

PACKAGE = Path(petal.__file__).parent
SOURCES = PACKAGE / "verification"
ENGINE_CHECKS = PACKAGE / "verification" / "engine_checks.py"   # verify.plant = "mujoco"


def _constructed_names() -> tuple[set[str], set[str]]:
    """(team names, level prefixes) of every ``Check(...)`` (and world.py's ``check(...)``)
    call in the verification code and in the engine's checks of a verify run: a string
    literal, or an f-string whose literal part before
    the level's name is the prefix."""
    team, prefixes = set(), set()
    for path in [*SOURCES.glob("*.py"), ENGINE_CHECKS]:
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.Call) and node.args and isinstance(
                    node.func, ast.Name) and node.func.id in ("Check", "check")):
                continue
            first = node.args[0]
            if isinstance(first, ast.Constant) and isinstance(first.value, str):
                team.add(first.value)
            elif isinstance(first, ast.JoinedStr):
                parts = [v for v in first.values
                         if not (isinstance(v, ast.FormattedValue) and isinstance(
                             v.value, ast.Name) and v.value.id == "prefix")]
                assert isinstance(parts[0], ast.Constant), ast.unparse(first)
                assert isinstance(parts[-1], ast.FormattedValue), ast.unparse(first)
                prefixes.add(parts[0].value)
    return team, prefixes


def test_the_catalogue_is_every_check_the_code_constructs():
    team, prefixes = _constructed_names()
    assert prefixes == set(LEVEL_CHECKS)
    assert team == set(TEAM_CHECKS) - {"min-distance"}   # min-distance: a default argument
    assert "min-distance" in (SOURCES / "team.py").read_text()


def test_what_runs_report_is_in_the_catalogue():
    for name, kw in (("sarkar-kar-3x3", {"t_final": 0.5}), ("head-on", {"t_final": 2.0}),
                     ("petal-flower", {"t_final": 0.2})):
        design = petal.load(name)
        report = verify(design, backend="c", **kw)
        names = {c.name for c in report.checks}
        assert names <= check_names(lv.name for lv in design.topology.levels), names
