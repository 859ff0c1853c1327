"""petal.clients.robotarium and `petal robotarium`: Petal's compiled controller drives the
Robotarium's own simulator, whose error counts are the verdict: the robotarium-9 preset, scenarios
not tuned to it (other formations, seeded starts, 20 robots), a crossing with and without the
filter, a head-on swap that forms, a jam that `deadlock` fails, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

import petal
from petal.apps.cli import main
from petal.clients import robotarium as rc
from petal.clients.scenarios import formation, robotarium_design
from petal.design import load

from .conftest import crossing


def _check(report, name):
    return next(c for c in report.checks if c.name == name)


def test_the_preset_passes_verify_and_drives_the_simulator_without_an_error(simulator):
    design = load("robotarium-9")
    report = petal.verify(design)
    assert report.passed, str(report)
    for name in ("collision", "boundary", "barrier", "safety-distance", "deadlock"):
        assert _check(report, name).passed and _check(report, name).required
    run = rc.run(design)
    assert run.errors == {"boundary": 0, "collision": 0, "actuator": 0}
    assert run.final_formation_error < 0.01 and run.passed
    assert run.min_midpoint_distance > 0.11                  # the simulator's collision bound
    v, omega = run.commands[..., 0], run.commands[..., 1]
    assert np.abs(v).max() <= 0.2 and np.abs(omega).max() <= 3.6
    wheels = np.maximum(np.abs(v - 0.0525 * omega), np.abs(v + 0.0525 * omega)) / 0.016
    assert wheels.max() <= 12.5                              # provably, not by one ulp more


def test_the_command_line_run(simulator, tmp_path, capsys):
    out = tmp_path / "run.json"
    code = main(["robotarium", "robotarium-9", "--json", str(out), "--plot", str(tmp_path)])
    captured = capsys.readouterr()
    assert code == 0 and "PASSED" in captured.out
    assert "formation error" in captured.err                 # progress lines
    data = json.loads(out.read_text())
    assert data["errors"] == {"boundary": 0, "collision": 0, "actuator": 0}
    assert data["final_formation_error"] < 0.01 and data["passed"]
    assert (tmp_path / "robotarium-9-robotarium.png").stat().st_size > 10_000


SCENARIOS = {
    "4 groups of 3": dict(groups=[3, 3, 3, 3], side=0.35, spread=0.55, t_final=60.0),
    "groups of 2, 4, 3": dict(groups=[2, 4, 3], side=0.34, spread=0.6, t_final=60.0),
    "20 robots, 4 x 5": dict(groups=[5, 5, 5, 5], side=0.3, spread=0.45, grid=(2, 2),
                             t_final=90.0),
}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_other_formations_from_seeded_starts(simulator, name):
    """Never an error of the simulator (the filter's promise); the formation forms from most
    starts (the deadlock rules' measured rate, docs/robotarium.md): at least 3 of 4 seeds."""
    cfg = dict(SCENARIOS[name])
    t_final = cfg.pop("t_final")
    groups = cfg["groups"]
    design = robotarium_design(groups, formation(**cfg), t_final=t_final)
    finals = []
    for seed in range(4):
        run = rc.run(design, poses=rc.arena_start(design, seed))
        assert run.errors == {"boundary": 0, "collision": 0, "actuator": 0}, (name, seed)
        finals.append(run.final_formation_error)
    print(f"\n{name}: final formation errors " + ", ".join(f"{e:.2g}" for e in finals) + " m")
    assert sum(e < 0.01 for e in finals) >= 3


def test_the_crossing_collides_without_the_filter_and_not_with_it(simulator):
    bare = crossing(safety=False)
    run = rc.run(bare)
    assert run.errors["collision"] > 0
    report = petal.verify(bare)
    assert not _check(report, "collision").passed and not report.passed
    safe = crossing(safety=True)
    run = rc.run(safe)
    assert run.errors == {"boundary": 0, "collision": 0, "actuator": 0} and run.passed
    report = petal.verify(safe)
    assert _check(report, "collision").passed and _check(report, "boundary").passed


def test_each_run_counts_only_its_own_errors(simulator):
    """The simulator's _validate keeps its counts in a mutable default dict shared by every
    Robotarium object: a clean run after a colliding one must still report zero."""
    rc.run(crossing(safety=False), t_final=20.0)
    assert rc.run(crossing(safety=True), t_final=20.0).errors["collision"] == 0


def test_a_wheel_speed_design_drives_it_through_the_robots_kinematics(simulator):
    design = petal.design.loader.load_with_overrides("robotarium-9",
                                                     ['robot.interface="wheel_speed"'])
    run = rc.run(design, t_final=40.0)
    assert run.errors == {"boundary": 0, "collision": 0, "actuator": 0}
    assert run.final_formation_error < 0.01


def test_a_head_on_swap_forms_and_a_jam_fails_deadlock(simulator):
    """Two robots of one group swap places head-on: the pair turn circles them past each
    other, in Petal's loop and on the simulator. Slots 0.1 m apart, inside the safety distance
    D = 0.24 m, are a jam no rule can resolve: the filter holds the pair at D, 0.07 m from
    their slots, and `deadlock` fails the run, naming both robots."""
    def pair(slots):
        return robotarium_design([2], slots, t_final=30.0,
                                 initial={"positions": [[-0.2, 0.0], [0.2, 0.0]],
                                          "headings": [0.0, np.pi]},
                                 trajectory={"centroid": ["0", "0"]})
    swap = pair([[0.165, 0.0], [-0.165, 0.0]])
    report = petal.verify(swap)
    assert _check(report, "deadlock").passed and report.passed, str(report)
    run = rc.run(swap)
    assert run.passed, run.summary()
    jammed = petal.verify(pair([[0.05, 0.0], [-0.05, 0.0]]))
    assert not _check(jammed, "deadlock").passed and not jammed.passed
    assert {s["robot"] for s in jammed.safety["deadlocks"]} == {1, 2}


def test_bad_input_is_one_line_and_exit_2(simulator, capsys, monkeypatch):
    assert main(["robotarium", "sarkar-kar-3x3"]) == 2
    assert "robot.interface" in capsys.readouterr().err
    assert main(["robotarium", "robotarium-9", "--set", "simulation.control_period=0.02"]) == 2
    assert "control_period" in capsys.readouterr().err
    assert main(["robotarium", "robotarium-9", "--seed", "-3"]) == 2
    assert main(["robotarium", "robotarium-9", "--t-final", "-1", "--quiet"]) == 2
    monkeypatch.setitem(__import__("sys").modules, "rps.robotarium", None)
    assert main(["robotarium", "robotarium-9"]) == 2
    err = capsys.readouterr().err
    assert "petal[robotarium]" in err and err.count("\n") == 3 and "Traceback" not in err


def test_check_warns_of_slots_closer_than_the_safety_distance_and_a_clearance():
    from petal.design import check_warnings
    from petal.design.summary import SLOT_CLEARANCE

    assert not [w for w in check_warnings(load("robotarium-9")) if "safety distance" in w]
    basis = [[0.0, 0.0], [0.27, 0.0], [0.6, 0.3], [0.6, -0.1]]   # 0.27 < D + 0.06 = 0.30
    crowded = robotarium_design([4], basis)
    warnings = [w for w in check_warnings(crowded) if "safety distance" in w]
    assert len(warnings) == 1 and "robot 1" in warnings[0] and "robot 2" in warnings[0]
    inside = robotarium_design([4], [[0.0, 0.0], [0.2, 0.0], [0.6, 0.3], [0.6, -0.3]])
    assert any("cannot both reach" in w for w in check_warnings(inside))
    unfiltered = robotarium_design([4], basis, safety=False)
    assert not [w for w in check_warnings(unfiltered) if "safety distance" in w]
    assert SLOT_CLEARANCE == 0.06


def test_a_robot_circling_at_the_slowest_levels_speed_is_not_stalled():
    """robotarium-9's centroid level drives at K = 0.05 m/s, the torque designs' stall speed:
    a velocity design's stall speed is half its slowest level's K (the preset's robots that
    circle each other for 5 s are moving, and the run forms on the simulator)."""
    from petal.verification.safety_checks import STALL_SPEED, stall_speed

    assert stall_speed(load("robotarium-9")) == pytest.approx(0.025)
    assert stall_speed(load("sarkar-kar-3x3")) == STALL_SPEED == 0.05
