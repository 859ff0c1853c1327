"""Completeness at verify time (issue 32 item 3): what the recorded samples alone would miss.
The faults are data of this test (sparse records), never left in the package."""

from __future__ import annotations

import numpy as np
import pytest

from petal.apps.cli import load_with_overrides
from petal.verification import verify
from petal.verification.metrics import min_pair_distance, min_pair_distance_between


def test_hermite_closest_approach_of_two_straight_passes():
    """Two robots passing 0.1 m apart at t = 0, sampled at t = ±0.5 s only: the samples say
    1.005 m, the interval's cubic (exact for straight lines) 0.1 m."""
    t = np.array([-0.5, 0.5])
    X = np.array([[-0.5, 0.0, 0.5, 0.1], [0.5, 0.0, -0.5, 0.1]])
    Xdot = np.array([[1.0, 0.0, -1.0, 0.0], [1.0, 0.0, -1.0, 0.0]])
    sampled = min_pair_distance(X)[0]
    between = min_pair_distance_between(t, X, Xdot).distance_of(0, 1)
    assert sampled == pytest.approx(np.hypot(1.0, 0.1))
    assert between == pytest.approx(0.1, abs=1e-9)


@pytest.mark.slow
def test_a_graze_between_sparse_records_is_not_a_wide_pass():
    """The scaled paper's case comes within 3.4 mm (every step recorded). With robots of 1 cm
    radius and every 100th step recorded, the samples alone say 38 mm and ``collision``
    passes; the closest approach between them (3.5 mm) fails
    ``closest-approach-between-samples``."""
    sets = ["robot.radius=0.01"]
    dense = verify(load_with_overrides("sarkar-kar-3x3-scaled", sets), backend="c",
                   certificates=False)
    sparse = verify(load_with_overrides("sarkar-kar-3x3-scaled",
                                        [*sets, "simulation.record_every=100"]), backend="c",
                    certificates=False)
    by_name = {c.name: c for c in sparse.checks}
    assert not next(c for c in dense.checks if c.name == "collision").passed
    assert by_name["collision"].passed and sparse.min_distance > 5 * dense.min_distance
    between = by_name["closest-approach-between-samples"]
    assert between.required and not between.passed and not sparse.passed
    assert abs(between.value + 0.02 - dense.min_distance) <= 0.5 * dense.min_distance
