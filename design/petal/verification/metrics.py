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


def min_pair_distance(X: np.ndarray) -> tuple[float, tuple[int, int], np.ndarray]:
    """Minimum distance over the run, the pair attaining it, and the per-pair minima (n × n)."""
    n = X.shape[1] // 2
    p = X.reshape(len(X), n, 2)
    per_pair = np.full((n, n), np.inf)
    for i in range(n - 1):
        d = np.linalg.norm(p[:, i + 1:, :] - p[:, i:i + 1, :], axis=2).min(axis=0)
        per_pair[i, i + 1:] = d
        per_pair[i + 1:, i] = d
    return (*closest_pair(per_pair), per_pair)


HERMITE_POINTS = 16


def min_pair_distance_between(t: np.ndarray, X: np.ndarray, Xdot: np.ndarray,
                              chunk: int = 1024) -> np.ndarray:
    """Per-pair minima (n × n) of the distance between recorded samples: on each interval
    [t_r, t_r+1] the cubic Hermite curve through both ends' relative positions and
    velocities (the motion's own O(h⁴) interpolant), its squared length taken at the ends and
    :data:`HERMITE_POINTS` interior points and refined by the parabola through the least of
    them and its neighbours (exact where the relative motion is straight). With samples
    recorded every k-th step a graze between them (0.395 m reported as 0.573 m at k = 100)
    shows here, where the samples alone miss it."""
    n = X.shape[1] // 2
    per_pair = np.full((n, n), np.inf)
    if len(t) < 2 or n < 2:
        return per_pair
    step = 1.0 / (HERMITE_POINTS + 1)
    tau = (np.arange(HERMITE_POINTS + 2) * step)[:, None, None, None]
    h00, h10 = 2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau
    h01, h11 = -2 * tau**3 + 3 * tau**2, tau**3 - tau**2
    p, v = X.reshape(len(t), n, 2), Xdot.reshape(len(t), n, 2)
    for i in range(n - 1):
        best = np.full(n - i - 1, np.inf)
        for a in range(0, len(t) - 1, chunk):
            b = min(a + chunk, len(t) - 1)
            h = np.diff(t[a:b + 1])[None, :, None, None]
            dp = p[a:b + 1, i + 1:] - p[a:b + 1, i:i + 1]
            dv = v[a:b + 1, i + 1:] - v[a:b + 1, i:i + 1]
            curve = h00 * dp[:-1] + h10 * h * dv[:-1] + h01 * dp[1:] + h11 * h * dv[1:]
            sq = np.sum(curve * curve, axis=3)                   # points × intervals × pairs
            k = np.clip(np.argmin(sq, axis=0), 1, HERMITE_POINTS)[None]
            f0, f1, f2 = (np.take_along_axis(sq, k + o, axis=0)[0] for o in (-1, 0, 1))
            bend = f0 - 2 * f1 + f2   # the vertex only where it lies between the neighbours
            inside = (bend > 0) & (np.abs(f2 - f0) <= 2 * bend)
            vertex = f1 - np.where(inside, (f2 - f0) ** 2 / (8 * np.where(inside, bend, 1)),
                                   0.0)
            least = np.minimum(sq.min(axis=0), np.clip(vertex, 0.0, None))
            best = np.minimum(best, np.sqrt(least).min(axis=0))
        per_pair[i, i + 1:] = best
        per_pair[i + 1:, i] = best
    return per_pair


def closest_pair(per_pair: np.ndarray) -> tuple[float, tuple[int, int]]:
    """The smallest of the per-pair minima (n × n, symmetric) and its pair (0-based, i < j);
    (inf, (0, 0)) for one robot."""
    if per_pair.shape[0] < 2:
        return math.inf, (0, 0)
    i, j = np.unravel_index(np.argmin(per_pair), per_pair.shape)
    return float(per_pair[i, j]), (int(min(i, j)), int(max(i, j)))


def robot_pair(design: Design, pair: tuple[int, int]) -> tuple[int, int] | None:
    """A pair of :func:`min_pair_distance` (0-based indices) as users read it: robots
    numbered from 1, as in the design file's overrides; ``None`` when there is no pair."""
    return None if design.n_robots < 2 else (pair[0] + 1, pair[1] + 1)


def approach_times(run: SimulationResult) -> Callable[[int, int], float]:
    """``when(i, j)``: the first sample time at which pair (i, j) (0-based) of a recorded run
    is closest."""
    p = run.X.reshape(len(run.t), -1, 2)
    return lambda i, j: float(run.t[int(np.argmin(np.linalg.norm(p[:, i] - p[:, j], axis=1)))])


def closest_pairs(per_pair: np.ndarray, limit: float, when: Callable[[int, int], float],
                  count: int = 5) -> list[dict]:
    """The ``count`` closest pairs over the run (and every pair below ``limit``) from the
    per-pair minimum distances, with ``when(i, j)`` the time of closest approach; robots
    numbered from 1."""
    n = per_pair.shape[0]
    iu = np.triu_indices(n, 1)
    order = np.argsort(per_pair[iu])
    picked = [k for r, k in enumerate(order) if r < count or per_pair[iu][k] < limit]
    out = []
    for k in picked:
        i, j = int(iu[0][k]), int(iu[1][k])
        dmin = float(per_pair[i, j])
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
