"""Reports that contradict themselves (issue 32 item 2, :mod:`petal.verification.consistency`):
each self-consistency check passes on the loop as declared and fails on a seeded fault of its
kind. The faults are monkeypatches or small modified copies in this file, never left in the
package."""

from __future__ import annotations

import dataclasses

import casadi as ca
import pytest

import petal.model.plant as plant_module
import petal.model.robot as robot_module
import petal.simulation.sampled as sampled
import petal.verification.uncertainty as uncertainty
import petal.verification.verifier as verifier
from petal.verification import verify
from petal.verification.starts import worst_case

from ..simulation.test_sampled import small


def check(report, name):
    found = [c for c in report.checks if c.name == name]
    assert found, f"{name} not reported: {[c.name for c in report.checks]}"
    return found[0]


# --- applied torque within the limit wherever saturation is reported ------------------------

LIMITED = {"robot": {"max_torque": 12.0}}   # the small design's reaching asks for ~20 N m


def test_applied_torque_within_the_limit():
    report = verify(small("sign", **LIMITED), backend="casadi", certificates=False)
    c = check(report, "applied-torque-limit")
    assert c.required and c.passed and 0.9 < c.value <= 1.01, c
    assert report.peak_commanded_torque > 12.0


def test_applied_torque_fails_on_a_plant_that_never_saturates(monkeypatch):
    """Seeded fault: the plant applies the commanded torque unclipped while the report clips
    it at the limit."""
    monkeypatch.setattr(plant_module, "saturate", lambda U, limits: U)
    report = verify(small("sign", **LIMITED), backend="casadi", certificates=False)
    c = check(report, "applied-torque-limit")
    assert c.required and not c.passed and c.value > 1.2, c
    assert not report.passed


# --- the multi-start verdict is the worst start's -------------------------------------------

def several_starts():
    return small("sign", simulation={"t_final": 2.0}, verify={"initial_states": 2})


def test_worst_start_check_passes_on_the_worst_case():
    report = verify(several_starts(), backend="c", certificates=False)
    c = check(report, "starts-worst-case")
    assert c.required and c.passed and c.value == 0.0, c


def test_worst_start_check_fails_on_a_verdict_of_the_first_start(monkeypatch):
    """Seeded fault: the report of several starts takes the first start's verdict, checks and
    closest approach."""
    def first_start(reports, seeds):
        fields = worst_case(reports, seeds)
        first = reports[-1]   # one start that is not the worst by construction below
        return {**fields, "passed": True, "checks": [dataclasses.replace(c, passed=True)
                                                     for c in first.checks],
                "min_distance": max(r.min_distance for r in reports)}

    monkeypatch.setattr(verifier, "worst_case", first_start)
    report = verify(several_starts(), backend="c", certificates=False)
    c = check(report, "starts-worst-case")
    assert c.required and not c.passed and c.value >= 1, c
    assert "min_distance" in c.detail
    assert not report.passed


# --- the perturbed plant is the one the uncertainty run declares ----------------------------

UNCERTAIN = {"uncertainty": {"mass": 0.1, "inertia": 0.1}}


def test_uncertain_plant_is_the_declared_one():
    report = verify(small("sign", simulation={"t_final": 3.0}, verify=UNCERTAIN),
                    backend="c", certificates=False)
    c = check(report, "uncertain-plant")
    assert c.required and c.passed and c.value < 1e-3, c


def test_uncertain_plant_fails_on_a_run_of_the_nominal_plant(monkeypatch):
    """Seeded fault: the uncertainty run silently simulates the nominal plant and declares
    the perturbed one."""
    real = uncertainty.simulate

    def nominal(design, *, plant_robots=None, **kw):
        run = real(design, **kw)
        run.plant_robots = tuple(plant_robots)
        return run

    monkeypatch.setattr(uncertainty, "simulate", nominal)
    report = verify(small("sign", simulation={"t_final": 3.0}, verify=UNCERTAIN),
                    backend="c", certificates=False)
    c = check(report, "uncertain-plant")
    assert c.required and not c.passed, c
    assert not report.passed


# --- a sensing delay is applied; heading noise goes to the measurement ----------------------

def faulty_period(controller, plant, dt, m, sensing, noisy, *, ignore_delay=False,
                  heading_into_plant=False):
    """petal.simulation.sampled.period_function with one seeded fault: the controller sees
    the current measurement whatever the delay, or the heading noise is added to the plant's
    state (the constraint-exact state's θ entries) instead of the measurement."""
    n, ns, d = len(plant.robots), plant.n_states, sensing.delay
    ny = 6 * n
    xa, t, noise = ca.MX.sym("xa", ns + d * ny), ca.MX.sym("t"), ca.MX.sym("noise", ny)
    x, measured_noise = xa[:ns], noise
    if heading_into_plant:
        x = x + ca.vertcat(ca.MX.zeros(4 * n), noise[4 * n:5 * n])
        measured_noise = ca.vertcat(noise[:4 * n], ca.MX.zeros(n), noise[5 * n:])
    y = sampled.measurement(plant, sensing, noisy)(x, measured_noise)
    seen = xa[ns:ns + ny] if d and not ignore_delay else y
    U = controller(t, seen[:2 * n], seen[2 * n:4 * n], seen[4 * n:5 * n], seen[5 * n:])
    states = sampled.held_rk4(plant, dt).mapaccum("held", m)(x, ca.repmat(U, 1, m))
    starts = ca.horzcat(x, states[:, :m - 1]) if m > 1 else x
    outs = plant.output.map(m)(starts)
    line = ca.vertcat(xa[ns + ny:], y) if d else ca.MX(0, 1)
    return ca.Function("period", [xa, t, noise], [ca.vertcat(states[:, m - 1], line), *outs, U],
                       ["xa", "t", "noise"], ["xa_next", *sampled.FIELDS, "U"])


@pytest.mark.parametrize("sensing", [{"delay": 1}, {"delay": 2, "position_noise": 0.002}])
def test_sensing_replay_passes_on_the_declared_measurement(sensing):
    report = verify(small("implicit", simulation={"t_final": 2.0, "sensing": sensing}),
                    backend="casadi", certificates=False)
    c = check(report, "sensing-replay")
    assert c.required and c.passed and c.value < 1e-9, c


def test_sensing_replay_fails_on_an_ignored_delay(monkeypatch):
    """Seeded fault: the controller sees the current measurement, not the one a period
    before."""
    monkeypatch.setattr(sampled, "period_function",
                        lambda *a: faulty_period(*a, ignore_delay=True))
    report = verify(small("implicit", simulation={"t_final": 2.0, "sensing": {"delay": 1}}),
                    backend="casadi", certificates=False)
    c = check(report, "sensing-replay")
    assert c.required and not c.passed and c.value > 1e-4, c
    assert not report.passed


HEADING = {"t_final": 2.0, "sensing": {"heading_noise": 0.01}}


def test_plant_replay_passes_with_heading_noise_in_the_measurement():
    report = verify(small("sign", simulation=HEADING), backend="casadi", certificates=False)
    c = check(report, "plant-replay")
    assert c.required and c.passed and c.value < 1e-9, c


def test_plant_replay_fails_on_heading_noise_in_the_plant_state(monkeypatch):
    """Seeded fault: the heading noise is added to the plant's state instead of the
    measurement (the controller then sees the plant's noisy heading)."""
    monkeypatch.setattr(sampled, "period_function",
                        lambda *a: faulty_period(*a, heading_into_plant=True))
    report = verify(small("sign", simulation=HEADING), backend="casadi", certificates=False)
    c = check(report, "plant-replay")
    assert c.required and not c.passed and c.value > 1e-4, c
    assert not report.passed


# --- the controller's model against the independent Lagrangian -------------------------------

def test_model_agreement_passes():
    report = verify(small("sign", simulation={"t_final": 2.0}), backend="c",
                    certificates=False)
    c = check(report, "model-agreement")
    assert c.required and c.passed and c.value < 1e-12, c


def test_model_agreement_fails_on_a_sign_flip_in_the_drift_matrix(monkeypatch):
    """Seeded fault: A(θ, θ̇) of eq. (1) with its sign flipped, read by the controller and by
    a plant built on the controller's model alike: they agree with each other, not with the
    Lagrangian."""
    real = robot_module.drift_matrix
    monkeypatch.setattr(robot_module, "drift_matrix", lambda p, th, w: -real(p, th, w))
    report = verify(small("sign", simulation={"t_final": 2.0}), backend="casadi",
                    certificates=False)
    c = check(report, "model-agreement")
    assert c.required and not c.passed and c.value > 1e-6, c
    assert not report.passed


def test_model_agreement_fails_on_a_plant_with_its_own_sign_flip(monkeypatch):
    """Seeded fault: the plant (not the controller's model) with A(θ, θ̇) sign-flipped: it
    reads the controller's model, eq. (1), with the drift term negated."""
    def flipped(params, theta, thetadot, pdot, torque):
        p = robot_module.RobotParams(**{k: float(v) for k, v in zip(
            ("mass", "inertia", "offset", "axle", "wheel_radius"), params, strict=True)})
        return (robot_module.point_acceleration(p, theta, thetadot, pdot, torque)
                - 2 * ca.mtimes(robot_module.drift_matrix(p, theta, thetadot), pdot))

    monkeypatch.setattr(plant_module, "casadi_point_acceleration", flipped)
    report = verify(small("sign", simulation={"t_final": 2.0}), backend="casadi",
                    certificates=False)
    c = check(report, "model-agreement")
    assert c.required and not c.passed and c.value > 1e-6, c
