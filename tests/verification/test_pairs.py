"""The sparse record of close pairs (petal.simulation.pairs, issue 29): the measuring loop's grid
in C and the recorded road's k-d tree give the same pairs within R, bit for bit; a pair beyond R
is reported as beyond it; a full pair table is reported; a radius short of the collision reach
is refused; a 5,000-robot team's record is O(n)."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

import petal.simulation.measured as measured
from petal.design import InitialState
from petal.native.measuring import PairTableFull
from petal.simulation import simulate
from petal.simulation.pairs import PairMinima, design_pair_radius, nth_closest, pair_radius
from petal.verification.metrics import _all_pairs, closest_pairs, pair_minima
from petal.verification.team import pair_distance_checks
from petal.verification.world import collision_check

from ..sweeps.real import random_start, small_design


def same(a: PairMinima, b: PairMinima) -> bool:
    """Equal records, and == says so (a record differing in one first sample is not equal)."""
    moved = PairMinima(b.n, b.radius, b.i, b.j, b.distance, b.at + (np.arange(b.count) == 0))
    return a == b and (b.count == 0 or a != moved)


def brute(p: np.ndarray, radius: float) -> PairMinima:
    """Every pair's squares at every sample, one robot row at a time (an independent road)."""
    T, n, _ = p.shape
    rows = []
    for a in range(n - 1):
        d = p[:, a + 1:] - p[:, a:a + 1]
        sq = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
        least, at = sq.min(axis=0), sq.argmin(axis=0)
        for k in np.flatnonzero(least <= radius * radius):
            rows.append((a, a + 1 + k, least[k], at[k]))
    i, j, sq, at = (np.array(c) for c in zip(*rows, strict=True)) if rows else ([],) * 4
    return PairMinima.from_squares(n, radius, i, j, sq, at)


@pytest.fixture(scope="module")
def seeded():
    design = small_design()
    start = random_start(design, seed=11)
    return design, start, simulate(design, backend="c", initial=start)


def test_both_roads_give_the_same_pairs_on_a_seeded_run(seeded, monkeypatch):
    """R from the start (the five closest pairs at t = 0 within it) and R a hair above the
    third pair's least distance (the others beyond it): the measured table equals the
    recorded road's."""
    design, start, run = seeded
    R = design_pair_radius(design, start.positions)
    recorded = pair_minima(run.X, R)
    m = measured.measure_run(design, initial=start)
    assert same(m.pairs, recorded) and recorded.count >= 5   # the five closest at least
    assert np.array_equal(m.t, run.t)
    middle = float(np.sort(recorded.distance)[2]) * (1 + 1e-12)
    monkeypatch.setattr(measured, "design_pair_radius", lambda d, p: middle)
    m = measured.measure_run(design, initial=start)
    half = pair_minima(run.X, middle)
    assert same(m.pairs, half) and half.count == 3
    assert same(half, brute(run.X.reshape(len(run.t), -1, 2), middle))


def test_the_radius_covers_what_its_consumers_read(seeded):
    """R = max(D_min, d_(5)(0)) + max (r_i + r_j): the five closest pairs and the collision
    check read the same figures from the record as from every pair."""
    design, _, run = seeded
    p = run.X.reshape(len(run.t), -1, 2)
    radii = [r.radius for r in design.robots]
    R = pair_radius(p[0], radii, design.verify.min_distance)
    d0 = np.sort([np.linalg.norm(p[0, a] - p[0, b]) for a in range(4) for b in range(a + 1, 4)])
    assert nth_closest(p[0]) == pytest.approx(d0[4])
    assert R == pytest.approx(max(design.verify.min_distance, d0[4]) + 2 * max(radii),
                              rel=2e-9)
    assert R > max(design.verify.min_distance, d0[4]) + 2 * max(radii)
    every = brute(p, math.inf)
    record = pair_minima(run.X, R)

    def when(i, j):
        return 0.0

    assert closest_pairs(record, 0.1, when) == closest_pairs(every, 0.1, when)
    assert str(collision_check(design, record, when)) == str(collision_check(design, every,
                                                                             when))


def test_a_pair_beyond_r_is_reported_as_beyond(seeded):
    design, _, run = seeded
    record = pair_minima(run.X, 1e-3)
    assert record.count == 0 and record.distance_of(0, 1) == math.inf
    assert record.describe(0, 1) == "> 0.001 m"
    near = pair_minima(run.X, 20.0)
    assert near.describe(0, 1) == f"{near.distance_of(0, 1):.4g} m"
    wide = PairMinima(4, 0.5, *(np.zeros(0, int),) * 2, np.zeros(0), np.zeros(0, int))
    figures, checks = pair_distance_checks(design, wide, lambda i, j: 0.0)
    assert figures["min_distance"] is None and figures["closest"] == []
    assert checks[0].value is None and "> 0.5 m" in checks[0].detail and checks[0].passed
    assert checks[1].passed and "no pair came within R = 0.5 m" in checks[1].detail


def test_a_radius_short_of_the_reach_is_refused(seeded):
    """Seeded fault: R below r_i + r_j could hide a collision; the check refuses the record,
    and a limit above R refuses the closest-pairs listing."""
    design, _, run = seeded
    short = pair_minima(run.X, 0.5 * 2 * design.robots[0].radius)
    with pytest.raises(ValueError, match="below the largest r_i"):
        collision_check(design, short, lambda i, j: 0.0)
    with pytest.raises(ValueError, match="R must be at least the limit"):
        closest_pairs(short, 2 * short.radius, lambda i, j: 0.0)


def test_a_full_pair_table_is_reported_then_grown(seeded, monkeypatch):
    design, start, run = seeded
    lib, prefix, plant = measured.library_for(design, tuple(design.robots))
    loop = measured._Loop(design, lib, prefix, None)
    x, R = loop.start(plant, start)
    with pytest.raises(PairTableFull, match="more than 1 pairs came within R"):
        loop.c.measure(x.copy(), R, 1)
    monkeypatch.setattr(measured, "default_pairs", lambda n: 1)
    grown = measured.measure_run(design, initial=start)
    assert same(grown.pairs, pair_minima(run.X, R))


def test_the_k_d_tree_road_is_every_pair_road():
    """Beyond 63 robots the recorded road takes a k-d tree per sample: the same record as
    every pair's squares (and the brute road), near and far pairs both present."""
    rng = np.random.default_rng(7)
    p = rng.uniform(0, 20, (4, 300, 2)) + np.linspace(0, 1, 4)[:, None, None]
    tree = pair_minima(p.reshape(4, -1), 0.8)
    assert same(tree, _all_pairs(p, 0.8)) and same(tree, brute(p, 0.8))
    assert 0 < tree.count < 300 * 299 // 2 // 10


def test_a_5000_robot_record_is_linear_in_memory():
    """5,000 robots at 0.5 per m² over 3 samples, R = 1 m: the record holds O(n) pairs (about
    π R² × density / 2 per robot per sample), and the computation never holds n × n (200 MB
    in doubles)."""
    n, rng = 5000, np.random.default_rng(3)
    side = math.sqrt(n / 0.5)
    p = rng.uniform(0, side, (3, n, 2))
    tracemalloc.start()
    record = pair_minima(p.reshape(3, -1), 1.0)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert 0.5 * n < record.count < 3 * n
    assert all(getattr(record, f).size == record.count for f in ("i", "j", "distance", "at"))
    assert peak < 16e6
    assert np.all(record.distance <= 1.0) and np.all(record.i < record.j)


def test_a_lane_whose_table_fills_is_measured_again_alone(seeded, monkeypatch):
    """On the lanes loop every lane's table of one pair fills (PETAL_MEASURE_PAIRS_FULL for
    that lane): each run is measured again alone with a larger table, the same record as the
    recorded road's."""
    design, _, _ = seeded
    starts = [(None, random_start(design, seed)) for seed in range(4)]
    again = []
    real = measured._measure_one
    monkeypatch.setattr(measured, "default_pairs", lambda n: 1)
    monkeypatch.setattr(measured, "_measure_one",
                        lambda loop, plant, initial, pairs=None:
                        again.append(pairs) or real(loop, plant, initial, pairs))
    runs = dict(measured.measure_runs(design, starts, t_final=1.0, lanes=True))
    assert again == [measured.PAIRS_GROWTH] * 4
    for k, (_, start) in enumerate(starts):
        run = simulate(design, backend="c", initial=start, t_final=1.0)
        R = design_pair_radius(design, start.positions)
        assert runs[k].pairs == pair_minima(run.X, R) and runs[k].pairs.count > 1


def test_both_roads_agree_on_a_team_of_120():
    """The C pair grid beyond the small cases: 120 robots (a three-level team, measured on
    the structured library) from a start spread over a 60 m box, so the grid has many cells,
    hashed buckets and negative cell indices; the measured table equals the recorded road's
    and a brute force over every pair, and holds fewer pairs than all."""
    from ..conftest import make_design

    design = make_design([[10] * 4] * 3, seed=4, gains={"epsilon": [0.3] * 3, "lambda": 2.0,
                                                       "delta": [2.0, 1.0, 1.0, 1.0]},
                         simulation={"t_final": 0.4, "dt": 2e-3})
    rng = np.random.default_rng(3)
    n = design.n_robots
    start = InitialState(rng.uniform(-30, 30, (n, 2)), rng.uniform(-3, 3, n), np.zeros(n),
                         np.zeros(n))
    run = simulate(design, backend="c", initial=start)
    m = measured.measure_run(design, initial=start)
    R = m.pairs.radius
    recorded = pair_minima(run.X, R)
    assert same(m.pairs, recorded)
    assert same(recorded, brute(run.X.reshape(len(run.t), -1, 2), R))
    assert 5 <= recorded.count < n * (n - 1) // 2


def test_the_between_samples_record_does_not_depend_on_its_chunks():
    """The Hermite curves between samples, curved PAIR_CHUNK pairs (and chunk intervals) at a
    time: the same record, bit for bit, with every pair and interval in chunks of 8."""
    from petal.verification.metrics import PAIR_CHUNK, min_pair_distance_between

    rng = np.random.default_rng(5)
    n, samples = 60, 30
    t = np.linspace(0.0, 1.0, samples)
    velocity = rng.normal(size=(n, 2))
    X = (rng.uniform(-3, 3, (n, 2))[None] + t[:, None, None] * velocity[None]).reshape(samples, -1)
    Xdot = np.broadcast_to(velocity.reshape(1, -1), X.shape).copy()
    whole = min_pair_distance_between(t, X, Xdot, radius=2.0)
    assert whole.count > 2 * PAIR_CHUNK
    assert whole == min_pair_distance_between(t, X, Xdot, radius=2.0, chunk=8)
