"""Robotarium scenarios built in code (none of them is the robotarium-9 preset): GRITSbot robots,
the arena, formations of groups on polygons or a grid."""

from __future__ import annotations

import numpy as np
import pytest

from petal.design import from_dict

GRITSBOT = {"interface": "twist", "offset": 0.05, "radius": 0.11, "axle": 0.105,
            "wheel_radius": 0.016, "max_speed": 0.2, "max_wheel_speed": 12.5,
            "max_turn_rate": 3.6}
ARENA = [-1.6, 1.6, -1.0, 1.0]


def polygon(k: int, side: float, phase: float = 0.0) -> np.ndarray:
    if k == 1:
        return np.zeros((1, 2))
    radius = side / (2 * np.sin(np.pi / k))
    a = phase + 2 * np.pi * np.arange(k) / k
    return radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def formation(groups, side, spread, grid=None, phase=0.3) -> np.ndarray:
    """Each group a regular polygon of the given side around its centre; the centres on a
    polygon (stretched 1.5 × in x, the arena's shape) or on a cols × rows grid."""
    if grid:
        cols, rows = grid
        xs = np.linspace(-1.5 * spread, 1.5 * spread, cols) if cols > 1 else [0.0]
        ys = np.linspace(-spread, spread, rows) if rows > 1 else [0.0]
        centres = np.array([[x, y] for y in ys for x in xs])[:len(groups)]
    else:
        centres = polygon(len(groups), 1.0, phase)
        centres *= spread / max(np.linalg.norm(centres, axis=1).max(), 1e-9)
        centres *= np.array([1.5, 1.0])
    return np.vstack([c + polygon(k, side) for c, k in zip(centres, groups, strict=True)]).round(4)


def robotarium_design(groups, basis, *, safety=True, t_final=60.0, initial=None, **overrides):
    data = {"name": "scenario", "topology": {"groups": list(groups)},
            "formation": {"basis": np.asarray(basis).tolist()},
            "trajectory": {"centroid": ["0.15*sin(0.1*t)", "0.1*sin(0.2*t)"]},
            "gains": {"lambda": 0.5, "delta": 0.05, "epsilon": [0.5, 0.5],
                      "switching": "implicit"},
            "robot": dict(GRITSBOT),
            "simulation": {"t_final": t_final, "dt": 0.0033, "control_period": 0.033}}
    if safety:
        data["safety"] = {"method": "cbf", "boundary": ARENA}
    if initial is not None:
        data["simulation"]["initial"] = initial
    for key, value in overrides.items():
        data.setdefault(key, {}).update(value)
    return from_dict(data)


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
