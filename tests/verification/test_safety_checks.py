"""petal verify with the filter: min_barrier, deadlock, the barrier checks, the level checks
where the filter acts; each check shown failing on a seeded fault."""

from __future__ import annotations

import json

import numpy as np
import pytest

import petal
from petal.law import safety_filter as casadi_filter

from ..conftest import make_design


def head_on_pair(method="cbf", **safety):
    """Two robots swapping places exactly head-on (zero lateral offset), 8 s at dt = 1 ms."""
    return make_design([2], basis=[[2.0, 0.0], [-2.0, 0.0]],
                       trajectory={"centroid": ["0", "0"]},
                       gains={"lambda": 2.0, "epsilon": 0.2},
                       safety={"method": method, **safety},
                       simulation={"t_final": 8.0, "dt": 1e-3, "initial": {
                           "positions": [[-2.0, 0.0], [2.0, 0.0]],
                           "headings": [0.0, 3.141592653589793]}})


def _check(report, name):
    return next(c for c in report.checks if c.name == name)


@pytest.fixture(scope="module")
def guarded():
    return petal.verify(head_on_pair())


def test_the_filter_keeps_the_pair_apart_and_the_formation_forms(guarded):
    r = guarded
    assert r.passed, str(r)
    D = 0.2 + 0.2 + 0.02
    assert r.min_distance >= D - 1e-3
    assert 0 <= r.min_barrier < 1.0 and not r.deadlock
    for name in ("barrier", "safety-distance", "deadlock", "collision", "settled-intra"):
        assert _check(r, name).passed and _check(r, name).required
    s = r.safety
    assert s["active_samples"] > 0 and s["active_duration"] > 0 and s["infeasible_samples"] == 0
    assert s["deadlock_turn_samples"] > 0            # the right-hand rule turned the pair
    assert 0 < s["release_time"] < 8.0
    data = json.loads(json.dumps(r.to_dict(), default=str))
    assert data["min_barrier"] == r.min_barrier and data["deadlock"] is False


def test_level_checks_the_filter_interrupted_are_informational(guarded):
    r = guarded
    rereach = [c for c in r.checks if c.name.startswith("re-reaching-")]
    assert rereach and all(c.passed and c.required for c in rereach)
    for c in rereach:
        level = c.name.removeprefix("re-reaching-")
        deferred = [c for c in r.checks if c.name.endswith(f"-{level}") and not c.required]
        assert deferred and all("safety filter" in c.detail for c in deferred)
        assert _check(r, f"settled-{level}").required


def test_without_the_filter_the_pair_collides():
    r = petal.verify(head_on_pair("none"))
    assert not _check(r, "collision").passed and not r.passed
    assert r.min_barrier is None and r.deadlock is False
    assert not any(c.name in ("barrier", "deadlock") for c in r.checks)


def test_a_filter_with_the_wrong_sign_fails_barrier(monkeypatch):
    """Seeded fault: every row's normal flipped (the filter pushes the pair together)."""
    row = casadi_filter._row

    def flipped(*args):
        nx, ny, b, gg, speed2 = row(*args)
        return -nx, -ny, b, gg, speed2

    monkeypatch.setattr(casadi_filter, "_row", flipped)
    # the CasADi filter is the one patched (the C backend runs the emitted C filter)
    r = petal.verify(head_on_pair(), backend="casadi")
    assert not _check(r, "barrier").passed and r.min_barrier < -1e-6 and not r.passed


def test_without_the_right_hand_rule_the_pair_deadlocks(guarded):
    """The resolution's effect: off, the pair stalls face to face short of its slots."""
    r = petal.verify(head_on_pair(deadlock_resolution=False))
    assert r.deadlock and not _check(r, "deadlock").passed and not r.passed
    stalled = r.safety["deadlocks"]
    assert {s["robot"] for s in stalled} == {1, 2}
    assert all(s["end"] - s["start"] >= 1.0 for s in stalled)
    assert r.safety["deadlock_turn_samples"] == 0
    slots = np.array([[2.0, 0.0], [-2.0, 0.0]])
    final = r.run.X[-1].reshape(2, 2)
    assert np.linalg.norm(final - slots, axis=1).min() > 1.0
    assert not guarded.deadlock


def test_the_compiled_run_replays_the_compiled_filter_not_the_casadi_one():
    """Issue 25 G/14: on the C backend the run, its final torque and verify's replay of the
    filter use the compiled filter; the CasADi reference (O(n³) to build) is never built, and
    the figures equal the CasADi backend's replay."""
    design = head_on_pair()
    fast = petal.verify(design, backend="c", t_final=3.0)
    assert "filter" not in design.symbolic.safety.__dict__
    assert "_laws" not in design.symbolic.__dict__
    slow = petal.verify(head_on_pair(), backend="casadi", t_final=3.0)
    for key in ("min_barrier", "active_samples", "deadlock_turn_samples", "release_time"):
        assert fast.safety[key] == pytest.approx(slow.safety[key], rel=1e-6, abs=1e-9), key
