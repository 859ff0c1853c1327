"""Velocity-commanded designs (robot.interface twist / wheel_speed) simulated and verified: the
ideal kinematic plant, reaching against the relative-degree-one closed forms, the limits and
the `saturation` check, the PI wheel loop and the formation error it adds."""

import dataclasses

import numpy as np
import pytest

import petal
from petal.design import InitialState, from_dict
from petal.simulation import simulate
from petal.simulation.wheel_loop import verified_plant, wheel_period_function, wheel_plant
from petal.verification.levels import measure_levels
from petal.verification.verifier import verify

SLOTS = [[0.0, 0.0], [1.0, 0.0], [0.5, 0.8], [3.0, 0.0], [4.0, 0.0], [3.5, 0.8]]
START = [[-1.0, -1.0], [1.5, -1.2], [0.2, 1.5], [3.0, -1.5], [5.0, -0.5], [4.0, 2.0]]


def velocity_design(interface="twist", switching="implicit", period=0.02, robot=None,
                    t_final=12.0, headings=None):
    return from_dict({
        "name": "velocity", "topology": {"groups": [3, 3]}, "formation": {"basis": SLOTS},
        "trajectory": {"centroid": ["0.1*t", "0.2*sin(0.1*t)"]},
        "gains": {"lambda": 0.5, "delta": 0.2, "epsilon": [0.5, 0.5], "switching": switching,
                  "boundary_layer": 0.05},
        "robot": {"interface": interface, "radius": 0.2, **(robot or {})},
        "simulation": {"t_final": t_final, "dt": 1e-3, "control_period": period,
                       "initial": {"positions": START,
                                   "headings": headings or [0, 1, 2, 3, -1, -2]}}})


def facing(design):
    """The same design with every robot starting to face its first command's point velocity
    (u = M(0)(v, ω) = (v, d ω) at θ = 0): small turn rates, short arcs per period."""
    U0 = np.array(design.controller(0.0, np.ravel(START), np.zeros(6))).ravel()
    headings = np.arctan2(design.robots[0].offset * U0[1::2], U0[0::2])
    return design.replace_source("simulation.initial", headings=headings.tolist())


def level_errors(run):
    d = run.design
    return measure_levels(run, d.verify.reaching_band, d.verify.settle_tol,
                          d.verify.reaching_slack)


@pytest.mark.parametrize("switching", ["sign", "sat", "tanh"])
def test_continuous_reaching_within_one_dt(switching):
    """Continuous (T = 0): every component of every level enters its band within one dt of
    the closed form of ṡ = −λ s − K sw(s)."""
    run = simulate(velocity_design(switching=switching, period=0.0, t_final=6.0), backend="c")
    for lv in level_errors(run):
        assert lv.reaching_time is not None
        assert lv.reaching_error_dt <= 1.0, (lv.name, lv.reaching_error_dt)


@pytest.mark.parametrize("switching", ["sign", "sat", "tanh", "implicit"])
def test_sampled_reaching_within_one_period(switching):
    """Sampled at T: the law's own map, less the held twist's measured drift (the point moves
    on an arc within a period), within one period of the measured reaching; and raw, within one
    period, when the robots start facing their first command (small turn rates, short arcs).
    The sampled sign law is left out of the raw comparison: its chattering turns the robots
    at large ω every period (measured: 23 periods late on the centroid), which the drift
    allowance accounts for."""
    design = velocity_design(switching=switching)
    for lv in level_errors(simulate(design, backend="c")):
        assert lv.reaching_error_excess <= 1.0, (lv.name, lv.reaching_error_excess)
    if switching == "sign":
        return
    for lv in level_errors(simulate(facing(design), backend="c")):
        assert lv.reaching_error_dt <= 1.0, (lv.name, lv.reaching_error_dt)


def test_backends_agree_and_records_take_rates_from_the_command():
    design = velocity_design("wheel_speed", "sat", t_final=3.0)
    a, b = simulate(design, backend="casadi"), simulate(design, backend="c")
    np.testing.assert_allclose(a.X, b.X, rtol=0, atol=1e-12)
    # Ẋ of a kinematic robot: ṗ = v e_θ + d ω n_θ of the applied wheel speeds
    r, R, d = 0.05, 0.3, 0.1
    wr, wl = b.U[:, 0::2], b.U[:, 1::2]
    v, w = r * (wr + wl) / 2, r * (wr - wl) / R
    th = b.theta
    expected = np.stack([v * np.cos(th) - d * w * np.sin(th),
                         v * np.sin(th) + d * w * np.cos(th)], -1).reshape(len(b.t), -1)
    np.testing.assert_allclose(b.Xdot, expected, atol=1e-12)
    # and they integrate to the positions: trapezoids within each period (the command jumps
    # at a period's end), to O(dt²)
    inside = (np.arange(len(b.t) - 1) + 1) % 20 != 0
    trapezoid = (b.Xdot[:-1] + b.Xdot[1:]) / 2
    np.testing.assert_allclose((np.diff(b.X, axis=0) / 1e-3)[inside], trapezoid[inside],
                               atol=1e-3)


def test_plant_enforces_the_limits_as_firmware():
    """A command beyond the limits is clipped by the plant (v and ω apart, then the wheels)."""
    design = velocity_design(robot={"max_speed": 0.2, "max_turn_rate": 1.0})
    plant = verified_plant(design)
    x = plant.initial_state(np.asarray(START), np.zeros(6), np.zeros(6), np.zeros(6))
    xdot = np.array(plant.rhs(x, np.tile([5.0, -9.0], 6))).ravel()
    np.testing.assert_allclose(xdot[:12:2], 0.2)            # θ = 0: ẋ = v
    np.testing.assert_allclose(xdot[1:12:2], -0.1)           # ẏ = d ω = 0.1·(−1)
    np.testing.assert_allclose(xdot[12:], -1.0)


def test_saturation_check_applies_to_velocity_limits():
    limited = velocity_design(robot={"max_speed": 0.3}, t_final=25.0)
    report = verify(limited, backend="c", certificates=False)
    saturation = [c for c in report.checks if c.name == "saturation"]
    assert saturation and saturation[0].required
    assert report.saturated_fraction > 0.05          # far starts: the limit acted
    assert saturation[0].passed                      # … and not after reaching
    # the closed forms were deferred to re-reaching after the last limited command
    assert any(c.name.startswith("re-reaching-") for c in report.checks)
    tight = velocity_design(robot={"max_speed": 0.05}, t_final=12.0)
    report = verify(tight, backend="c", certificates=False)
    assert not report.passed


def test_closed_form_check_fails_on_a_wrong_model():
    """A seeded fault: the robots' offset is 40 % off the controller's (its M(θ)⁻¹ is wrong),
    and the closed-form reaching checks fail (continuous: within reaching_slack dt)."""
    design = velocity_design(period=0.0, switching="sat", t_final=8.0).with_gains(
        epsilon=[0.5, 0.25])
    assert verify(design, backend="c", certificates=False).passed
    wrong = tuple(dataclasses.replace(r, offset=r.offset * 1.4) for r in design.robots)
    report = verify(design, backend="c", certificates=False, plant_robots=wrong)
    failed = {c.name for c in report.failed()}
    assert any(name.startswith("reaching-closed-form-") for name in failed), failed


def test_default_pi_gains_track_a_step_within_a_tenth_of_a_second():
    """The default robot, 50 Hz: v and ω within 2 % of a step command by 0.1 s, on the
    Lagrangian torque plant under the wheel loop (docs/concepts.md)."""
    one = from_dict({"name": "one", "topology": {"groups": [1]},
                     "formation": {"basis": [[0.0, 0.0]]}, "trajectory": {"centroid": ["0", "0"]},
                     "robot": {"interface": "twist", "wheel_loop": {"rate": 50.0}},
                     "simulation": {"dt": 1e-3, "control_period": 0.02}})
    plant = wheel_plant(one, one.robots)
    wheel = wheel_period_function(one, plant, 1e-3, 20)
    x = plant.initial_state(np.zeros((1, 2)), np.zeros(1), np.zeros(1), np.zeros(1))
    integral, command = np.zeros(2), np.array([0.5, 1.0])
    v, w = [], []
    for _ in range(25):
        out = wheel(x, integral, command)
        x, integral = np.array(out[0]).ravel(), np.array(out[1]).ravel()
        Xdot, theta, omega = np.array(out[3]).T, np.array(out[4]).ravel(), np.array(out[5]).ravel()
        v += list(np.cos(theta) * Xdot[:, 0] + np.sin(theta) * Xdot[:, 1])
        w += list(omega)
    t = np.arange(len(v)) * 1e-3
    for series, target in ((np.array(v), 0.5), (np.array(w), 1.0)):
        outside = np.nonzero(np.abs(series - target) > 0.02 * target)[0]
        assert t[outside[-1] + 1] <= 0.1


def test_pi_wheel_loop_at_50_hz_passes_verify_and_reports_what_it_adds():
    design = velocity_design(robot={"max_torque": 2.0, "wheel_loop": {"rate": 50.0}},
                             t_final=20.0)
    report = verify(design, backend="c", certificates=False)
    assert report.passed, [c.name for c in report.failed()]
    wl = report.wheel_loop
    assert wl["saturated_fraction"] > 0 and wl["peak_torque"] <= 2.0
    # against a run with the ideal loop, from the same start, computed here
    ideal = simulate(design.replace_source("robot", wheel_loop="ideal"), backend="c",
                     initial=InitialState(np.asarray(START), np.array([0, 1, 2, 3, -1, -2.0]),
                                          np.zeros(6), np.zeros(6)))
    wheel = report.run

    def error(run):
        xi = np.asarray(SLOTS) - np.mean(SLOTS, 0)
        t = run.t[-1]
        slots = xi + [0.1 * t, 0.2 * np.sin(0.1 * t)]
        return np.linalg.norm(run.X[-1].reshape(6, 2) - slots, axis=1).max()

    assert wl["added_final"] == pytest.approx(error(wheel) - error(ideal), rel=1e-9, abs=1e-15)
    assert wl["deviation_peak"] == pytest.approx(
        np.abs(wheel.X - ideal.X).reshape(len(ideal.t), 6, 2).__pow__(2).sum(-1).__pow__(0.5)
        .max(), rel=1e-9)
    assert wl["deviation_peak"] > 1e-3    # the loop's lag is visible over the run


def test_the_robust_potentials_margin_divides_the_rate_by_lambda(tmp_path):
    """Relative degree one: s = e − F_pot/λ, so dF_pot/dt enters ṡ over λ and the margin is
    K − max‖dF_pot/dt‖∞/λ (with λ < 1 the torque law's K − max‖dF_pot/dt‖∞ was too lenient)."""
    path = tmp_path / "vpot.toml"
    path.write_text(
        'name = "vpot"\n[topology]\ngroups = [3]\n[formation]\n'
        "basis = [[0, 0], [1, 0], [0.5, 0.8]]\n"
        '[trajectory]\ncentroid = ["0.1*t", "0"]\n'
        '[gains]\nlambda = 0.3\ndelta = 0.3\nepsilon = [0.5, 0.5]\nswitching = "sat"\n'
        '[robot]\ninterface = "twist"\n[potential]\nb = 0.1\nc = 2.0\n'
        "[simulation]\nt_final = 4.0\ndt = 1e-3\n")
    report = verify(petal.load(str(path)), backend="c", certificates=False)
    intra = next(lv for lv in report.levels if lv.name == "intra")
    check = next(c for c in report.checks if c.name == "potential-rate-margin-intra")
    assert intra.potential_rate_max > 0.1
    assert check.value == pytest.approx(intra.reaching_rate - intra.potential_rate_max / 0.3)
