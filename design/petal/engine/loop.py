"""The closed loop on the engine: MuJoCo integrates the team of :func:`petal.engine.mjcf.
team_mjcf` at ``simulation.dt`` and the design's compiled controller (the generated C through
the host library, :func:`petal.codegen.host.build`) closes it, as a firmware would
(docs/crosscheck.md).

Per control period T (``simulation.control_period``; for a continuous design T = dt, the
controller at every engine step), m = T/dt engine steps, t_j = j·m·dt::

    y_j = measured(engine state at t_j) + noise_j, positions quantised    ([simulation.sensing])
    U_j = controller(t_j, y_max(j−d, 0))                                 d = sensing.delay
    ctrl ← U_j for m engine steps (zero-order hold; the motors saturate at ±max_torque)

with the noise, quantum and delay line of :mod:`petal.simulation.sampled` (the same noise rows,
drawn from the same seed). The state the controller needs is read from the engine's bodies:
the controlled point p (the site at (d, 0, 0) of the chassis) and its velocity, the heading θ
(the chassis's x axis in the floor's plane, unwrapped) and θ̇ (its angular velocity about the
vertical). The engine's *wheel slip* is the velocity of each wheel's contact point, the wheel's
lowest point, over the floor: zero when it rolls, the sliding speed when it slips.

The run is a :class:`petal.simulation.SimulationResult` (``backend = "mujoco"``) like a sampled
run of Petal's plant, so that every check of ``petal verify`` reads it
(``verify.plant = "mujoco"``); ``meta["engine"]`` holds the slip.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._escape import one_line
from ..design import Design, InitialState, period_steps
from ..errors import DesignError
from ..limits import check_recording
from ..model.robot import RobotParams
from ..progress import Phase, Progress
from ..simulation.continuous import step_count
from ..simulation.initial import default_initial
from ..simulation.loop import Sampled, control_loop
from ..simulation.result import DIVERGENCE_LIMIT, FIELDS, SimulationResult
from ..simulation.sampled import noise_table, sampled_result
from .dependency import mujoco_module
from .mjcf import actuator_builder, robot_interface, team_mjcf

SLIP_SPEED = 0.01
"""m/s: a wheel whose contact point slides faster than this over the floor slips (a rolling
wheel's soft contact creeps at well under a mm/s in the runs of tests/engine)."""


@dataclass(frozen=True)
class TeamIndex:
    """Where each robot lives in the engine's arrays: its free joint's position (3, n),
    quaternion (4, n), linear (3, n) and angular (3, n) velocity entries and its wheel hinges'
    rates (2, n: right, left), to set the start; ``sensors`` the entries of
    ``data.sensordata`` (:data:`petal.engine.mjcf.SENSORS`) that :meth:`EngineState.read`
    takes, in its order; and the offset d, half-track R and wheel radius r (n each)."""

    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    rate: np.ndarray
    wheels: np.ndarray
    sensors: np.ndarray
    offset: np.ndarray
    axle: np.ndarray
    wheel_radius: np.ndarray

    @classmethod
    def of(cls, model, robots: tuple[RobotParams, ...]) -> TeamIndex:
        mujoco = mujoco_module()
        joint = mujoco.mjtObj.mjOBJ_JOINT

        def address(name: str, table) -> int:
            return int(table[mujoco.mj_name2id(model, joint, name)])

        n = len(robots)
        numbers = range(1, n + 1)
        qpos = np.array([address(f"robot{i}_free", model.jnt_qposadr) for i in numbers])
        qvel = np.array([address(f"robot{i}_free", model.jnt_dofadr) for i in numbers])

        def sensed(block: int, axes: tuple[int, ...], per_robot: int = 1) -> np.ndarray:
            """Entries of sensor block ``block`` (3-vectors, ``per_robot`` each), axis-minor."""
            start = 3 * n * (block if block < 4 else 4) + (6 * n if block == 5 else 0)
            rows = np.arange(per_robot * n)[:, None]
            return (start + 3 * rows + np.array(axes)).ravel()

        # X and Ẋ (x, y per robot), the heading axis's x then y, ω_z; each wheel's centre
        # velocity x, y and angular velocity x, y
        sensors = np.concatenate([sensed(0, (0, 1)), sensed(1, (0, 1)),
                                  sensed(2, (0,)), sensed(2, (1,)), sensed(3, (2,)),
                                  sensed(4, (0,), 2), sensed(4, (1,), 2),
                                  sensed(5, (0,), 2), sensed(5, (1,), 2)])
        return cls(qpos + np.arange(3)[:, None], qpos + np.arange(3, 7)[:, None],
                   qvel + np.arange(3)[:, None], qvel + np.arange(3, 6)[:, None],
                   np.array([[address(f"robot{i}_{side}", model.jnt_dofadr) for i in numbers]
                             for side in ("right", "left")]), sensors,
                   np.array([p.offset for p in robots]), np.array([p.axle for p in robots]),
                   np.array([p.wheel_radius for p in robots]))


@dataclass
class EngineState:
    """The team as the controller needs it, read from the engine's sensors
    (:data:`petal.engine.mjcf.SENSORS`, fresh after ``mj_step1``): y = [X, Ẋ (2n), θ
    (unwrapped), θ̇ (n)], the layout of the sampled loop's measurements; and each wheel's
    contact-point speed over the floor, ``slip`` (n, 2: right, left)."""

    y: np.ndarray
    slip: np.ndarray

    @classmethod
    def read(cls, data, index: TeamIndex, previous: np.ndarray) -> EngineState:
        """From ``data.sensordata``; θ continues ``previous`` without a 2π jump."""
        n = len(previous)
        raw = data.sensordata[index.sensors]
        y = np.empty(6 * n)
        y[:4 * n] = raw[:4 * n]
        heading = np.arctan2(raw[5 * n:6 * n], raw[4 * n:5 * n])
        y[4 * n:5 * n] = (previous + np.remainder(heading - previous + math.pi, 2 * math.pi)
                          - math.pi)
        y[5 * n:] = raw[6 * n:7 * n]
        # the contact point, r below the wheel's centre: v + ω × (0, 0, −r), in the plane
        v, w = raw[7 * n:11 * n].reshape(2, 2 * n), raw[11 * n:].reshape(2, 2 * n)
        r = index.wheel_radius.repeat(2)
        return cls(y, np.hypot(v[0] - w[1] * r, v[1] + w[0] * r).reshape(n, 2))

    @property
    def X(self) -> np.ndarray:
        return self.y[:len(self.y) // 3]

    @property
    def Xdot(self) -> np.ndarray:
        return self.y[len(self.y) // 3:2 * len(self.y) // 3]

    @property
    def theta(self) -> np.ndarray:
        return self.y[2 * len(self.y) // 3:5 * len(self.y) // 6]

    @property
    def thetadot(self) -> np.ndarray:
        return self.y[5 * len(self.y) // 6:]


SETTLE_STEPS = 50
"""Engine steps the team rests on the floor before t = 0 (25 contact time constants): the
wheels sink to their load, so that the first torques do not spin wheels that touch nothing."""


def set_start(model, data, index: TeamIndex, initial: InitialState) -> None:
    """The engine's state at t = 0: each robot resting on the floor (settled for
    :data:`SETTLE_STEPS` steps without torque), then at p(0), θ(0) (as the MJCF places it),
    moving at v(0) and turning at θ̇(0) with its wheels rolling ((v ± R θ̇)/r, right wheel +)."""
    mujoco = mujoco_module()
    theta, v, w = initial.headings, initial.speeds, initial.turn_rates
    heading = np.array([np.cos(theta), np.sin(theta)])
    axle = initial.positions.T - index.offset * heading
    data.ctrl[:] = 0.0
    for _ in range(SETTLE_STEPS):
        mujoco.mj_step(model, data)
    height = data.qpos[index.position[2]].copy()
    mujoco.mj_resetData(model, data)
    data.qpos[index.position] = [axle[0], axle[1], height]
    data.qpos[index.quaternion] = [np.cos(theta / 2), 0 * theta, 0 * theta, np.sin(theta / 2)]
    data.qvel[index.velocity] = [v * heading[0], v * heading[1], 0 * v]
    data.qvel[index.rate] = [0 * w, 0 * w, w]
    data.qvel[index.wheels] = [(v + index.axle * w) / index.wheel_radius,
                               (v - index.axle * w) / index.wheel_radius]
    mujoco.mj_step1(model, data)


def _torque_command(data, U: np.ndarray) -> None:
    """The ``torque`` interface: the motors' controls are the wheel torques, in U's layout."""
    data.ctrl[:] = U


COMMANDS: dict[str, Callable] = {"torque": _torque_command}
"""How the controller's output reaches the engine, per ``robot.interface`` (the MJCF's
actuators of :data:`petal.engine.mjcf.ACTUATORS` take it)."""


def _sense(y: np.ndarray, noise: np.ndarray | None, quantum: float | None, n: int) -> np.ndarray:
    """The measurement of the sampled loop (:func:`petal.simulation.sampled.measurement`, the
    same arithmetic): y + noise, positions rounded to multiples of the quantum."""
    if noise is not None:
        y = y + noise
    if quantum:
        y = np.concatenate([np.floor(y[:2 * n] / quantum + 0.5) * quantum, y[2 * n:]])
    return y


def simulate_engine(design: Design, *, t_final: float | None = None,
                    initial: InitialState | None = None, plant_robots=None,
                    progress: bool = False) -> SimulationResult:
    """Run the design's closed loop on MuJoCo (module docstring) to ``t_final`` (default the
    design's) from ``initial`` (default the design's start), the team built from
    ``plant_robots`` (default the design's robots; the controller keeps its model)."""
    mujoco = mujoco_module()
    actuator_builder(design)   # refuse an interface the engine cannot drive before any work
    messages: list[str] = []   # MuJoCo's warnings, kept for the report instead of printed
    previous_handler = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(messages.append)
    try:
        loop = _EngineLoop(mujoco, design, tuple(plant_robots or design.robots),
                           initial or design.simulation.initial or default_initial(design),
                           design.simulation.t_final if t_final is None else t_final, progress)
        run = loop.run(progress)
    finally:
        mujoco.set_mju_user_warning(previous_handler)
    run.meta["engine"]["warnings"] = messages[:10]
    return run


def engine_model(mujoco, mjcf: str):
    """The MuJoCo model of an MJCF text; what MuJoCo refuses (extreme parameters: masses below
    its smallest, a step it cannot take) is a one-line :class:`~petal.errors.DesignError`."""
    try:
        return mujoco.MjModel.from_xml_string(mjcf)
    except ValueError as exc:
        raise DesignError(f"the MuJoCo plant cannot load this team: "
                          f"{one_line(str(exc).splitlines()[0])}") from None


class _EngineLoop:
    """The engine, the team's indices and the compiled controller of one run."""

    def __init__(self, mujoco, design: Design, robots: tuple, initial: InitialState,
                 t_final: float, progress: bool):
        from ..codegen.host import build

        spec = design.simulation
        self.mujoco, self.design, self.robots, self.initial = mujoco, design, robots, initial
        # the controller's period, or every engine step for a continuous design
        period = control_loop(design).step
        self.loop = Sampled(spec.dt, period, period_steps(period, spec.dt), spec.sensing.delay,
                            spec.sensing.position_quantum)
        self.period, self.m = self.loop.period, self.loop.steps
        check_recording(design.n_robots, step_count(t_final, spec.dt), spec.record_every)
        self.n_periods = max(1, int(t_final / self.period + 1e-9))
        self.command = COMMANDS[robot_interface(design)]
        with Phase(f"engine {one_line(design.name)}: MJCF, MuJoCo model, controller "
                   "(generate, compile or cached)", progress):
            self.model = engine_model(mujoco, team_mjcf(design, robots, initial, spec.dt))
            self.data = mujoco.MjData(self.model)
            self.index = TeamIndex.of(self.model, robots)
            set_start(self.model, self.data, self.index, initial)
            # MuJoCo's counts of the warnings that it raises when it resets an unstable state
            self.unstable = [self.data.warning[getattr(mujoco.mjtWarning, f"mjWARN_BAD{what}")]
                             for what in ("QPOS", "QVEL", "QACC")]
            lib = build(design)
        self.lib = lib   # its control function on the measurement's own memory

    def unstable_now(self) -> bool:
        """MuJoCo found the last step's state unstable (and reset it)."""
        return any(stat.number for stat in self.unstable)

    def run(self, progress: bool) -> SimulationResult:
        """The loop of the module docstring from the engine's start."""
        mujoco, model, data, design = self.mujoco, self.model, self.data, self.design
        spec, m = design.simulation, self.m
        dt, every, n, sensing = spec.dt, spec.record_every, design.n_robots, spec.sensing
        noise = noise_table(sensing, n, self.n_periods)
        rows = -(-self.n_periods * m // every)
        rec = {key: np.zeros((rows, n if key.startswith("theta") else 2 * n))
               for key in (*FIELDS, "U")}
        slip = np.zeros((rows + 1, n, 2))
        U_samples = np.zeros((self.n_periods, 2 * n))
        bar = Progress(self.n_periods * m * dt, f"engine {design.name}", progress)
        started = time.perf_counter()
        state = EngineState.read(data, self.index, np.asarray(self.initial.headings, float))
        line = [_sense(state.y, None if noise is None else noise[0],
                       sensing.position_quantum, n)] * sensing.delay
        row = periods = 0
        for j in range(self.n_periods):
            y = _sense(state.y, None if noise is None else noise[j],
                       sensing.position_quantum, n)
            seen = line[0] if sensing.delay else y
            if sensing.delay:
                line = [*line[1:], y]
            U = U_samples[j]
            if not self.lib.control_measured(j * m * dt, seen, U):
                break   # the controller refused a measurement (a diverged run): it ends here
            self.command(data, U)
            for k in range(j * m, (j + 1) * m):
                if k % every == 0:
                    for key in FIELDS:
                        rec[key][row] = getattr(state, key)
                    rec["U"][row], slip[row] = U, state.slip
                    row += 1
                mujoco.mj_step2(model, data)
                if self.unstable_now():
                    break
                mujoco.mj_step1(model, data)   # sensors at the new state, before its control
                state = EngineState.read(data, self.index, state.theta)
            else:
                periods = j + 1
            if periods == j or not np.all(np.abs(state.y) <= DIVERGENCE_LIMIT):
                break   # MuJoCo reset an unstable state, or the team left every bound
            if j % 64 == 0:
                bar.update(periods * m * dt)
        bar.update(periods * m * dt)
        wall = time.perf_counter() - started
        slip[row] = state.slip   # the final sample's, if the run completed
        run = sampled_result(design, {key: v[:row] for key, v in rec.items()},
                             U_samples[:periods], [getattr(state, key) for key in FIELDS],
                             state.y, loop=self.loop, n_periods=self.n_periods,
                             record_every=every, state="mujoco", backend="mujoco",
                             robots=self.robots, wall=wall)
        run.meta["engine"] = {**wheel_slip(slip[:len(run.t)], run.t),
                              "bodies": int(model.nbody)}
        return run


def wheel_slip(speed: np.ndarray, t: np.ndarray) -> dict:
    """The slip figures of a run from each wheel's contact-point speed (T, n, 2) at the
    recorded samples: peak and RMS [m/s], the fraction of samples in which some wheel slides
    faster than :data:`SLIP_SPEED`, and when and where the peak was (robots from 1)."""
    if not len(speed):
        return {"peak": 0.0, "rms": 0.0, "slipping_fraction": 0.0, "threshold": SLIP_SPEED}
    worst = np.unravel_index(int(np.argmax(speed)), speed.shape)
    return {"peak": float(speed.max()), "rms": float(np.sqrt(np.mean(speed ** 2))),
            "slipping_fraction": float(np.mean(speed.max(axis=(1, 2)) > SLIP_SPEED)),
            "threshold": SLIP_SPEED, "peak_time": float(t[worst[0]]),
            "peak_robot": int(worst[1]) + 1, "peak_wheel": ("right", "left")[worst[2]],
            "per_sample": speed.max(axis=(1, 2))}
