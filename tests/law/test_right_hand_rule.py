"""The right-hand rule turns pairs, not robots: its corrections cancel over the team.

Robot i's turn for neighbour j is +½ sin φ ‖Δa_nom‖ t̂_ij and robot j's for i is the opposite
(t̂_ji = −t̂_ij), so with symmetric neighbour sets the rule leaves the team's mean acceleration,
and hence the centroid level, alone. A robot-level rotation of a chattering sign-law nominal did
not: on ``crossing-groups`` with the filter the centroid surface stood at ‖s_c‖ = 24 m/s when the
filter released (docs/safety.md, Known limits).
"""

from __future__ import annotations

import numpy as np

from petal.apps.cli import load_with_overrides
from petal.law.barrier import SafetySpec, deadlock_perturbation, robot_rows, select_neighbors
from petal.simulation.loop import simulate


def team_turns(X, Xdot, a_nom, spec: SafetySpec) -> tuple[np.ndarray, int]:
    """Every robot's right-hand-rule change (n × 2) and how many robots it turned."""
    V, A = Xdot.reshape(-1, 2), a_nom.reshape(-1, 2)
    speed2 = np.sum(V * V, axis=1)
    turns, count = np.zeros_like(A), 0
    for i, nb in enumerate(select_neighbors(X, spec)):
        rows, rhs = robot_rows(X, Xdot, i, nb, spec)
        start, turned = deadlock_perturbation(A[i], A[nb], rows, rhs, speed2[i] + speed2[nb],
                                              spec)
        turns[i], count = start - A[i], count + turned
    return turns, count


def test_the_turns_of_a_team_sum_to_zero():
    rng = np.random.default_rng(17)
    n = 6
    spec = SafetySpec(radii=(0.2,) * n, max_acceleration=1.0, gain=1000.0, neighbors=n - 1,
                      deadlock_speed=1000.0, deadlock_cosine=0.7)
    turned_total = 0
    for _ in range(40):
        X = rng.uniform(-0.8, 0.8, 2 * n)
        Xdot = rng.normal(size=2 * n) * 0.3
        a_nom = -100.0 * np.sign(X + rng.normal(size=2 * n) * 0.3)   # bang-bang, inward
        turns, count = team_turns(X, Xdot, a_nom, spec)
        turned_total += count
        assert np.abs(turns.sum(axis=0)).max() < 1e-9 * max(1.0, np.abs(turns).max())
    assert turned_total > 0                   # the rule did turn robots


def test_a_head_on_pair_turns_both_robots_to_their_right():
    spec = SafetySpec(radii=(0.2, 0.2), max_acceleration=1.0, gain=1.0, neighbors=1)
    X, Xdot = np.array([-0.5, 0.0, 0.5, 0.0]), np.zeros(4)
    turns, count = team_turns(X, Xdot, np.array([3.0, 0.0, -3.0, 0.0]), spec)
    assert count == 2
    assert turns[0, 1] < 0 < turns[1, 1]     # robot 1 heads +x, veers −y; robot 2 the mirror
    assert np.allclose(turns[0], -turns[1], rtol=0, atol=1e-15)


def test_the_sign_law_with_the_filter_leaves_the_centroid_reachable():
    """crossing-groups with the filter and the sign law, to just after the filter's release
    (5.8 s): the centroid surface is within what the centroid level (1 m/s²) removes in a few
    seconds, not the 24 m/s the robot-level rotation left."""
    design = load_with_overrides("crossing-groups", ['safety.method="cbf"',
                                                     'gains.switching="sign"'])
    run = simulate(design, backend="c", t_final=6.0, record_every=100)
    s_centroid = np.linalg.norm(run.level("centroid")["s"][-1])
    assert s_centroid < 2.0
