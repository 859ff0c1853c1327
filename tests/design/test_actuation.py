"""robot.interface and its keys: parsed, per robot through the overrides, and refused in one
line with exit 2 where they make no sense."""

import pytest

from petal.apps.cli import main
from petal.design import from_dict
from petal.design.actuation import default_pi_gains
from petal.errors import DesignError
from petal.model.robot import RobotParams

BASE = {"name": "v", "topology": {"groups": [2, 2]},
        "formation": {"basis": [[0, 0], [1, 0], [0, 2], [1, 2]]},
        "trajectory": {"centroid": ["t", "0"]},
        "simulation": {"dt": 1e-3, "control_period": 0.02}}


def design(robot=None, **sections):
    return from_dict({**BASE, "robot": robot or {}, **sections})


def test_torque_is_the_default_and_velocity_keys_parse_per_robot():
    assert design().actuation.interface == "torque"
    d = design({"interface": "wheel_speed", "max_speed": 0.3, "max_wheel_speed": 9.0,
                "limit_scaling": "team", "overrides": {"3": {"max_speed": 0.1}}})
    act = d.actuation
    assert act.max_speed == (0.3, 0.3, 0.1, 0.3) and act.max_wheel_speed == (9.0,) * 4
    assert act.max_turn_rate == () and act.limit_scaling == "team" and act.wheel_loop is None
    assert act.limits(2) == (0.1, None, 9.0)
    assert d.controller.name_in() == ["t", "X", "theta"]


def test_wheel_loop_table_and_default_gains():
    d = design({"interface": "twist", "max_torque": 1.5, "wheel_loop": {"rate": 100}})
    loop = d.actuation.wheel_loop
    kp, ki = default_pi_gains(RobotParams(), 100.0)
    assert (loop.rate, loop.kp, loop.ki, loop.max_torque) == (100.0, kp, ki, 1.5)
    # kp equalises the two wheel modes' pole magnitudes |1 − T b kp|
    T, b_c, b_d = 0.01, 2 / (4 * 0.05 ** 2), 0.3 ** 2 / (0.46 * 0.05 ** 2)
    assert abs(1 - T * b_c * kp) == pytest.approx(abs(1 - T * b_d * kp))
    own = design({"interface": "twist", "wheel_loop": {"rate": 50, "kp": 0.2, "ki": 0.0,
                                                       "max_torque": 3.0}}).actuation.wheel_loop
    assert (own.kp, own.ki, own.max_torque) == (0.2, 0.0, 3.0)


def test_velocity_potential_is_robust():
    d = design({"interface": "twist"}, potential={"b": 1.0, "c": 1.0})
    assert d.potential.mode == "robust"


BAD = {
    "d = 0": ({"interface": "twist", "offset": 0.0}, {}, "robot: offset d must be non-zero"),
    "negative limit": ({"interface": "twist", "max_speed": -0.2}, {},
                       "robot.max_speed: must be > 0, got -0.2"),
    "negative override": ({"interface": "twist", "overrides": {"2": {"max_wheel_speed": -1}}},
                          {}, "robot.overrides.2.max_wheel_speed: must be > 0"),
    "slow wheel loop": ({"interface": "twist", "wheel_loop": {"rate": 10}}, {},
                        "robot.wheel_loop.rate: 10 Hz is below the control rate 50 Hz"),
    "wheel loop off the grid": ({"interface": "twist", "wheel_loop": {"rate": 30}}, {},
                                "robot.wheel_loop.rate"),
    "wheel loop unknown key": ({"interface": "twist", "wheel_loop": {"rate": 50, "kd": 1}}, {},
                               "robot.wheel_loop.kd: unknown key"),
    "wheel loop bad value": ({"interface": "twist", "wheel_loop": "fast"}, {},
                             "robot.wheel_loop: expected \"ideal\" or a table"),
    "unknown interface": ({"interface": "velocity"}, {},
                          "robot.interface: 'velocity' is not one of torque, twist, wheel_speed"),
    "exact potential": ({"interface": "twist"}, {"potential": {"b": 1, "c": 1, "mode": "exact"}},
                        "potential.mode: \"exact\" cancels dF_pot/dt"),
    "limit on a torque robot": ({"max_speed": 1.0}, {}, "robot.max_speed: a velocity limit "
                                "needs robot.interface"),
    "team key per robot": ({"interface": "twist", "overrides": {"1": {"interface": "torque"}}},
                           {}, "robot.overrides.1.interface: holds for the whole team"),
    "wheel loop on a torque robot": ({"wheel_loop": {"rate": 50}}, {},
                                     "robot.wheel_loop: needs robot.interface"),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_bad_values_are_refused_naming_the_key(case):
    robot, sections, message = BAD[case]
    with pytest.raises(DesignError) as refused:
        design(robot, **sections)
    assert message in str(refused.value) and "\n" not in str(refused.value)


def test_command_line_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('name = "v"\n[topology]\ngroups = [2, 2]\n[formation]\n'
                    "basis = [[0, 0], [1, 0], [0, 2], [1, 2]]\n[trajectory]\n"
                    'centroid = ["t", "0"]\n[robot]\ninterface = "twist"\nmax_speed = -1\n')
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "robot.max_speed" in err[0] and "Traceback" not in err[0]


def test_a_mixed_team_gets_default_gains_stable_for_every_robot():
    """The reviewer's case: robot 2's small wheels (r = 0.03 m) made robot 1's defaults put its
    common-mode pole at −3. The defaults now come from the robot whose wheels answer fastest."""
    from petal.design.actuation import wheel_mode_gains

    d = design({"interface": "twist", "max_torque": 1.0, "wheel_loop": {"rate": 50},
                "overrides": {"2": {"wheel_radius": 0.03}}})
    loop = d.actuation.wheel_loop
    for robot in d.robots:
        for b in wheel_mode_gains(robot):
            assert abs(1 - b * loop.kp / loop.rate) < 1
    assert loop.kp == default_pi_gains(d.robots[1], 50.0)[0]


def test_a_gain_that_makes_a_wheel_mode_unstable_is_refused(capsys, tmp_path):
    with pytest.raises(DesignError, match=r"robot\.wheel_loop\.kp: 1\.5 makes robot 1's common "
                                          r"wheel mode unstable"):
        design({"interface": "twist", "wheel_loop": {"rate": 50, "kp": 1.5}})


@pytest.mark.parametrize("key, value", [("max_torque", 5.0), ("require_traction", True)])
def test_torque_verify_keys_are_refused_for_velocity_designs(key, value):
    with pytest.raises(DesignError, match=f"verify.{key}: "):
        design({"interface": "twist"}, verify={key: value})
    design(verify={key: value})   # a torque design keeps them


def test_check_names_limits_that_only_some_robots_have():
    d = design({"interface": "twist", "overrides": {"2": {"max_speed": 0.2}}})
    assert "max_speed 0.2 (robot 2)" in d.summary()


def test_target_check_starts_a_wheel_loop_design_in_the_folders_plant():
    """The generated folder's plant of a velocity design is the unicycle (3 states a robot),
    also under a PI wheel loop, whose torque plant (5) only the verified loop integrates:
    ``petal target-check`` failed with exit 3 on the shape before."""
    from petal.simulation import initial_state
    from petal.target.check import firmware_inputs

    d = design({"interface": "twist", "max_torque": 1.0, "wheel_loop": {"rate": 50}})
    _, x0, _ = firmware_inputs(d, n_trajectory=2, n_random=2)
    assert x0.shape == (3 * 4,) and initial_state(d).shape == (5 * 4,)
