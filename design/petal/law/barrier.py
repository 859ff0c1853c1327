"""Control-barrier-function (CBF) safety filter: the barrier, its derivative, a numpy reference.

Model. Robot i's controlled point p_i obeys p̈_i = a_i, a double integrator whose input is the
virtual input a_i (Petal's desired acceleration; the torque is U_i = B_i(θ_i)⁻¹ (a_i − drift_i),
paper eq. (1)). The formation law proposes a_nom,i; the filter returns the a_i closest to it for
which every constrained pair keeps its barrier h_ij ≥ 0.

Barrier (braking distance, Wang, Ames & Egerstedt 2017). With Δp = p_i − p_j, Δv = ṗ_i − ṗ_j,
r = ‖Δp‖, n̂ = Δp/r, v_n = n̂ᵀΔv = ṙ and s = √(4 a_max max(0, r − D_ij)),

    h_ij = s + v_n.

If both robots brake with |a| ≤ a_max the relative deceleration is 2 a_max and the stopping
distance v_n²/(4 a_max); h ≥ 0 says exactly that it fits in the gap r − D (for v_n < 0).

Derivative. ṡ = 2 a_max v_n / s (r > D). dn̂/dt = (Δv − n̂ v_n)/r, so
d(n̂ᵀΔv)/dt = n̂ᵀ(a_i − a_j) + (‖Δv‖² − v_n²)/r, and

    ḣ = n̂ᵀ(a_i − a_j) + q_ij,      q_ij = (‖Δv‖² − v_n²)/r + 2 a_max v_n / s.

Constraint. ḣ ≥ −γ h³ (cubic class-K function, gain γ) is linear in (a_i, a_j):
n̂ᵀa_i − n̂ᵀa_j ≥ −c_ij with c_ij = q_ij + γ h³ (symmetric in i, j). Each robot takes half:

    robot i:  n̂ᵀ a_i ≥ −c_ij/2,         robot j:  (−n̂)ᵀ a_j ≥ −c_ij/2,

and the two halves add up to the pair's constraint: a decentralised filter, each robot needs
only the positions and velocities of its neighbours.

Guarantee and its premises. In continuous time (the filter evaluated on the current state, not
held over a sampling period), if for every pair (i, j) both robots constrain the pair and apply
accelerations satisfying their rows (per-robot problem feasible, residual 0), then
ḣ_ij ≥ −γ h_ij³ and, by the comparison lemma (y' = −γ y³ keeps y ≥ 0), h_ij(0) ≥ 0 implies
h_ij(t) ≥ 0 for all t: {h ≥ 0} is forward invariant. Along such a trajectory with
‖Δp(0)‖ ≥ D_ij the distance never drops below D_ij: wherever r < D, s = 0 and ṙ = v_n = h ≥ 0.
(At a single instant h ≥ 0 with r < D is possible for separating robots: that is what the
max(0, ·) under the root allows.) The acceleration bound is the premise that makes braking
possible: on {h ≥ 0, r > D}, v_n ≥ −s gives q_ij ≥ −2 a_max, so each robot's row alone is met by
a_i = a_max n̂; with a_max at most what the torque limits achieve in every direction (see
:func:`acceleration_bound`) that braking is realisable. It does not make several rows jointly
feasible (a robot squeezed between neighbours); the filter then reports a residual. The filter
does not clip ‖a_i‖ to a_max: a filtered acceleration beyond what the torques achieve voids the
guarantee. Where torques are limited, a_max beyond what a robot reaches in every direction at
rest cannot be braked at all: the design is refused (:func:`petal.design.safety.check_braking`).
Pairs outside the neighbour set are not constrained at all; k-nearest selection is not
symmetric (j may be among i's k nearest while i is not among j's), so such a pair gets only
one half of its constraint. Radius selection R is symmetric, and a pair entering it still has
h ≥ 0 if its closing speed is at most √(4 a_max (R − D)) then. The deadlock turn below acts
on a_nom before the filter, so it does not touch the guarantee. Two numerical guards change the rows
only in degenerate states: s is floored at √(4 a_max · 10⁻⁶ m) in the 1/s term (the rows are
relaxed within 1 µm of D) and r at 10⁻⁶ m (coincident robots use the fixed normal ±x̂, +x̂ for
i < j).

Sampled-data (``period`` T > 0): the pair rows become ḣ_k ≥ −min(γ e³, κ e/T), e = h − σ,
σ = 2 a_max T; the derivation and its premise are :mod:`petal.law.sampling`'s.

Walls (``boundary``, off by default): one more row per wall, :mod:`petal.law.walls`.

Per-robot problem: min ‖a − a_start,i‖² s.t. g_kᵀ a ≥ b_k (rows in ascending neighbour index,
then the walls), solved exactly in the plane (:mod:`petal.law.plane_qp`); its residual
max_k (b_k − g_kᵀ a)⁺ is reported. ``iterations`` sets the velocity filter's Hildreth sweeps
(:func:`filter_robot`).

Deadlock resolution (right-hand rule), pair by pair. CBF-QP teams can stall where the nominal
pull balances the barriers (a_nom,i = −Σ λ_k g_k with a ≈ 0). Before filtering robot i, for each
of its rows (neighbour j, n̂ = n̂_ij) with Δa = a_nom,i − a_nom,j: if ‖ṗ_i‖² + ‖ṗ_j‖² <
2 ``deadlock_speed``², the nominals violate the pair's constraint (n̂ᵀΔa < 2 b = −c_ij) and head
into each other (n̂ᵀΔa < −``deadlock_cosine`` ‖Δa‖), robot i's start gets

    + ρ_ij t̂_ij,    ρ_ij = ½ sin(``deadlock_angle``) ‖Δa‖,    t̂_ij = (−n̂_y, n̂_x),

t̂_ij being robot i's right when it heads at j (the clockwise perpendicular of −n̂_ij). Every
quantity in the test and in ρ_ij is the same for (j, i), and t̂_ji = −t̂_ij: the pair's two turns
cancel, so with symmetric neighbour sets the rule does not move the team's mean acceleration
(the centroid level). Head-on robots both veer to their right and pass; a symmetric ring
circulates like a roundabout. For a head-on pair (Δa = 2 a_nom,i) the turn equals the
tangential part of a_nom,i rotated by ``deadlock_angle``. A robot-level rule (rotate a_nom,i
when it nearly opposes its violated normals) does not cancel: the test reads one robot's own
a_nom, which a sign-law nominal swings by tens of degrees from step to step, so it fires for one
robot of a pair and not for the other, and the rotation kicks by 2 sin(φ/2) ‖a_nom,i‖
(docs/safety.md, Known limits). Deterministic (fixed thresholds, no randomness); the turns are
added in ascending neighbour order like everything else. The rule acts on the start of the
projection, not on the rows, so it does not touch the guarantee.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import DesignError
from .plane_qp import PARALLEL_SINE, closest_acceleration
from .sampling import SAMPLING_SHARE, sampled_class_k, sampling_margin
from .walls import checked_boundary, finite_value, wall_rows

COLLISION_MARGIN = 0.02       # m, D_ij = r_i + r_j + margin when no distance is given
COINCIDENT_DISTANCE = 1e-6    # m, below it the normal is the fixed ±x̂ and 1/r uses this floor
ROOT_FLOOR_DISTANCE = 1e-6    # m, 1/s uses s ≥ √(4 a_max · this)
DRIFT_SHARE = 0.5             # fraction of acceleration_bound() left to the filter by default


def _finite(value, key: str, positive: bool = True) -> float:
    value = finite_value(value, key)
    if positive and value <= 0:
        raise DesignError(f"safety: {key} must be > 0, got {value!r}")
    return value


@dataclass(frozen=True, kw_only=True)
class SafetySpec:
    """The safety filter's settings (SI units).

    radii: robot radius per robot [m]; distance: D_s for every pair [m], or None for
    D_ij = r_i + r_j + 0.02 m; max_acceleration: a_max [m/s²], the braking capability the
    barrier assumes (by default DRIFT_SHARE × :func:`acceleration_bound`, see
    :func:`default_max_acceleration`); gain: γ of ḣ ≥ −γ h³ [s/m²];
    period: the control period T [s] the filter is sampled at (0: continuous; the pair rows'
    α of :mod:`petal.law.sampling`);
    neighbors: an int k (the k nearest robots, ties by index) or a float (every robot strictly
    within that radius [m]; so 2 means two robots and 2.0 a 2 m radius); iterations: Hildreth
    sweeps of the velocity filter's robots with several rows (the acceleration filter solves
    exactly).
    deadlock_resolution: apply the right-hand rule's pair turns (module docstring) to pairs
    with ‖ṗ_i‖² + ‖ṗ_j‖² < 2 deadlock_speed² [m/s] whose nominals violate the pair's
    constraint and make an angle with −n̂_ij whose cosine exceeds deadlock_cosine; the turn is
    ½ sin(deadlock_angle [rad]) ‖a_nom,i − a_nom,j‖ to the robot's right.
    residual_tolerance [m/s²]: a robot whose final residual exceeds it is counted infeasible.
    boundary: [x_min, x_max, y_min, y_max] [m] of the arena every robot's disc stays in (one
    more row per wall, module docstring), or None (no walls).
    slots: the formation's slots ξ_i [m] per robot, which fix each pair's wanted relative
    position ξ_i − ξ_j and so the side the velocity filter's pair turn circles to
    (:mod:`petal.law.velocity_barrier`), or None (every pair turns to its right).
    """

    radii: tuple[float, ...]
    max_acceleration: float
    gain: float
    neighbors: int | float
    distance: float | None = None
    iterations: int = 16
    deadlock_resolution: bool = True
    deadlock_speed: float = 0.05
    deadlock_cosine: float = 0.95
    deadlock_angle: float = 1.2
    residual_tolerance: float = 1e-5
    boundary: tuple[float, float, float, float] | None = None
    period: float = 0.0
    slots: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self):
        radii = tuple(_finite(r, f"radii[{i}]") for i, r in enumerate(self.radii))
        if not radii:
            raise DesignError("safety: radii must name at least one robot")
        object.__setattr__(self, "radii", radii)
        if self.boundary is not None:
            object.__setattr__(self, "boundary", checked_boundary(self.boundary, radii))
        if self.distance is not None:
            _finite(self.distance, "distance")
        if finite_value(self.period, "period") < 0:
            raise DesignError(f"safety: period must be ≥ 0 (0: continuous), got {self.period!r}")
        if self.slots is not None:
            slots = tuple((_finite(x, f"slots[{i}]", False), _finite(y, f"slots[{i}]", False))
                          for i, (x, y) in enumerate(self.slots))
            if len(slots) != len(radii):
                raise DesignError(f"safety: slots must name {len(radii)} robots, got "
                                  f"{len(slots)}")
            object.__setattr__(self, "slots", slots)
        for key in ("max_acceleration", "gain", "deadlock_speed", "deadlock_angle",
                    "residual_tolerance"):
            _finite(getattr(self, key), key)
        if not 0 < _finite(self.deadlock_cosine, "deadlock_cosine") < 1:
            raise DesignError(f"safety: deadlock_cosine must be in (0, 1), "
                              f"got {self.deadlock_cosine!r}")
        k = self.neighbors
        if isinstance(k, bool) or not isinstance(k, int | float):
            raise DesignError(f"safety: neighbors must be an int (k) or a float (radius), "
                              f"got {k!r}")
        if isinstance(k, int) and k < 1:
            raise DesignError(f"safety: neighbors = {k} must be at least 1")
        if isinstance(k, float):
            _finite(k, "neighbors (radius)")
        it = self.iterations
        if isinstance(it, bool) or not isinstance(it, int) or it < 1:
            raise DesignError(f"safety: iterations must be an int ≥ 1, got {it!r}")
        if not isinstance(self.deadlock_resolution, bool):
            raise DesignError(f"safety: deadlock_resolution must be true or false, "
                              f"got {self.deadlock_resolution!r}")

    @property
    def n_robots(self) -> int:
        return len(self.radii)

    @property
    def by_radius(self) -> bool:
        """True when ``neighbors`` is a radius, False when it is a count k."""
        return isinstance(self.neighbors, float)

    def pair_distance(self, i: int, j: int) -> float:
        """D_ij [m]: ``distance`` if given, else r_i + r_j + COLLISION_MARGIN."""
        if self.distance is not None:
            return self.distance
        return self.radii[i] + self.radii[j] + COLLISION_MARGIN

    def wall_limits(self, i: int) -> tuple[float, float, float, float]:
        """(x_min + r_i, x_max − r_i, y_min + r_i, y_max − r_i) [m]: the rectangle robot i's
        controlled point stays in (``boundary`` must be set)."""
        x_min, x_max, y_min, y_max = self.boundary
        r = self.radii[i]
        return (x_min + r, x_max - r, y_min + r, y_max - r)

    @property
    def sampled(self) -> bool:
        """True when the filter is evaluated once per control period T > 0 and held."""
        return self.period > 0

    def class_k(self, h):
        """α(h) of the pair rows' ḣ ≥ −α(h): γh³ in continuous time; with a period T,
        min(γ e³, κ e / T), e = h − σ (:mod:`petal.law.sampling`; numpy, elementwise)."""
        c = self.constants()
        if not self.sampled:
            return c["gamma"] * (h * h * h)
        return sampled_class_k(h, c["gamma"], c["rate"], c["margin"])

    def constants(self) -> dict[str, float]:
        """The derived constants the three implementations (numpy, CasADi, C) share, computed
        once here in double so that they are the same numbers everywhere."""
        a = self.max_acceleration
        return {"four_a": 4.0 * a, "two_a": 2.0 * a, "gamma": self.gain,
                "r_min": COINCIDENT_DISTANCE,
                "s_floor": math.sqrt(4.0 * a * ROOT_FLOOR_DISTANCE),
                "pair_speed2": 2.0 * (self.deadlock_speed * self.deadlock_speed),
                "neg_cos": -self.deadlock_cosine,
                "half_sin": 0.5 * math.sin(self.deadlock_angle),
                "radius2": float(self.neighbors) ** 2 if self.by_radius else 0.0,
                "tolerance": self.residual_tolerance,
                "max_a": a, "s_floor_wall": math.sqrt(2.0 * a * ROOT_FLOOR_DISTANCE),
                "parallel": PARALLEL_SINE,
                "rate": SAMPLING_SHARE / self.period if self.sampled else 0.0,
                "margin": sampling_margin(a, self.period)}


def acceleration_bound(mass: float, inertia: float, offset: float, axle: float,
                       wheel_radius: float, max_torque: float) -> float:
    """The largest a such that every point acceleration of norm a is reachable with
    |τ_r|, |τ_l| ≤ max_torque at zero speed (no drift).

    B = Rot(θ) [[1/(m r), 1/(m r)], [d R/(J r), −d R/(J r)]], J = I − m d² (eq. (1)): with
    u = τ_r + τ_l, w = τ_r − τ_l the box |τ| ≤ τ_max is the rhombus |u| + |w| ≤ 2 τ_max, so the
    reachable accelerations form a rhombus with half-diagonals p = 2τ/(m r) (along the heading)
    and q = 2 d R τ/(J r) (across it), whose inscribed circle has radius p q / √(p² + q²).
    :func:`default_max_acceleration` takes DRIFT_SHARE (half) of it for the barrier's a_max, to
    leave torque for the drift terms A ṗ + C once the robot moves.
    """
    J = inertia - mass * offset**2
    if min(mass, axle, wheel_radius, max_torque, J) <= 0 or offset == 0:
        raise DesignError(f"safety: acceleration bound needs m, R, r, τ_max, J = I − m d² > 0 "
                          f"and d ≠ 0 (m {mass}, I {inertia}, d {offset}, τ_max {max_torque})")
    p = 2.0 * max_torque / (mass * wheel_radius)
    q = 2.0 * abs(offset) * axle * max_torque / (J * wheel_radius)
    return p * q / math.hypot(p, q)


def default_max_acceleration(mass: float, inertia: float, offset: float, axle: float,
                             wheel_radius: float, max_torque: float) -> float:
    """DRIFT_SHARE × :func:`acceleration_bound` (take the minimum over a team's robots)."""
    return DRIFT_SHARE * acceleration_bound(mass, inertia, offset, axle, wheel_radius, max_torque)


def pair_barrier(dp, dv, distance, max_acceleration: float, fallback=1.0):
    """h, n̂ and q of a pair (vectorised over leading axes; dp, dv of shape (..., 2)):
    ḣ = n̂ᵀ(a_i − a_j) + q. h uses the exact root, q the floored one (module docstring);
    coincident robots get n̂ = fallback · x̂ (fallback = ±1, broadcast like distance)."""
    dp, dv = np.asarray(dp, float), np.asarray(dv, float)
    r = np.sqrt(np.sum(dp * dp, axis=-1))
    safe_r = np.maximum(r, COINCIDENT_DISTANCE)
    fixed = np.stack(np.broadcast_arrays(np.asarray(fallback, float), 0.0), axis=-1)
    normal = np.where((r > COINCIDENT_DISTANCE)[..., None], dp / safe_r[..., None], fixed)
    v_n = np.sum(normal * dv, axis=-1)
    s = np.sqrt(4.0 * max_acceleration * np.maximum(0.0, r - distance))
    s_floor = math.sqrt(4.0 * max_acceleration * ROOT_FLOOR_DISTANCE)
    q = ((np.sum(dv * dv, axis=-1) - v_n**2) / safe_r
         + 2.0 * max_acceleration * v_n / np.maximum(s, s_floor))
    return s + v_n, normal, q


def barrier_values(X, Xdot, spec: SafetySpec) -> np.ndarray:
    """h_ij for every pair, an n × n symmetric array (the diagonal is +inf)."""
    P, V = np.asarray(X, float).reshape(-1, 2), np.asarray(Xdot, float).reshape(-1, 2)
    n = len(P)
    D = np.array([[spec.pair_distance(i, j) for j in range(n)] for i in range(n)])
    index = np.arange(n)
    h, _, _ = pair_barrier(P[:, None, :] - P[None, :, :], V[:, None, :] - V[None, :, :], D,
                           spec.max_acceleration, np.where(index[None, :] > index[:, None], 1, -1))
    np.fill_diagonal(h, np.inf)
    return h


def robot_rows(X, Xdot, i: int, neighbors, spec: SafetySpec):
    """Robot i's rows (g_k, b_k) for its neighbours (in the given order): g_k = n̂_ij,
    b_k = −c_ij/2 with c_ij = q_ij + γ h_ij³. Coincident robots use n̂_ij = +x̂ for i < j."""
    P, V = np.asarray(X, float).reshape(-1, 2), np.asarray(Xdot, float).reshape(-1, 2)
    nb = np.asarray(neighbors, dtype=int)
    D = np.array([spec.pair_distance(i, int(j)) for j in nb])
    h, normal, q = pair_barrier(P[i] - P[nb], V[i] - V[nb], D, spec.max_acceleration,
                                np.where(nb > i, 1.0, -1.0))
    return normal.reshape(-1, 2), -0.5 * (q + spec.class_k(h))


def filter_robot(a_nom_i, rows, rhs, iterations: int):
    """min ‖a − a_nom,i‖² s.t. rows[k]ᵀ a ≥ rhs[k], by Hildreth's dual coordinate ascent.

    From λ = 0, one sweep if there is a single row (then it is the closed-form projection
    a_nom + max(0, (b − gᵀa_nom)/‖g‖²) g onto the half-space), else ``iterations`` sweeps over
    the rows in order. Returns (a, residual = max_k max(0, b_k − g_kᵀ a), changed = a ≠ a_nom).
    Rows with g = 0 cannot be influenced and are skipped (they still count in the residual).
    """
    a0 = np.asarray(a_nom_i, float).reshape(2)
    G, b = np.asarray(rows, float).reshape(-1, 2), np.asarray(rhs, float).reshape(-1)
    a, lam = a0.copy(), np.zeros(len(b))
    gg = G[:, 0] * G[:, 0] + G[:, 1] * G[:, 1]
    for _ in range(iterations if len(b) > 1 else 1):
        for k in np.flatnonzero(gg > 0):
            new = max(0.0, lam[k] + (b[k] - G[k] @ a) / gg[k])
            a = a + (new - lam[k]) * G[k]
            lam[k] = new
    residual = float(max(0.0, np.max(b - G @ a))) if len(b) else 0.0
    return a, residual, bool(np.any(a != a0))


def select_neighbors(X, spec: SafetySpec) -> list[np.ndarray]:
    """Brute-force neighbour sets, each sorted by ascending index: the k nearest (by
    (‖Δp‖², index)) or every robot with ‖Δp‖² < radius²."""
    P = np.asarray(X, float).reshape(-1, 2)
    n, index = len(P), np.arange(len(P))
    out = []
    for i in range(n):
        d2 = (P[:, 0] - P[i, 0]) ** 2 + (P[:, 1] - P[i, 1]) ** 2
        others = index != i
        if spec.by_radius:
            out.append(index[others & (d2 < float(spec.neighbors) ** 2)])
        else:
            order = [j for j in np.lexsort((index, d2)) if j != i]
            out.append(np.sort(np.asarray(order[:spec.neighbors], dtype=int)))
    return out


def deadlock_perturbation(a_nom_i, a_nom_neighbors, rows, rhs, pair_speed2,
                          spec: SafetySpec):
    """Robot i's start for the filter after the right-hand rule (module docstring), and whether
    any of its pairs turned it.

    a_nom_neighbors: the neighbours' a_nom,j (m × 2, in the rows' order); rows, rhs: robot i's
    (g_k = n̂_ij, b_k); pair_speed2: ‖ṗ_i‖² + ‖ṗ_j‖² per row. A pair turns i when
    ‖ṗ_i‖² + ‖ṗ_j‖² < 2 deadlock_speed², its nominals violate the pair's constraint
    (n̂ᵀ(a_nom,i − a_nom,j) < 2 b) and head into each other (n̂ᵀΔa_nom < −deadlock_cosine
    ‖Δa_nom‖); the turn adds ½ sin(deadlock_angle) ‖Δa_nom‖ t̂_ij, t̂_ij = (−n̂_y, n̂_x).
    """
    a0 = np.asarray(a_nom_i, float).reshape(2)
    if not spec.deadlock_resolution or len(rhs) == 0:
        return a0, False
    G = np.asarray(rows, float).reshape(-1, 2)
    others = np.asarray(a_nom_neighbors, float).reshape(-1, 2)
    half_sin = 0.5 * math.sin(spec.deadlock_angle)
    a, turned = a0.copy(), False
    for g, b, a_j, v2 in zip(G, np.asarray(rhs, float), others, pair_speed2, strict=True):
        rel = a0 - a_j
        pn, rn = float(g @ rel), math.hypot(*rel)
        if v2 < 2.0 * spec.deadlock_speed**2 and pn < b + b and pn < -spec.deadlock_cosine * rn:
            a = a + half_sin * rn * np.array([-g[1], g[0]])
            turned = True
    return a, turned


def filter_accelerations(X, Xdot, a_nom, spec: SafetySpec):
    """The team's filtered accelerations (flat 2n arrays [x1, y1, x2, y2, …]) and
    diag = [robots whose a changed, max residual, robots with residual > residual_tolerance,
    deadlock perturbations applied]."""
    X, Xdot = np.asarray(X, float).reshape(-1), np.asarray(Xdot, float).reshape(-1)
    a_nom = np.asarray(a_nom, float).reshape(-1)
    n = len(X) // 2
    if n != spec.n_robots or len(Xdot) != 2 * n or len(a_nom) != 2 * n:
        raise DesignError(f"safety: X, Xdot, a_nom must have 2 × {spec.n_robots} entries, got "
                          f"{len(X)}, {len(Xdot)}, {len(a_nom)}")
    a, diag = np.empty(2 * n), np.zeros(4)
    for i, nb in enumerate(select_neighbors(X, spec)):
        rows, rhs = robot_rows(X, Xdot, i, nb, spec)
        V = Xdot.reshape(-1, 2)
        speed2 = np.sum(V * V, axis=1)
        start, perturbed = deadlock_perturbation(a_nom[2 * i:2 * i + 2],
                                                 a_nom.reshape(-1, 2)[nb], rows, rhs,
                                                 speed2[i] + speed2[nb], spec)
        walls, wall_rhs = wall_rows(X, Xdot, i, spec)
        a_i, residual, _ = closest_acceleration(start, np.vstack([rows, walls]),
                                                np.concatenate([rhs, wall_rhs]))
        a[2 * i:2 * i + 2] = a_i
        diag += [bool(np.any(a_i != a_nom[2 * i:2 * i + 2])), 0.0,
                 residual > spec.residual_tolerance, perturbed]
        diag[1] = max(diag[1], residual)
    return a, diag
