"""Verification of the safety filter's guarantee (docs/safety.md, docs/verification.md).

With ``[safety] method = "cbf"`` the run is replayed through the filter (the design's own
CasADi pieces, :class:`petal.law.filtered_law.FilteredLaw`; on a C run the filter compiled in it)
at evaluation samples t_m (every recorded sample, or a uniform stride of them so that at most
:data:`MAX_EVALUATIONS` are evaluated), and measured:

* ``min_barrier``: min over every pair and every recorded sample of h_ij (m/s), the braking
  barrier the filter keeps (:func:`petal.law.barrier.pair_barrier`); check ``barrier``:
  min_barrier ≥ −1e-6;
* ``safety-distance``: min over pairs and samples of ‖p_i − p_j‖ − D_ij ≥ −1 mm;
* ``boundary`` (with ``[safety] boundary``): min over robots, walls and recorded samples of
  the gap w between the robot's disc and the wall (:func:`petal.law.walls.wall_gaps`);
  check ``boundary``: min gap ≥ −1 mm;
* activity: samples where the filter changed some robot's a (count, duration = count × the
  evaluation spacing, intervals), the largest residual, infeasible samples (a robot's
  residual above the tolerance), right-hand-rule turns; check ``safety-feasible`` (required):
  no infeasible sample at a safe state (every pair's barrier ≥ its tolerance), where the
  guarantee says the rows can be met (the acceleration filter solves each robot's problem
  exactly, the velocity filter's rows hold at u = 0); infeasible samples at unsafe states are
  counted and named in its detail (``barrier`` fails there already);
* deadlock: a robot that over some :data:`DEADLOCK_TIME` window came less than
  :func:`stall_speed` × that time closer to its slot (robots jammed together that drift
  slowly side by side stall too), was farther than :data:`STALL_DISTANCE` from its formation
  slot X_d = Φ_M⁻¹ Z_d(t) at both ends, and had its acceleration changed by the filter at half
  the window's samples or more is *stalled*; a stall that lasts to the end of the run or
  :data:`PERSISTENT_STALL` or longer is a *deadlock* (check ``deadlock``): robots that wait
  a moment in a crowd and then go on are counted (``stall_count``), not failed.

Level checks (:func:`treat_level_checks`). The closed forms of the reaching time, the bound
T* and the Lyapunov envelope assume the nominal law acts: where the filter modified the control
before a level reached its surface, those checks become informational (they run and are
reported, but cannot fail the verdict), the reaching order too, and a required
``re-reaching-<level>`` check takes their place: after the filter's last release t_r the
nominal law acts alone, ṡ_k = −K_k sw(s_k), so the level must be in its band by
t_r + T*_k(‖s_k(t_r)‖₂), the law's bound from t_r (‖s‖₂/K_k for sgn, plus the layer's
logarithmic approach for sat and tanh; :class:`.reaching.ReachingLaw`), plus reaching_slack
steps and one evaluation spacing (the resolution at which activity is seen).
``reaching-<level>`` (the surface is reached at all) and the settling checks stay required.
"""

from __future__ import annotations

import numpy as np

from ..law.barrier import SafetySpec, pair_barrier
from ..law.filtered_law import barrier_spec_of
from ..law.velocity_barrier import sampling_margin
from ..law.walls import wall_gaps
from ..simulation.result import SimulationResult
from .reaching import level_law
from .report import Check, LevelReport

MAX_EVALUATIONS = 4000   # filter replays per run (uniform stride over the records)
STALL_SPEED = 0.05       # m/s
STALL_DISTANCE = 0.05    # m from the formation slot
DEADLOCK_TIME = 1.0      # s stalled with the filter active: a stall
PERSISTENT_STALL = 5.0   # s: a stall this long, or one that lasts to the end, is a deadlock
BARRIER_TOLERANCE = 1e-6  # m/s
DISTANCE_TOLERANCE = 1e-3  # m
DEFERRED = ("reaching-closed-form-", "reaching-bound-", "lyapunov-envelope-",
            "reaching-drift-", "reaching-robust-bound-", "reaching-fixed-time-")
CHUNK = 512


def _map(f, columns: list[np.ndarray]):
    """f evaluated at every row of the given (T, ·) arrays, as (T, ·) arrays."""
    out = f.map(columns[0].shape[0])(*(c.T for c in columns))
    out = out if isinstance(out, tuple | list) else [out]
    return [np.array(v).T for v in out]


def sample_barriers(run: SimulationResult, spec: SafetySpec, idx: np.ndarray,
                    velocity: bool) -> np.ndarray:
    """min over pairs of h_ij at the records idx (the braking barrier, or for a velocity
    design ‖Δp‖² − D_ij²); +inf for a single robot."""
    n = run.design.n_robots
    if n < 2:
        return np.full(len(idx), np.inf)
    D = np.array([[spec.pair_distance(i, j) for j in range(n)] for i in range(n)])
    index = np.arange(n)
    sign = np.where(index[None, :] > index[:, None], 1.0, -1.0)
    off = ~np.eye(n, dtype=bool)
    out = []
    for k in range(0, len(idx), CHUNK):
        rows = idx[k:k + CHUNK]
        P = run.X[rows].reshape(-1, n, 2)
        dp = P[:, :, None, :] - P[:, None, :, :]
        if velocity:
            h = np.sum(dp * dp, axis=3) - D * D
        else:
            V = run.Xdot[rows].reshape(-1, n, 2)
            h, _, _ = pair_barrier(dp, V[:, :, None, :] - V[:, None, :, :], D,
                                   spec.max_acceleration, sign)
        out.append(h[:, off].min(axis=1))
    return np.concatenate(out)


def barrier_minimum(run: SimulationResult, spec: SafetySpec) -> tuple[float, float]:
    """(min over pairs and samples of h_ij, min of ‖p_i − p_j‖ − D_ij), in chunks of samples
    (h as :func:`petal.law.barrier.barrier_values`, vectorised over time)."""
    n = run.design.n_robots
    D = np.array([[spec.pair_distance(i, j) for j in range(n)] for i in range(n)])
    index = np.arange(n)
    sign = np.where(index[None, :] > index[:, None], 1.0, -1.0)
    off = ~np.eye(n, dtype=bool)
    h_min, gap_min = np.inf, np.inf
    for k in range(0, len(run.t), CHUNK):
        P = run.X[k:k + CHUNK].reshape(-1, n, 2)
        V = run.Xdot[k:k + CHUNK].reshape(-1, n, 2)
        dp, dv = P[:, :, None, :] - P[:, None, :, :], V[:, :, None, :] - V[:, None, :, :]
        h, _, _ = pair_barrier(dp, dv, D, spec.max_acceleration, sign)
        h_min = min(h_min, float(h[:, off].min()))
        gap_min = min(gap_min, float((np.linalg.norm(dp, axis=3) - D)[:, off].min()))
    return h_min, gap_min


def velocity_barrier_minimum(run: SimulationResult, spec: SafetySpec) -> tuple[float, float]:
    """(min over pairs and samples of h_ij = ‖Δp‖² − D_ij², min of ‖Δp‖ − D_ij) of a velocity
    design's run (:mod:`petal.law.velocity_barrier`)."""
    n = run.design.n_robots
    D = np.array([[spec.pair_distance(i, j) for j in range(n)] for i in range(n)])
    off = ~np.eye(n, dtype=bool)
    h_min, gap_min = np.inf, np.inf
    for k in range(0, len(run.t), CHUNK):
        P = run.X[k:k + CHUNK].reshape(-1, n, 2)
        r = np.linalg.norm(P[:, :, None, :] - P[:, None, :, :], axis=3)
        h_min = min(h_min, float((r * r - D * D)[:, off].min()))
        gap_min = min(gap_min, float((r - D)[:, off].min()))
    return h_min, gap_min


def velocity_tolerances(run: SimulationResult, spec: SafetySpec) -> tuple[float, float, str]:
    """(distance tolerance [m], barrier tolerance [m²], the barrier's wording) of a velocity
    run: 1 mm in a continuous loop; in a sampled one (period T) the larger of 1 mm and the
    stated sampling margin 2δ/(γT) (:func:`petal.law.velocity_barrier.sampling_margin`), δ from
    the run's own largest speed ‖ṗ‖ ≥ |v| and turn rate |θ̇|."""
    d = run.design
    margin = DISTANCE_TOLERANCE
    period = d.simulation.control_period
    if period > 0 and spec.gain * period <= 1:
        speed = float(np.linalg.norm(run.Xdot.reshape(len(run.t), -1, 2), axis=2).max())
        turn = float(np.abs(run.thetadot).max())
        offset = max(abs(p.offset) for p in d.robots)
        margin = max(margin, sampling_margin(offset, speed, turn, period, spec.gain))
    D = max(spec.pair_distance(i, j) for i in range(d.n_robots) for j in range(d.n_robots)
            if i != j) if d.n_robots > 1 else 0.0
    return margin, D * D - max(0.0, D - margin) ** 2, (
        f"h_ij = ‖Δp‖² − D_ij² (γ {spec.gain:g} 1/s; tolerance from a sampling margin of "
        f"{margin * 1e3:.3g} mm), in m²")


def _intervals(t: np.ndarray, flags: np.ndarray, spacing: float) -> list[list[float]]:
    """[start, end) of each run of True flags at times t (end = last flagged + spacing)."""
    out, start = [], None
    for k, f in enumerate(flags):
        if f and start is None:
            start = t[k]
        if start is not None and (not f or k == len(flags) - 1):
            out.append([float(start), float(t[k - 1 if not f else k] + spacing)])
            start = None
    return out


def stall_speed(design) -> float:
    """The progress toward its slot [m/s] below which a robot is stalled: STALL_SPEED, and for
    a velocity design at most half its slowest level's reaching speed min_k K_k, K_k = δ_k/ε_k
    (the law drives a robot far from its slot at least that fast; a GRITSbot team's centroid
    level asks 0.05 m/s, STALL_SPEED itself, and a robot circling a neighbour at it is moving)."""
    if not design.actuation.velocity:
        return STALL_SPEED
    return min(STALL_SPEED, 0.5 * min(g.reaching_rate for g in design.level_gains()))


def _stalls(t: np.ndarray, P: np.ndarray, slot: np.ndarray, changed: np.ndarray,
            speed: float = STALL_SPEED) -> list[dict]:
    """Per robot, the stretches [t_k, t_k + DEADLOCK_TIME] over which it came less than
    ``speed``·DEADLOCK_TIME closer to its slot, was farther than STALL_DISTANCE from it at
    both ends and had its acceleration changed by the filter at half the samples or more
    (merged per robot). Progress toward the slot, not speed or displacement: a sliding-mode
    law keeps a stalled robot jittering, and robots jammed together may drift side by side
    (at 0.09 m/s, say) without getting any closer to where their nominal sends them."""
    end = np.searchsorted(t, t + DEADLOCK_TIME * (1 - 1e-9))
    ok = end < len(t)
    k, k2 = np.nonzero(ok)[0], end[ok]
    if k.size == 0:
        return []
    progress = slot[k] - slot[k2]      # how much closer to its slot the robot came
    counts = np.vstack([np.zeros((1, changed.shape[1])), np.cumsum(changed, axis=0)])
    share = (counts[k2 + 1] - counts[k]) / (k2 - k + 1)[:, None]
    stalled = ((progress < speed * DEADLOCK_TIME) & (slot[k] > STALL_DISTANCE)
               & (slot[k2] > STALL_DISTANCE) & (share >= 0.5))
    found = []
    for i in range(stalled.shape[1]):
        windows = [(t[a], t[b]) for a, b, f in zip(k, k2, stalled[:, i], strict=True) if f]
        for start, stop in windows:
            if found and found[-1]["robot"] == i + 1 and start <= found[-1]["end"]:
                found[-1]["end"] = float(max(found[-1]["end"], stop))
            else:
                found.append({"robot": i + 1, "start": float(start), "end": float(stop)})
    return found


def _filtered(run: SimulationResult, a_nom: np.ndarray, idx: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """(a, diag) of the filter at the evaluated records: on a C run the compiled filter the
    run used (the CasADi reference's bits, without its O(n³) build), else the CasADi one."""
    if run.backend != "c":
        return _map(run.design.symbolic.safety.filter, [run.X[idx], run.Xdot[idx], a_nom])
    from ..codegen.host import build

    lib = build(run.design, plant_robots=run.plant_robots, state=run.state)
    out = [lib.safety_filter(X, V, A) for X, V, A in zip(run.X[idx], run.Xdot[idx], a_nom,
                                                         strict=True)]
    return np.array([a for a, _ in out]), np.array([d for _, d in out])


def boundary_check(wall_min: float, boundary) -> Check:
    """Check ``boundary``: every robot's disc inside the arena (gap ≥ −1 mm) at every sample."""
    x_min, x_max, y_min, y_max = boundary
    return Check("boundary", wall_min >= -DISTANCE_TOLERANCE, wall_min, -DISTANCE_TOLERANCE,
                 f"min over robots, walls and samples of the gap between a robot's disc and "
                 f"the arena [{x_min:g}, {x_max:g}] × [{y_min:g}, {y_max:g}], in m",
                 direction="at_least")


def safety_verification(run: SimulationResult) -> tuple[dict, list[Check]]:
    """The safety figures (JSON ``safety``; ``min_barrier`` and ``deadlock`` go top-level)
    and the checks ``barrier``, ``safety-distance``, ``safety-feasible``, ``deadlock``."""
    d = run.design
    law, n = d.symbolic.safety, d.n_robots
    spec = barrier_spec_of(d)
    stride = max(1, -(-len(run.t) // MAX_EVALUATIONS))
    idx = np.arange(0, len(run.t), stride)
    t = run.t[idx]
    spacing = float(run.t[min(stride, len(run.t) - 1)] - run.t[0]) if len(run.t) > 1 else 0.0
    cols = [t[:, None], run.X[idx], run.Xdot[idx], run.theta[idx], run.thetadot[idx]]
    velocity = d.actuation.velocity
    if velocity:   # the points' velocities u (petal.law.velocity_filtered_law), CasADi replay
        a_nom, = _map(law.nominal, [t[:, None], run.X[idx], run.theta[idx]])
        a, diag = _map(law.filter, [run.X[idx], a_nom])
    else:
        a_nom, = _map(law.nominal, cols)
        a, diag = _filtered(run, a_nom, idx)
    changed = np.any((a != a_nom).reshape(len(t), n, 2), axis=2)
    active = changed.any(axis=1)
    zd = _map(d.symbolic.surfaces, cols[:3])[3]
    slot = np.linalg.norm((run.X[idx] - d.cbt.apply_inverse(zd)).reshape(len(t), n, 2), axis=2)
    stalled_below = stall_speed(d)
    stalls = _stalls(t, run.X[idx].reshape(len(t), n, 2), slot, changed, stalled_below)
    deadlocks = [s for s in stalls
                 if s["end"] >= t[-1] or s["end"] - s["start"] >= PERSISTENT_STALL]
    minimum = velocity_barrier_minimum if velocity else barrier_minimum
    h_min, gap_min = minimum(run, spec) if n > 1 else (np.inf, np.inf)
    gap_tolerance, h_tolerance, h_text = (velocity_tolerances(run, spec) if velocity else
                                          (DISTANCE_TOLERANCE, BARRIER_TOLERANCE,
                                           f"the braking barrier h_ij (a_max "
                                           f"{spec.max_acceleration:.4g} m/s²), in m/s"))
    intervals = _intervals(t, active, spacing)
    infeasible_at = diag[:, 2] > 0
    infeasible = int(np.count_nonzero(infeasible_at))
    # safe: the braking barrier within its tolerance; a velocity pair at ‖Δp‖ ≥ D (h ≥ 0,
    # where u = 0 meets every row; closer than D a velocity row may have b > 0)
    safe = sample_barriers(run, spec, idx, velocity) >= (0.0 if velocity else -h_tolerance)
    infeasible_safe = int(np.count_nonzero(infeasible_at & safe))
    figures = {
        "min_barrier": h_min if np.isfinite(h_min) else None,
        "min_gap": gap_min if np.isfinite(gap_min) else None,
        "deadlock": bool(deadlocks), "deadlocks": deadlocks, "stalls": stalls[:50],
        "stall_count": len(stalls),
        "active_samples": int(active.sum()), "evaluated_samples": len(t),
        "evaluation_spacing": spacing, "active_duration": float(active.sum() * spacing),
        "active_intervals": intervals[:20], "active_interval_count": len(intervals),
        "release_time": intervals[-1][1] if intervals else None,
        "max_residual": float(diag[:, 1].max()), "infeasible_samples": infeasible,
        "infeasible_safe_samples": infeasible_safe,
        "deadlock_turn_samples": int(np.count_nonzero(diag[:, 3] > 0)),
        "max_acceleration": spec.max_acceleration, "gain": spec.gain,
        "neighbors": spec.neighbors, "distance": spec.distance,
        "deadlock_resolution": spec.deadlock_resolution,
    }
    checks = [
        Check("barrier", h_min >= -h_tolerance, figures["min_barrier"],
              -h_tolerance, f"min over pairs and samples of {h_text}",
              direction="at_least" if np.isfinite(h_min) else "none"),
        Check("safety-distance", gap_min >= -gap_tolerance, figures["min_gap"],
              -gap_tolerance, "min over pairs and samples of ‖p_i − p_j‖ − D_ij, in m",
              direction="at_least" if np.isfinite(gap_min) else "none"),
        Check("safety-feasible", infeasible_safe == 0, infeasible_safe, 0,
              f"evaluated samples at a safe state (every h_ij ≥ "
              f"{0.0 if velocity else -h_tolerance:.3g}) with a "
              f"robot's residual above {spec.residual_tolerance:g} "
              f"{'m/s' if velocity else 'm/s²'} (max residual {figures['max_residual']:.3g}; "
              f"{infeasible - infeasible_safe} more at unsafe states)"),
        Check("deadlock", not deadlocks, len(deadlocks), 0,
              f"robots stalled (< {stalled_below * DEADLOCK_TIME:g} m closer to the slot in "
              f"{DEADLOCK_TIME:g} s, "
              f"> {STALL_DISTANCE:g} m from the slot, filter active) to the end or for "
              f"≥ {PERSISTENT_STALL:g} s: "
              + (", ".join(f"robot {s['robot']} {s['start']:.3g}–{s['end']:.3g} s"
                           for s in deadlocks[:5]) or "none")
              + (f" ({len(stalls) - len(deadlocks)} shorter stalls resolved)"
                 if len(stalls) > len(deadlocks) else "")),
    ]
    if spec.boundary is not None:
        wall_min = float(wall_gaps(run.X.reshape(len(run.t), n, 2), spec).min())
        figures["min_wall_gap"] = wall_min
        checks.append(boundary_check(wall_min, spec.boundary))
    figures["summary"] = (
        (f"Safety filter (velocity CBF, γ {spec.gain:g} 1/s): min barrier {h_min:.4g} m², "
         if velocity else
         f"Safety filter (CBF, a_max {spec.max_acceleration:.4g} m/s², γ {spec.gain:g}): "
         f"min barrier {h_min:.4g} m/s, ")
        + f"min gap to D_ij {gap_min * 1e3:.4g} mm; active at "
        f"{int(active.sum())} of {len(t)} evaluated samples ({figures['active_duration']:.4g} s"
        f", {len(intervals)} intervals, released at "
        + (f"{figures['release_time']:.4g} s" if intervals else "never active")
        + f"); {infeasible} infeasible; {figures['deadlock_turn_samples']} "
        f"{'pair-turn' if velocity else 'right-hand-rule'} samples; {len(stalls)} stalls "
        f"≥ {DEADLOCK_TIME:g} s; deadlock: "
        f"{'YES' if deadlocks else 'no'}.")
    return figures, checks


def wheel_loop_level_checks(checks: list[Check]) -> None:
    """With a PI wheel loop the robots reach the command with their own lag, which the closed
    forms (of the ideal loop) leave out: every level's closed-form, bound, envelope, drift and
    order checks become informational; reaching at all, settling and the world-frame, collision
    and saturation checks stay required, and the report gives what the loop adds against the
    ideal one (:func:`petal.verification.world.wheel_loop_figures`)."""
    for c in checks:
        if c.name.startswith(DEFERRED) or c.name == "reaching-order":
            c.make_informational("the robots' wheel loop lags the command; the closed form is "
                                 "the ideal loop's")


def limit_level_checks(checks: list[Check], levels: list[LevelReport], run: SimulationResult,
                       slack_dt: float, dt: float) -> list[Check]:
    """:func:`treat_level_checks` for a velocity design's limits: where the controller scaled
    a command onto a robot's limit (:func:`petal.model.unicycle.at_velocity_limit`) before
    a level reached, the nominal law did not act, so its closed-form checks become
    informational and ``re-reaching-<level>`` from the last limited sample takes their place."""
    from ..model.unicycle import at_velocity_limit

    t_s, U = run.control_samples()
    hit = np.nonzero(at_velocity_limit(run.design, U))[0]
    if not hit.size:
        return []
    step = float(t_s[1] - t_s[0]) if len(t_s) > 1 else dt
    release = float(t_s[min(hit[-1] + 1, len(t_s) - 1)])
    figures = {"release_time": release, "active_intervals": [(float(t_s[hit[0]]), release)],
               "evaluation_spacing": step}
    return treat_level_checks(checks, levels, run, figures, slack_dt, dt,
                              "the velocity limits scaled the command", "the last limited "
                              "command")


def treat_level_checks(checks: list[Check], levels: list[LevelReport], run: SimulationResult,
                       figures: dict, slack_dt: float, dt: float,
                       cause: str = "the safety filter modified the control",
                       release: str = "the filter's last release") -> list[Check]:
    """Mark the closed-form reaching, bound, envelope and order checks informational for the
    levels whose reaching the filter (or ``cause``) interrupted, and return the
    ``re-reaching-<level>`` checks that replace them (module docstring)."""
    released = figures["release_time"]
    if released is None:
        return []
    first = figures["active_intervals"][0][0]
    k = min(int(np.searchsorted(run.t, released)), len(run.t) - 1)
    touched, added = [], []
    for lv in levels:
        if lv.reaching_time is not None and lv.reaching_time <= first:
            continue
        touched.append(lv.name)
        s_release = float(np.linalg.norm(run.level(lv.name)["s"][k]))
        law = level_law(run.design, lv, lv.reaching_rate_effective or lv.reaching_rate,
                        lv.reaching_band, run.loop.period)
        bound = (float(run.t[k]) + law.bound(s_release) + slack_dt * dt
                 + figures["evaluation_spacing"])   # activity is seen at that resolution
        added.append(Check(f"re-reaching-{lv.name}", lv.reaching_time is not None
                           and lv.reaching_time <= bound, lv.reaching_time, bound,
                           f"in the band after {release} t_r = "
                           f"{run.t[k]:.4g} s by t_r + T*(‖s(t_r)‖₂) (‖s(t_r)‖₂ = "
                           f"{s_release:.3g} m/s)"))
    for c in checks:
        if any(c.name == p + name for p in DEFERRED for name in touched) or (
                c.name == "reaching-order" and touched):
            c.make_informational(f"{cause} before reaching")
    return added
