"""Robotarium scenarios built in code (none of them is the robotarium-9 preset):
:mod:`petal.clients.scenarios`' GRITSbot teams, and a crossing."""

from __future__ import annotations

import numpy as np
import pytest

from petal.clients.scenarios import robotarium_design


def crossing(safety: bool, t_final: float = 40.0):
    """Two groups of three swap sides in the same three lanes, head-on: robot i of the left
    group meets robot i of the right group on the way (no trajectory offset: z_cd = 0)."""
    lanes = [-0.4, 0.0, 0.4]
    left = [[-1.1, y] for y in lanes]
    right = [[1.1, y] for y in lanes]
    return robotarium_design(
        [3, 3], right + left, safety=safety, t_final=t_final,
        initial={"positions": left + right, "headings": [0.0] * 3 + [np.pi] * 3},
        trajectory={"centroid": ["0", "0"]})


@pytest.fixture(scope="session")
def simulator():
    import rps.robotarium  # the test extra installs it (petal[robotarium])

    return rps.robotarium
