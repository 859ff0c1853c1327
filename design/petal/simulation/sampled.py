"""Sampled-data closed loop: the controller as a firmware runs it (docs/verification.md).

With ``simulation.control_period`` T > 0 (m = T/dt RK4 steps per period, t_j = j·m·dt)::

    y_j = [q(X + n_X), Ẋ + n_Ẋ, θ + n_θ, θ̇ + n_θ̇](x(t_j))        measurement of period j
    U_j = controller(t_j, y_max(j−d, 0))                           d = sensing.delay
    x   ← m RK4 steps of ẋ = f(x, sat(U_j)),  U_j held (zero-order hold)

With ``sensing.velocities`` = "differentiator" or "difference" the controller reads, in
place of the measured Ẋ + n_Ẋ and θ̇ + n_θ̇, the estimate of :mod:`petal.law.differentiator`
stepped on the positions and headings of y_max(j−d, 0) (its state carried in the loop's
state on CasADi's side, the generated ``<prefix>_differentiator_step`` on C's), recorded as
the result's ``velocity_estimates``.

n are Gaussian errors (``[simulation.sensing]``, one row of 6n per period, drawn up front from
its seed so both backends see the same ones), q(v) = δq·⌊v/δq + ½⌋ the optional position
quantum. The controller sees y; verify judges the plant's true state. Both backends run the
same arithmetic: the CasADi one as one MX function per period mapped over chunks of periods
(``mapaccum``), the C one in ``runtime/``'s ``petal_simulate_sampled``.

A run *diverges* when a recorded state is non-finite or exceeds :data:`DIVERGENCE_LIMIT` in
magnitude (m, m/s, rad, rad/s): it then ends at the last good sample and the result says when.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..codegen.host import build
from ..design import Design, SensingSpec, period_steps
from ..errors import DesignError
from ..law.derive import loop_controller
from ..law.differentiator import initial_state, sensing_estimator, state_size
from ..model.plant import Plant, build_plant
from ..progress import Progress
from .result import FIELDS, SimulationResult, first_bad_row, sliding_surfaces
from .rk4 import rk4_update

if TYPE_CHECKING:
    from .loop import Sampled

CHUNK_STEPS = 2000


def noise_table(sensing: SensingSpec, n: int, n_periods: int) -> np.ndarray | None:
    """Measurement errors, one row [n_X (2n), n_Ẋ (2n), n_θ (n), n_θ̇ (n)] per period (None
    without noise); drawn from ``sensing.seed`` for the whole run at once."""
    scales = np.concatenate([np.full(2 * n, sensing.position_noise),
                             np.full(2 * n, sensing.rate_noise),
                             np.full(n, sensing.heading_noise), np.full(n, sensing.rate_noise)])
    if not scales.any():
        return None
    rng = np.random.default_rng(sensing.seed)
    return rng.standard_normal((n_periods, 6 * n)) * scales


def measurement(plant: Plant, sensing: SensingSpec, noisy: bool) -> ca.Function:
    """measure(x, noise) -> y (6n): the corrupted outputs the controller sees."""
    n = len(plant.robots)
    x, noise = ca.SX.sym("x", plant.n_states), ca.SX.sym("noise", 6 * n)
    y = ca.vertcat(*plant.output(x))
    if noisy:
        y = y + noise
    q = sensing.position_quantum
    if q:
        y = ca.vertcat(ca.floor(y[:2 * n] / q + 0.5) * q, y[2 * n:])
    return ca.Function("measure", [x, noise], [y], ["x", "noise"], ["y"])


def held_rk4(plant: Plant, dt: float) -> ca.Function:
    """step(x, U) -> x⁺: one RK4 step of the plant alone with U held (the C stepper's order)."""
    x, U = ca.MX.sym("x", plant.n_states), ca.MX.sym("U", 2 * len(plant.robots))
    return ca.Function("rk4_held", [x, U], [held_rk4_update(plant, x, U, dt)])


def held_rk4_of_length(plant: Plant) -> ca.Function:
    """step(x, U, h) -> x⁺: :func:`held_rk4` with the step's length an input (the onboard
    team's steps between asynchronous instants, :mod:`.onboard`)."""
    x, U, h = (ca.MX.sym("x", plant.n_states), ca.MX.sym("U", 2 * len(plant.robots)),
               ca.MX.sym("h"))
    return ca.Function("rk4_held_h", [x, U, h], [held_rk4_update(plant, x, U, h)])


def held_rk4_update(plant: Plant, x, U, h):
    """x⁺ of one RK4 step of length ``h`` (a number or a symbol) with U held."""
    return rk4_update(lambda xs, _: plant.rhs(xs, U), x, 0.0, h, plant.rhs(x, U))


def period_function(controller: ca.Function, plant: Plant, dt: float, m: int,
                    sensing: SensingSpec, noisy: bool) -> ca.Function:
    """period(xa, t_j, noise_j) -> (xa⁺, X, Xdot, theta, thetadot, U_j, v_j[, velocity_j]) for
    one control period (v_j the integral state the controller read, empty for a stateless law;
    velocity_j the estimated [Ẋ̂, θ̇̂] it read, when estimated).

    xa = [x; the d measurements still in the delay line, oldest first; a super-twisting
    controller's integral state v (2n, :data:`petal.law.derive.INTEGRAL_NAME`), which it reads
    and replaces every period; the velocity estimator's state (3n or 6n)]; the records are the
    true outputs at the m step starts (2n × m, …); U_j is the held torque."""
    n, ns, d = len(plant.robots), plant.n_states, sensing.delay
    ny = 6 * n
    nv = controller_state_size(controller)
    ne = estimator_size(sensing, n)
    xa, t, noise = (ca.MX.sym("xa", ns + d * ny + nv + ne), ca.MX.sym("t"),
                    ca.MX.sym("noise", ny))
    x = xa[:ns]
    y = measurement(plant, sensing, noisy)(x, noise)
    seen = xa[ns:ns + ny] if d else y
    args = [t, seen[:2 * n], seen[2 * n:4 * n], seen[4 * n:5 * n], seen[5 * n:]]
    if ne:   # the velocities estimated from the positions seen (petal.law.differentiator)
        estimate, velocity = _estimated(sensing, n, m * dt, xa[-ne:], seen)
        args[2], args[4] = velocity[:2 * n], velocity[2 * n:]
    if nv:
        U, v_next = controller(*args, xa[ns + d * ny:ns + d * ny + nv])
    else:
        U, v_next = controller(*args), ca.MX(0, 1)
    states = held_rk4(plant, dt).mapaccum("held", m)(x, ca.repmat(U, 1, m))
    starts = ca.horzcat(x, states[:, :m - 1]) if m > 1 else x
    outs = plant.output.map(m)(starts)
    line = ca.vertcat(xa[ns + ny:ns + d * ny], y) if d else ca.MX(0, 1)
    v = xa[ns + d * ny:ns + d * ny + nv] if nv else ca.MX(0, 1)
    # estimated: the estimator's next state in xa, and the velocities the controller read
    xa_next = ca.vertcat(states[:, m - 1], line, v_next, *([estimate] if ne else []))
    return ca.Function("period", [xa, t, noise],
                       [xa_next, *outs, U, v, *([velocity] if ne else [])],
                       ["xa", "t", "noise"],
                       ["xa_next", *FIELDS, "U", "v", *(["velocity"] if ne else [])])


def estimator_size(sensing: SensingSpec, n: int) -> int:
    """Reals of the velocity estimator's state in the loop's state (0 when measured)."""
    return state_size(sensing.velocities, n) if sensing.estimated else 0


def _estimated(sensing: SensingSpec, n: int, T: float, state, seen):
    """(state_next, [Ẋ̂, θ̇̂]) of the design's estimator on the positions and headings seen."""
    p = ca.vertcat(seen[:2 * n], seen[4 * n:5 * n])
    return sensing_estimator(sensing, n, T)(state, p)


def estimator_start(sensing: SensingSpec, n: int, y0: np.ndarray) -> np.ndarray:
    """The estimator's state before period 0 from the first measurement y0 (6n)."""
    if not sensing.estimated:
        return np.zeros(0)
    return initial_state(sensing.velocities, np.concatenate([y0[:2 * n], y0[4 * n:5 * n]]))


def controller_state_size(controller: ca.Function) -> int:
    """The size of the state a controller carries from period to period: 0 for the stateless
    laws (U of the five inputs), 2n for super-twisting's integral v (a sixth input)."""
    return controller.size1_in(5) if controller.n_in() > 5 else 0


class _Chunks:
    """Chunks of whole periods; records every ``every``-th RK4 step (counted from t = 0)."""

    def __init__(self, m: int, n_periods: int, every: int):
        self.m, self.n_periods, self.every = m, n_periods, every
        self.per_chunk = max(1, CHUNK_STEPS // m)

    def chunks(self):
        j = 0
        while j < self.n_periods:
            count = min(self.per_chunk, self.n_periods - j)
            yield j, count, (-j * self.m) % self.every
            j += count


def _run_casadi(design, plant, x, dt, m, periods, noise, bar):
    sensing = design.simulation.sensing
    period = period_function(loop_controller(design), plant, dt, m, sensing, noise is not None)
    ny = 6 * design.n_robots
    zeros = np.zeros((periods.n_periods, ny)) if noise is None else noise
    y0 = np.array(measurement(plant, sensing, noise is not None)(x, zeros[0])).ravel()
    # the integral state starts at 0 (docs/c-abi.md: the caller zeroes it before the first call)
    xa = np.concatenate([x, np.tile(y0, sensing.delay),
                         np.zeros(controller_state_size(loop_controller(design))),
                         estimator_start(sensing, design.n_robots, y0)])
    fns: dict[int, ca.Function] = {}
    chunks, samples, integrals, estimates = [], [], [], []
    for j, count, phase in periods.chunks():
        if count not in fns:
            fns[count] = period.mapaccum("periods", count)
        t = dt * (np.arange(j, j + count) * m).astype(float)
        out = fns[count](xa, t[None, :], zeros[j:j + count].T)
        xa = np.array(out[0])[:, -1]
        keep = np.arange(phase, count * m, periods.every)
        rec = {k: np.array(v).T[keep] for k, v in zip(FIELDS, out[1:5], strict=True)}
        U = np.array(out[5]).T
        rec["U"] = np.repeat(U, m, axis=0)[keep]
        chunks.append(rec)
        samples.append(U)
        integrals.append(np.array(out[6]).T.reshape(count, -1) if len(out) > 6
                         else np.zeros((count, 0)))
        if len(out) > 7:
            estimates.append(np.array(out[7]).T)
        bar.update((j + count) * m * dt)
        if first_bad_row(rec) is not None or not np.all(np.isfinite(U)):
            break
    return (chunks, samples, integrals, xa[:plant.n_states],
            np.concatenate(estimates) if estimates else None)


def _run_c(design, plant, x, dt, m, periods, noise, bar):
    lib = build(design, plant_robots=plant.robots, state=plant.state)
    sensing = design.simulation.sensing
    if lib.stateful or sensing.estimated:
        run = lib.stateful_runner(dt, m, sensing.delay, sensing.position_quantum or 0.0, noise,
                                  sensing.velocities)
    else:
        run = lib.sampled_runner(dt, m, sensing.delay, sensing.position_quantum or 0.0, noise)
    x = lib.full_state(x)
    chunks, samples = [], []
    for j, count, phase in periods.chunks():
        rec, U, stopped = run.periods(x, j, count, periods.every, phase)
        chunks.append(rec)
        samples.append(U)
        bar.update((j + count) * m * dt)
        if stopped or first_bad_row(rec) is not None:
            break
    integrals = [np.array(run.integrals).reshape(-1, 2 * design.n_robots)] if lib.stateful else [
        np.zeros((len(U), 0)) for U in samples]
    estimates = (np.array(run.estimates).reshape(-1, 3 * design.n_robots)
                 if sensing.estimated else None)
    return chunks, samples, integrals, lib.plant_state(x), estimates


def compiled_final_state(design: Design, x0: np.ndarray, n_periods: int) -> np.ndarray:
    """x after ``n_periods`` of the host C sampled loop from ``x0`` (delay and quantum as the
    design, no noise): the reference of the firmware's closed-loop check."""
    spec = design.simulation
    m = period_steps(spec.control_period, spec.dt)
    plant = build_plant(design.robots, spec.state, design.torque_limits, design.actuation)
    x = _run_c(design, plant, np.asarray(x0, float), spec.dt, m, _Chunks(m, n_periods, m),
               None, Progress(1.0, "", False))[3]
    return x


def run_sampled(design: Design, plant: Plant, x: np.ndarray, loop: Sampled, *,
                t_final: float, record_every: int, backend: str, robots: tuple,
                progress: bool) -> SimulationResult:
    """The sampled-data loop of ``design`` (module doc) from the plant state ``x``
    (:func:`petal.simulation.simulate` calls it).

    Runs ⌊t_final/T⌋ whole periods; the result's ``U`` is the held (commanded) torque at every
    record, ``U_samples`` the torque of every period at ``t_samples``."""
    dt, m = loop.dt, loop.steps
    n_periods = max(1, int(t_final / loop.period + 1e-9))
    chunks_of = _Chunks(m, n_periods, record_every)
    noise = noise_table(design.simulation.sensing, design.n_robots, n_periods)
    bar = Progress(n_periods * m * dt, f"simulate {design.name}", progress)
    started = time.perf_counter()
    runner = {"casadi": _run_casadi, "c": _run_c}.get(backend)
    if runner is None:
        raise DesignError(f"backend: {backend!r} is not casadi or c")
    chunks, samples, integrals, x, estimates = runner(design, plant, x, dt, m, chunks_of,
                                                      noise, bar)
    wall = time.perf_counter() - started
    rec = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    final = [np.array(v).ravel() for v in plant.output(x)]
    V = np.concatenate(integrals)
    result = sampled_result(design, rec, np.concatenate(samples), final, x, loop=loop,
                            n_periods=n_periods, record_every=record_every,
                            state=plant.state, backend=backend, robots=robots,
                            wall=wall, rates=plant.rates, integrals=V if V.shape[1] else None)
    if estimates is not None:   # the controller's velocities, a row per period it ran (cut with U)
        result.velocity_estimates = estimates[:len(result.U_samples)]
    return result


def sampled_result(design: Design, rec: dict, U_samples: np.ndarray, final: list, x, *,
                   loop: Sampled, n_periods: int, record_every: int, state: str,
                   backend: str, robots: tuple, wall: float, rates=None,
                   integrals: np.ndarray | None = None, times: np.ndarray | None = None,
                   t_samples: np.ndarray | None = None, t_end: float | None = None,
                   stopped_at: float | None = None) -> SimulationResult:
    """The :class:`SimulationResult` of a sampled loop's records ``rec`` (the true outputs at
    every ``record_every``-th step start, the held U) and torques ``U_samples`` (one row per
    period): cut where it diverged, else closed by the final sample (the outputs ``final`` at
    n_periods·m·dt, U held), with the surfaces at every sample; ``x`` the final state;
    ``loop`` the sampled loop that made them; ``rates`` a kinematic plant's
    (:attr:`petal.model.plant.Plant.rates`: Ẋ and θ̇ of the records from the held command);
    ``integrals`` a super-twisting law's v_j of every period (cut with ``U_samples``).
    A loop whose records and samples are not on the grid of dt and T (the onboard team's
    asynchronous clocks, :mod:`.onboard`) gives their ``times`` and ``t_samples``, the run's
    end ``t_end`` and where it stopped short (``stopped_at``); ``n_periods`` is then its count
    of samples."""
    dt, m = loop.dt, loop.steps
    if times is None:
        times = dt * (np.arange(len(rec["X"])) * record_every).astype(float)
    if t_samples is None:
        t_samples = dt * (np.arange(len(U_samples)) * m).astype(float)
    t_end = n_periods * m * dt if t_end is None else t_end
    diverged = _divergence_time(rec, times, U_samples, t_samples, n_periods, m * dt)
    if stopped_at is not None:
        diverged = stopped_at if diverged is None else min(diverged, stopped_at)
    if diverged is not None:   # keep what came before it (the initial state is finite)
        rec = {k: v[:max(1, int(np.searchsorted(times, diverged)))] for k, v in rec.items()}
        times = times[:len(rec["X"])]
        keep = max(1, int(np.searchsorted(t_samples, diverged)))
        U_samples, t_samples = U_samples[:keep], t_samples[:keep]
        integrals = None if integrals is None else integrals[:keep]
    else:   # the final sample, so that records span [0, t_final]
        for key, last in {**dict(zip(FIELDS, final, strict=True)), "U": U_samples[-1]}.items():
            rec[key] = np.vstack([rec[key], last[None, :]])
        times = np.concatenate([times, [t_end]])
    if rates is not None:
        rec["Xdot"], rec["thetadot"] = rates(rec["theta"], rec["U"])
    e, edot, s, fpot, fpot_dot = sliding_surfaces(design, times, rec["X"], rec["Xdot"])
    return SimulationResult(design, times, rec["X"], rec["Xdot"], rec["theta"], rec["thetadot"],
                            rec["U"], e, edot, s, x, dt, state, backend, robots, wall,
                            potential=fpot, potential_rate=fpot_dot, loop=loop,
                            t_samples=t_samples, U_samples=U_samples,
                            torque_limits=design.torque_limits, diverged_at=diverged,
                            integral_samples=integrals)


def _divergence_time(rec, times, U_samples, t_samples, n_periods, period) -> float | None:
    """The first time a record is bad (:func:`first_bad_row`), a control sample non-finite,
    or the run stopped short (the C controller refused a non-finite measurement)."""
    found = []
    bad = first_bad_row(rec)
    if bad is not None:
        found.append(float(times[bad]))
    nonfinite = np.nonzero(~np.all(np.isfinite(U_samples), axis=1))[0]
    if nonfinite.size:
        found.append(float(t_samples[nonfinite[0]]))
    if len(U_samples) < n_periods:
        found.append(len(U_samples) * period)
    return min(found) if found else None

