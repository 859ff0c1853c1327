"""Traction in Petal's own plant (petal.verification.traction, check ``traction``): the ratio
against its closed form, the same on a measured run (the C loop's probe, a lifted plant's
constants included) as on the recorded one, informational by default and required with
``verify.require_traction``, failing on the paper's case (tests/engine/test_crosscheck.py:
passing on the traction preset, failing there on a low μ)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import petal
from petal.model.robot import STANDARD_GRAVITY
from petal.model.traction import traction_ratios
from petal.simulation import simulate
from petal.simulation.measured import measure_run
from petal.verification import verify
from petal.verification.traction import run_traction

from ..sweeps.real import perturbed, small_design


def test_the_ratio_is_the_wheel_force_over_what_friction_gives():
    robot = dataclasses.replace(petal.load("sarkar-kar-3x3").robots[0], friction=0.5)
    N = robot.mass * STANDARD_GRAVITY / 2            # each wheel's load
    # straight (θ̇ = 0): |τ| / (r μ N); turning at θ̇ with forward speed v: the lateral m θ̇ v
    # shared by the two wheels, on the friction circle
    theta = np.array([[0.7], [0.7]])
    v, w = 2.0, 0.6
    Xdot = np.array([[v * np.cos(0.7), v * np.sin(0.7)]] * 2) + np.array(
        [[0.0, 0.0], [-robot.offset * w * np.sin(0.7), robot.offset * w * np.cos(0.7)]])
    torque = np.array([[0.3, -0.2], [0.3, -0.2]])
    rho = traction_ratios([robot], torque, theta, np.array([[0.0], [w]]), Xdot)
    assert np.allclose(rho[0], [0.3 / (robot.wheel_radius * robot.friction * N),
                                0.2 / (robot.wheel_radius * robot.friction * N)], rtol=1e-14)
    lateral = robot.mass * w * v / 2
    assert np.allclose(rho[1], np.hypot(torque[1] / robot.wheel_radius, lateral)
                       / (robot.friction * N), rtol=1e-14)


def test_a_measured_run_reads_the_recorded_runs_traction_with_a_lifted_plant():
    design = small_design(robot={"max_torque": 0.4, "friction": 0.3})
    robots = perturbed(design)
    recorded = run_traction(simulate(design, backend="c", t_final=0.5, plant_robots=robots))
    measured = measure_run(design, robots, t_final=0.5)
    assert np.allclose(measured.traction, recorded, rtol=1e-12, atol=0)
    assert measured.traction_peak == pytest.approx(recorded.max(), rel=1e-12)
    # over the floor's limit, and moving with the turning robots' lateral force (the torques
    # stay saturated at 0.4 N m)
    assert recorded.max() > 1 and np.ptp(recorded) > 0.1


def test_the_paper_case_fails_traction_informationally_and_required_on_request():
    design = petal.load("sarkar-kar-3x3")
    report = verify(design, backend="c", record=False, t_final=1.0)
    traction = next(c for c in report.checks if c.name == "traction")
    assert not traction.passed and not traction.required
    assert traction.value > 100 and "100 % of the samples over 1" in traction.detail
    assert traction.name not in [c.name for c in report.failed()]
    strict = verify(design.replace_source("verify", require_traction=True), backend="c",
                    record=False, t_final=1.0)
    assert "traction" in [c.name for c in strict.failed()]
    assert len(strict.failed()) == len(report.failed()) + 1
