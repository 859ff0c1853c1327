"""Measurements on a recorded run (docs/verification.md): when a signal stays below a limit, the
sliding-phase decay rate, pair distances and each level's share of the peak torque.

The torque shares use the controller's model B(θ)⁻¹ of :mod:`petal.model.robot` (what the controller
commands), evaluated over every sample with :func:`petal.codegen.numpy_eval.evaluate`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..codegen.numpy_eval import evaluate
from ..design import Design
from ..law.level_torques import level_torques_function
from ..simulation.pairs import CLOSEST_COUNT, PairMinima, pair_radius
from ..simulation.result import SimulationResult


def stays_below(t: np.ndarray, value: np.ndarray, limit: float) -> float | None:
    """First time after which ``value`` stays ≤ ``limit`` until the end (None if never)."""
    above = np.nonzero(value > limit)[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return None
    return float(t[above[-1] + 1])


def decay_rate(t: np.ndarray, err_norm: np.ndarray, start: float, floor: float) -> float | None:
    """Slope of −ln‖e‖ over [start, first time ‖e‖ ≤ floor], by least squares."""
    mask = (t >= start) & (err_norm > floor)
    idx = np.nonzero(mask)[0]
    if idx.size < 10:
        return None
    # the contiguous stretch right after reaching
    stop = idx[0] + np.argmax(np.diff(np.concatenate([idx, [idx[-1] + 2]])) > 1)
    seg = idx[0], stop + 1
    tt, yy = t[seg[0]:seg[1]], np.log(err_norm[seg[0]:seg[1]])
    if len(tt) < 10 or tt[-1] - tt[0] <= 0:
        return None
    # the least-squares slope in centred form (what polyfit(tt, yy, 1) solves, without its
    # SVD: a sweep fits three of these per run over up to 200,000 samples)
    centred = tt - tt.mean()
    return float(-np.dot(centred, yy - yy.mean()) / np.dot(centred, centred))


#: Teams of at most this many pairs take every pair at once over chunks of samples (a bounded
#: constant: 63 robots); larger ones a k-d tree per sample, O(n + pairs within R).
ALL_PAIRS_AT_ONCE = 1953
SAMPLE_CHUNK = 1024
#: Pairs curved at once between samples (:func:`min_pair_distance_between`): with
#: SAMPLE_CHUNK intervals and HERMITE_POINTS + 2 points each, about 19 MB per temporary.
PAIR_CHUNK = 64


def pair_minima(X: np.ndarray, radius: float | None = None, radii=None,
                min_distance: float = 0.0) -> PairMinima:
    """The recorded road's :class:`~petal.simulation.pairs.PairMinima` of positions ``X``
    (T × 2n): every pair within ``radius`` at some sample, its least distance and first
    sample, from the squared distance Δx² + Δy² of Δ = p_j − p_i as the measuring loop takes
    it. ``radius`` None: :func:`~petal.simulation.pairs.pair_radius` of ``X[0]`` with
    ``radii`` (None: 0) and ``min_distance``. Memory O(n + pairs): a k-d tree per sample
    (``query_pairs`` a shade wider than R, then the exact squares against R²); a team of at most
    :data:`ALL_PAIRS_AT_ONCE` pairs takes all of them over chunks of samples instead (the same
    squares, the same minima)."""
    T, n = len(X), X.shape[1] // 2 if X.ndim == 2 else 0
    if radius is None:
        radius = pair_radius(X[0] if T else np.zeros((0, 2)), radii if radii is not None
                             else np.zeros(n), min_distance)
    if n < 2 or T == 0:
        return PairMinima.from_squares(n, radius, [], [], [], [])
    p = X.reshape(T, n, 2)
    if n * (n - 1) // 2 <= ALL_PAIRS_AT_ONCE:
        return _all_pairs(p, radius)
    from scipy.spatial import cKDTree

    R2, keys = radius * radius, np.zeros(0, np.int64)
    best, at = np.zeros(0), np.zeros(0, np.int64)
    for s in range(T):
        finite = np.flatnonzero(np.isfinite(p[s]).all(axis=1))
        found = cKDTree(p[s, finite]).query_pairs(radius * (1 + 1e-9) + 1e-300,
                                                  output_type="ndarray")
        a, b = finite[found[:, 0]], finite[found[:, 1]]
        a, b = np.minimum(a, b), np.maximum(a, b)
        d = p[s, b] - p[s, a]
        sq = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        near = sq <= R2
        k, sq = a[near] * n + b[near], sq[near]
        order = np.argsort(k)
        k, sq = k[order], sq[order]
        pos = np.searchsorted(keys, k)
        old = pos < keys.size
        old[old] = keys[pos[old]] == k[old]
        closer = old.copy()
        closer[old] = sq[old] < best[pos[old]]   # strictly: the first sample attaining it
        best[pos[closer]], at[pos[closer]] = sq[closer], s
        new = ~old
        keys = np.insert(keys, pos[new], k[new])
        best = np.insert(best, pos[new], sq[new])
        at = np.insert(at, pos[new], s)
    return PairMinima.from_squares(n, radius, keys // n, keys % n, best, at)


def _all_pairs(p: np.ndarray, radius: float) -> PairMinima:
    """:func:`pair_minima` of a small team: every pair's squares over chunks of samples."""
    n = p.shape[1]
    a, b = np.triu_indices(n, 1)
    best, at = np.full(a.size, np.inf), np.zeros(a.size, np.int64)
    for lo in range(0, len(p), SAMPLE_CHUNK):
        d = p[lo:lo + SAMPLE_CHUNK, b] - p[lo:lo + SAMPLE_CHUNK, a]
        sq = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
        k = np.argmin(np.where(np.isnan(sq), np.inf, sq), axis=0)
        least = sq[k, np.arange(a.size)]
        closer = least < best
        best[closer], at[closer] = least[closer], lo + k[closer]
    near = best <= radius * radius
    return PairMinima.from_squares(n, radius, a[near], b[near], best[near], at[near])


def min_pair_distance(X: np.ndarray, radius: float | None = None, radii=None,
                      min_distance: float = 0.0) -> tuple[float, tuple[int, int], PairMinima]:
    """Minimum distance over the run, the pair attaining it, and the record of the pairs within
    R (:func:`pair_minima`, its arguments); the distance ``math.inf`` when no pair came within
    R (:func:`closest_pair`)."""
    record = pair_minima(X, radius, radii, min_distance)
    return (*closest_pair(record), record)


HERMITE_POINTS = 16


def excursion(t: np.ndarray, X: np.ndarray, Xdot: np.ndarray) -> float:
    """M: how far a pair's relative position may move from a sample within the interval's
    cubic Hermite curve, 2 max_{i, r} (‖Δp_i‖ + 4/27 h_r (‖v_i(t_r)‖ + ‖v_i(t_r+1)‖)) (the
    curve's basis: |h01| ≤ 1, |h10|, |h11| ≤ 4/27). A pair whose curve comes within R was
    within R + M at a sample."""
    n = X.shape[1] // 2
    if len(t) < 2 or n < 1:
        return 0.0
    p, v = X.reshape(len(t), n, 2), Xdot.reshape(len(t), n, 2)
    h = np.diff(t)[:, None]
    step = np.linalg.norm(np.diff(p, axis=0), axis=2)
    speed = np.linalg.norm(v, axis=2)
    return float(2 * np.max(step + 4 / 27 * h * (speed[:-1] + speed[1:])))


def min_pair_distance_between(t: np.ndarray, X: np.ndarray, Xdot: np.ndarray,
                              radius: float | None = None, radii=None,
                              chunk: int = SAMPLE_CHUNK) -> PairMinima:
    """The pairs whose distance between recorded samples came within R (``radius``; None:
    :func:`~petal.simulation.pairs.pair_radius` of ``X[0]`` and ``radii``), their least such
    distance and the interval attaining it: on each interval [t_r, t_r+1] the cubic Hermite
    curve through both ends' relative positions and velocities (the motion's own O(h⁴)
    interpolant), its squared length taken at the ends and :data:`HERMITE_POINTS` interior
    points and refined by the parabola through the least of them and its neighbours (exact
    where the relative motion is straight). With samples recorded every k-th step a graze
    between them (0.395 m reported as 0.573 m at k = 100) shows here, where the samples alone
    miss it. Only the pairs within R + M at a sample (:func:`excursion`) are curved: O(pairs),
    never n × n."""
    n = X.shape[1] // 2
    if radius is None:
        radius = pair_radius(X[0], radii if radii is not None else np.zeros(n))
    if len(t) < 2 or n < 2:
        return PairMinima.from_squares(n, radius, [], [], [], [])
    near = pair_minima(X, radius + excursion(t, X, Xdot))
    step = 1.0 / (HERMITE_POINTS + 1)
    tau = (np.arange(HERMITE_POINTS + 2) * step)[:, None, None, None]
    h00, h10 = 2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau
    h01, h11 = -2 * tau**3 + 3 * tau**2, tau**3 - tau**2
    p, v = X.reshape(len(t), n, 2), Xdot.reshape(len(t), n, 2)
    best, at = np.full(near.count, np.inf), np.zeros(near.count, np.int64)
    pairs = min(chunk, PAIR_CHUNK)
    for lo in range(0, near.count, pairs):
        a, b = near.i[lo:lo + pairs], near.j[lo:lo + pairs]
        for r0 in range(0, len(t) - 1, chunk):
            r1 = min(r0 + chunk, len(t) - 1)
            h = np.diff(t[r0:r1 + 1])[None, :, None, None]
            dp = p[r0:r1 + 1, b] - p[r0:r1 + 1, a]
            dv = v[r0:r1 + 1, b] - v[r0:r1 + 1, a]
            curve = h00 * dp[:-1] + h10 * h * dv[:-1] + h01 * dp[1:] + h11 * h * dv[1:]
            sq = np.sum(curve * curve, axis=3)                   # points × intervals × pairs
            k = np.clip(np.argmin(sq, axis=0), 1, HERMITE_POINTS)[None]
            f0, f1, f2 = (np.take_along_axis(sq, k + o, axis=0)[0] for o in (-1, 0, 1))
            bend = f0 - 2 * f1 + f2   # the vertex only where it lies between the neighbours
            inside = (bend > 0) & (np.abs(f2 - f0) <= 2 * bend)
            vertex = f1 - np.where(inside, (f2 - f0) ** 2 / (8 * np.where(inside, bend, 1)),
                                   0.0)
            least = np.sqrt(np.minimum(sq.min(axis=0), np.clip(vertex, 0.0, None)))
            r = np.argmin(least, axis=0)
            value = least[r, np.arange(a.size)]
            closer = value < best[lo:lo + pairs]
            best[lo:lo + pairs][closer] = value[closer]
            at[lo:lo + pairs][closer] = r0 + r[closer]
    keep = best <= radius
    return PairMinima.from_rows(n, radius, near.i[keep], near.j[keep], best[keep], at[keep])


def closest_pair(record: PairMinima) -> tuple[float, tuple[int, int]]:
    """The least distance of ``record`` and its pair (0-based, i < j); (inf, (0, 0)) for one
    robot, and (inf, (0, 0)) when no pair came within R (the distance is then only known to
    exceed R: ``record.radius``)."""
    if record.count == 0:
        return math.inf, (0, 0)
    k = int(np.argmin(record.distance))
    return float(record.distance[k]), (int(record.i[k]), int(record.j[k]))


def robot_pair(design: Design, pair: tuple[int, int]) -> tuple[int, int] | None:
    """A pair of :func:`min_pair_distance` (0-based indices) as users read it: robots
    numbered from 1, as in the design file's overrides; ``None`` when there is no pair."""
    return None if design.n_robots < 2 else (pair[0] + 1, pair[1] + 1)


def approach_times(t: np.ndarray, record: PairMinima) -> Callable[[int, int], float]:
    """``when(i, j)``: the first sample time at which pair (i, j) (0-based) of ``record`` is
    closest (nan for a pair beyond R)."""
    def when(i: int, j: int) -> float:
        k = record.index(i, j)
        return math.nan if k is None else float(t[int(record.at[k])])

    return when


def closest_pairs(record: PairMinima, limit: float, when: Callable[[int, int], float],
                  count: int = CLOSEST_COUNT) -> list[dict]:
    """The ``count`` closest pairs over the run (and every pair below ``limit``) of the pairs
    within R, with ``when(i, j)`` the time of closest approach; robots numbered from 1. Fewer
    than ``count`` when fewer came within R (the others are beyond R); ``limit`` must not
    exceed R, or a pair below it could be missing."""
    if limit > record.radius:
        raise ValueError(f"closest pairs below {limit} m from a record of pairs within "
                         f"R = {record.radius} m: R must be at least the limit")
    order = np.argsort(record.distance, kind="stable")
    picked = [k for r, k in enumerate(order) if r < count or record.distance[k] < limit]
    out = []
    for k in picked:
        i, j = int(record.i[k]), int(record.j[k])
        dmin = float(record.distance[k])
        out.append({"robots": [i + 1, j + 1], "min_distance": dmin, "time": when(i, j),
                    "below_limit": bool(dmin < limit)})
    return out


def level_torques(run: SimulationResult) -> dict[str, float]:
    """Peak |τ| over the run of each level's law and (key ``"drift"``) of the drift
    compensation (:func:`petal.law.level_torques.level_torques_function`)."""
    d = run.design
    held = run.integral_at(run.t)   # super-twisting: v of each record's period
    torques = evaluate(level_torques_function(d), run.t, run.X, run.Xdot, run.theta,
                       run.thetadot, *(() if held is None else (held,)))
    names = [lv.name for lv in d.topology.levels] + ["drift"]
    return {name: float(np.abs(tau).max()) if tau.size else 0.0
            for name, tau in zip(names, torques, strict=True)}
