"""Self-consistency of a run: what the report says it did, read back from the run itself
(docs/verification.md, "What the run says of itself").

A report states figures the run's own arithmetic could contradict: the torque it says the
motors applied, the plant it says it simulated, the measurement it says the controller saw,
the model it says the plant agrees with. Each check here re-derives one of them from the
recorded states by a road of its own:

* ``applied-torque-limit`` — with torque limits: the torque the plant actually applied,
  solved from each held step's effective acceleration with the declared plant (the
  Lagrangian's p̈ = a₀ + B u, affine in u, at the step's midpoint), within the limit wherever
  the commanded torque exceeded it;
* ``plant-replay`` — the recorded steps replayed through the declared plant (its parameters,
  its torque limits) and the recorded torque (sampled: held; continuous: the controller at
  every stage): the next record, to rounding. A plant that is not the one declared (an
  uncertainty run on the nominal plant), or a plant state that sensing errors entered,
  shows here; with ``[verify.uncertainty]`` the perturbed run's replay is
  ``uncertain-plant``, which also requires the nominal plant *not* to replay it;
* ``sensing-replay`` — sampled, with ``[simulation.sensing]``: each period's command against
  the controller evaluated on the measurement the declared sensing gives (the true outputs
  ``delay`` periods before, plus the seeded noise of that period, quantised);
* ``model-agreement`` — the controller's model (eq. 1, :mod:`petal.model.robot`) against the
  independent Lagrangian derivation (:mod:`petal.model.lagrangian`), and the simulated
  plant's acceleration against eq. (1) of its robots, at sampled states and torques of the
  run: the plant and the law must not share an error.

* ``closest-approach-between-samples`` — with ``simulation.record_every`` > 1: every pair's
  closest approach between the recorded samples (the cubic Hermite curve of each interval,
  :func:`petal.verification.metrics.min_pair_distance_between`, the pairs within R of
  :func:`petal.simulation.pairs.pair_radius`) against r_i + r_j: a graze
  between samples is not a wide pass (``collision`` and ``min-distance`` keep the samples'
  figure, the one a measured run computes too).

The replays take up to :data:`REPLAY_ROWS` evenly spaced records. A measured run keeps no
records: it reports none of :data:`RECORDED_ONLY`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..codegen.numpy_eval import evaluate
from ..model.lagrangian import PARAMETER_NAMES, casadi_point_acceleration
from ..model.plant import applied_torque, build_plant
from ..model.robot import RobotParams, point_acceleration
from ..simulation.pairs import pair_radius
from .metrics import min_pair_distance_between
from .report import Check
from .sensing_replay import REPLAY_TOL, sensing_check

RECORDED_ONLY = frozenset({"plant-replay", "model-agreement", "applied-torque-limit",
                           "sensing-replay", "closest-approach-between-samples",
                           "differentiator-error"})
"""The checks only a recorded run reports (the uncertain run, always recorded, reports
``uncertain-plant``)."""
REPLAY_ROWS = 400
TORQUE_TOL = 0.01    # relative: the midpoint rule's error over one step of held torque
MODEL_TOL = 1e-9


def _rows(run, count: int = REPLAY_ROWS) -> np.ndarray:
    """Evenly spaced record indices r with a record r + 1 after them."""
    last = len(run.t) - 1
    if last < 1:
        return np.zeros(0, dtype=int)
    return np.unique(np.linspace(0, last - 1, min(count, last)).astype(int))


def _states(plant, run, rows: np.ndarray) -> np.ndarray:
    """The plant states of records ``rows`` (rows × n_states), from the recorded outputs."""
    n = len(plant.robots)
    speeds = (np.cos(run.theta[rows]) * run.Xdot[rows][:, 0::2]
              + np.sin(run.theta[rows]) * run.Xdot[rows][:, 1::2])
    return np.array([plant.initial_state(run.X[r].reshape(n, 2), run.theta[r], speeds[k],
                                         run.thetadot[r]) for k, r in enumerate(rows)])


def _held_pairs(run, rows: np.ndarray) -> np.ndarray:
    """The rows whose step to the next record lies inside one control period (held torque)."""
    if run.loop.period <= 0:
        return rows[:0]
    T = run.loop.period
    if _uneven(run):   # the onboard team's events: none strictly inside the step
        events, tol = run.t_samples, 1e-9 * T
        inside = (np.searchsorted(events, run.t[rows + 1] - tol)
                  - np.searchsorted(events, run.t[rows] + tol, side="right"))
        rows = rows[(inside == 0) & (rows + 2 < len(run.t))]   # not the closing sample's gap
        return rows
    start = np.floor(run.t[rows] / T + 1e-9)
    return rows[np.floor(run.t[rows + 1] / T - 1e-9) == start]


def _uneven(run) -> bool:
    """Whether the run's records are not on the grid of dt: the onboard team with
    asynchronous clocks (:mod:`petal.simulation.onboard`; its RK4 steps divide each interval
    between two robots' instants evenly)."""
    network = run.meta.get("network")
    return network is not None and not network["synchronous"]


def replay_error(run, robots: tuple[RobotParams, ...], rows: np.ndarray) -> float:
    """max over ``rows`` of |record r + 1 − the replay of record r| / (1 + |record r + 1|),
    the replay through the plant of ``robots`` (with the run's torque limits) over the steps
    between the records."""
    if rows.size == 0:
        return 0.0
    from ..simulation.continuous import rk4_step
    from ..simulation.sampled import held_rk4

    d, dt = run.design, run.dt
    plant = build_plant(robots, run.state, run.torque_limits)
    x = _states(plant, run, rows)
    steps = int(round((run.t[rows[0] + 1] - run.t[rows[0]]) / dt))
    if _uneven(run):   # record_every equal steps of each record's own length
        from ..simulation.sampled import held_rk4_of_length

        every = run.meta["network"]["record_every"]
        h = ((run.t[rows + 1] - run.t[rows]) / every)[None, :]
        step = held_rk4_of_length(plant).map(len(rows))
        for _ in range(every):
            x = np.array(step(x.T, run.U[rows].T, h)).T
    elif run.loop.period > 0:
        step = held_rk4(plant, dt)
        for _ in range(steps):
            x = np.array(step.map(len(rows))(x.T, run.U[rows].T)).T
    else:
        step = rk4_step(d.controller, plant, dt)
        t = run.t[rows].copy()
        for _ in range(steps):
            x = np.array(step.map(len(rows))(x.T, t[None, :])[0]).T
            t = t + dt
    got = np.hstack(evaluate(plant.output, x))
    want = np.hstack([run.X[rows + 1], run.Xdot[rows + 1], run.theta[rows + 1],
                      run.thetadot[rows + 1]])
    return float((np.abs(got - want) / (1.0 + np.abs(want))).max())


def plant_replay_check(run) -> Check:
    """``plant-replay``: the recorded steps replayed through the declared plant."""
    rows = _rows(run)
    if run.loop.period > 0:
        rows = _held_pairs(run, rows)
    err = replay_error(run, tuple(run.plant_robots), rows)
    return Check("plant-replay", err <= REPLAY_TOL, err, REPLAY_TOL,
                 f"{rows.size} recorded steps replayed through the declared plant (its "
                 "parameters and torque limits) and the recorded torque: the largest "
                 "relative difference from the next record")


def uncertain_plant_check(run, nominal: tuple[RobotParams, ...]) -> Check:
    """``uncertain-plant``: the perturbed run replays through its declared (perturbed) plant,
    and not through the nominal one: value the declared replay's error over the nominal's."""
    rows = _rows(run)
    if run.loop.period > 0:
        rows = _held_pairs(run, rows)
    declared = replay_error(run, tuple(run.plant_robots), rows)
    if tuple(run.plant_robots) == tuple(nominal):
        return Check("uncertain-plant", False, None, REPLAY_TOL,
                     "the uncertainty run declares the nominal plant: nothing was perturbed")
    against = replay_error(run, tuple(nominal), rows)
    ratio = declared / against if against > 0 else float("inf")
    limit = 0.01
    return Check("uncertain-plant", ratio <= limit and declared <= REPLAY_TOL, ratio, limit,
                 f"replayed through the declared perturbed plant: error {declared:.3g}; "
                 f"through the nominal one: {against:.3g}; the value is their ratio (the "
                 f"declared replay must also stay within {REPLAY_TOL:g})")


def _torque_function(robots: tuple[RobotParams, ...]) -> ca.Function:
    """(θ, θ̇, Ẋ, Ẍ) -> u per robot: the torque that gives the plant of ``robots`` (the
    Lagrangian's p̈ = a₀ + B u) the acceleration Ẍ."""
    n = len(robots)
    th, w = ca.SX.sym("theta", n), ca.SX.sym("thetadot", n)
    v, acc, u = ca.SX.sym("Xdot", 2 * n), ca.SX.sym("Xddot", 2 * n), ca.SX.sym("u", 2)
    out = []
    for i, p in enumerate(robots):
        sl = slice(2 * i, 2 * i + 2)
        params = [float(getattr(p, k)) for k in PARAMETER_NAMES]
        actual = casadi_point_acceleration(params, th[i], w[i], v[sl], u)
        free = ca.substitute(actual, u, ca.DM.zeros(2))
        out.append(ca.solve(ca.jacobian(actual, u), acc[sl] - free))
    return ca.Function("effective_torque", [th, w, v, acc], [ca.vertcat(*out)])


def applied_torque_check(run) -> Check | None:
    """``applied-torque-limit`` (with torque limits, sampled runs): the torque the plant
    applied, solved from each held step, within the limit where the command exceeded it."""
    if not run.torque_limits or run.loop.period <= 0:
        return None
    rows = _held_pairs(run, np.arange(len(run.t) - 1))
    commanded = run.U[rows]
    bound = np.repeat([np.inf if v is None else v for v in run.torque_limits], 2)
    over = np.abs(commanded) > bound
    if not over.any():
        return Check("applied-torque-limit", True, 0.0, 1 + TORQUE_TOL,
                     "no commanded torque exceeded its limit: nothing was clipped")
    rows, over = rows[over.any(axis=1)], over[over.any(axis=1)]
    mid = {k: 0.5 * (getattr(run, k)[rows] + getattr(run, k)[rows + 1])
           for k in ("theta", "thetadot", "Xdot")}
    acc = (run.Xdot[rows + 1] - run.Xdot[rows]) / (run.t[rows + 1] - run.t[rows])[:, None]
    u, = evaluate(_torque_function(tuple(run.plant_robots)), mid["theta"], mid["thetadot"],
                  mid["Xdot"], acc)
    ratio = float((np.abs(u)[over] / np.broadcast_to(bound, u.shape)[over]).max())
    clipped = applied_torque(commanded, run.torque_limits)
    return Check("applied-torque-limit", ratio <= 1 + TORQUE_TOL, ratio, 1 + TORQUE_TOL,
                 f"{int(over.sum())} wheel samples commanded beyond ±max_torque (the report "
                 f"clips them to {float(np.abs(clipped).max()):.4g} N m): the largest torque "
                 "the plant applied there, solved from the step's acceleration, over the "
                 "limit")


def _eq1_gap(robots: tuple[RobotParams, ...], law: bool) -> ca.Function:
    """(θ, θ̇, Ẋ, U, Ẍ) -> eq. (1) of ``robots`` (:mod:`petal.model.robot`) minus, with
    ``law``, the Lagrangian's p̈ (:mod:`petal.model.lagrangian`), else minus the given Ẍ."""
    n = len(robots)
    th, w = ca.SX.sym("theta", n), ca.SX.sym("thetadot", n)
    v, u, acc = ca.SX.sym("Xdot", 2 * n), ca.SX.sym("U", 2 * n), ca.SX.sym("Xddot", 2 * n)
    gap = []
    for i, p in enumerate(robots):
        sl = slice(2 * i, 2 * i + 2)
        other = (casadi_point_acceleration([float(getattr(p, k)) for k in PARAMETER_NAMES],
                                           th[i], w[i], v[sl], u[sl]) if law else acc[sl])
        gap.append(point_acceleration(p, th[i], w[i], v[sl], u[sl]) - other)
    return ca.Function("model_gap", [th, w, v, u, acc], [ca.vertcat(*gap)])


def model_agreement_check(run) -> Check:
    """``model-agreement``: at sampled states and torques of the run, eq. (1) of the
    controller's model against the independent Lagrangian (the model's parameters), and the
    simulated plant's own acceleration (its right-hand side) against eq. (1) of its robots
    with the torque it applies (constraint-exact and six-state plants, whose state holds Ẋ)."""
    d = run.design
    rows = _rows(run)
    n = d.n_robots
    columns = [run.theta[rows], run.thetadot[rows], run.Xdot[rows], run.U[rows]]
    law, = evaluate(_eq1_gap(tuple(d.robots), True), *columns, run.Xdot[rows])
    gaps = [np.abs(law).max(initial=0.0)]
    what = "the controller's eq. (1) against the independent Lagrangian derivation"
    if run.state in ("constraint-exact", "six-state"):
        robots = tuple(run.plant_robots)
        plant = build_plant(robots, run.state, run.torque_limits)
        rhs, = evaluate(plant.rhs, _states(plant, run, rows), run.U[rows])
        applied = applied_torque(run.U[rows], run.torque_limits)
        own, = evaluate(_eq1_gap(robots, False), *columns[:3], applied, rhs[:, 2 * n:4 * n])
        gaps.append(np.abs(own).max(initial=0.0))
        what += ", and the simulated plant's acceleration against eq. (1) of its robots"
    scale = 1.0 + float(np.abs(run.Xdot[rows]).max() * np.abs(run.thetadot[rows]).max()
                        + np.abs(run.U[rows]).max())
    value = float(max(gaps)) / scale
    return Check("model-agreement", value <= MODEL_TOL, value, MODEL_TOL,
                 f"at {rows.size} recorded states and torques: {what}; largest |Δp̈| "
                 "relative to 1 + |Ẋ||θ̇| + |U| (a plant and a law that share an error agree "
                 "with each other, not with this)")


def between_samples_check(run) -> Check | None:
    """``closest-approach-between-samples`` (``simulation.record_every`` > 1): the least
    clearance between the samples, ‖p_i − p_j‖ − (r_i + r_j) over pairs, at least 0."""
    d = run.design
    if d.simulation.record_every <= 1 or d.n_robots < 2:
        return None
    radii = np.array([p.radius for p in d.robots])
    record = min_pair_distance_between(run.t, run.X, run.Xdot,
                                       pair_radius(run.X[0], radii))
    if record.count == 0:   # R exceeds r_i + r_j: every pair's clearance exceeds R - their reach
        return Check("closest-approach-between-samples", True, None, 0.0,
                     f"no pair came within R = {record.radius:.4g} m between the samples "
                     "(clearance > R − max (r_i + r_j) ≥ 0), in m", direction="at_least")
    clearance = record.distance - (radii[record.i] + radii[record.j])
    k = int(np.argmin(clearance))
    i, j, value = int(record.i[k]), int(record.j[k]), float(clearance[k])
    return Check("closest-approach-between-samples", value >= 0.0, value, 0.0,
                 f"robots {i + 1} and {j + 1}: {record.distance[k]:.4g} m apart "
                 f"between the samples recorded every {d.simulation.record_every} steps "
                 "(the cubic through each interval's positions and velocities) less r_i + "
                 "r_j, in m", direction="at_least")


def consistency_checks(run) -> list[Check]:
    """The checks of the module docstring that apply to the recorded ``run`` (none for a
    measured run: it keeps no records)."""
    if run is None or "engine" in run.meta or len(run.t) < 2:
        return []
    if run.design.actuation.velocity:
        # the replays and the model agreement re-derive eq. (1)'s torque loop; a velocity
        # design's loop (the unicycle, or the PI wheel loop) has none of them yet
        extra = between_samples_check(run)
        return [] if extra is None else [extra]
    checks = [model_agreement_check(run)]
    # continuous: one step only (over several, a switching law's rounding flips a sign and
    # the replay parts from the run), and not through the CasADi filter (costly)
    one_step = run.design.simulation.record_every == 1 and not run.design.safety.active
    if run.loop.period > 0 or one_step:
        checks.append(plant_replay_check(run))
    if any(p.actuator_lag is not None for p in run.plant_robots):
        for check in checks:   # eq. (1) at the recorded U: the plant applied its lagged τ
            check.make_informational("the records hold the commanded torque U; the plant "
                                     "applied its lagged τ of robot.actuator_lag, not recorded")
    from .differentiator import differentiator_check

    for extra in (applied_torque_check(run), sensing_check(run), between_samples_check(run),
                  differentiator_check(run)):
        if extra is not None:
            checks.append(extra)
    return checks


def worst_start_check(report, reports: list) -> Check:
    """``starts-worst-case`` (``verify.initial_states`` > 1): the report of several starts
    re-derived from the starts' own reports: it fails if any start failed, every check that
    failed from some start fails in it, and its closest approach, peak torque and earliest
    divergence are the starts' extremes. The value counts the contradictions."""
    wrong = []
    if report.passed and not all(r.passed for r in reports):
        wrong.append("passed although a start failed")
    merged = {c.name: c for c in report.checks}
    for r in reports:
        for c in r.checks:
            if c.required and not c.passed and merged.get(c.name, c).passed:
                wrong.append(f"{c.name} failed from a start and passes")
    figures = [("min_distance", min), ("peak_torque", max), ("peak_commanded_torque", max)]
    for name, pick in figures:
        if getattr(report, name) != pick(getattr(r, name) for r in reports):
            wrong.append(f"{name} is not the starts' {pick.__name__}imum")
    diverged = [r.diverged_at for r in reports if r.diverged_at is not None]
    if report.diverged_at != (min(diverged) if diverged else None):
        wrong.append("diverged_at is not the starts' earliest")
    return Check("starts-worst-case", not wrong, float(len(wrong)), 0.0,
                 f"the report of {len(reports)} starts against each start's: "
                 + ("; ".join(sorted(set(wrong))) if wrong else "no contradiction"))
