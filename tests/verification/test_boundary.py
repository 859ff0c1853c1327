"""[safety] boundary: the wall barriers of the torque filter keep every robot's disc in the arena;
check `boundary` passes with them and fails on a seeded fault (wall rows pushing outwards);
bad boundaries are one line; without a boundary the filter is the one it was."""

from __future__ import annotations

import numpy as np
import pytest

import petal
from petal.errors import DesignError
from petal.law import safety_filter as casadi_filter
from petal.law.barrier import SafetySpec, filter_accelerations
from petal.law.walls import wall_gaps

from ..conftest import make_design

ARENA = [-1.2, 1.2, -1.0, 1.0]
RADIUS = 0.2


def wide_pair(**safety):
    """Two robots whose slots lie 0.8 m beyond the walls x = ±1.2 (their discs would leave)."""
    return make_design([2], basis=[[2.0, 0.0], [-2.0, 0.0]],
                       trajectory={"centroid": ["0", "0"]},
                       gains={"lambda": 2.0, "epsilon": 0.2},
                       robot={"radius": RADIUS},
                       safety={"method": "cbf", **safety},
                       simulation={"t_final": 6.0, "dt": 1e-3, "initial": {
                           "positions": [[0.3, 0.0], [-0.3, 0.0]], "headings": [0.0, 3.14159]}})


def _check(report, name):
    return next(c for c in report.checks if c.name == name)


def test_the_walls_keep_every_disc_inside_the_arena():
    r = petal.verify(wide_pair(boundary=ARENA), backend="casadi")
    gap = _check(r, "boundary")
    assert gap.passed and gap.required
    P = r.run.X.reshape(len(r.run.t), 2, 2)
    assert np.abs(P[..., 0]).max() + RADIUS <= 1.2 + 1e-3
    # pressed against its wall: the barrier, not a formation inside the arena, held it
    assert -1e-3 <= r.safety["min_wall_gap"] < 0.05
    assert _check(r, "barrier").passed and _check(r, "safety-distance").passed


def test_the_compiled_filter_keeps_them_inside_too():
    r = petal.verify(wide_pair(boundary=ARENA), backend="c", t_final=4.0)
    assert _check(r, "boundary").passed and r.safety["min_wall_gap"] < 0.05


def test_without_walls_the_robots_leave_and_no_boundary_check_is_made():
    r = petal.verify(wide_pair(), backend="casadi", t_final=4.0)
    assert not any(c.name == "boundary" for c in r.checks)
    assert np.abs(r.run.X.reshape(-1, 2, 2)[-1, :, 0]).min() > 1.5


def test_wall_rows_that_never_bind_fail_boundary(monkeypatch):
    """Seeded fault: the wall rows' right-hand sides lost (the rows never bind)."""
    rows = casadi_filter._wall_rows

    def slack(*args):
        return [(gx, gy, -1e30, gg, vv) for gx, gy, _, gg, vv in rows(*args)]

    monkeypatch.setattr(casadi_filter, "_wall_rows", slack)
    r = petal.verify(wide_pair(boundary=ARENA), backend="casadi", t_final=4.0)
    assert not _check(r, "boundary").passed and r.safety["min_wall_gap"] < -1e-3
    assert not r.passed


def test_a_robot_outside_gets_pushed_back_by_the_numpy_filter():
    spec = SafetySpec(radii=(0.1, 0.1), max_acceleration=1.0, gain=1.0, neighbors=1,
                      boundary=(-1.0, 1.0, -1.0, 1.0))
    X = np.array([0.95, 0.0, -0.5, 0.0])          # robot 1's disc crosses x = 1, moving out
    a, _ = filter_accelerations(X, np.array([0.1, 0, 0, 0]), np.zeros(4), spec)
    assert a[0] < 0 and wall_gaps(X.reshape(2, 2), spec)[0, 1] < 0
    moving_out = np.array([0.5, 0.0, -0.5, 0.0]), np.array([2.0, 0.0, 0.0, 0.0])
    a, _ = filter_accelerations(*moving_out, np.zeros(4), spec)
    assert a[0] < -1.0                          # braking: 2 m/s with 0.4 m to go needs > 1 m/s²


@pytest.mark.parametrize("boundary, words", [
    ([1.0, -1.0, -1.0, 1.0], "x_min < x_max"),
    ([-1.0, 1.0, -1.0], "[x_min, x_max, y_min, y_max]"),
    ("box", "[x_min, x_max, y_min, y_max]"),
    ([-1.0, 1.0, -1.0, float("nan")], "safety.boundary[3]"),
    ([-0.1, 0.1, -1.0, 1.0], "room for a robot's disc"),
])
def test_bad_boundaries_are_one_line(boundary, words):
    with pytest.raises(DesignError) as e:
        wide_pair(boundary=boundary)
    assert words in str(e.value) and "\n" not in str(e.value)
