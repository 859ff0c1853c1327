"""``sensing-replay`` (docs/verification.md, "What the run says of itself"): a sampled run's
commands against the controller evaluated on the measurement the declared sensing gives (the
true outputs ``delay`` periods before, the seeded noise of that period, the quantum, and the
declared velocity estimator), so that a loop whose controller saw something else shows. One
of :mod:`.consistency`'s checks, in a module of its own for the replays of the estimator and
of super-twisting's integral state it needs."""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..codegen.numpy_eval import evaluate
from .report import Check

if TYPE_CHECKING:
    from ..simulation.result import SimulationResult

REPLAY_TOL = 1e-7    # relative: rounding of one to record_every RK4 steps, with margin


def sensing_check(run) -> Check | None:
    """``sensing-replay`` (sampled, with sensing errors or a delay, and every super-twisting
    run): each period's command against the controller on the declared measurement. A
    super-twisting law is replayed with its own integral state, v_0 = 0 and v_{j+1} from each
    replayed call (where every period's measurement was recorded), so that a loop that loses,
    resets or mis-steps the state shows; else with the state each period recorded."""
    d = run.design
    sensing = d.simulation.sensing
    if run.loop.period <= 0 or run.t_samples is None or not (
            sensing.active or d.gains.super_twisting):
        return None
    n, T, delay = d.n_robots, run.loop.period, sensing.delay
    t_j, U_j = run.t_samples, run.U_samples
    usable, seen = declared_measurements(run)
    state = ""
    if sensing.estimated:   # the estimator's velocities, from its numpy form (two roads)
        seen, state = _estimated_seen(d, T, seen, usable, run.velocity_estimates)
    if d.gains.super_twisting and usable.all():   # the law's own state from v_0 = 0
        expected = _replayed_twisting(d, t_j, seen)
        state = "; the integral state replayed from v = 0"
    else:   # each period's law with the integral state that period read (if any)
        held = () if run.integral_samples is None else (run.integral_samples[usable],)
        expected = evaluate(d.controller, t_j[usable], seen[:, :2 * n], seen[:, 2 * n:4 * n],
                            seen[:, 4 * n:5 * n], seen[:, 5 * n:], *held)[0]
        if held:
            state = "; with the integral state each period recorded"
    got = U_j[usable]
    err = float((np.abs(expected - got) / (1.0 + np.abs(got))).max()) if got.size else 0.0
    return Check("sensing-replay", err <= REPLAY_TOL, err, REPLAY_TOL,
                 f"{int(usable.sum())} periods: the command against the controller on the "
                 f"declared measurement (the true outputs {delay} period(s) before, the seeded "
                 f"noise, the quantum){state}, the largest relative difference")


def declared_measurements(run: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """(usable, seen): which periods of a sampled run can be replayed (their period start and
    the one their measurement was taken at were recorded) and, for those, the measurement the
    controller saw by the declared sensing (6n a row: the true outputs ``delay`` periods
    before, that period's seeded noise, the quantum; the measured rates, not an estimate)."""
    from ..simulation.sampled import noise_table

    sensing = run.design.simulation.sensing
    n, T, t_j = run.design.n_robots, run.loop.period, run.t_samples
    idx = np.searchsorted(run.t, t_j - 1e-12 * T)
    keep = (idx < len(run.t)) & (np.abs(run.t[np.minimum(idx, len(run.t) - 1)] - t_j)
                                 <= 1e-9 * T)
    y = np.hstack([run.X, run.Xdot, run.theta, run.thetadot])[np.minimum(idx, len(run.t) - 1)]
    noise = noise_table(sensing, n, len(t_j))
    if noise is not None:
        y = y + noise
    if sensing.position_quantum:
        q = sensing.position_quantum
        y[:, :2 * n] = np.floor(y[:, :2 * n] / q + 0.5) * q
    late = np.maximum(np.arange(len(t_j)) - sensing.delay, 0)
    # the delay line starts full of the first measurement (petal.simulation.sampled)
    usable = keep[late] & keep
    return usable, y[late][usable]


def _estimated_seen(design, T: float, seen: np.ndarray, usable: np.ndarray, recorded):
    """``seen`` with Ẋ, θ̇ replaced by the declared estimator's velocities, the estimator
    (:func:`petal.law.differentiator.sensing_estimator`) stepped from its start on the
    positions and headings seen, when every period's were recorded (one ``mapaccum``: the
    loop's arithmetic, so that a loop that loses, resets or mis-feeds the estimator shows);
    else the run's own estimates."""
    n = design.n_robots
    sensing = design.simulation.sensing
    if usable.all():
        velocity = replayed_estimator(design, T, seen)[2]
        note = "replayed from the estimator's start"
    else:
        velocity, note = recorded[usable[:len(recorded)]], "as recorded"
    out = seen.copy()
    out[:, 2 * n:4 * n], out[:, 5 * n:] = velocity[:, :2 * n], velocity[:, 2 * n:]
    return out, f"; the {sensing.velocities} velocities {note}"


def replayed_estimator(design, T: float, seen: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The declared estimator (:func:`petal.law.differentiator.sensing_estimator`) stepped from
    its start on the positions and headings of ``seen`` (rows of 6n, every period's), in one
    ``mapaccum``: (its start, its state after each step, the velocities of each step, the
    poses p [X (2n), θ (n)] it stepped on)."""
    from ..law.differentiator import initial_state, sensing_estimator

    n, sensing = design.n_robots, design.simulation.sensing
    p = np.hstack([seen[:, :2 * n], seen[:, 4 * n:5 * n]])
    start = initial_state(sensing.velocities, p[0])
    after, velocity = sensing_estimator(sensing, n, T).mapaccum("estimates", len(p))(start, p.T)
    return start, np.array(after).T, np.array(velocity).T, p


def _replayed_twisting(design, t_j: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """U_j of a super-twisting controller called on ``seen`` (rows of 6n) at ``t_j`` in order,
    its integral state carried from call to call from 0 (one ``mapaccum``)."""
    n = design.n_robots
    law = design.controller
    v, t, y = ca.MX.sym("v", 2 * n), ca.MX.sym("t"), ca.MX.sym("y", 6 * n)
    U, v_next = law(t, y[:2 * n], y[2 * n:4 * n], y[4 * n:5 * n], y[5 * n:], v)
    step = ca.Function("replay", [v, t, y], [v_next, U])
    out = step.mapaccum("replays", len(t_j))(np.zeros(2 * n), t_j[None, :], seen.T)
    return np.array(out[1]).T
