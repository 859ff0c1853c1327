"""The safety filter for velocity-commanded robots (relative degree one): barrier, rows, the
pair turn that resolves deadlocks, a numpy reference.

Model. A robot that takes velocity commands (``robot.interface`` = twist or wheel_speed) moves
its controlled point p_i at the commanded point velocity u_i (ṗ_i = M(θ_i)(v_i, ω_i) = u_i, a
single integrator). The formation law proposes u_nom,i; the filter returns the u_i closest to
it for which every constrained pair keeps h_ij ≥ 0, with the same per-robot Hildreth sweeps as
the acceleration filter (:func:`petal.law.barrier.filter_robot`): one solver for both.

Barrier. With Δp = p_i − p_j, r = ‖Δp‖, n̂ = Δp/r:

    h_ij = ‖Δp‖² − D_ij²,     ḣ_ij = 2 Δpᵀ(u_i − u_j).

ḣ ≥ −γ h (linear class-K function, gain γ in 1/s) is linear in (u_i, u_j); each robot takes
half, and the row is divided by 2r (a unit normal, as the acceleration filter's rows):

    robot i:  n̂ᵀ u_i ≥ −γ h_ij / (4 r),     robot j:  (−n̂)ᵀ u_j ≥ −γ h_ij / (4 r).

Coincident robots (r ≤ 10⁻⁶ m) use n̂ = ±x̂ (+ for i < j) and r = 10⁻⁶ m, as the acceleration
filter. Walls (``boundary``, :mod:`petal.law.walls`): per wall, gap w (the controlled point to
the wall shrunk by r_i) and inward normal n̂_w, the whole row n̂_wᵀ u_i ≥ −γ w.

Guarantee. In continuous time, if every pair's two robots constrain it and meet their rows,
ḣ ≥ −γ h and h(0) ≥ 0 gives h(t) ≥ h(0) e^{−γt} ≥ 0: no pair comes closer than D_ij, no disc
leaves the arena.

Feasibility and the limits. At a safe state every right-hand side is ≤ 0 (h ≥ 0, w ≥ 0), so
u = 0 meets every row: the per-robot problem is always feasible, with any speed limits that
contain 0. The fixed sweep count may stop short of the projection; the filter then shrinks
its result toward 0 just enough to meet every row (:func:`shrink_to_rows`), so at a safe
state its rows hold whether or not the sweeps converged. Scaling a filtered u by α ∈ [0, 1]
keeps every row (gᵀ(αu) = α gᵀu ≥ α b ≥ b as b ≤ 0), and the unicycle's limit scaling
(``robot.limit_scaling``, per robot or one α for the team) multiplies (v, ω), hence
u = M(θ)(v, ω), by such an α. So the controller filters first and limits second, and the
limits cannot break the barrier (tests/law/test_velocity_barrier.py checks it on random
states). Only a pair already closer than D (b > 0) leaves a residual.

Sampling. A robot holds (v, ω) over a control period T, not u. Held u, a single integrator
gives h_{k+1} = h_k + 2TΔpᵀΔu + T²‖Δu‖² ≥ (1 − γT) h_k whenever the rows hold and γT ≤ 1: no
margin needed. The unicycle's point deviates from T·u over one period by at most, to leading
order, δ = d (ωT)²/2 + |v| |ω| T²/2 (the heading's turn of the offset arm and of the axle's
path), so h_{k+1} ≥ (1 − γT) h_k − 4 r δ and, at the fixed point, r ≥ D − 2δ/(γT): the margin
:func:`sampling_margin`, which D_ij = r_i + r_j + 0.02 m must cover for the discs to stay apart
(GRITSbot limits, d = 0.05 m, T = 33 ms, γ = 3/s: δ = 0.76 mm, margin 15 mm).

Deadlocks: the pair turn. Before filtering robot i, for each row (neighbour j) with
Δu = u_nom,i − u_nom,j, p_n = n̂ᵀΔu, t̂ = (−n̂_y, n̂_x): if the nominals violate the pair's
constraint (p_n < 2b) and close within 60° of head-on (p_n < −PAIR_TURN_COSINE ‖Δu‖), the
component of robot i's start along t̂ is *replaced* by σρ, ρ = ½ sin(``deadlock_angle``) ‖Δu‖:

    start ← start + (σρ − t̂ᵀstart) t̂,    σ = −1 if t̂ᵀ(ξ_i − ξ_j) < 0, else +1,

so a blocked pair circles each other at ρ each, the way that turns its relative position
Δp = p_i − p_j toward the one its formation slots ξ want by the shorter arc (+ t̂ turns Δp
counter-clockwise; a pair that must swap exactly, ξ_i − ξ_j = −Δp, turns to its right, and
once turned the shorter arc keeps its side). Replaced, not added: under the sign and implicit
laws the formation law's own sideways component is a restoring pull of up to K per component
(a robot pushed off the line to its slot is pulled back within a period), which undoes any
added turn. σ is a property of the pair's geometry, not of the nominals, so the pull cannot
flip it from one period to the next either. ρ, σ, p_n, ‖Δu‖ and b are the same for (j, i) and
t̂_ji = −t̂_ij: for a pair with no other neighbour the two starts' tangential parts are
opposite and the pair's relative start is a pure rotation. The cone is 60°, wider than the
acceleration filter's (cosine 0.7): a robot wedged between two neighbours meets each of them
obliquely, and a neighbour with no nominal of its own that blocks it must get its turn too
(at 0.7, a robot pinned between two still teammates stayed put). Measured with
scripts/robotarium_scenarios.py on the Robotarium's simulator (docs/robotarium.md): the cone
was chosen on scenarios 0–99 (100 formed at cosine 0.5, 100 at 0.3, 93 at 0.7); on 100–199,
not used to choose it, 99 formed at 0.5 and 96 at 0.7; the earlier rule, which added the turn
along the pair's slide, formed 75 of 0–99. The rule moves the projection's start, never the
rows: the guarantee stands.
Deterministic, in ascending neighbour order (a robot with two blocked neighbours: the later
row's replacement acts on the earlier one's result). Without slots (``SafetySpec.slots``
None) σ = +1.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import DesignError
from .barrier import COINCIDENT_DISTANCE, SafetySpec, filter_robot, select_neighbors
from .walls import WALL_NORMALS, robot_gaps

DEFAULT_VELOCITY_GAIN = 3.0   # 1/s, γ of ḣ ≥ −γ h for velocity designs
PAIR_TURN_COSINE = 0.5        # the pair turn acts on pairs closing within 60° of head-on


def constants(spec: SafetySpec) -> dict[str, float]:
    """The derived constants numpy, CasADi and C share (computed once, in double)."""
    return {"neg_quarter_gamma": -0.25 * spec.gain, "neg_gamma": -spec.gain,
            "r_min": COINCIDENT_DISTANCE, "neg_cos": -PAIR_TURN_COSINE,
            "half_sin": 0.5 * math.sin(spec.deadlock_angle),
            "radius2": float(spec.neighbors) ** 2 if spec.by_radius else 0.0,
            "tolerance": spec.residual_tolerance}


def pair_rows(X, i: int, neighbors, spec: SafetySpec):
    """Robot i's rows (n̂_ij, b_ij = −γ h_ij / (4 max(r, r_min))) for its neighbours, in the C
    template's operation order."""
    P = np.asarray(X, float).reshape(-1, 2)
    c = constants(spec)
    G, b = np.zeros((len(neighbors), 2)), np.zeros(len(neighbors))
    for k, j in enumerate(int(j) for j in neighbors):
        dx, dy = P[i, 0] - P[j, 0], P[i, 1] - P[j, 1]
        d2 = dx * dx + dy * dy
        r = math.sqrt(d2)
        far = r > c["r_min"]
        G[k] = (dx / r, dy / r) if far else (1.0 if i < j else -1.0, 0.0)
        D = spec.pair_distance(i, j)
        b[k] = c["neg_quarter_gamma"] * (d2 - D * D) / max(r, c["r_min"])
    return G, b


def wall_rows(X, i: int, spec: SafetySpec):
    """Robot i's four wall rows (n̂_w, −γ w) (none without a boundary)."""
    if spec.boundary is None:
        return np.zeros((0, 2)), np.zeros(0)
    w = robot_gaps(np.asarray(X, float).reshape(-1, 2)[i], i, spec)
    return np.array(WALL_NORMALS), constants(spec)["neg_gamma"] * w


def pair_turn_start(u_nom_i, u_nom_neighbors, rows, rhs, spec: SafetySpec,
                    slot_offsets=None):
    """Robot i's start for the projection after the pair turns (module docstring), and
    whether any pair turned it. ``slot_offsets``: ξ_i − ξ_j per neighbour (k × 2), or None
    (σ = +1)."""
    u0 = np.asarray(u_nom_i, float).reshape(2)
    if not spec.deadlock_resolution or len(rhs) == 0:
        return u0, False
    c = constants(spec)
    offsets = (np.zeros((len(rhs), 2)) if slot_offsets is None
               else np.asarray(slot_offsets, float).reshape(-1, 2))
    ux, uy, turned = u0[0], u0[1], False
    for (nx, ny), b, (ujx, ujy), (sx, sy) in zip(
            np.asarray(rows, float).reshape(-1, 2), rhs,
            np.asarray(u_nom_neighbors, float).reshape(-1, 2), offsets, strict=True):
        rx, ry = u0[0] - ujx, u0[1] - ujy
        pn = nx * rx + ny * ry
        rn = math.sqrt(rx * rx + ry * ry)
        if pn < b + b and pn < c["neg_cos"] * rn:
            rho = c["half_sin"] * rn
            srho = -rho if nx * sy - ny * sx < 0.0 else rho    # σρ, σ by t̂ᵀ(ξ_i − ξ_j)
            slip = nx * uy - ny * ux - srho                   # t̂ᵀstart − σρ
            ux, uy, turned = ux + slip * ny, uy - slip * nx, True
    return np.array([ux, uy]), turned


def slot_offsets(spec: SafetySpec, i: int, neighbors) -> np.ndarray | None:
    """ξ_i − ξ_j (k × 2) for robot i's neighbours, or None without slots."""
    if spec.slots is None:
        return None
    S = np.asarray(spec.slots, float)
    return S[i][None, :] - S[np.asarray(neighbors, int)].reshape(-1, 2)


def shrink_to_rows(u, G, b) -> np.ndarray:
    """α u with α = min(1, min over rows with gᵀu < b ≤ 0 of b/(gᵀu)): after the fixed
    Hildreth sweeps, the largest shrink toward u = 0 (which meets every row with b ≤ 0) that
    meets them all, so that an unconverged projection still keeps the barrier at a safe state.
    Rows with b > 0 (a pair already inside D) are left to the residual."""
    ux, uy = float(u[0]), float(u[1])
    alpha = 1.0
    for (gx, gy), bk in zip(np.asarray(G, float).reshape(-1, 2), b, strict=True):
        gu = gx * ux + gy * uy
        if gu < bk and bk <= 0.0 and bk / gu < alpha:
            alpha = bk / gu
    return np.array([alpha * ux, alpha * uy])


def filter_velocities(X, u_nom, spec: SafetySpec):
    """The team's filtered point velocities (flat 2n [x1, y1, …]) and diag = [robots whose u
    changed, max residual [m/s], robots with residual > residual_tolerance, robots a pair
    turn moved]."""
    X, u_nom = np.asarray(X, float).reshape(-1), np.asarray(u_nom, float).reshape(-1)
    n = spec.n_robots
    if len(X) != 2 * n or len(u_nom) != 2 * n:
        raise DesignError(f"safety: X, u_nom must have 2 × {n} entries, got {len(X)}, "
                          f"{len(u_nom)}")
    u, diag = np.empty(2 * n), np.zeros(4)
    for i, nb in enumerate(select_neighbors(X, spec)):
        rows, rhs = pair_rows(X, i, nb, spec)
        start, turned = pair_turn_start(u_nom[2 * i:2 * i + 2], u_nom.reshape(-1, 2)[nb],
                                        rows, rhs, spec, slot_offsets(spec, i, nb))
        walls, wall_rhs = wall_rows(X, i, spec)
        G, b = np.vstack([rows, walls]), np.concatenate([rhs, wall_rhs])
        u_i, _, _ = filter_robot(start, G, b, spec.iterations)
        u_i = shrink_to_rows(u_i, G, b)
        residual = float(max(0.0, np.max(b - G @ u_i))) if len(b) else 0.0
        u[2 * i:2 * i + 2] = u_i
        diag += [bool(np.any(u_i != u_nom[2 * i:2 * i + 2])), 0.0,
                 residual > spec.residual_tolerance, turned]
        diag[1] = max(diag[1], residual)
    return u, diag


def barrier_values(X, spec: SafetySpec) -> np.ndarray:
    """h_ij = ‖p_i − p_j‖² − D_ij² for every pair, n × n (the diagonal +inf); X may carry
    leading axes (..., 2n)."""
    P = np.asarray(X, float).reshape(*np.shape(X)[:-1], -1, 2)
    n = P.shape[-2]
    D = np.array([[spec.pair_distance(i, j) for j in range(n)] for i in range(n)])
    dP = P[..., :, None, :] - P[..., None, :, :]
    h = np.sum(dP * dP, axis=-1) - D * D
    h[..., np.arange(n), np.arange(n)] = np.inf
    return h


def point_deviation(offset: float, max_speed: float, max_turn_rate: float,
                    period: float) -> float:
    """δ [m]: to leading order, how far a unicycle's controlled point at offset d strays in one
    period T of held (v, ω) from the straight step T·u, δ = d (ωT)²/2 + |v| |ω| T²/2."""
    return 0.5 * abs(offset) * (max_turn_rate * period) ** 2 \
        + 0.5 * max_speed * max_turn_rate * period**2


def sampling_margin(offset: float, max_speed: float, max_turn_rate: float, period: float,
                    gain: float) -> float:
    """2δ/(γT) [m]: how far below D_ij the sampled loop may let a pair come (module
    docstring, Sampling), for γT ≤ 1; D_ij's margin over r_i + r_j must cover it."""
    if not 0 < gain * period <= 1:
        raise DesignError(f"safety: the sampled velocity barrier needs 0 < γT ≤ 1, got "
                          f"γ = {gain:g} 1/s, T = {period:g} s")
    return 2.0 * point_deviation(offset, max_speed, max_turn_rate, period) / (gain * period)
