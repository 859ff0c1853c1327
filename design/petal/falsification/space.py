"""The declared uncertainty a falsifier searches, as a unit cube: a point u ∈ [0, 1]^D is one
run of the design, in the sweep's own terms (:class:`petal.sweeps.sampling.RunInputs`), so a
candidate is a sweep run whose draws were chosen rather than sampled.

Dimensions, in order:

1. the initial state of the sweep's policy (:func:`petal.sweeps.sampling.draw_run_inputs`):
   each robot's position in ``simulation.initial.box`` (default 40 m × 40 m) centred on the
   desired centroid at t = 0, then each heading in [−π, π); at rest;
2. each varied design key of ``[sweep] vary``, sorted by key: ``uniform = [lo, hi]`` on its
   range, ``normal = [mean, std]`` on mean ± 3 std, a ``choice`` or a list as an index (the
   cube's coordinate cut into equal parts);
3. each varied plant error (``plant.*``), one coordinate per robot, likewise;
4. the sensing noise seed, when the design has measurement noise (``[simulation.sensing]``),
   as an integer in [0, 2^31).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design.sweep import Choice, Grid, Normal, SweepSpec, Uniform
from ..sweeps.sampling import RunInputs, desired_centroid, initial_box, uses_sensing

NORMAL_SPAN = 3.0   # a normal distribution is searched on mean ± 3 std
SENSING_SEEDS = 2**31


@dataclass(frozen=True)
class SearchSpace:
    """The dimensions of one design's declared uncertainty (module docstring)."""

    n: int
    centre: np.ndarray
    box: tuple[float, float]
    design_keys: tuple
    plant_keys: tuple
    sensing: bool

    @property
    def dimension(self) -> int:
        return 3 * self.n + len(self.design_keys) + self.n * len(self.plant_keys) + int(
            self.sensing)

    @property
    def parameters(self) -> slice:
        """The coordinates of the ``[sweep]`` keys and plant errors (after the start's 3 n,
        before the sensing seed): the parameters, as against the initial state."""
        return slice(3 * self.n, self.dimension - int(self.sensing))

    def names(self) -> list[str]:
        """A name per coordinate (for reports)."""
        out = [f"p{i + 1}.{xy}" for i in range(self.n) for xy in "xy"]
        out += [f"theta{i + 1}" for i in range(self.n)]
        out += [key for key, _ in self.design_keys]
        out += [f"{key}[{j}]" for key, _ in self.plant_keys for j in range(self.n)]
        return out + (["sensing.seed"] if self.sensing else [])

    def decode(self, u: np.ndarray, run: int = 0) -> RunInputs:
        """The run of point ``u`` (clipped into the cube)."""
        u = np.clip(np.asarray(u, float), 0.0, 1.0)
        n, k = self.n, 0
        positions = self.centre + (u[:2 * n].reshape(n, 2) - 0.5) * np.asarray(self.box)
        headings = -math.pi + 2 * math.pi * np.minimum(u[2 * n:3 * n], 1 - 2**-53)
        k = 3 * n
        values = []
        for key, dist in self.design_keys:
            values.append((key, _value(dist, u[k])))
            k += 1
        errors = []
        for key, dist in self.plant_keys:
            errors.append((key, tuple(float(_value(dist, x)) for x in u[k:k + n])))
            k += n
        sensing_seed = int(min(u[k], 1 - 2**-53) * SENSING_SEEDS) if self.sensing else 0
        return RunInputs(run, run, tuple(values), tuple(errors), positions, headings,
                         sensing_seed)


def search_space(design) -> SearchSpace:
    """The :class:`SearchSpace` of ``design`` (its ``[sweep]``, or only the start)."""
    spec: SweepSpec = design.sweep or SweepSpec()
    design_keys = tuple((k, spec.distribution(k)) for k in spec.design_keys)
    plant_keys = tuple((k, spec.distribution(k)) for k in spec.plant_keys)
    return SearchSpace(design.n_robots, desired_centroid(design), initial_box(design),
                       design_keys, plant_keys, uses_sensing(design, dict(design_keys)))


def _value(dist, x: float):
    """The value at cube coordinate ``x`` of one distribution."""
    if isinstance(dist, Uniform):
        return float(dist.lo + x * (dist.hi - dist.lo))
    if isinstance(dist, Normal):
        return float(dist.mean + (2 * x - 1) * NORMAL_SPAN * dist.std)
    values = dist.values if isinstance(dist, Choice | Grid) else tuple(dist)
    index = min(int(x * len(values)), len(values) - 1)
    value = values[index]
    return value.item() if isinstance(value, np.generic) else value
