"""The closed loop of the onboard team over a network model (docs/c-abi.md, "One controller
per robot"; issue 28 item 3, in part).

Every robot runs its own compiled step (:mod:`petal.codegen.onboard_c`, a host build) once per
control period T, at t_j = j T, on its own measurement and its inbox; the plant integrates the
held commands with RK4 between the periods (the loop of :mod:`.sampled` with the team's law
replaced by n onboard steps). The network (:class:`Network`), seeded:

* each robot broadcasts its message (stamp t_j, its point's position and velocity) every
  1/``rate`` s, at the first period on or after each multiple of 1/rate;
* each receiver misses each message with probability ``loss``, independently;
* a message that is not missed arrives ``delay`` + U(0, ``jitter``) s after its stamp and is
  in the receiver's inbox from the first period on or after its arrival (before that period's
  step);
* the steps extrapolate by velocity × age up to ``max_age`` and apply the safe policy beyond.

``Network()`` is the ideal network: rate = the control rate, no delay, no loss; every robot
then acts on every teammate's message of the same instant, which is the central controller's
information. Not yet: asynchronous clocks, a ``[network]`` section in design files, the
network in ``verify``, ``sweep`` and ``envelope``.
"""

from __future__ import annotations

import ctypes
import heapq
import itertools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..codegen.onboard_c import SAFE_POLICY, generate_onboard, host_source
from ..design import Design
from ..design.network import NetworkSettings
from ..errors import DesignError
from ..native import abi
from ..native.compiler import cached_library
from .initial import initial_state
from .sampled import held_rk4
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


class OnboardTeam:
    """The host build of the onboard step: one robot state per robot, stepped by ctypes."""

    def __init__(self, design: Design, age: float | None = None):
        code = generate_onboard(design, age=age)
        p = code.prefix
        extra = {f"{p}_robot_host.c": host_source(p, "double")}
        path = cached_library(code.files, extra, [f"{p}_robot.c", f"{p}_robot_host.c"],
                              f"lib{p}_robot.so", "double", runtime_files=())
        self.lib = ctypes.CDLL(str(path))
        self.n = design.n_robots
        real, ptr = ctypes.c_double, ctypes.c_void_p
        getattr(self.lib, f"{p}_host_robot_size").restype = ctypes.c_size_t
        size = getattr(self.lib, f"{p}_host_robot_size")()
        self._receive = getattr(self.lib, f"{p}_host_receive")
        self._receive.argtypes = [ptr, ctypes.c_int, ptr]
        self._message = getattr(self.lib, f"{p}_host_message")
        self._message.argtypes = [ptr, real, ptr, ptr, ptr]
        self._step = getattr(self.lib, f"{p}_host_step")
        self._step.argtypes = [ptr, real, ptr, ptr, real, real, ptr]
        init = getattr(self.lib, f"{p}_robot_init")
        self.robots = [ctypes.create_string_buffer(size) for _ in range(self.n)]
        for i, robot in enumerate(self.robots):
            if init(robot, i + 1) != abi.OK:
                raise RuntimeError(f"{p}_robot_init({i + 1}) failed")

    def message(self, i: int, t: float, X: np.ndarray, Xdot: np.ndarray) -> np.ndarray:
        """[t, p, v] of robot i's (0-based) message at t."""
        m = np.zeros(5)
        Xi, Vi = (np.ascontiguousarray(v[2 * i:2 * i + 2]) for v in (X, Xdot))
        self._message(self.robots[i], t, Xi.ctypes.data, Vi.ctypes.data, m.ctypes.data)
        return m

    def receive(self, i: int, sender: int, m: np.ndarray) -> int:
        return self._receive(self.robots[i], sender + 1, m.ctypes.data)

    def step(self, i: int, t: float, X, Xdot, theta, thetadot, U: np.ndarray) -> int:
        Xi, Vi = (np.ascontiguousarray(v[2 * i:2 * i + 2]) for v in (X, Xdot))
        out = np.zeros(2)
        rc = self._step(self.robots[i], t, Xi.ctypes.data, Vi.ctypes.data, float(theta[i]),
                        float(thetadot[i]), out.ctypes.data)
        U[2 * i:2 * i + 2] = out
        return rc


def simulate_onboard(design: Design, network: Network | None = None,
                     t_final: float | None = None) -> OnboardRun:
    """The closed loop of the onboard team over ``network`` (default ideal) from the design's
    initial state; ``simulation.control_period`` must be > 0 (every robot steps once per T)."""
    network = (network or Network()).checked()
    T = design.simulation.control_period
    if T <= 0:
        raise DesignError("simulation.control_period: the onboard team steps once per period; "
                          "set a period > 0")
    dt, n = design.simulation.dt, design.n_robots
    m = max(int(round(T / dt)), 1)
    periods = int(math.floor((design.simulation.t_final if t_final is None else t_final) / T
                             + 1e-9))
    plant = verified_plant(design)
    team = OnboardTeam(design, network.max_age)
    step = held_rk4(plant, dt).fold(m) if m > 1 else held_rk4(plant, dt)
    output = plant.output
    rng = np.random.default_rng(network.seed)
    send_every = T if network.rate is None else 1.0 / network.rate
    sent = np.zeros(n, int)                  # messages robot i has broadcast (k/rate is next)
    stamps = np.full((n, n), -np.inf)        # latest stamp robot i holds of robot j
    in_flight: list = []                     # (arrival, order, receiver, sender, message)
    order = itertools.count()
    x, diverged = initial_state(design), None
    rows = {key: [] for key in ("X", "Xdot", "theta", "thetadot", "U", "codes", "age")}
    for j in range(periods):
        t = j * T
        X, Xdot, theta, thetadot = (np.array(v, float).ravel() for v in output(x))
        for i in range(n):
            if t + 1e-9 * T >= sent[i] * send_every:   # the first period on or after k/rate
                sent[i] = math.floor((t + 1e-9 * T) / send_every) + 1
                msg = team.message(i, t, X, Xdot)
                for r in range(n):
                    if r == i or rng.random() < network.loss:
                        continue
                    late = network.delay + (rng.random() * network.jitter if network.jitter
                                            else 0.0)
                    heapq.heappush(in_flight, (t + late, next(order), r, i, msg))
        while in_flight and in_flight[0][0] <= t + 1e-9 * T:
            _, _, r, i, msg = heapq.heappop(in_flight)
            if team.receive(r, i, msg) == abi.OK:
                stamps[r, i] = max(stamps[r, i], msg[0])
        U, codes = np.zeros(2 * n), np.zeros(n, int)
        for i in range(n):
            codes[i] = team.step(i, t, X, Xdot, theta, thetadot, U)
        if not np.isin(codes, (abi.OK, SAFE_POLICY)).all():   # diverged: the run ends here
            diverged = t
            break
        held = np.delete(t - stamps, np.arange(n) * (n + 1)).reshape(n, n - 1)
        for key, value in (("X", X), ("Xdot", Xdot), ("theta", theta), ("thetadot", thetadot),
                           ("U", U), ("codes", codes), ("age", held.max(axis=1))):
            rows[key].append(value)
        x = np.array(step(x, ca.repmat(ca.DM(U), 1, m) if m > 1 else U)).ravel()
    out = {key: np.array(v) for key, v in rows.items()}
    ages, periods = out.pop("age"), len(rows["age"])
    heard = np.isfinite(ages)
    shape = design.cbt.apply(out["X"])[:, :-2] - design.desired_shape()
    with np.errstate(invalid="ignore"):
        age_mean = np.where(heard, ages, 0).sum(axis=0) / heard.sum(axis=0)
    return OnboardRun(np.arange(periods) * T, **out,
                      formation_error=np.abs(shape).reshape(periods, -1, 2).max(axis=(1, 2)),
                      age_mean=age_mean, age_max=_largest(ages, heard),
                      safe_policy_periods=(out["codes"] == SAFE_POLICY).sum(axis=0),
                      diverged_at=diverged)


def network_figures(design: Design, t_final: float | None = None) -> dict:
    """What ``petal simulate`` prints for a design with ``[network]``: the onboard run over
    it, per robot (1-based) the ages of the information it acted on and its safe-policy
    periods, and the formation error the network adds against the ideal network (the largest
    excess over the run, and at the end)."""
    run = simulate_onboard(design, design.network, t_final)
    ideal = simulate_onboard(design, Network(max_age=design.network.max_age), t_final)
    k = min(len(run.t), len(ideal.t))
    added = run.formation_error[:k] - ideal.formation_error[:k]
    return {"design": design.name, "t_final": float(run.t[-1]) if len(run.t) else 0.0,
            "control_period": design.simulation.control_period, "diverged_at": run.diverged_at,
            "formation_error_final": float(run.formation_error[-1]),
            "ideal_formation_error_final": float(ideal.formation_error[-1]),
            "network": {
                "robots": [{"robot": i + 1, "age_mean": float(run.age_mean[i]),
                            "age_max": float(run.age_max[i]),
                            "safe_policy_periods": int(run.safe_policy_periods[i])}
                           for i in range(design.n_robots)],
                "added_formation_error_max": float(added.max()),
                "added_formation_error_final": float(added[-1])}}


def _largest(ages: np.ndarray, heard: np.ndarray) -> np.ndarray:
    """Per robot the largest age over the periods it had heard every teammate (nan: never)."""
    return np.array([ages[heard[:, i], i].max() if heard[:, i].any() else np.nan
                     for i in range(ages.shape[1])])
