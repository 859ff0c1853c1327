"""The [safety] section: defaults that work with only method = "cbf", one-line errors naming
the key, and designs without it unchanged."""

from __future__ import annotations

import pytest

import petal
from petal.design.safety import DEFAULT_GAIN, DEFAULT_MAX_ACCELERATION, NO_SAFETY
from petal.law.barrier import default_max_acceleration

from ..conftest import make_design


def _design(safety, robot=None, groups=(2, 2)):
    sections = {"safety": safety}
    if robot is not None:
        sections["robot"] = robot
    return make_design(list(groups), **sections)


def test_without_a_section_the_method_is_none():
    d = make_design([2, 2])
    assert d.safety is NO_SAFETY and d.safety.method == "none" and not d.safety.active
    assert d.symbolic.safety is None


def test_defaults_with_only_the_method():
    d = _design({"method": "cbf"})
    s = d.safety
    assert s.active and s.distance is None and s.gain == DEFAULT_GAIN
    assert s.max_acceleration == DEFAULT_MAX_ACCELERATION      # no robot.max_torque
    assert s.neighbors == 3 and s.deadlock_resolution and s.iterations == 16
    spec = s.barrier_spec(tuple(p.radius for p in d.robots))
    assert spec.pair_distance(0, 1) == pytest.approx(0.2 + 0.2 + 0.02)


def test_max_acceleration_follows_the_torque_limits():
    d = _design({"method": "cbf"}, robot={"max_torque": 2.0, "overrides": {"3": {
        "max_torque": 0.5}}})
    p = d.robots[0]
    expected = default_max_acceleration(p.mass, p.inertia, p.offset, p.axle, p.wheel_radius,
                                        0.5)
    assert d.safety.max_acceleration == pytest.approx(expected)
    assert expected < DEFAULT_MAX_ACCELERATION
    strong = _design({"method": "cbf"}, robot={"max_torque": 20.0})     # 25 m/s² by torque
    assert strong.safety.max_acceleration == DEFAULT_MAX_ACCELERATION   # the measured cap


def test_a_max_beyond_the_torques_is_refused_with_the_reason():
    """The braking premise where torques are limited: a_max within what every limited robot
    reaches in every direction at rest (50.5 m/s² at max_torque 20 N m), else a one-line
    error naming the key, the robot and the bound (``petal check`` exits 2)."""
    ok = _design({"method": "cbf", "max_acceleration": 50.0}, robot={"max_torque": 20.0})
    assert ok.safety.max_acceleration == 50.0
    with pytest.raises(petal.DesignError) as info:
        _design({"method": "cbf", "max_acceleration": 51.0}, robot={"max_torque": 20.0})
    text = str(info.value)
    assert text.startswith("safety.max_acceleration: 51 m/s²") and "robot 1" in text
    assert "50.48 m/s²" in text and "\n" not in text
    _design({"method": "cbf", "max_acceleration": 51.0})        # no torque limit: no premise


def test_explicit_values_and_a_radius():
    d = _design({"method": "cbf", "distance": 0.6, "max_acceleration": 2.5, "gain": 10,
                 "neighbors": 3.5, "deadlock_resolution": False, "iterations": 4})
    s = d.safety
    assert (s.distance, s.max_acceleration, s.gain, s.neighbors, s.deadlock_resolution,
            s.iterations) == (0.6, 2.5, 10.0, 3.5, False, 4)
    assert isinstance(s.neighbors, float)


@pytest.mark.parametrize("table, key", [
    ({"method": "qp"}, "safety.method"),
    ({"method": "cbf", "distance": -1.0}, "safety.distance"),
    ({"method": "cbf", "distance": float("nan")}, "safety.distance"),
    ({"method": "cbf", "max_acceleration": 0}, "safety.max_acceleration"),
    ({"method": "cbf", "gain": "big"}, "safety.gain"),
    ({"method": "cbf", "neighbors": 0}, "safety.neighbors"),
    ({"method": "cbf", "neighbors": 4}, "safety.neighbors"),       # only 3 other robots
    ({"method": "cbf", "neighbors": True}, "safety.neighbors"),
    ({"method": "cbf", "neighbors": -2.0}, "safety.neighbors"),
    ({"method": "cbf", "deadlock_resolution": "yes"}, "safety.deadlock_resolution"),
    ({"method": "cbf", "iterations": 0}, "safety.iterations"),
    ({"method": "cbf", "radius": 1.0}, "safety.radius"),          # unknown key
])
def test_bad_values_are_one_line_errors_naming_the_key(table, key):
    with pytest.raises(petal.DesignError) as info:
        _design(table)
    message = str(info.value)
    assert message.startswith(key) and "\n" not in message


def test_a_section_that_is_not_a_table():
    with pytest.raises(petal.DesignError, match="safety"):
        make_design([2, 2], safety="cbf")


def test_method_none_generates_the_same_c_as_no_section():
    from petal.codegen import generate

    plain = generate(make_design([2, 2])).files
    off = generate(_design({"method": "none"})).files
    strip = petal.native.compiler.without_banner
    assert {k: strip(v) for k, v in plain.items()} == {k: strip(v) for k, v in off.items()}


def test_the_schema_states_the_parser_defaults():
    from petal.design.safety import DEFAULT_DEADLOCK_ANGLE, DEFAULT_ITERATIONS
    from petal.design.schema import SCHEMA
    from petal.law.velocity_barrier import DEFAULT_VELOCITY_GAIN

    keys = SCHEMA["safety"]
    assert keys["method"].default == "none" and keys["gain"].default is None   # by interface
    assert "1000" in keys["gain"].doc and f"{DEFAULT_VELOCITY_GAIN:g}" in keys["gain"].doc
    assert keys["deadlock_angle"].default == DEFAULT_DEADLOCK_ANGLE
    assert keys["iterations"].default == DEFAULT_ITERATIONS
    assert keys["deadlock_resolution"].default is True
