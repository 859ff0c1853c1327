"""The head-on preset: exactly head-on groups pass with the filter (no pair closer than
D − 1 mm, every robot in its slot by t_final) and collide without it."""

from __future__ import annotations

import numpy as np
import pytest

import petal
from petal.design import from_dict


@pytest.fixture(scope="module")
def head_on():
    return petal.load("head-on")


def test_the_preset_is_exactly_head_on(head_on):
    start = np.array(head_on.source["simulation"]["initial"]["positions"])
    slots = head_on.basis
    # robot i meets robot i + 2 on the same line y = const, going opposite ways
    for i, j in ((0, 2), (1, 3)):
        assert start[i, 1] == start[j, 1] == slots[i, 1] == slots[j, 1]
        assert np.array_equal(start[i], slots[j]) and np.array_equal(start[j], slots[i])


@pytest.mark.slow
def test_head_on_passes_with_the_filter(head_on):
    r = petal.verify(head_on, backend="c")
    assert r.passed, str(r)
    assert r.min_distance >= 0.2 + 0.2 + 0.02 - 1e-3 and r.min_barrier >= -1e-6
    assert not r.deadlock and r.safety["active_samples"] > 0
    final = r.run.X[-1].reshape(-1, 2)
    assert np.linalg.norm(final - head_on.basis, axis=1).max() < 0.05   # centroid 0: slots ξ


def test_head_on_collides_without_the_filter(head_on):
    source = dict(head_on.source, safety={"method": "none"})
    r = petal.verify(from_dict(source), backend="c")
    collision = next(c for c in r.checks if c.name == "collision")
    assert not collision.passed and collision.value < 0.05
