"""``petal crosscheck``: on a design whose wheel forces stay within traction
(``sarkar-kar-3x3-traction``) MuJoCo and Petal's Lagrangian plant agree (formation-error RMS
within 1 %, settling within 2 %, peak torque within 2 %, positions within 1 mm); with a low μ
the engine's wheels slip and Petal's plant fails ``traction`` on the same run; a wrong robot
in the engine fails ``plant-agreement``."""

from __future__ import annotations

import dataclasses
import json

import pytest

import petal
from petal.apps.cli import main
from petal.crosscheck.agreement import crosscheck
from petal.engine import mjcf
from petal.engine.loop import SLIP_SPEED


@pytest.fixture(scope="module")
def agreed(tmp_path_factory):
    out = tmp_path_factory.mktemp("crosscheck")
    code = main(["crosscheck", "sarkar-kar-3x3-traction", "--quiet", "--json",
                 str(out / "cc.json"), "--plot", str(out / "plots")])
    return code, json.loads((out / "cc.json").read_text()), out


def test_the_engine_and_petals_plant_agree_within_traction(agreed):
    code, report, _ = agreed
    assert code == 0 and report["passed"] and report["plant_agreement"]["passed"]
    for level in report["levels"]:
        assert level["rms_difference"] <= 0.01, level
        assert level["settling_engine"] is not None and level["settling_difference"] <= 0.02
    assert report["peak_torque"]["difference"] <= 0.02
    assert report["max_position_difference"] < 1e-3            # m, over the whole run
    assert report["position_limit"] >= 0.01
    assert report["wheel_slip"]["slipping_fraction"] == 0.0
    traction = {c["name"]: c for c in report["lagrangian"]["checks"]}["traction"]
    assert traction["passed"] and traction["required"] and traction["value"] < 1
    engine_checks = {c["name"]: c for c in report["engine"]["checks"]}
    assert engine_checks["wheel-slip"]["passed"] and not engine_checks["wheel-slip"]["required"]
    assert not engine_checks["constraint-drift"]["required"]
    assert not engine_checks["traction"]["required"]   # friction is physics on the engine
    assert report["engine"]["simulation"]["plant"] == "mujoco"


def test_the_crosscheck_figures_are_written(agreed):
    _, _, out = agreed
    assert sorted(p.name for p in (out / "plots").iterdir()) == [
        f"sarkar-kar-3x3-traction-crosscheck-{name}.png" for name in ("errors", "paths", "slip")]


def test_a_low_friction_floor_slips_the_engine_and_fails_traction_in_petals_plant():
    design = petal.load("sarkar-kar-3x3-traction").replace_source("robot", friction=0.2)
    result = crosscheck(design, t_final=3.0)
    slip = result.wheel_slip
    assert slip["peak"] > 10 * SLIP_SPEED and slip["slipping_fraction"] > 0.01
    traction = next(c for c in result.lagrangian.checks if c.name == "traction")
    assert not traction.passed and traction.value > 3 and "traction" in [
        c.name for c in result.lagrangian.failed()]
    assert not next(c for c in result.engine.checks if c.name == "wheel-slip").passed


def test_a_wrong_robot_in_the_engine_fails_plant_agreement(monkeypatch):
    of = mjcf.RobotBody.of

    def heavier(p):   # a seeded fault: the engine's chassis 20 % too heavy
        body = of(p)
        return dataclasses.replace(body, chassis_mass=1.2 * body.chassis_mass)

    monkeypatch.setattr(mjcf.RobotBody, "of", heavier)
    result = crosscheck(petal.load("sarkar-kar-3x3-traction"), t_final=6.0)
    assert not result.check.passed and "intra RMS" in result.check.detail
    assert not result.passed and "plant-agreement" in result.failed()
