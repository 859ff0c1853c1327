"""The Robotarium simulator as a reference client of Petal's compiled controller.

The Robotarium (Georgia Tech's remote swarm testbed) runs GRITSbots that take a twist (v, ω)
every 33 ms; its Python simulator (``pip install 'petal[robotarium]'``, module ``rps``) is the
testbed's own acceptance check: it counts every step with a robot outside the arena, two robots
closer than 0.11 m (axle midpoints), or a wheel beyond 12.5 rad/s. :func:`run` drives it with a
Petal design of ``robot.interface = "twist"`` (or ``"wheel_speed"``), every period:

    poses (x, y, θ) of the axle midpoints  → controlled points p = q + d e_θ and headings θ
    → Petal's compiled controller ``lib.control(t, X, θ)`` (the generated C, the host library)
    → (v, ω) per robot → ``set_velocities`` → ``step()``

and reads the simulator's own error counts. Three traps of the simulator, handled here:

* ``RobotariumABC._validate(self, errors={})`` has a mutable default dict: the error counts of
  every Robotarium object in one process accumulate in it. :func:`run` clears it before its
  run and copies the counts out after it.
* The simulator writes into the arrays it is given (``initial_conditions`` becomes its pose
  array; ``set_velocities`` clips in place): it gets copies.
* It validates the velocities set in the step before integrating them, so the count of a step
  is that of the command just sent.

The acceptance figure is the world-frame formation error of
:func:`petal.verification.world.formation_errors` (every robot's distance from its slot
ξ_i − ξ̄ + z_cd(t), no Φ_M) at the end of the run.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..design import Design, InitialState
from ..design.safety import start_walls
from ..errors import DesignError
from ..model import unicycle as uc
from ..verification.world import formation_errors

TIME_STEP = 0.033                              # s, the simulator's (and testbed's) period
ARENA = (-1.6, 1.6, -1.0, 1.0)                 # m, [x_min, x_max, y_min, y_max]
MAX_ROBOTS = 50                                # the simulator's limit
ERROR_KINDS = ("boundary", "collision", "actuator")
FORMATION_TOLERANCE = 0.01                     # m, the final world-frame formation error
INSTALL_HINT = "the Robotarium simulator is not installed: pip install 'petal[robotarium]'"


@dataclass(frozen=True)
class RobotariumRun:
    """One run on the simulator. ``t`` (K+1,), ``poses`` (K+1, 3, n) of the axle midpoints,
    ``points`` (K+1, n, 2) the controlled points, ``commands`` (K, n, 2) the (v, ω) sent,
    ``errors`` the simulator's counts per kind, ``formation_error`` (K+1,) in m."""

    design_name: str
    t: np.ndarray
    poses: np.ndarray
    points: np.ndarray
    commands: np.ndarray
    errors: dict[str, int]
    formation_error: np.ndarray
    tolerance: float = FORMATION_TOLERANCE
    notes: list[str] = field(default_factory=list)

    @property
    def final_formation_error(self) -> float:
        return float(self.formation_error[-1])

    @property
    def min_midpoint_distance(self) -> float:
        """Closest approach of two axle midpoints over the run (the simulator's collision
        figure: ≤ 0.11 m counts), m; inf for one robot."""
        q = np.transpose(self.poses[:, :2, :], (0, 2, 1))
        n = q.shape[1]
        if n < 2:
            return math.inf
        i, j = np.triu_indices(n, 1)
        return float(np.linalg.norm(q[:, i] - q[:, j], axis=-1).min())

    @property
    def passed(self) -> bool:
        """Zero simulator errors and a final formation error below the tolerance."""
        return (not any(self.errors.values())
                and self.final_formation_error < self.tolerance)

    def summary(self) -> str:
        counts = ", ".join(f"{k} {self.errors[k]}" for k in ERROR_KINDS)
        return (f"Robotarium run of {self.design_name}: {len(self.t) - 1} steps of "
                f"{TIME_STEP:g} s; simulator errors: {counts}; final formation error "
                f"{self.final_formation_error:.3g} m (limit {self.tolerance:g} m); closest axle "
                f"midpoints {self.min_midpoint_distance:.3f} m: "
                f"{'PASSED' if self.passed else 'FAILED'}")

    def to_dict(self) -> dict:
        return {"design": self.design_name, "steps": len(self.t) - 1, "time_step": TIME_STEP,
                "errors": dict(self.errors), "final_formation_error": self.final_formation_error,
                "tolerance": self.tolerance, "min_midpoint_distance": self.min_midpoint_distance,
                "passed": self.passed}


def simulator():
    """The simulator's ``Robotarium`` class and ``RobotariumABC`` (a DesignError naming the
    extra when it is missing)."""
    try:
        from rps.robotarium import Robotarium
        from rps.robotarium_abc import RobotariumABC
    except ImportError as exc:
        raise DesignError(INSTALL_HINT) from exc
    return Robotarium, RobotariumABC


def check_design(design: Design) -> None:
    """A DesignError (one line) unless the design can drive the simulator: a velocity
    interface, a non-zero offset (the controlled point ahead of the axle), 1 to 50 robots, a
    control period of the simulator's 33 ms."""
    act = design.actuation
    if not act.velocity:
        raise DesignError(f"{design.name}: robot.interface must be \"twist\" or \"wheel_speed\" "
                          f"for the Robotarium (its robots take (v, ω)), got {act.interface!r}")
    if not 1 <= design.n_robots <= MAX_ROBOTS:
        raise DesignError(f"{design.name}: the Robotarium takes 1 to {MAX_ROBOTS} robots, this "
                          f"design has {design.n_robots}")
    period = design.simulation.control_period
    if not math.isclose(period, TIME_STEP, rel_tol=1e-9):
        raise DesignError(f"simulation.control_period: the Robotarium steps every {TIME_STEP} s, "
                          f"the design's controller runs every {period:g} s")


def poses_of_points(design: Design, points: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """The 3 × n poses (axle midpoints q = p − d e_θ, headings) of controlled points p."""
    d = np.array([p.offset for p in design.robots])
    headings = np.asarray(headings, float)
    q = (np.asarray(points, float).reshape(-1, 2)
         - d[:, None] * np.stack([np.cos(headings), np.sin(headings)], axis=1))
    return np.vstack([q.T, headings[None, :]])


def points_of_poses(design: Design, poses: np.ndarray) -> np.ndarray:
    """The controlled points p = q + d e_θ (n, 2) of 3 × n poses."""
    d = np.array([p.offset for p in design.robots])
    th = poses[2]
    return (poses[:2] + d[None, :] * np.vstack([np.cos(th), np.sin(th)])).T


def design_start(design: Design) -> np.ndarray:
    """The design's own initial state ([simulation.initial], or its seeded default) as poses."""
    from ..simulation.initial import default_initial

    init = design.simulation.initial or default_initial(design)
    return poses_of_points(design, init.positions, init.headings)


def arena_start(design: Design, seed: int, arena=ARENA, max_tries: int = 100_000) -> np.ndarray:
    """Seeded random poses for the arena: controlled points uniform in the arena shrunk by
    robot.radius + START_CLEARANCE, every pair more than D_ij + START_CLEARANCE apart
    (D_ij = the safety distance, r_i + r_j + 0.02 m by default), headings uniform: the random
    start of a design with walls (:meth:`petal.design.InitialState.random`) with the arena as
    its walls and no box. Rejection sampling, bounded: a DesignError when the team does not
    fit."""
    walls = start_walls(design.safety, [p.radius for p in design.robots], tuple(arena),
                        spaced=True)
    walls = dataclasses.replace(walls, max_tries=max_tries)
    start = InitialState.random(np.random.default_rng(seed), np.zeros(2), None,
                                design.n_robots, walls)
    return poses_of_points(design, start.positions, start.headings)


def twists_of_commands(design: Design, U: np.ndarray) -> np.ndarray:
    """The 2 × n (v, ω) the simulator takes, of the controller's interleaved commands U: a
    twist design's as they are, a wheel-speed design's through the robot's own kinematics."""
    pairs = np.asarray(U, float).reshape(-1, 2)
    if design.actuation.interface == "twist":
        return pairs.T.copy()
    axle = np.array([p.axle for p in design.robots])
    radius = np.array([p.wheel_radius for p in design.robots])
    v, omega = uc.twist_of_wheels(axle, radius, pairs[:, 0], pairs[:, 1])
    return np.vstack([v, omega])


def run(design: Design, poses: np.ndarray | None = None, t_final: float | None = None,
        controller=None, progress: Callable[[str], None] | None = None,
        progress_every: float = 10.0) -> RobotariumRun:
    """Drive the simulator with the design's compiled controller (module docstring).

    ``poses``: 3 × n initial poses (default :func:`design_start`); ``t_final``: default the
    design's; ``controller``: an object with ``control(t, X, theta)`` (default the host library
    :func:`petal.codegen.host.build` compiles from the generated C); ``progress``: called with a
    line every ``progress_every`` simulated seconds.
    """
    check_design(design)
    Robotarium, RobotariumABC = simulator()
    n = design.n_robots
    poses = design_start(design) if poses is None else np.array(poses, float)
    if poses.shape != (3, n) or not np.all(np.isfinite(poses)):
        raise DesignError(f"{design.name}: initial poses must be a finite 3 × {n} array, got "
                          f"shape {poses.shape}")
    t_final = design.simulation.t_final if t_final is None else float(t_final)
    if not 0 < t_final <= 3600:
        raise DesignError(f"t_final: must be in (0, 3600] s, got {t_final:g}")
    if controller is None:
        from ..codegen.host import build

        controller = build(design)
    steps = int(round(t_final / TIME_STEP))
    RobotariumABC._validate.__defaults__[0].clear()   # the simulator's shared error dict
    sim = Robotarium(number_of_robots=n, show_figure=False, sim_in_real_time=False,
                     initial_conditions=poses.copy())
    ids = np.arange(n)
    t = np.arange(steps + 1) * TIME_STEP
    history, commands = np.empty((steps + 1, 3, n)), np.empty((steps, n, 2))
    stride = max(1, int(round(progress_every / TIME_STEP)))
    try:
        for k in range(steps):
            x = np.array(sim.get_poses(), float)
            history[k] = x
            if progress is not None and k % stride == 0:
                err = formation_errors(design, t[k:k + 1], points_of_poses(design, x)[None])[0]
                progress(f"robotarium {design.name}: t = {t[k]:.1f} s, formation error "
                         f"{err:.3g} m, simulator errors {_counts(sim)}")
            U = controller.control(t[k], points_of_poses(design, x).ravel(), x[2])
            velocities = twists_of_commands(design, U)
            commands[k] = velocities.T
            sim.set_velocities(ids, velocities.copy())
            sim.step()
        history[steps] = np.array(sim.get_poses(), float)
        errors = {kind: int(dict(sim._errors).get(kind, 0)) for kind in ERROR_KINDS}
    finally:
        RobotariumABC._validate.__defaults__[0].clear()
    points = np.stack([points_of_poses(design, x) for x in history])
    return RobotariumRun(design.name, t, history, points, commands, errors,
                         formation_errors(design, t, points))


def _counts(sim) -> str:
    errors = dict(getattr(sim, "_errors", {}) or {})
    return "/".join(str(int(errors.get(kind, 0))) for kind in ERROR_KINDS) + \
        " (boundary/collision/actuator)"
