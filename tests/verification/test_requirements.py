"""Issue 25 B: a design cannot make its own verification vacuous.

``verify.checks`` only adds requirements; narrowing is the command line's
(``--only-checks``/``--skip-check``), said in the report, the JSON and the JUnit file, and the
safety checks stay required whatever is asked.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

from petal.apps.cli import main
from petal.errors import DesignError
from petal.verification import verify
from petal.verification.report import SAFETY_CHECKS

from ..conftest import make_design
from .test_verifier import FAST

# two robots swapping places straight through each other: `collision` and `reaching-order` fail
CROSSING = dict(gains={"epsilon": 0.3, "lambda": 2.0, "delta": 2.0},
                simulation={"t_final": 3.0, "dt": 1e-3,
                            "initial": {"positions": [[1.0, 0.0], [-1.0, 0.0]],
                                        "headings": [0.0, 0.0]}})


def crossing(**verify_keys):
    return make_design([2], basis=[[-2.0, 0.0], [2.0, 0.0]], **CROSSING,
                       verify=verify_keys)


def unseparated():
    """Equal λ on every level and verify.separation = 5: `separation` fails, nothing else."""
    return make_design([3, 3], **FAST, verify={"separation": 5.0})


def junit_cases(path) -> dict:
    root = ET.parse(path).getroot()
    return {case.get("name"): case for case in root.iter("testcase")}


def junit_properties(path) -> dict:
    root = ET.parse(path).getroot()
    return {p.get("name"): p.get("value") for p in root.iter("property")}


def test_the_attack_verify_checks_diverged_no_longer_hides_a_collision(tmp_path, capsys):
    """The issue's attack: `verify.checks = ["diverged"]` on robots that collide used to print
    PASSED, exit 0 and mark the collision `skipped` in JUnit."""
    path = crossing(checks=["diverged"]).save(tmp_path / "attack.toml")
    out = tmp_path / "r"
    code = main(["verify", str(path), "--quiet", "--json", f"{out}.json",
                 "--junit", f"{out}.xml"])
    text = capsys.readouterr()
    assert code == 1, text.out
    assert "FAILED" in text.out and "[FAIL] collision" in text.out
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["passed"] is False
    collision = next(c for c in report["checks"] if c["name"] == "collision")
    assert collision["required"] and not collision["passed"]
    case = junit_cases(out.with_suffix(".xml"))["collision"]
    assert case.find("failure") is not None and case.find("skipped") is None


def test_verify_checks_only_adds_requirements():
    """Every check that applies stays required; a listed informational check becomes required
    (the push margin is negative on the crossing: the design now fails on it too)."""
    plain, listed = verify(crossing()), verify(crossing(checks=["diverged"]))
    assert [c.required for c in plain.checks] == [c.required for c in listed.checks]
    design = make_design([2], basis=[[-2.0, 0.0], [2.0, 0.0]], **CROSSING,
                         potential={"b": 0.5, "c": 1.0})
    push = {c.name: c for c in verify(design).checks}["potential-push-margin"]
    assert not push.required and not push.passed
    strict = design.replace_source("verify", checks=["potential-push-margin"])
    report = verify(strict)
    push = {c.name: c for c in report.checks}["potential-push-margin"]
    assert push.required and "potential-push-margin" in {c.name for c in report.failed()}
    assert any("Required by verify.checks" in line for line in report.summary)


def test_unknown_name_in_verify_checks_is_refused():
    with pytest.raises(DesignError, match="verify.checks: unknown check 'colision'"):
        verify(crossing(checks=["colision"]), t_final=0.1)


def test_skip_check_narrows_on_the_command_line_and_says_so(tmp_path, capsys):
    path = unseparated().save(tmp_path / "d.toml")
    assert main(["verify", str(path), "--quiet"]) == 1
    capsys.readouterr()
    out = tmp_path / "r"
    assert main(["verify", str(path), "--quiet", "--skip-check", "separation",
                 "--json", f"{out}.json", "--junit", f"{out}.xml"]) == 0
    text = capsys.readouterr().out
    assert "PASSED" in text and "[info] separation" in text
    assert "Narrowed on the command line (--skip-check separation)" in text
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["narrowed"]["skip"] == ["separation"]
    assert report["narrowed"]["not_required"] == ["separation"]
    case = junit_cases(out.with_suffix(".xml"))["separation"]
    assert "narrowed on the command line" in case.find("skipped").get("message")
    assert junit_properties(out.with_suffix(".xml"))["petal.skip_checks"] == "separation"


def test_only_checks_keeps_the_safety_checks_required(tmp_path, capsys):
    path = crossing().save(tmp_path / "d.toml")
    out = tmp_path / "r.json"
    assert main(["verify", str(path), "--quiet", "--only-checks", "settled-centroid",
                 "--json", str(out)]) == 1
    report = json.loads(out.read_text())
    required = {c["name"] for c in report["checks"] if c["required"]}
    assert required == {"settled-centroid"} | (set(SAFETY_CHECKS) & {c["name"] for c in
                                                                     report["checks"]})
    assert "collision" in required and "world-shape" in report["narrowed"]["not_required"]
    assert "petal verify: FAILED: collision" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--skip-check", "--only-checks"])
def test_narrowing_flags_refuse_bad_names(tmp_path, capsys, flag):
    path = crossing().save(tmp_path / "d.toml")
    for value, message in (("colision", "unknown check 'colision'"), ("a,,b", "commas")):
        assert main(["verify", str(path), "--quiet", "--t-final", "0.2", flag, value]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("name", SAFETY_CHECKS[:2])
def test_a_safety_check_cannot_be_skipped(tmp_path, capsys, name):
    path = crossing().save(tmp_path / "d.toml")
    assert main(["verify", str(path), "--quiet", "--t-final", "0.2", "--skip-check", name]) == 2
    assert f"--skip-check {name}: a safety check, always required" in capsys.readouterr().err
