"""The team's MJCF (petal.engine.mjcf): it loads in MuJoCo for every preset with the design's
numbers where docs/crosscheck.md says they go, the rolling robot has eq. (1)'s m and J (its
accelerations under constant torques against the closed forms), and no string or number of a
design file can change the XML's structure."""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

import petal
from petal._escape import one_line
from petal.design import InitialState
from petal.engine.loop import EngineState, TeamIndex, set_start
from petal.engine.mjcf import RobotBody, actuator_builder, team_mjcf
from petal.errors import DesignError

from ..sweeps.real import small_design


def loaded(design, **kwargs):
    model = mujoco.MjModel.from_xml_string(team_mjcf(design, **kwargs))
    return model, mujoco.MjData(model)


TORQUE_PRESETS = [name for name in petal.preset_names()
                  if not petal.load(name).actuation.velocity]
"""The MuJoCo plant drives wheel torques (a velocity preset is refused in one line)."""


@pytest.mark.parametrize("preset", TORQUE_PRESETS)
def test_every_preset_loads_with_its_numbers(preset):
    design = petal.load(preset)
    model, data = loaded(design)
    n = design.n_robots
    assert model.nbody == 1 + 3 * n and model.nu == 2 * n and model.nsensor == 8 * n
    assert model.opt.timestep == design.simulation.dt
    for i, p in enumerate(design.robots, start=1):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"robot{i}")
        spin = 2 * RobotBody.of(p).wheel_spin / p.wheel_radius ** 2   # the wheels' I_s/r²
        assert model.body_subtreemass[body] + spin == pytest.approx(p.mass, rel=1e-12)
        wheel = model.geom(f"robot{i}_right_tyre")
        assert wheel.size[0] == p.wheel_radius and wheel.friction[0] == p.friction
        assert wheel.priority[0] == 1 and model.geom(f"robot{i}_front_caster").priority[0] == 2
        assert model.body(f"robot{i}_left_wheel").pos[1] == p.axle
        assert model.site(f"robot{i}_point").pos[0] == p.offset
        limit = design.torque_limits[i - 1] if design.torque_limits else None
        motor = model.actuator(f"robot{i}_right_motor")
        assert bool(motor.ctrllimited[0]) == (limit is not None)
        if limit is not None:
            assert list(motor.ctrlrange) == [-limit, limit]
    mujoco.mj_step(model, data)


def test_the_rolling_robot_has_the_design_mass_and_yaw_inertia():
    """Constant torques from rest, 0.4 s: robot 1 drives straight, v = 2τt/(m r); robot 2
    spins in place, θ̇ = 2Rτt/(J r) (eq. (1)); robots 3 and 4 wait. Within 0.3 % (the soft
    contacts creep: the speed reads 0.12 % low)."""
    design = small_design(robot={"mass": 3.0, "inertia": 0.4, "offset": 0.15, "axle": 0.2,
                                 "wheel_radius": 0.06})
    n = design.n_robots
    start = InitialState(np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [15.0, 0.0]]),
                         np.array([0.3, -1.0, 0.0, 0.0]), np.zeros(n), np.zeros(n))
    model, data = loaded(design, initial=start, dt=1e-3)
    index = TeamIndex.of(model, design.robots)
    set_start(model, data, index, start)
    tau, T = 0.05, 0.4
    data.ctrl[:] = [tau, tau, tau, -tau, 0, 0, 0, 0]
    for _ in range(round(T / 1e-3)):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    state = EngineState.read(data, index, start.headings)
    p = design.robots[0]
    speed = np.hypot(*state.Xdot[0:2])
    assert speed == pytest.approx(2 * tau * T / (p.mass * p.wheel_radius), rel=3e-3)
    assert state.thetadot[1] == pytest.approx(2 * p.axle * tau * T / (p.J * p.wheel_radius),
                                              rel=3e-3)
    assert np.abs(state.Xdot[4:]).max() < 1e-6 and state.slip.max() < 1e-2


def test_state_read_from_the_sensors_matches_mujoco_kinematics():
    """p, ṗ, θ, θ̇ and the contact-point slip from the sensors, against MuJoCo's own site
    position and object velocities, on a moving, turning team."""
    design = small_design()
    n = design.n_robots
    rng = np.random.default_rng(3)
    start = InitialState(rng.uniform(-3, 3, (n, 2)), rng.uniform(-3, 3, n),
                         rng.uniform(0.5, 1.5, n), rng.uniform(-1, 1, n))
    model, data = loaded(design, initial=start)
    index = TeamIndex.of(model, design.robots)
    set_start(model, data, index, start)
    data.ctrl[:] = rng.uniform(-0.3, 0.3, 2 * n)
    for _ in range(200):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    state = EngineState.read(data, index, start.headings)
    velocity = np.zeros(6)
    for i, p in enumerate(design.robots, start=1):
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"robot{i}_point")
        assert np.allclose(state.X[2 * i - 2:2 * i], data.site_xpos[site][:2], atol=1e-12)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, site, velocity, 0)
        assert np.allclose(state.Xdot[2 * i - 2:2 * i], velocity[3:5], atol=1e-12)
        assert state.thetadot[i - 1] == pytest.approx(velocity[2], abs=1e-12)
        xaxis = data.xmat[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY,
                                            f"robot{i}")].reshape(3, 3)[:, 0]
        assert math.remainder(state.theta[i - 1] - math.atan2(xaxis[1], xaxis[0]),
                              2 * math.pi) == pytest.approx(0, abs=1e-12)
        for side, column in (("right", 0), ("left", 1)):
            wheel = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"robot{i}_{side}_wheel")
            below = data.xpos[wheel] - [0, 0, p.wheel_radius]   # the wheel's lowest point
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, wheel, velocity, 0)
            contact = velocity[3:] + np.cross(velocity[:3], below - data.xpos[wheel])
            assert state.slip[i - 1, column] == pytest.approx(np.hypot(*contact[:2]), abs=1e-12)


HOSTILE = 'x"/><body name="evil"><geom size="1"/></body><x a="&amp;<!-- ]]> é'


def test_design_strings_and_numbers_cannot_inject_xml():
    source = {**small_design().source, "name": HOSTILE}
    source["robot"] = {"mass": 1e-3, "radius": 123456.0, "friction": 99.5}
    design = petal.design.from_dict(source)
    text = team_mjcf(design)
    root = ET.fromstring(text)
    assert root.get("model") == one_line(HOSTILE)
    assert "evil" not in {b.get("name") for b in root.iter("body")}
    assert len(list(root.iter("body"))) == 3 * design.n_robots
    model = mujoco.MjModel.from_xml_string(text)
    assert model.nbody == 1 + 3 * design.n_robots
    assert model.geom("robot1_right_tyre").friction[0] == 99.5


def test_non_finite_numbers_and_other_interfaces_are_refused():
    design = small_design()
    broken = dataclasses.replace(design, robots=(dataclasses.replace(design.robots[0],
                                                                     axle=math.inf),
                                                 *design.robots[1:]))
    with pytest.raises(DesignError, match="finite"):
        team_mjcf(broken)
    twist = dataclasses.replace(design, source={**design.source, "robot": {"interface":
                                                                             "twist"}})
    with pytest.raises(DesignError, match="robot.interface = 'twist'"):
        actuator_builder(twist)


def test_wheels_leave_the_chassis_the_rest_of_m_and_j():
    p = petal.load("sarkar-kar-3x3").robots[0]
    b = RobotBody.of(p)
    spin_mass = 2 * b.wheel_spin / p.wheel_radius ** 2
    assert b.chassis_mass + 2 * b.wheel_mass + spin_mass == pytest.approx(p.mass, rel=1e-14)
    yaw = b.chassis_yaw + 2 * (b.wheel_mass * p.axle ** 2 + b.wheel_tilt) + spin_mass * p.axle ** 2
    assert yaw == pytest.approx(p.J, rel=1e-14) and b.chassis_yaw >= 0.9 * p.J


def test_the_documented_contact_traps_are_measured_as_written():
    """scripts/engine_traps.py re-run: every row of its table is in docs/crosscheck.md, and
    Petal's MJCF is the one within 0.1 % of eq. (1) in speed and turn rate."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, str(root / "scripts" / "engine_traps.py")],
                          capture_output=True, text=True, timeout=300, check=True)
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| ")][1:]
    assert len(rows) == 6
    doc = (root / "docs" / "crosscheck.md").read_text()
    for row in rows:
        assert row in doc, row
    ours = [float(cell.strip(" %+")) for cell in rows[0].split("|")[2:4]]
    assert max(abs(v) for v in ours) < 0.1
