"""The sparse record of a run's close pairs: every pair (i, j) of robots that came within a
stated radius R at some sample, with its least distance and the first sample attaining it
(docs/verification.md, "Pair distances"). Pairs never within R are *beyond R*: the record
holds no number for them, and what reads it says "> R m".

Both roads build one: the measuring loop in C (``runtime/petal_measure.c``, a uniform grid of
cell R per sample) and a recorded run in numpy (:func:`petal.verification.metrics.pair_minima`,
a k-d tree per sample); both keep the squared distance Δx² + Δy² of Δ = p_j − p_i (i < j) in
the same operations, so the two records are equal.

The radius (:func:`pair_radius`) is derived from the team, not guessed:

    R = (max(D_min, d_(c)(0)) + max_{i<j} (r_i + r_j)) (1 + 1e-9)

with D_min the ``verify.min_distance`` limit, d_(c)(0) the c-th smallest pair distance at
t = 0 (c = :data:`CLOSEST_COUNT`, the closest-pairs listing's length; the largest one when
there are fewer pairs), r_i the robots' radii and 1e-9 (:data:`RADIUS_SLACK`) for the rounding
of a root. Each consumer then reads exact figures:

* the c closest pairs over the run (each pair's minimum is at most its distance at t = 0, so
  the c smallest minima are at most d_(c)(0) ≤ R) and every pair below D_min ≤ R;
* the collision check: a pair with ‖p_i − p_j‖ < r_i + r_j is within R, and the pair of least
  clearance d_ij − (r_i + r_j) ≤ d_min has d_ij ≤ d_min + max (r_i + r_j) ≤ R;
* the least clearance between samples (at most the samples' least, the ends being samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

#: The closest-pairs listing's length (:func:`petal.verification.metrics.closest_pairs`).
CLOSEST_COUNT = 5
#: R's relative widening over the rounding of a root (a few ulp): 1e-9.
RADIUS_SLACK = 1e-9


@dataclass(frozen=True, eq=False)
class PairMinima:
    """The pairs of a team of ``n`` robots that came within ``radius`` (R, m) at some sample:
    ``i`` < ``j`` (0-based, sorted by (i, j)), ``distance`` their least distance over the run,
    ``at`` the first sample attaining it. O(pairs) in memory, never n × n."""

    n: int
    radius: float
    i: np.ndarray
    j: np.ndarray
    distance: np.ndarray
    at: np.ndarray

    def __post_init__(self):
        if not self.radius >= 0:
            raise ValueError(f"pair radius R = {self.radius}: must be >= 0")

    def __eq__(self, other: object) -> bool:
        """The same team, radius and pairs, bit for bit (what the two roads must give)."""
        if not isinstance(other, PairMinima):
            return NotImplemented
        return (self.n == other.n and self.radius == other.radius and all(
            np.array_equal(getattr(self, f), getattr(other, f))
            for f in ("i", "j", "distance", "at")))

    @property
    def count(self) -> int:
        """How many pairs came within R."""
        return int(self.i.size)

    def distance_of(self, i: int, j: int) -> float:
        """Pair (i, j)'s least distance over the run; ``math.inf`` if it stayed beyond R (no
        number is known for it, only that it exceeds R: :meth:`describe`)."""
        k = self.index(i, j)
        return math.inf if k is None else float(self.distance[k])

    def describe(self, i: int, j: int) -> str:
        """Pair (i, j)'s least distance as text: "0.42 m", or "> R m" beyond R."""
        k = self.index(i, j)
        return f"> {self.radius:.4g} m" if k is None else f"{self.distance[k]:.4g} m"

    def index(self, i: int, j: int) -> int | None:
        """The row of pair (i, j) (either order), or None if it stayed beyond R."""
        a, b = min(i, j), max(i, j)
        k = int(np.searchsorted(self.keys, a * self.n + b))
        return k if k < self.count and self.i[k] == a and self.j[k] == b else None

    @cached_property
    def keys(self) -> np.ndarray:
        """i n + j of each pair (ascending), formed once per record."""
        return self.i.astype(np.int64) * self.n + self.j

    @classmethod
    def from_rows(cls, n: int, radius: float, i, j, distance, at) -> PairMinima:
        """The record from unordered rows (i < j, least distance, first sample), sorted by
        (i, j)."""
        i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
        order = np.argsort(i * n + j, kind="stable")
        return cls(n, float(radius), i[order], j[order], np.asarray(distance, float)[order],
                   np.asarray(at, np.int64)[order])

    @classmethod
    def from_squares(cls, n: int, radius: float, i, j, squared, at) -> PairMinima:
        """:meth:`from_rows` from squared least distances (the root taken once, as the dense
        minima took it)."""
        return cls.from_rows(n, radius, i, j, np.sqrt(np.asarray(squared, float)), at)


def reach(radii) -> float:
    """max_{i<j} (r_i + r_j): the two largest radii (0 for fewer than two robots)."""
    r = np.sort(np.asarray(radii, float))
    return float(r[-1] + r[-2]) if r.size >= 2 else 0.0


def nth_closest(positions: np.ndarray, count: int = CLOSEST_COUNT) -> float:
    """d_(count): the count-th smallest pair distance of ``positions`` (n × 2), the largest
    one with fewer pairs, 0 for one robot. A pair among the count closest joins each robot to
    one of its count nearest neighbours, so a k-d tree's count nearest per robot hold them
    (O(n log n), no n × n)."""
    from scipy.spatial import cKDTree

    p = np.asarray(positions, float).reshape(-1, 2)
    n = len(p)
    if n < 2:
        return 0.0
    k = min(count, n - 1) + 1   # with itself (not always first where robots coincide)
    d, nb = cKDTree(p).query(p, k=k)
    a, b, d = np.repeat(np.arange(n), k), nb.ravel(), d.ravel()
    other = a != b
    a, b, d = a[other], b[other], d[other]
    _, first = np.unique(np.minimum(a, b) * n + np.maximum(a, b), return_index=True)
    dist = np.sort(d[first])
    return float(dist[min(count, dist.size) - 1])


def pair_radius(positions: np.ndarray, radii, min_distance: float = 0.0,
                count: int = CLOSEST_COUNT) -> float:
    """R of the module docstring: max(D_min, d_(count)(0)) + max (r_i + r_j), from the
    positions at t = 0 (n × 2 or 2n), the robots' radii and the min-distance limit, widened
    by :data:`RADIUS_SLACK` (relative): d_(count)(0) is a root taken by the k-d tree, and the
    pair attaining it must count as within R against its own square Δx² + Δy²."""
    return (max(float(min_distance), nth_closest(positions, count)) + reach(radii)) * (
        1 + RADIUS_SLACK)


def design_pair_radius(design, positions: np.ndarray) -> float:
    """:func:`pair_radius` of ``design`` (its robots' radii, ``verify.min_distance``) from the
    positions at t = 0: the R both roads record a run of it with."""
    return pair_radius(positions, [p.radius for p in design.robots],
                       design.verify.min_distance)
