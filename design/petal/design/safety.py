"""The ``[safety]`` section of a design file: parsed and validated into :class:`SafetySettings`.

``method = "none"`` (the default, and what a design without the section has) leaves the
controller exactly as derived; ``method = "cbf"`` puts the barrier-function filter of
:mod:`petal.law.barrier` between the sliding-mode law and the torque map (docs/safety.md).
Every other key has a default that works when only ``method = "cbf"`` is given:

* ``distance`` D_s [m]: default None, i.e. D_ij = r_i + r_j + 0.02 m from ``robot.radius``;
* ``max_acceleration`` a_max [m/s²]: default the smallest
  :func:`~petal.law.barrier.default_max_acceleration` over the robots that have a
  ``robot.max_torque`` (half the acceleration every direction can reach at the torque limit),
  capped at :data:`DEFAULT_MAX_ACCELERATION` (see :func:`default_acceleration`);
* ``gain`` γ [s/m²] of ḣ ≥ −γ h³ (velocity interfaces: [1/s] of ḣ ≥ −γ h, default
  :data:`~petal.law.velocity_barrier.DEFAULT_VELOCITY_GAIN`): default :data:`DEFAULT_GAIN`,
  large, so that the filter
  leaves a sliding-mode law's bang-bang nominal alone until a pair nears its braking bound
  (with γ = 1 a pair 2 m apart at rest caps each robot's approach at 8 m/s², below a reaching
  gain δ/ε, and the clipped chattering drives the formation off its surface);
* ``neighbors``: an int k (the k nearest) or a float radius [m]; default every other robot
  (k = n − 1, the guarantee's symmetric premise) up to :data:`DEFAULT_MAX_NEIGHBORS`;
* ``deadlock_resolution`` (default true) and ``iterations`` (the velocity filter's Hildreth
  sweeps, default 16);
* ``boundary`` [x_min, x_max, y_min, y_max] [m]: default None (no walls); with it every robot's
  disc is kept inside the rectangle by one more barrier per wall (check ``boundary``).

The right-hand rule of :func:`~petal.law.barrier.deadlock_perturbation` runs here with
``deadlock_speed`` = :data:`DEADLOCK_SPEED` (any speed) and ``deadlock_cosine`` =
:data:`DEADLOCK_COSINE`: a sliding-mode nominal chatters (its direction wanders by tens of
degrees at the reaching gain) and is stiff (a robot that has stalled is pulled straight back
onto the blocked line), so the turn must start while the barrier brakes the pair, not after it
has stopped. Measured on the head-on preset with the sign law and the earlier robot-level
rule: with the barrier's defaults (0.05 m/s, 0.95) the two pairs stalled 0.44 m apart for good;
with these they passed and reached their slots (the pair rule passes with both laws).

Errors are one-line :class:`~petal.errors.DesignError` messages naming the key.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .._escape import short_repr
from ..errors import DesignError
from ..law.barrier import SafetySpec, acceleration_bound, default_max_acceleration
from ..law.velocity_barrier import DEFAULT_VELOCITY_GAIN
from .values import checked_number, entry, section_values

if TYPE_CHECKING:
    from ..model.robot import RobotParams

DEFAULT_MAX_ACCELERATION = 1.0   # m/s², a_max without torque limits, and its cap with them
DEFAULT_GAIN = 1000.0            # s/m², γ of ḣ ≥ −γ h³: pairs with h ≳ 1 m/s are never touched
DEFAULT_DEADLOCK_ANGLE = 1.2     # rad, φ of the deadlock turn (both filters)
DEADLOCK_COSINE = 0.7            # the right-hand rule: a pair's Δa_nom within ~45° of −n̂_ij
DEADLOCK_SPEED = 1000.0          # m/s: the rule acts at any speed, before the pair stalls
DEFAULT_MAX_NEIGHBORS = 32       # default k = min(n − 1, this)
DEFAULT_ITERATIONS = 16


@dataclass(frozen=True)
class SafetySettings:
    """The resolved ``[safety]`` section (SI units; see the module docstring).

    method: "none" or "cbf"; distance: D_s [m] or None for r_i + r_j + 0.02 m;
    max_acceleration: a_max [m/s²]; gain: γ [s/m²]; neighbors: int k or float radius [m];
    deadlock_resolution: the right-hand-rule perturbation; iterations: the velocity filter's
    Hildreth sweeps (the acceleration filter solves exactly);
    boundary: [x_min, x_max, y_min, y_max] [m] of the arena, or None.
    """

    method: str = "none"
    distance: float | None = None
    max_acceleration: float = DEFAULT_MAX_ACCELERATION
    gain: float = DEFAULT_GAIN
    neighbors: int | float = 1
    deadlock_resolution: bool = True
    iterations: int = DEFAULT_ITERATIONS
    boundary: tuple[float, float, float, float] | None = None
    deadlock_angle: float = DEFAULT_DEADLOCK_ANGLE

    @property
    def active(self) -> bool:
        """True when the filter is in the loop (``method = "cbf"``)."""
        return self.method == "cbf"

    def barrier_spec(self, radii: tuple[float, ...], period: float = 0.0,
                     slots: tuple[tuple[float, float], ...] | None = None) -> SafetySpec:
        """The :class:`~petal.law.barrier.SafetySpec` of these settings for robots of the
        given radii (r_i = ``robot.radius``), evaluated every ``period`` s (0: continuous) and,
        for the velocity filter's pair turn, the formation's slots."""
        return SafetySpec(radii=tuple(radii), max_acceleration=self.max_acceleration,
                          gain=self.gain, neighbors=self.neighbors, distance=self.distance,
                          iterations=self.iterations,
                          deadlock_resolution=self.deadlock_resolution,
                          deadlock_cosine=DEADLOCK_COSINE, deadlock_speed=DEADLOCK_SPEED,
                          deadlock_angle=self.deadlock_angle, boundary=self.boundary,
                          period=period, slots=slots)


NO_SAFETY = SafetySettings()


START_CLEARANCE = 0.03     # m a drawn start keeps beyond D_ij and inside the walls


@dataclass(frozen=True)
class StartWalls:
    """Where a random start may place each robot: ``region[i]`` = (x_lo, x_hi, y_lo, y_hi) [m]
    of robot i's controlled point, ``spacing[i][j]`` [m] the distance robots i and j start
    more than apart (:meth:`petal.design.InitialState.random`)."""

    region: tuple[tuple[float, float, float, float], ...]
    spacing: tuple[tuple[float, ...], ...]
    spacing_text: str = ""
    max_tries: int = 100_000


def start_walls(settings: SafetySettings, radii: Sequence[float],
                arena: tuple[float, float, float, float] | None = None,
                spaced: bool | None = None) -> StartWalls | None:
    """A design with ``[safety] boundary`` (or the given ``arena``) starts inside it: each
    robot's disc START_CLEARANCE inside the walls, and (with ``method = "cbf"``) every pair
    START_CLEARANCE beyond the safety distance D_ij, so that every barrier holds at t = 0
    (``spaced`` True or False overrides whether pairs are spaced). None without either: the
    start is the box alone, as before walls existed."""
    arena = settings.boundary if arena is None else arena
    if arena is None:
        return None
    x_min, x_max, y_min, y_max = arena
    margins = [r + START_CLEARANCE for r in radii]
    region = tuple((x_min + m, x_max - m, y_min + m, y_max - m) for m in margins)
    n = len(radii)
    if settings.active if spaced is None else spaced:
        spec = settings.barrier_spec(tuple(radii))
        spacing = tuple(tuple(spec.pair_distance(i, j) + START_CLEARANCE for j in range(n))
                        for i in range(n))
        text = f"with pairs D_ij + {START_CLEARANCE:g} m apart"
    else:
        spacing = tuple((0.0,) * n for _ in range(n))
        text = ""
    return StartWalls(region, spacing, text)


def default_acceleration(robots: Sequence[RobotParams],
                         torque_limits: Sequence[float | None]) -> float:
    """a_max when ``max_acceleration`` is not given: the smallest
    ``default_max_acceleration`` over the robots with a torque limit, and at most
    DEFAULT_MAX_ACCELERATION. The cap is a choice, not derived: a larger a_max lets pairs close
    faster (a 16-robot circle swap with max_torque 20 N m, 25 m/s² by the torques' half share,
    passes `petal verify` with a_max 1 and 3 m/s², docs/safety.md)."""
    bounds = [default_max_acceleration(p.mass, p.inertia, p.offset, p.axle, p.wheel_radius, tau)
              for p, tau in zip(robots, torque_limits, strict=False) if tau is not None]
    return min([*bounds, DEFAULT_MAX_ACCELERATION])


def check_braking(a_max: float, robots: Sequence[RobotParams],
                  torque_limits: Sequence[float | None]) -> None:
    """The barrier's braking premise where the torques are limited (docs/safety.md, "The
    guarantee and its premises"): every robot with ``robot.max_torque`` must reach a_max in
    every direction at rest (:func:`~petal.law.barrier.acceleration_bound`), else a
    DesignError naming the robot: no braking at a_max, no guarantee."""
    for k, (p, tau) in enumerate(zip(robots, torque_limits, strict=False)):
        if tau is None:
            continue
        bound = acceleration_bound(p.mass, p.inertia, p.offset, p.axle, p.wheel_radius, tau)
        if a_max > bound:
            raise DesignError(f"safety.max_acceleration: {a_max:g} m/s² exceeds what robot "
                              f"{k + 1}'s torques reach in every direction at rest "
                              f"({bound:.4g} m/s² with robot.max_torque {tau:g} N m): the "
                              f"barrier's braking premise cannot hold")


def parse_boundary(raw: Any) -> tuple[float, float, float, float] | None:
    """``safety.boundary`` as (x_min, x_max, y_min, y_max) [m], or None when absent."""
    if raw is None:
        return None
    if not isinstance(raw, list) or len(raw) != 4:
        raise DesignError(f"safety.boundary: expected [x_min, x_max, y_min, y_max], got "
                          f"{short_repr(raw)}")
    spec = entry("safety.boundary")
    x_min, x_max, y_min, y_max = (checked_number(x, f"safety.boundary[{k}]", spec)
                                  for k, x in enumerate(raw))
    if not (x_min < x_max and y_min < y_max):
        raise DesignError(f"safety.boundary: expected x_min < x_max and y_min < y_max, got "
                          f"[{x_min:g}, {x_max:g}, {y_min:g}, {y_max:g}]")
    return (x_min, x_max, y_min, y_max)


def parse_safety(table: Any, robots: Sequence[RobotParams],
                 torque_limits: Sequence[float | None], velocity: bool = False
                 ) -> SafetySettings:
    """The :class:`SafetySettings` of a design's ``[safety]`` table (None: no section).
    ``robots`` are the design's :class:`~petal.model.robot.RobotParams`, ``torque_limits`` its
    ``robot.max_torque`` per robot (() when none); ``velocity``: the robots take velocity
    commands (the barrier of :mod:`petal.law.velocity_barrier`, γ by default
    :data:`~petal.law.velocity_barrier.DEFAULT_VELOCITY_GAIN`)."""
    if table is None:
        return NO_SAFETY
    if not isinstance(table, dict):
        raise DesignError(f"safety: expected a table [safety], got {str(table)[:40]!r}")
    # every scalar checked against its petal.design.schema entry (type, range, choices)
    v = section_values({"safety": table}, "safety")
    n = len(robots)
    a_max = (default_acceleration(robots, torque_limits) if v["max_acceleration"] is None
             else v["max_acceleration"])
    if v["method"] == "cbf" and not velocity:
        check_braking(a_max, robots, torque_limits)
    neighbors = v["neighbors"]
    if neighbors is None:
        neighbors = max(1, min(n - 1, DEFAULT_MAX_NEIGHBORS))
    elif isinstance(neighbors, bool) or not isinstance(neighbors, int | float):
        raise DesignError(f"safety.neighbors: expected an int k (nearest) or a float radius "
                          f"[m], got {str(neighbors)[:40]!r}")
    elif isinstance(neighbors, int):
        if not 1 <= neighbors <= max(1, n - 1):
            raise DesignError(f"safety.neighbors: k = {neighbors} must be in 1..{max(1, n - 1)} "
                              "(the other robots)")
    else:
        neighbors = checked_number(neighbors, "safety.neighbors", entry("safety.neighbors"))
    method, distance, gain = v["method"], v["distance"], v["gain"]
    if gain is None:
        gain = DEFAULT_VELOCITY_GAIN if velocity else DEFAULT_GAIN
    resolution, iterations = v["deadlock_resolution"], v["iterations"]
    settings = SafetySettings(method, distance, a_max, gain, neighbors, resolution, iterations,
                              parse_boundary(v["boundary"]), v["deadlock_angle"])
    settings.barrier_spec(tuple(p.radius for p in robots))   # the barrier's own checks
    return settings
