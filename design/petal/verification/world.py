"""Checks in the world frame that do not trust Φ_M, and the collision check (issue 15).

Every figure of :mod:`petal.verification`'s level table is measured in Z = Φ_M X (paper eqs. 3–5),
through the same transform the controller uses: a wrong Φ_M (say a team centroid taken as the
unweighted mean of group centroids with groups of 2 and 5) moves the controller and its
verification together, and every Z-frame check passes. The checks here read only the robot
positions p_j (the controlled points of eq. (1)), the formation basis ξ and the trajectory
z_cd(t), evaluated as plain numbers:

* ``collision``: every pair keeps ‖p_i − p_j‖ ≥ r_i + r_j (``robot.radius``, a disc centred on
  p) over the whole run; it always runs;
* ``world-centroid-tracking``: the plain mean of all positions against z_cd(t_final) (its
  distance is the report's ``centroid_tracking_error``, m);
* ``world-group-centroids``: the plain mean of each group's positions (every internal node
  below the root) against its desired place, ξ̄_group − ξ̄ + z_cd(t_final);
* ``world-shape``: pairwise distances inside each group (robots of one deepest group) against
  those of the basis;
* ``potential-shape`` (with a potential): how far the potential keeps each robot from its slot,
  relative to the team centroid, against ``verify.shape_tolerance`` (:func:`shape_tolerance`).

The limits follow the ``settled-*`` rule of :mod:`petal.verification` in world units: the figure at
t_final must be ≤ ``verify.settle_tol`` · max(1 m, the same figure at t = 0), plus what the
law's own quasi-sliding band holds (:func:`band_allowance`; twice for a distance). With a potential
the formation settles where λ_k e_k = F_pot,k (docs/concepts.md), so the limits add the residual the
repulsion can hold, taken in the world frame: ‖f_i(t_final)‖/min_k λ_k per position (twice that
for a distance), f the Gaussian repulsion of the final positions (:func:`repulsion_numpy`).
That allowance is the potential's equilibrium, whatever its size: ``world-shape`` checks that
the team reached the equilibrium the law and the potential define, not that the equilibrium is
the designed shape. ``potential-shape`` bounds the second: a potential that holds the corners
of a 2 m square 0.8 m from their slots passes ``world-shape`` and fails it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..design import Design
from ..expr import centroid_at
from ..model.potential import repulsion_numpy
from ..model.topology import Node
from ..simulation.pairs import PairMinima, reach
from ..simulation.result import SimulationResult
from .bands import predicted_band
from .report import Check
from .twisting import twisting_band_scale

SQRT2 = 2 ** 0.5


@dataclass(frozen=True)
class WorldFigures:
    """World-frame figures of a run (m): at t_final and at t = 0 (where the limits start)."""

    centroid_tracking_error: float
    centroid_error_initial: float
    group_centroid_error: float | None
    group_centroid_error_initial: float | None
    shape_error: float | None
    shape_error_initial: float | None
    potential_allowance: float
    slot_error: float = 0.0      # max_i ‖(p_i − p̄) − (ξ_i − ξ̄)‖ at t_final

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def positions(run: SimulationResult) -> np.ndarray:
    """p_j(t) of every robot, shape (T, n, 2)."""
    return run.X.reshape(len(run.t), -1, 2)


def desired_centroid(design: Design, t: np.ndarray) -> np.ndarray:
    """z_cd(t) evaluated as numbers (not through the derivation), shape (T, 2)."""
    return centroid_at(design.trajectory, t)


def _subtrees(design: Design) -> list[Node]:
    """Internal nodes below the root (every group, at every depth)."""
    return [node for node in design.topology.internal_nodes() if node is not design.topology.root]


def collision_check(design: Design, record: PairMinima,
                    when: Callable[[int, int], float]) -> Check:
    """``collision``: min over the run of ‖p_i − p_j‖ − (r_i + r_j) ≥ 0 for every pair.

    ``record`` holds the pairs that came within R (:func:`.metrics.pair_minima`, or a measured
    run's); R must reach every pair's r_i + r_j (else a collision could lie beyond it: a
    ValueError), so a pair beyond R has clearance > R − max (r_i + r_j) ≥ 0. The check's value
    is the recorded pair of least clearance's minimum distance, its limit r_i + r_j (with R of
    :func:`petal.simulation.pairs.pair_radius` the team's pair of least clearance).
    ``when(i, j)`` gives the time of a pair's closest approach.
    """
    n = design.n_robots
    if n < 2:
        return Check("collision", True, None, None, "one robot: no pair", direction="none")
    radii = np.array([p.radius for p in design.robots])
    if record.radius < reach(radii):
        raise ValueError(f"collision: the pair record's R = {record.radius:.6g} m is below "
                         f"the largest r_i + r_j = {reach(radii):.6g} m")
    if record.count == 0:
        return Check("collision", True, None, float(reach(radii)),
                     f"no pair came within R = {record.radius:.4g} m ≥ r_i + r_j: every centre "
                     f"distance > {record.radius:.4g} m", direction="at_least")
    contact = radii[record.i] + radii[record.j]
    k = int(np.argmin(record.distance - contact))
    i, j = int(record.i[k]), int(record.j[k])
    at = when(i, j)
    return Check("collision", bool(record.distance[k] >= contact[k]), float(record.distance[k]),
                 float(contact[k]),
                 f"robots {i + 1} and {j + 1} (radii {radii[i]:g} m, {radii[j]:g} m) at "
                 f"t = {at:.4g} s; centre distance ≥ r_i + r_j between controlled points, in m",
                 direction="at_least")


def _potential_allowance(design: Design, final: np.ndarray) -> float:
    """max_i ‖f_i‖/min_k λ_k at the final positions (0 without a potential)."""
    if design.potential is None:
        return 0.0
    f = repulsion_numpy(final, design.potential)
    return float(np.linalg.norm(f, axis=-1).max() / min(g.lam for g in design.level_gains()))


def world_figures(design: Design, run: SimulationResult) -> WorldFigures:
    """The world-frame errors at t = 0 and t_final (see the module docstring)."""
    p = positions(run)
    ends = p[[0, -1]]
    z = desired_centroid(design, run.t[[0, -1]])
    xi = design.basis
    xi_bar = xi.mean(axis=0)
    team = np.linalg.norm(ends.mean(axis=1) - z, axis=-1)
    groups = _subtrees(design)
    group_err = None
    if groups:
        errs = []
        for node in groups:
            sl = slice(node.first_robot, node.first_robot + node.n_robots)
            want = xi[sl].mean(axis=0) - xi_bar + z
            errs.append(np.linalg.norm(ends[:, sl].mean(axis=1) - want, axis=-1))
        group_err = np.max(errs, axis=0)
    shape_err = None
    pairs = [(node.first_robot + a, node.first_robot + b) for node in design.topology.groups
             for a in range(node.n_robots) for b in range(a + 1, node.n_robots)]
    if pairs:
        i, j = np.array(pairs).T
        dist = np.linalg.norm(ends[:, i] - ends[:, j], axis=-1)
        shape_err = np.abs(dist - np.linalg.norm(xi[i] - xi[j], axis=-1)).max(axis=1)

    def pick(v, k):
        return None if v is None else float(v[k])

    return WorldFigures(float(team[1]), float(team[0]), pick(group_err, 1), pick(group_err, 0),
                        pick(shape_err, 1), pick(shape_err, 0),
                        _potential_allowance(design, p[-1]), slot_error(p[-1], xi))


def formation_errors(design: Design, t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """max_i ‖p_i(t) − (ξ_i − ξ̄ + z_cd(t))‖ (m) at every time of ``t``: every robot's distance
    from its slot, the slot placed by the group and team centroids' targets, in plain numbers
    (no Φ_M); ``points`` (T, n, 2). The Robotarium client's acceptance figure."""
    return np.linalg.norm(np.asarray(points, float) - slots(design, t),
                          axis=-1).max(axis=-1)


def slots(design: Design, t: np.ndarray) -> np.ndarray:
    """ξ_i − ξ̄ + z_cd(t): every robot's formation slot at every time of ``t``, (T, n, 2)."""
    t = np.atleast_1d(np.asarray(t, float))
    return design.basis - design.basis.mean(axis=0) + desired_centroid(design, t)[:, None, :]


def slot_error(final: np.ndarray, xi: np.ndarray) -> float:
    """max_i ‖(p_i − p̄) − (ξ_i − ξ̄)‖ (m): how far a robot sits from its formation slot once
    the team centroid's own error is taken out (rotation is not: the basis is fixed in the
    world frame, as the law's targets ξ_i − ξ̄ + z_cd are)."""
    offset = (final - final.mean(axis=0)) - (xi - xi.mean(axis=0))
    return float(np.linalg.norm(offset, axis=-1).max())


def smallest_slot_distance(xi: np.ndarray) -> float:
    """min over robot pairs of ‖ξ_i − ξ_j‖ (m; inf for one robot), by a k-d tree: O(n log n)."""
    if len(xi) < 2:
        return float("inf")
    from scipy.spatial import cKDTree

    distance, _ = cKDTree(xi).query(xi, k=2)
    return float(distance[:, 1].min())


SHAPE_TOLERANCE_SHARE = 0.05
"""The default ``verify.shape_tolerance`` as a share of the smallest slot distance."""


def shape_tolerance(design: Design) -> float:
    """``verify.shape_tolerance`` (m), default :data:`SHAPE_TOLERANCE_SHARE` (5 %) of the
    smallest distance between two formation slots. Relative to that distance because a shape
    is judged at its finest feature: 5 % of it keeps every pair's distance within 10 % of the
    design's (each end moves at most 5 %), so no two neighbours can trade places or merge, and
    a 2 m square and a 20 m one are judged alike; a few percent because the repulsion always
    holds something (exp(−d²/c) never vanishes without a cut-off); the presets' potentials
    hold 0.007–1 % of it (``petal-flower`` 0.96 %, ``crossing-groups`` 0.58 %)."""
    if design.verify.shape_tolerance is not None:
        return design.verify.shape_tolerance
    return SHAPE_TOLERANCE_SHARE * smallest_slot_distance(design.basis)


def band_allowance(design: Design, dt: float) -> float:
    """How far (m, per coordinate) a position can sit from its slot while every surface stays
    in its predicted quasi-sliding band b_k (:func:`.bands.predicted_band`): from
    ė = −λ_k e + s, |s_k,i| ≤ b_k gives |e_k,i| → ≤ b_k/λ_k, and p = Φ_M⁻¹ Z sums those
    through each level's columns, Σ_k max_j Σ_{i∈k} |(Φ_M⁻¹)_ji| b_k/λ_k. The sign law at a
    coarse step (K_k dt/2 = 1.25 cm/s at K = 25, dt = 1 ms) holds its shape that far off.
    A super-twisting level's b_k is its band's size (:func:`.twisting.twisting_band_scale`)."""
    total = 0.0
    for level, gains in zip(design.topology.levels, design.level_gains(), strict=True):
        columns = design.cbt.inverse_abs_row_sums(level.offset, level.offset + level.size)
        band = (twisting_band_scale(gains, design.simulation.control_period)
                if design.gains.super_twisting else predicted_band(design, gains, dt, 1.0))
        total += float(columns.max()) * band / gains.lam
    return total


def world_frame_checks(design: Design, run: SimulationResult) -> tuple[WorldFigures,
                                                                       list[Check]]:
    """The figures and the three ``world-*`` checks of the module docstring."""
    w = world_figures(design, run)
    tol, allow = design.verify.settle_tol, w.potential_allowance
    band = SQRT2 * band_allowance(design, run.dt)   # a 2-D offset from per-coordinate bounds
    extra = f"; + {allow:.3g} m the potential can hold" if allow else ""

    def check(name: str, final: float, initial: float, factor: float, what: str) -> Check:
        limit = tol * max(1.0, initial) + factor * allow + max(factor, 1.0) * band
        return Check(name, final <= limit, final, limit,
                     f"{what} at t_final, world frame (no Φ_M); limit {tol:g}·max(1 m, "
                     f"{initial:.4g} m at t = 0) + {max(factor, 1.0) * band:.3g} m the "
                     f"quasi-sliding band holds{extra if factor else ''}")

    checks = [check("world-centroid-tracking", w.centroid_tracking_error,
                    w.centroid_error_initial, 0.0, "‖mean of all p_j − z_cd‖")]
    if w.group_centroid_error is not None:
        checks.append(check("world-group-centroids", w.group_centroid_error,
                            w.group_centroid_error_initial, 1.0,
                            "max over groups ‖mean of the group's p_j − (ξ̄_group − ξ̄ + z_cd)‖"))
    if w.shape_error is not None:
        checks.append(check("world-shape", w.shape_error, w.shape_error_initial, 2.0,
                            "max over pairs in a group |‖p_i − p_j‖ − ‖ξ_i − ξ_j‖|"))
    if design.potential is not None and design.n_robots > 1:
        tolerance = shape_tolerance(design)
        limit = tolerance + band
        given = design.verify.shape_tolerance is not None
        checks.append(Check(
            "potential-shape", w.slot_error <= limit, w.slot_error, limit,
            "max over robots ‖(p_i − p̄) − (ξ_i − ξ̄)‖ at t_final, world frame: how far the "
            f"potential holds a robot from its slot, in m; limit verify.shape_tolerance "
            f"{tolerance:.3g} m" + ("" if given else f" ({SHAPE_TOLERANCE_SHARE:.0%} of the "
                                     f"smallest slot distance "
                                     f"{smallest_slot_distance(design.basis):.4g} m)")
            + f" + {band:.3g} m the quasi-sliding band holds"))
    return w, checks


def formation_error(design: Design, t: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Per sample, max_i ‖p_i(t) − (z_cd(t) + ξ_i − ξ̄)‖ (m): every robot's distance from its
    formation slot placed on the desired team centroid, in the world frame
    (:func:`formation_errors` of the flat rows ``X``)."""
    return formation_errors(design, t, X.reshape(len(t), -1, 2))


def wheel_loop_figures(design: Design, run: SimulationResult) -> dict:
    """What a PI wheel loop (``robot.wheel_loop`` a table) adds to the formation error against
    the ideal loop: the same design with ``wheel_loop = "ideal"`` from the same start (positions
    and headings), on the same backend and samples; ``added_peak`` = max_t (e_PI − e_ideal),
    ``added_final`` at t_final (e the :func:`formation_error`), ``deviation_peak`` =
    max_t,i ‖p_i,PI − p_i,ideal‖, with the wheel loop's own torque figures."""
    from ..design import InitialState
    from ..simulation.loop import simulate

    n = design.n_robots
    ideal = design.replace_source("robot", wheel_loop="ideal")
    start = InitialState(run.X[0].reshape(n, 2), run.theta[0], np.zeros(n), np.zeros(n))
    reference = simulate(ideal, backend=run.backend, initial=start, t_final=float(run.t[-1]),
                         record_every=int(round((run.t[1] - run.t[0]) / run.dt)))
    count = min(len(run.t), len(reference.t))
    wheel, nominal = (formation_error(design, r.t[:count], r.X[:count]) for r in (run, reference))
    deviation = np.linalg.norm((run.X[:count] - reference.X[:count]).reshape(count, n, 2), axis=-1)
    loop = run.meta.get("wheel_loop", {})
    return {**loop, "formation_error_final": float(wheel[-1]),
            "ideal_formation_error_final": float(nominal[-1]),
            "added_final": float(wheel[-1] - nominal[-1]),
            "added_peak": float(np.max(wheel - nominal)),
            "deviation_peak": float(deviation.max()),
            "summary": f"Wheel loop (PI at {loop.get('rate', 0):g} Hz, kp {loop.get('kp', 0):.4g},"
                       f" ki {loop.get('ki', 0):.4g}, max_torque {loop.get('max_torque')}): "
                       f"formation error {wheel[-1]:.3g} m at t_final against {nominal[-1]:.3g} m "
                       f"with the ideal loop (added {wheel[-1] - nominal[-1]:.3g} m; at most "
                       f"{np.max(wheel - nominal):.3g} m over the run; the runs' positions "
                       f"differ by up to {deviation.max():.3g} m); "
                       f"{100 * loop.get('saturated_fraction', 0.0):.3g} % of the wheel periods "
                       f"with a torque at ±max_torque."}
