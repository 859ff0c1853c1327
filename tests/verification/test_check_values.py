"""Issue 25 item 10: every check reports the quantity it tests and the limit it tests it
against, so that pass/fail follows from (value, limit, direction) alone.

For every check of several designs' reports (passing and failing ones, every law, with a
potential in both modes, uncertainty, a sampled loop with torque limits, the safety filter,
several starts, one robot), and of their JSON, the verdict is re-derived here from the three
fields and compared with ``passed``.
"""

from __future__ import annotations

import json

import pytest

from petal.verification import verify
from petal.verification.report import DIRECTIONS

from ..conftest import make_design
from .test_requirements import crossing
from .test_safety_checks import head_on_pair
from .test_verifier import FAST

QUICK = {"t_final": 3.0, "dt": 1e-3, "initial": {"seed": 9, "box": [12.0, 12.0]}}


def holds(value, limit, direction: str) -> bool:
    """The verdict the three fields state, written out independently of the checks."""
    if direction == "never":
        return value is None
    if direction == "none":
        return True
    if value is None or limit is None:
        return False
    return {"at_most": value <= limit, "at_least": value >= limit,
            "above": value > limit}[direction]


def _designs():
    gains = FAST["gains"]
    return {
        "sign": lambda: make_design([3, 3], **FAST, verify={"separation": 1.5}),
        "sat-robust-potential-uncertain": lambda: make_design(
            [3, 3], gains={**gains, "switching": "sat"}, simulation=QUICK,
            potential={"b": 2.0, "c": 1.0, "mode": "robust", "margin": 0.1},
            verify={"uncertainty": {"mass": 0.1}, "max_torque": 5.0, "min_distance": 0.5}),
        "tanh-exact-potential": lambda: make_design(
            [2, 3], gains={**gains, "switching": "tanh"}, simulation=QUICK,
            potential={"b": 4.0, "c": 2.0, "cutoff": 3.0}),
        "implicit-sampled-limited": lambda: make_design(
            [3, 3], gains={**gains, "switching": "implicit"}, robot={"max_torque": 2.0},
            simulation={**QUICK, "control_period": 2e-3}),
        "sign-sampled-slow": lambda: make_design(
            [3, 3], gains=gains, simulation={**QUICK, "control_period": 0.02}),
        "crossing-fails": crossing,
        "safety-filter": head_on_pair,
        "three-starts": lambda: make_design([2, 2], **{**FAST, "simulation": {
            **QUICK, "t_final": 2.0}}, verify={"initial_states": 3}),
        "one-robot": lambda: make_design([1], basis=[[0.0, 0.0]], simulation=QUICK),
    }


DESIGNS = _designs()


@pytest.fixture(scope="module", params=sorted(DESIGNS))
def report(request):
    return verify(DESIGNS[request.param]())


def test_every_check_passes_exactly_when_its_value_meets_its_limit(report):
    assert report.checks
    for c in report.checks:
        assert c.direction in DIRECTIONS, c.name
        assert c.passed == holds(c.value, c.limit, c.direction), (
            f"{c.name}: passed={c.passed} but value {c.value} {c.direction} limit {c.limit}")
        if c.direction == "none":
            assert c.value is None and c.passed, c.name


def test_the_json_states_the_same_verdicts(report, tmp_path):
    report.write_json(tmp_path / "r.json")
    for c in json.loads((tmp_path / "r.json").read_text())["checks"]:
        assert c["passed"] == holds(c["value"], c["limit"], c["direction"]), c


def test_the_lyapunov_check_reports_the_excess_it_compares():
    """The issue's case: the envelope check printed the undelayed excess (7.3e-12, or 513 in
    JSON) against a limit of 0 while it compared the excess over the delayed envelope with
    V's rounding level."""
    report = verify(make_design([3, 3], **FAST))
    levels = {lv.name: lv for lv in report.levels}
    for c in report.checks:
        if c.name.startswith("lyapunov-envelope-"):
            lv = levels[c.name.removeprefix("lyapunov-envelope-")]
            assert c.value == lv.lyapunov_slack_violation and c.limit > 0
            assert "m²/s²" in c.detail


def test_the_reaching_bounds_report_the_limit_with_the_slack():
    report = verify(make_design([3, 3], **FAST))
    dt = report.simulation["dt"]
    levels = {lv.name: lv for lv in report.levels}
    for c in report.checks:
        if c.name.startswith("reaching-bound-"):
            lv = levels[c.name.removeprefix("reaching-bound-")]
            assert c.value == lv.reaching_time
            assert c.limit == pytest.approx(lv.reaching_bound + 3 * dt)
