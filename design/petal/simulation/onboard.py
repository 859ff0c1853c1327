"""The closed loop of the onboard team over a network model (docs/c-abi.md, "One controller
per robot" and "The onboard team in closed loop"; issue 28 items 3 and 5).

Every robot runs its own compiled step (:mod:`petal.codegen.onboard_c`, a host build) at its
own sampling instants t_ij = o_i + j T (1 + ρ_i 1e-6) (:mod:`petal.design.network`; o = ρ = 0:
every robot at t_j = j T), on its own measurement and its inbox; each robot's command is held
until its next instant, and the plant integrates the held commands with RK4 between the union
of all robots' instants (steps of at most ``simulation.dt``: m = T/dt steps of dt per period
when the clocks are synchronous, the loop of :mod:`.sampled` with the team's law replaced by n
onboard steps). The network (:class:`Network`), seeded:

* each robot broadcasts its message (stamp t_ij, its point's position and velocity) every
  1/``rate`` s of its own clock (j T), at its first instant on or after each multiple of
  1/rate (at every instant without a ``rate``);
* each receiver r misses each message with probability ``loss`` (its own with a list),
  independently;
* a message that is not missed arrives ``delay`` + U(0, ``jitter``) s after its stamp and is
  in the receiver's inbox from the first instant of the team on or after its arrival;
* the steps extrapolate by velocity × age up to ``max_age`` and apply the safe policy beyond.

The stamps and the steps' t are the team's common time (the clocks differ in when they tick,
not in what they read: a time-synchronised team); a clock's reading error is not modelled.

``Network()`` is the ideal network: rate = the control rate, no delay, no loss, synchronous
clocks; every robot then acts on every teammate's message of the same instant, which is the
central controller's information. :class:`Networked` (:mod:`.loop`) runs this loop wherever a
design has ``[network]``; :class:`Faults` are the seeded faults its tests show failing.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..codegen.numpy_eval import evaluate
from ..codegen.onboard_c import SAFE_POLICY
from ..design import Design
from ..design.network import NetworkSettings
from ..errors import DesignError
from ..native import abi
from ..progress import Phase
from .initial import initial_state
from .onboard_team import OnboardTeam
from .result import DIVERGENCE_LIMIT, FIELDS, SimulationResult
from .sampled import held_rk4, held_rk4_of_length
from .wheel_loop import verified_plant

Network = NetworkSettings
"""The network of the module doc (the ``[network]`` section's values)."""


@dataclass(frozen=True, eq=False)
class OnboardRun:
    """A run of the onboard team: per period t_j (P,), the measurement X, Ẋ, θ, θ̇ it acted
    on, the commands U (P, 2n), the steps' return codes (P, n) and the formation error
    max_k |Z_k − Z_kd| over the shape vectors (P,); per robot (0-based here, robot i + 1) the
    mean and largest age of the information it acted on (the oldest teammate's t_j − stamp,
    over the periods it had heard every teammate) and the periods it applied the safe
    policy."""

    t: np.ndarray
    X: np.ndarray
    Xdot: np.ndarray
    theta: np.ndarray
    thetadot: np.ndarray
    U: np.ndarray
    codes: np.ndarray
    formation_error: np.ndarray
    age_mean: np.ndarray
    age_max: np.ndarray
    safe_policy_periods: np.ndarray
    diverged_at: float | None = None   # t_j of a step that met a non-finite value (run ends)


@dataclass(frozen=True)
class Faults:
    """Seeded faults of the onboard loop (tests only; each makes a figure of the network's
    report or a check differ): ``ignore_age`` — every robot treats its latest message of each
    teammate as fresh (the harness re-stamps it at every step: no extrapolation, never the safe
    policy); ``drop_velocity`` — the messages arrive without the velocity (zeros);
    ``synchronous_clocks`` — the clock offsets and drifts are ignored."""

    ignore_age: bool = False
    drop_velocity: bool = False
    synchronous_clocks: bool = False


@dataclass(frozen=True, eq=False)
class TeamRun:
    """One run of the loop of the module doc: at every event (an instant some robot steps,
    E of them) the team's measurement, the held commands after it and the codes (robots that
    did not step keep their last); the plant's records (every ``record_every``-th RK4 step
    start, the held U) and the final state; per robot its ages (the oldest teammate's
    t − stamp at each of its steps, nan before it heard every teammate) and safe-policy
    steps."""

    events: np.ndarray
    measured: dict
    U: np.ndarray
    codes: np.ndarray
    records: dict
    record_times: np.ndarray
    x_final: np.ndarray
    t_end: float
    ages: list
    safe_policy_periods: np.ndarray
    stopped_at: float | None
    synchronous: bool
    steps: int   # RK4 steps integrated

    def age_figures(self) -> tuple[np.ndarray, np.ndarray]:
        """Per robot the mean and the largest age over its steps that had heard every teammate
        (nan: never)."""
        if len({len(a) for a in self.ages}) == 1:   # every robot stepped at every event
            ages = np.column_stack(self.ages) if self.ages[0].size else np.zeros((0, len(
                self.ages)))
            heard = np.isfinite(ages)
            with np.errstate(invalid="ignore"):
                mean = np.where(heard, ages, 0).sum(axis=0) / heard.sum(axis=0)
        else:
            mean = np.array([float(a[np.isfinite(a)].mean()) if np.isfinite(a).any()
                             else np.nan for a in self.ages])
        largest = np.array([float(a[np.isfinite(a)].max()) if np.isfinite(a).any() else np.nan
                            for a in self.ages])
        return mean, largest


def period_count(design: Design, t_final: float | None) -> int:
    """⌊t_final / T⌋ whole periods of the design's control period."""
    t_final = design.simulation.t_final if t_final is None else t_final
    return int(math.floor(t_final / design.simulation.control_period + 1e-9))


def sampling_instants(network: Network, n: int, T: float, t_end: float) -> list[np.ndarray]:
    """Per robot its instants o_i + j T (1 + ρ_i 1e-6) before ``t_end`` (module doc)."""
    offsets, drifts = network.offsets(n, T), network.drifts(n)
    out = []
    for o, rho in zip(offsets, drifts, strict=True):
        period = T * (1 + rho * 1e-6)
        count = int(math.floor((t_end - 1e-9 * T - o) / period)) + 1
        j = np.arange(max(count, 0))
        t = o + j * period
        out.append(t[t < t_end - 1e-9 * T])
    return out


def check_networked(design: Design) -> None:
    """Refuse, in one line, a design whose run the onboard loop cannot make."""
    if design.simulation.control_period <= 0:
        raise DesignError("simulation.control_period: the onboard team steps once per period; "
                          "set a period > 0")
    if design.actuation.wheel_loop is not None:
        raise DesignError("robot.wheel_loop: the onboard run holds each robot's command on the "
                          "ideal wheels; a PI wheel loop under [network] is not built yet")
    if design.simulation.sensing.active:
        raise DesignError("simulation.sensing: the onboard run measures each robot exactly; "
                          "sensing errors and delays under [network] are not modelled yet")
    if design.verify.plant != "lagrangian":
        raise DesignError(f"verify.plant = {design.verify.plant!r}: the engine's loop runs "
                          "the central controller; [network] runs on Petal's plant only")


def run_team(design: Design, plant, x: np.ndarray, network: Network, *,
             t_final: float | None = None, record_every: int = 1,
             faults: Faults = Faults(), dt: float | None = None) -> TeamRun:
    """The loop of the module doc on ``plant`` from its state ``x`` over ``network`` (RK4
    steps of at most ``dt``, default ``simulation.dt``)."""
    check_networked(design)
    T, n = design.simulation.control_period, design.n_robots
    dt = design.simulation.dt if dt is None else dt
    network = network.checked(n, T)
    if faults.synchronous_clocks:
        network = replace(network, clock_offset=0.0, clock_drift=0.0)
    m = max(int(round(T / dt)), 1)
    t_end = period_count(design, t_final) * T
    instants = sampling_instants(network, n, T, t_end)
    synchronous = network.synchronous
    if synchronous:
        events = np.arange(period_count(design, t_final)) * T
        who = [np.arange(n)] * len(events)
    else:
        stamp = np.concatenate(instants)
        robot = np.concatenate([np.full(len(v), i) for i, v in enumerate(instants)])
        order = np.lexsort((robot, stamp))
        events, first = np.unique(stamp[order], return_index=True)
        who = np.split(robot[order], first[1:])
    team = OnboardTeam(design, network.max_age)
    output = plant.output
    integrate = _Integrator(plant, dt, m, synchronous)
    rng = np.random.default_rng(network.seed)
    loss = network.losses(n)
    send_every = None if network.rate is None else 1.0 / network.rate
    own = [0] * n                            # robot i's instants so far (its clock reads j T)
    sent = np.zeros(n, int)                  # messages robot i has broadcast (k/rate is next)
    stamps = np.full((n, n), -np.inf)        # latest stamp robot i holds of robot j
    latest: dict = {}                        # (receiver, sender): the latest message (faults)
    in_flight: list = []                     # (arrival, order, receiver, sender, message)
    count = itertools.count()
    U, codes = np.zeros(2 * n), np.zeros(n, int)
    ages: list[list[float]] = [[] for _ in range(n)]
    rows = {key: [] for key in ("X", "Xdot", "theta", "thetadot", "U", "codes")}
    rec: list[np.ndarray] = []
    rec_U: list[np.ndarray] = []
    rec_t: list[float] = []
    steps, stopped = 0, None

    def integrate_held(x: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """The plant from t0 to t1 with U held, every record_every-th RK4 step start kept."""
        nonlocal steps
        x, states, times = integrate(x, U, t0, t1, steps)
        keep = [k for k in range(len(times)) if (steps + k) % record_every == 0]
        rec.extend(states[k] for k in keep)
        rec_t.extend(times[k] for k in keep)
        rec_U.extend(U.copy() for _ in keep)
        steps += len(times)
        return x

    if len(events) and events[0] > 0:   # before any robot's first instant: no command yet
        x = integrate_held(x, 0.0, float(events[0]))
    for e, t in enumerate(events):
        X, Xdot, theta, thetadot = (np.array(v, float).ravel() for v in output(x))
        for i in who[e]:
            clock = own[i] * T
            own[i] += 1
            if send_every is not None:
                if clock + 1e-9 * T < sent[i] * send_every:
                    continue
                sent[i] = math.floor((clock + 1e-9 * T) / send_every) + 1
            msg = team.message(int(i), t, X, Xdot)
            if faults.drop_velocity:
                msg[3:5] = 0.0
            for r in range(n):
                if r == i or rng.random() < loss[r]:
                    continue
                late = network.delay + (rng.random() * network.jitter if network.jitter
                                        else 0.0)
                heapq.heappush(in_flight, (t + late, next(count), r, int(i), msg))
        while in_flight and in_flight[0][0] <= t + 1e-9 * T:
            _, _, r, i, msg = heapq.heappop(in_flight)
            if team.receive(r, i, msg) == abi.OK:
                stamps[r, i] = max(stamps[r, i], msg[0])
                latest[r, i] = msg
        for i in who[e]:
            if faults.ignore_age:   # the latest of every teammate handed over as of now
                for (r, j), msg in latest.items():
                    if r == i:
                        team.receive(int(i), j, np.concatenate([[t], msg[1:]]))
            codes[i] = team.step(int(i), t, X, Xdot, theta, thetadot, U)
            held = np.delete(t - stamps[i], i)
            ages[i].append(float(held.max()) if np.isfinite(held).all() else np.nan)
        if not np.isin(codes, (abi.OK, SAFE_POLICY)).all():   # diverged: the run ends here
            stopped = float(t)
            break
        for key, value in (("X", X), ("Xdot", Xdot), ("theta", theta), ("thetadot", thetadot),
                           ("U", U.copy()), ("codes", codes.copy())):
            rows[key].append(value)
        end = events[e + 1] if e + 1 < len(events) else t_end
        x = integrate_held(x, float(t), float(end))
        if not (np.all(np.isfinite(x)) and np.abs(x).max() <= DIVERGENCE_LIMIT):
            break
    outs = (evaluate(output, np.array(rec)) if rec else
            [np.zeros((0, 2 * n)), np.zeros((0, 2 * n)), np.zeros((0, n)), np.zeros((0, n))])
    records = dict(zip(FIELDS, outs, strict=True))
    records["U"] = np.array(rec_U).reshape(-1, 2 * n)
    measured = {k: np.array(rows[k]).reshape(len(rows["X"]), -1) for k in FIELDS}
    return TeamRun(events[:len(rows["X"])], measured, np.array(rows["U"]).reshape(-1, 2 * n),
                   np.array(rows["codes"]).reshape(-1, n), records,
                   np.array(rec_t), x, t_end, [np.array(a) for a in ages],
                   _safe_counts(rows["codes"], who, n), stopped, synchronous, steps)


def _safe_counts(codes: list, who: list, n: int) -> np.ndarray:
    """Per robot the steps it returned the safe policy at (its own steps only)."""
    out = np.zeros(n, int)
    for e, row in enumerate(codes):
        for i in who[e]:
            out[i] += int(row[i] == SAFE_POLICY)
    return out


class _Integrator:
    """The plant from one event to the next with the held commands: m RK4 steps of dt over a
    whole period (synchronous clocks, :func:`.sampled.held_rk4`), else ⌈L/dt⌉ equal steps of
    the interval L (each at most dt)."""

    def __init__(self, plant, dt: float, m: int, synchronous: bool):
        self.plant, self.dt, self.m, self.synchronous = plant, dt, m, synchronous
        self._held = held_rk4(plant, dt)
        self._period = self._held.mapaccum("held", m)
        self._free: dict[int, ca.Function] = {}
        self._step_h = held_rk4_of_length(plant)

    def __call__(self, x, U, t0: float, t1: float, done: int):
        """(x at t1, the states at the step starts, their times)."""
        length = t1 - t0
        if abs(length - self.m * self.dt) <= 1e-9 * self.dt:   # one whole period of dt steps
            k, h = self.m, self.dt
            states = np.array(self._period(x, ca.repmat(ca.DM(U), 1, k)))
            times = [self.dt * (done + i) if self.synchronous else t0 + i * h
                     for i in range(k)]
        else:
            k = max(1, int(math.ceil(length / self.dt - 1e-9)))
            h = length / k
            if k not in self._free:
                self._free[k] = self._step_h.mapaccum("held_h", k)
            states = np.array(self._free[k](x, ca.repmat(ca.DM(U), 1, k),
                                            ca.DM.ones(1, k) * h))
            times = [t0 + i * h for i in range(k)]
        starts = np.column_stack([np.asarray(x, float).reshape(-1, 1), states[:, :k - 1]])
        return states[:, k - 1].copy(), list(starts.T), times


FAULTS = Faults()
"""The faults :func:`run_networked` injects (none; a test replaces it to seed one)."""


def run_networked(design: Design, plant, x: np.ndarray, loop, *, t_final: float,
                  record_every: int, robots: tuple, progress: bool) -> SimulationResult:
    """The :class:`SimulationResult` of the onboard team (:class:`.loop.Networked`, which
    :func:`petal.simulation.simulate` runs for a design with ``[network]``): the records and
    the samples (t_j the events, U_j the held commands after each) as the sampled loop gives
    them, and in ``meta["network"]`` the figures of the network's report
    (:func:`.network_report.network_report`): per robot the ages and safe-policy periods, the
    events, and the start and plant the ideal network is compared from."""
    import time

    from .sampled import sampled_result

    started = time.perf_counter()
    x0 = np.asarray(x, float).copy()
    with Phase(f"simulate {design.name}: the onboard team over [network]", progress):
        run = run_team(design, plant, x, loop.network, t_final=t_final,
                       record_every=record_every, faults=FAULTS, dt=loop.dt)
    final = [np.array(v).ravel() for v in plant.output(run.x_final)]
    mean, largest = run.age_figures()
    result = sampled_result(design, dict(run.records), run.U if len(run.U) else
                            np.zeros((1, 2 * design.n_robots)), final, run.x_final,
                            loop=loop, n_periods=len(run.events),
                            record_every=record_every, state=plant.state, backend="c",
                            robots=robots, wall=time.perf_counter() - started,
                            rates=plant.rates, times=run.record_times,
                            t_samples=run.events[:max(len(run.U), 1)], t_end=run.t_end,
                            stopped_at=run.stopped_at)
    result.meta["network"] = {"age_mean": mean, "age_max": largest,
                              "safe_policy_periods": run.safe_policy_periods,
                              "events": len(run.events), "x0": x0, "t_final": t_final,
                              "record_every": record_every, "synchronous": run.synchronous}
    return result


def simulate_onboard(design: Design, network: Network | None = None,
                     t_final: float | None = None, faults: Faults = Faults()) -> OnboardRun:
    """The closed loop of the onboard team over ``network`` (default ideal) from the design's
    initial state; ``simulation.control_period`` must be > 0 (every robot steps once per T)."""
    network = network or Network()
    run = run_team(design, verified_plant(design), initial_state(design), network,
                   t_final=t_final, faults=faults)
    mean, largest = run.age_figures()
    P = len(run.events)
    return OnboardRun(run.events, run.measured["X"], run.measured["Xdot"],
                      run.measured["theta"], run.measured["thetadot"], run.U, run.codes,
                      formation_error=shape_error(design, run.measured["X"]),
                      age_mean=mean, age_max=largest,
                      safe_policy_periods=run.safe_policy_periods,
                      diverged_at=run.stopped_at) if P else _empty(design)


def shape_error(design: Design, X: np.ndarray) -> np.ndarray:
    """max_k |Z_k − Z_kd| over the shape vectors at every row of X (the network's formation
    error; z_c, the centroid, is the trajectory's, not the shape's)."""
    if not len(X):
        return np.zeros(0)
    shape = design.cbt.apply(X)[:, :-2] - design.desired_shape()
    return np.abs(shape).reshape(len(X), -1, 2).max(axis=(1, 2))


def _empty(design: Design) -> OnboardRun:
    raise DesignError("simulation.t_final: shorter than one control period: no onboard step")
