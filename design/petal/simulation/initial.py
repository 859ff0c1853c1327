"""The initial plant state of a run: the design's ``[simulation.initial]`` or a seeded default."""

from __future__ import annotations

import numpy as np

from ..design import Design, InitialState
from ..plant import build_plant


def default_initial(design: Design) -> InitialState:
    """The start when the design gives none: :meth:`InitialState.random` with seed 0 in a box
    twice the formation's extent (at least 2 m) around the desired centroid at t = 0."""
    extent = max(float(np.ptp(design.basis, axis=0).max()), 1.0)
    centre = np.array([float(e.evaluate(0.0, "numpy")) for e in design.trajectory])
    return InitialState.random(np.random.default_rng(0), centre, (2 * extent, 2 * extent),
                               design.n_robots)


def initial_state(design: Design) -> np.ndarray:
    """The plant state x(0) of the design's ``[simulation.initial]`` (or :func:`default_initial`)
    in the layout of ``simulation.state``."""
    plant = build_plant(design.robots, design.simulation.state)
    init = design.simulation.initial or default_initial(design)
    return np.asarray(plant.initial_state(init.positions, init.headings, init.speeds,
                                          init.turn_rates), float).ravel()
