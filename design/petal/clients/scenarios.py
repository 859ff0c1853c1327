"""Seeded Robotarium scenarios: GRITSbot teams in groups on the arena, drawn from a seed.

A scenario is a twist design of GRITSbots (``robot.*`` as the preset robotarium-9: d = 0.05 m,
0.11 m discs, |v| ≤ 0.2 m/s, wheels ≤ 12.5 rad/s) with the implicit law, the velocity filter and
the arena's walls, and a seeded start (:func:`petal.clients.robotarium.arena_start`). Its
formation is one of three kinds: every group a regular polygon around a centre on a polygon of
centres (stretched 1.5 × in x, the arena's shape), the centres on a grid, or slots drawn at
random; its centroid holds still or follows a slow wave. :func:`draw` keeps only scenarios a
team can form: slots at least :data:`SLOT_SPACING` apart (the safety distance plus the
clearance ``petal check`` asks) and, along the whole trajectory, every slot's disc inside the
arena with :data:`WALL_CLEARANCE` to spare. No scenario here is tuned to a rule of the filter:
scripts/robotarium_scenarios.py runs them and docs/robotarium.md gives the counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..design import Design, from_dict
from ..design.summary import SLOT_CLEARANCE
from ..expr import centroid_at, parse
from ..law.barrier import COLLISION_MARGIN
from .robotarium import ARENA

GRITSBOT = {"interface": "twist", "offset": 0.05, "radius": 0.11, "axle": 0.105,
            "wheel_radius": 0.016, "max_speed": 0.2, "max_wheel_speed": 12.5,
            "max_turn_rate": 3.6}
WAVE = ("0.15*sin(0.1*t)", "0.1*sin(0.2*t)")     # m, the centroid's slow wave z_cd(t)
STILL = ("0", "0")
# m: the safety distance D = 2 r + COLLISION_MARGIN (0.24 m) plus the clearance `petal check`
# asks of slots (0.06 m): 0.30 m
SLOT_SPACING = 2 * GRITSBOT["radius"] + COLLISION_MARGIN + SLOT_CLEARANCE
WALL_CLEARANCE = 0.03                            # m beyond a slot's disc
MAX_ROBOTS = 20


def polygon(k: int, side: float, phase: float = 0.0) -> np.ndarray:
    """k points of a regular polygon of the given side around 0 (one point: the origin)."""
    if k == 1:
        return np.zeros((1, 2))
    radius = side / (2 * np.sin(np.pi / k))
    a = phase + 2 * np.pi * np.arange(k) / k
    return radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def formation(groups, side: float, spread: float, grid=None, phase: float = 0.3) -> np.ndarray:
    """Each group a regular polygon of the given side around its centre; the centres on a
    polygon of radius ``spread`` (stretched 1.5 × in x) or on a cols × rows ``grid``."""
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


def robotarium_design(groups, basis, *, safety: bool = True, t_final: float = 60.0,
                      initial=None, centroid=WAVE, **overrides) -> Design:
    """A twist design of GRITSbots in the given groups and slots (module docstring); each
    keyword of ``overrides`` updates that section of the design's table."""
    data = {"name": "scenario", "topology": {"groups": list(groups)},
            "formation": {"basis": np.asarray(basis).tolist()},
            "trajectory": {"centroid": list(centroid)},
            "gains": {"lambda": 0.5, "delta": 0.05, "epsilon": [0.5, 0.5],
                      "switching": "implicit"},
            "robot": dict(GRITSBOT),
            "simulation": {"t_final": t_final, "dt": 0.0033, "control_period": 0.033}}
    if safety:
        data["safety"] = {"method": "cbf", "boundary": list(ARENA)}
    if initial is not None:
        data["simulation"]["initial"] = initial
    for key, value in overrides.items():
        data.setdefault(key, {}).update(value)
    return from_dict(data)


@dataclass(frozen=True)
class Scenario:
    """One drawn scenario: its groups, slots (n × 2), formation kind, centroid and the seed of
    its start."""

    groups: tuple[int, ...]
    basis: np.ndarray
    kind: str
    centroid: tuple[str, str]
    start_seed: int

    def design(self, t_final: float = 90.0) -> Design:
        return robotarium_design(self.groups, self.basis, t_final=t_final,
                                 centroid=self.centroid)

    def describe(self) -> str:
        motion = "still" if self.centroid == STILL else "wave"
        return (f"groups {list(self.groups)}, {self.kind} slots, centroid {motion}, start "
                f"seed {self.start_seed}")


def _candidate(rng: np.random.Generator) -> Scenario:
    while True:
        groups = [int(g) for g in rng.integers(1, 6, int(rng.integers(1, 6)))]
        if 2 <= sum(groups) <= MAX_ROBOTS:
            break
    side = float(rng.uniform(0.3, 0.4))
    kind = str(rng.choice(["polygon", "grid", "random"]))
    if kind == "grid":
        cols = int(np.ceil(np.sqrt(len(groups))))
        basis = formation(groups, side, float(rng.uniform(0.45, 0.6)),
                          grid=(cols, int(np.ceil(len(groups) / cols))))
    elif kind == "polygon":
        basis = formation(groups, side, float(rng.uniform(0.4, 0.65)),
                          phase=float(rng.uniform(0, 2 * np.pi)))
    else:
        slots: list[np.ndarray] = []
        while len(slots) < sum(groups):
            p = rng.uniform([-1.2, -0.7], [1.2, 0.7])
            if all(np.linalg.norm(p - q) > SLOT_SPACING + 0.06 for q in slots):
                slots.append(p)
        basis = np.array(slots).round(4)
    centroid = WAVE if rng.choice([True, False]) else STILL
    return Scenario(tuple(groups), basis, kind, centroid, int(rng.integers(0, 10_000)))


def formable(scenario: Scenario, t_final: float = 90.0) -> bool:
    """Slots SLOT_SPACING apart and, along the trajectory, every slot's disc WALL_CLEARANCE
    inside the arena."""
    basis = np.asarray(scenario.basis, float)
    t = np.linspace(0.0, t_final, 2000)
    path = centroid_at(tuple(parse(e) for e in scenario.centroid), t)
    slots = (basis - basis.mean(axis=0))[None, :, :] + path[:, None, :]
    margin = GRITSBOT["radius"] + WALL_CLEARANCE
    x_min, x_max, y_min, y_max = ARENA
    inside = (slots[..., 0].min() >= x_min + margin and slots[..., 0].max() <= x_max - margin
              and slots[..., 1].min() >= y_min + margin and slots[..., 1].max() <= y_max - margin)
    gaps = np.linalg.norm(basis[:, None] - basis[None], axis=-1) + np.eye(len(basis)) * 1e9
    return bool(inside and gaps.min() >= SLOT_SPACING)


def draw(seed: int) -> Scenario:
    """Scenario number ``seed``: the first formable candidate of a generator seeded with it."""
    rng = np.random.default_rng([20261225, seed])
    while True:
        scenario = _candidate(rng)
        if formable(scenario):
            return scenario
