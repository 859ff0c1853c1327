"""What run i of a sweep uses, drawn from its own seed.

One ``numpy.random.SeedSequence(spec.seed)`` per sweep; run i uses its i-th child,
``SeedSequence(spec.seed, spawn_key=(i,))`` (the same as ``SeedSequence(seed).spawn(N)[i]``), so a
run is reproducible alone, whatever N and the number of workers. From a generator on that child
run i draws, in this order:

1. the varied design keys, sorted by key (a grid ``[a, b, …]`` draws nothing: element i mod len);
2. the plant's relative errors, sorted by key, one per robot (robot order);
3. the initial state: positions uniform in ``simulation.initial.box`` (default 40 m × 40 m)
   centred on the desired centroid z_cd(0), headings uniform in [−π, π), at rest
   (:meth:`petal.design.InitialState.random`, the one random-start policy; a design with
   ``[safety] boundary`` inside its walls, pairs D_ij + 0.03 m apart); with
   ``sweep.start = "design"`` nothing is drawn: every run starts from the design's own
   initial state (its speeds and turn rates too);
4. a sensing seed (the noise realisation, when the design has a ``simulation.sensing`` section
   or varies one of its keys).

The run's recorded ``seed`` is the first 63 bits of the child's state: distinct per run, and an
integer every table tool reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..design import InitialState
from ..design.sweep import Grid, SweepSpec
from ..errors import DesignError
from ..expr import start_centroid
from ..model.robot import perturbed_robots
from ..simulation.initial import default_initial, design_walls

DEFAULT_BOX = (40.0, 40.0)
SENSING_SECTION = "simulation.sensing"
SENSING_SEED_KEY = "simulation.sensing.seed"


@dataclass(frozen=True, eq=False)
class RunInputs:
    """Everything run i of a sweep uses besides the design.

    ``values`` are the varied design keys as ``(key, value)`` pairs, ``plant_errors`` the
    relative errors ``(key, (e_1, …, e_n))`` of the simulated robots' parameters,
    ``positions`` (n, 2) and ``headings`` (n,) the initial state (with ``speeds`` and
    ``turn_rates``, zero for a random start).
    """

    run: int
    seed: int
    values: tuple[tuple[str, Any], ...]
    plant_errors: tuple[tuple[str, tuple[float, ...]], ...]
    positions: np.ndarray
    headings: np.ndarray
    sensing_seed: int
    speeds: np.ndarray | None = None
    turn_rates: np.ndarray | None = None

    def overrides(self, design) -> dict[str, Any]:
        """The design keys this run sets (``apply_overrides`` input)."""
        out = dict(self.values)
        if uses_sensing(design, out):
            out[SENSING_SEED_KEY] = self.sensing_seed
        return out

    def plant_robots(self, design) -> tuple:
        """The simulated robots: each nominal :class:`RobotParams` scaled by 1 + error."""
        return perturbed_robots(design.robots, self.plant_errors, f"sweep run {self.run}")

    def initial_state(self):
        """The run's :class:`petal.design.InitialState` (p(0), θ(0), v(0) = 0, θ̇(0) = 0)."""
        n = len(self.headings)
        return InitialState(self.positions.copy(), self.headings.copy(),
                            np.zeros(n) if self.speeds is None else self.speeds.copy(),
                            np.zeros(n) if self.turn_rates is None else self.turn_rates.copy())

    def columns(self) -> dict[str, Any]:
        """The run's columns of the sweep table: run, seed, each varied design key, each
        plant error as ``plant.mass[j]`` (robot j, 0-based), and ``initial.min_distance``
        (the closest pair at t = 0; NaN for one robot)."""
        out: dict[str, Any] = {"run": self.run, "seed": self.seed}
        out.update(self.values)
        for key, per_robot in self.plant_errors:
            out.update({f"{key}[{j}]": e for j, e in enumerate(per_robot)})
        out["initial.min_distance"] = closest_pair(self.positions)
        return out


def run_seed_sequence(spec: SweepSpec, run: int) -> np.random.SeedSequence:
    """Child ``run`` of the sweep's SeedSequence (independent of N and of the workers)."""
    return np.random.SeedSequence(spec.seed, spawn_key=(run,))


def draw_run_inputs(design, spec: SweepSpec, run: int) -> RunInputs:
    """Draw what run ``run`` uses (see the module docstring for the order of the draws)."""
    if isinstance(run, bool) or not isinstance(run, int | np.integer) or run < 0:
        raise DesignError(f"sweep run {run!r}: expected a run number ≥ 0")
    run = int(run)
    sequence = run_seed_sequence(spec, run)
    seed = int(sequence.generate_state(1, np.uint64)[0] >> np.uint64(1))
    rng = np.random.default_rng(sequence)
    n = design.n_robots
    values = []
    for key in spec.design_keys:
        dist = spec.distribution(key)
        values.append((key, _plain(dist.at(run) if isinstance(dist, Grid) else dist.draw(rng))))
    errors = []
    for key in spec.plant_keys:
        dist = spec.distribution(key)
        per_robot = [dist.at(run)] * n if isinstance(dist, Grid) else dist.draw(rng, n)
        errors.append((key, tuple(float(e) for e in per_robot)))
    if spec.start == "design":   # the design's own start, nothing drawn
        start = design.simulation.initial or default_initial(design)
    else:
        width, height = initial_box(design)
        centre = desired_centroid(design)
        start = InitialState.random(rng, centre, (width, height), n, design_walls(design))
    sensing_seed = int(rng.integers(0, 2**63, dtype=np.int64))
    kept = spec.start == "design"
    return RunInputs(run, seed, tuple(values), tuple(errors), np.asarray(start.positions, float),
                     np.asarray(start.headings, float), sensing_seed,
                     np.asarray(start.speeds, float) if kept else None,
                     np.asarray(start.turn_rates, float) if kept else None)


def initial_box(design) -> tuple[float, float]:
    """(width, height) of the box the initial positions are drawn in: the design's
    ``simulation.initial.box``, else 40 m × 40 m."""
    initial = getattr(getattr(design, "simulation", None), "initial", None)
    box = getattr(initial, "box", None)
    if box is None:
        table = design.source.get("simulation", {}).get("initial", {})
        box = table.get("box") if isinstance(table, dict) else None
    if box is None:
        return DEFAULT_BOX
    width, height = (float(b) for b in box)
    if not (width > 0 and height > 0 and math.isfinite(width) and math.isfinite(height)):
        raise DesignError(f"simulation.initial.box: expected [width, height] > 0, got {box!r}")
    return width, height


def desired_centroid(design) -> np.ndarray:
    """z_cd(0): the design's trajectory expressions evaluated at t = 0."""
    return start_centroid(design.trajectory)


def uses_sensing(design, overrides: dict[str, Any]) -> bool:
    """Whether the run's closed loop has measurement noise whose seed the sweep should set."""
    simulation = design.source.get("simulation", {})
    return ((isinstance(simulation, dict) and "sensing" in simulation)
            or any(k.startswith(SENSING_SECTION + ".") for k in overrides))


def closest_pair(positions: np.ndarray) -> float:
    """min over pairs i < j of ‖p_i − p_j‖ (NaN for fewer than two robots)."""
    if len(positions) < 2:
        return math.nan
    difference = positions[:, None, :] - positions[None, :, :]
    squared = np.einsum("ijk,ijk->ij", difference, difference)
    np.fill_diagonal(squared, np.inf)
    return float(np.sqrt(squared.min()))


def _plain(value: Any) -> Any:
    """numpy scalars as Python ones (for TOML overrides, JSON and the table)."""
    return value.item() if isinstance(value, np.generic) else value
