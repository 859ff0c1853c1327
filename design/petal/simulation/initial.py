"""The initial plant state of a run: the design's ``[simulation.initial]`` or a seeded default.

One policy draws every random start (:func:`petal.design.random_initial`): positions uniform in
a box centred on the desired centroid at t = 0, headings uniform, at rest. ``[simulation.initial]``
gives the seed and box; without it the seed is 0 and the box twice the formation's extent. A
design with ``[safety] boundary`` draws inside its walls, pairs apart (:func:`design_walls`).
``verify.initial_states = K`` takes the starts of seeds seed, seed + 1, …, seed + K − 1 of that
same policy (:func:`start_states`); start 0 is the design's own.
"""

from __future__ import annotations

import numpy as np

from ..design import Design, InitialState, random_initial
from ..design.safety import StartWalls, start_walls
from ..errors import DesignError
from ..expr import start_centroid


def default_box(design: Design) -> tuple[float, float]:
    """The box of the default start: twice the formation's extent (at least 2 m) each way."""
    extent = max(float(np.ptp(design.basis, axis=0).max()), 1.0)
    return 2 * extent, 2 * extent


def design_walls(design: Design) -> StartWalls | None:
    """Where the design's random starts may place its robots (:func:`petal.design.safety.
    start_walls`: inside a ``[safety] boundary``, pairs apart), None without a boundary."""
    return start_walls(design.safety, [p.radius for p in design.robots])


def default_initial(design: Design) -> InitialState:
    """Seeded random initial state when the design gives none: seed 0, positions in a box twice
    the formation's extent (inside the walls of a ``[safety] boundary``), random headings, at
    rest."""
    return random_initial(design.n_robots, start_centroid(design.trajectory), 0,
                          default_box(design), design_walls(design))


def start_states(design: Design, count: int) -> tuple[list[int], list[InitialState]]:
    """The seeds and initial states of ``count`` starts: the design's random start (or the
    default one) and the next ``count − 1`` seeds of the same policy. A design with an explicit
    start (positions, headings) has only that one: more is a :class:`DesignError`."""
    init = design.simulation.initial
    if init is not None and init.seed is None:
        if count > 1:
            raise DesignError(f"verify.initial_states: {count} starts need a random "
                              "[simulation.initial] (seed and box); this design gives positions")
        return [0], [init]
    seed, box = (0, default_box(design)) if init is None else (init.seed, init.box)
    seeds = [seed + k for k in range(count)]
    walls = design_walls(design)
    return seeds, [random_initial(design.n_robots, start_centroid(design.trajectory), s, box,
                                  walls) for s in seeds]


def initial_state(design: Design, folder: bool = False) -> np.ndarray:
    """The plant state x(0) of the design's ``[simulation.initial]`` (or :func:`default_initial`)
    in the layout of ``simulation.state``; ``folder=True``: in the layout of the generated
    folder's plant instead, which for a velocity design is the ideal unicycle also under a PI
    ``robot.wheel_loop`` (the folder leaves the wheel loop to the robot)."""
    from ..model.plant import build_plant
    from .wheel_loop import verified_plant

    plant = (build_plant(design.robots, design.simulation.state, design.torque_limits,
                         design.actuation) if folder else verified_plant(design))
    init = design.simulation.initial or default_initial(design)
    return np.asarray(plant.initial_state(init.positions, init.headings, init.speeds,
                                          init.turn_rates), float).ravel()
