"""The robot's own wheel-speed loop in the verified plant (``robot.wheel_loop`` a table;
docs/concepts.md, "The robot's wheel loop").

A velocity design's controller runs once per control period T on the measurement, its command
held; the robot's firmware turns it into wheel-speed references (the limits clipped as
:func:`petal.model.unicycle.firmware_twist` does) and closes a discrete PI per wheel at its own
period T_w = T/k (k whole), on the torque-input Lagrangian plant Petal verifies torque designs
with (:mod:`petal.model.plant`), m_w = T_w/dt RK4 steps per wheel period::

    e_j = ω_ref − ω_wheel(x(t_j)),   τ_j = sat(kp e_j + ki I_j),   I_{j+1} = I_j + T_w e_j
    (the integral is held while τ_j is saturated and e_j pushes further: anti-windup)

ω_wheel = (v ± R θ̇/2)/r with v = e_θ·ṗ, the robot's encoders. Both backends run this loop;
they differ in who evaluates the controller: CasADi, or the compiled C library
(:mod:`petal.codegen.host`, ``control(t, X, theta)``). The plant and the PI are CasADi
functions in both (the host library's model is the ideal kinematic plant).
"""

from __future__ import annotations

import time
from collections import deque

import casadi as ca
import numpy as np

from ..design import Design
from ..law.derive import loop_controller
from ..model.plant import Plant, build_plant
from ..model.unicycle import firmware_twist, wheel_speeds
from ..progress import Progress
from .result import FIELDS, SimulationResult
from .sampled import CHUNK_STEPS, held_rk4, measurement, noise_table, sampled_result


def wheel_plant(design: Design, robots: tuple) -> Plant:
    """The torque plant under the wheel loop, its torques saturated at ``max_torque``."""
    limit = design.actuation.wheel_loop.max_torque
    return build_plant(robots, design.simulation.state,
                       () if limit is None else (limit,) * len(robots))


def verified_plant(design: Design, robots: tuple | None = None) -> Plant:
    """The plant a run of ``design`` integrates: the torque plant under a PI wheel loop
    (:func:`wheel_plant`), else :func:`petal.model.plant.build_plant` (a velocity design's
    ideal kinematic plant, a torque design's eq. (1))."""
    robots = tuple(robots or design.robots)
    if design.actuation.wheel_loop is not None:
        return wheel_plant(design, robots)
    return build_plant(robots, design.simulation.state, design.torque_limits, design.actuation)


def wheel_period_function(design: Design, plant: Plant, dt: float, steps: int) -> ca.Function:
    """wheel(x, I, U) -> (x⁺, I⁺, outputs at the ``steps`` step starts, τ): one wheel period
    of the PI (module doc) with the held command U."""
    n = design.n_robots
    act, loop = design.actuation, design.actuation.wheel_loop
    x, integral = ca.MX.sym("x", plant.n_states), ca.MX.sym("I", 2 * n)
    U = ca.MX.sym("U", 2 * n)
    _, Xdot, theta, thetadot = plant.output(x)
    torques, integral_next = [], []
    for i, robot in enumerate(design.robots):
        v_ref, w_ref = firmware_twist(robot, act.limits(i), act.interface,
                                      (U[2 * i], U[2 * i + 1]))
        reference = wheel_speeds(robot.axle, robot.wheel_radius, v_ref, w_ref)
        c, s = ca.cos(theta[i]), ca.sin(theta[i])
        v = c * Xdot[2 * i] + s * Xdot[2 * i + 1]
        measured = wheel_speeds(robot.axle, robot.wheel_radius, v, thetadot[i])
        for wheel in range(2):
            k = 2 * i + wheel
            error = reference[wheel] - measured[wheel]
            raw = loop.kp * error + loop.ki * integral[k]
            tau = raw if loop.max_torque is None else ca.fmin(ca.fmax(raw, -loop.max_torque),
                                                              loop.max_torque)
            winding = (raw != tau) * (error * raw > 0)   # saturated and pushing further
            torques.append(tau)
            integral_next.append(integral[k] + ca.if_else(winding, 0, loop.period * error))
    tau = ca.vertcat(*torques)
    states = held_rk4(plant, dt).mapaccum("held", steps)(x, ca.repmat(tau, 1, steps))
    starts = ca.horzcat(x, states[:, :steps - 1]) if steps > 1 else x
    outs = plant.output.map(steps)(starts)
    return ca.Function("wheel_period", [x, integral, U],
                       [states[:, steps - 1], ca.vertcat(*integral_next), *outs, tau],
                       ["x", "I", "U"], ["x_next", "I_next", *FIELDS, "tau"])


def run_wheel_loop(design: Design, x: np.ndarray, loop, *, t_final: float, record_every: int,
                   backend: str, robots: tuple, progress: bool) -> SimulationResult:
    """The sampled loop of a velocity design with its PI wheel loop (module doc) from the
    torque plant's state ``x``; the result's ``meta["wheel_loop"]`` holds the fraction of
    wheel periods with a torque at ±max_torque and the peak torque."""
    wl = design.actuation.wheel_loop
    plant = wheel_plant(design, robots)
    dt, m, n = loop.dt, loop.steps, design.n_robots
    steps = int(round(wl.period / dt))
    per_period = m // steps
    n_periods = max(1, int(t_final / loop.period + 1e-9))
    sensing = design.simulation.sensing
    noise = noise_table(sensing, n, n_periods)
    measure = measurement(plant, sensing, noise is not None)
    wheel = wheel_period_function(design, plant, dt, steps)
    control = _controller(design, backend)
    bar = Progress(n_periods * m * dt, f"simulate {design.name}", progress)
    started = time.perf_counter()
    integral = np.zeros(2 * n)
    line: deque = deque(maxlen=sensing.delay + 1)   # y_max(j−d, 0) is its oldest
    rec = {k: [] for k in (*FIELDS, "U")}
    samples, taus, local = [], [], 0
    for j in range(n_periods):
        y = np.array(measure(x, np.zeros(6 * n) if noise is None else noise[j])).ravel()
        line.append(y)
        seen = line[0]
        U = control(j * m * dt, seen[:2 * n], seen[4 * n:5 * n])
        if not np.all(np.isfinite(U)):
            break
        samples.append(U)
        for _ in range(per_period):
            out = wheel(x, integral, U)
            x, integral = np.array(out[0]).ravel(), np.array(out[1]).ravel()
            keep = [k for k in range(steps) if (local + k) % record_every == 0]
            for key, value in zip(FIELDS, out[2:6], strict=True):
                rec[key].append(np.array(value).T[keep])
            rec["U"].append(np.tile(U, (len(keep), 1)))
            taus.append(np.array(out[6]).ravel())
            local += steps
        if j % max(1, CHUNK_STEPS // m) == 0:
            bar.update((j + 1) * m * dt)
    bar.update(n_periods * m * dt)
    records = {k: np.concatenate(v) if v else np.zeros((0, 2 * n)) for k, v in rec.items()}
    final = [np.array(v).ravel() for v in plant.output(x)]
    U_samples = np.array(samples) if samples else np.full((1, 2 * n), np.nan)
    result = sampled_result(design, records, U_samples, final, x, loop=loop,
                            n_periods=n_periods, record_every=record_every, state=plant.state,
                            backend=backend, robots=robots, wall=time.perf_counter() - started)
    tau = np.abs(np.array(taus)) if taus else np.zeros((1, 2 * n))
    at_limit = (np.any(tau >= wl.max_torque * (1 - 1e-12), axis=1)
                if wl.max_torque is not None else np.zeros(len(tau), bool))
    result.meta["wheel_loop"] = {"rate": wl.rate, "kp": wl.kp, "ki": wl.ki,
                                 "max_torque": wl.max_torque,
                                 "saturated_fraction": float(at_limit.mean()),
                                 "peak_torque": float(tau.max())}
    return result


def _controller(design: Design, backend: str):
    """control(t, X, theta) -> U (2n) of ``backend``: CasADi, or the compiled library (NaN
    where it refuses its input)."""
    if backend == "c":
        from ..codegen.host import build
        from ..native.abi import OK

        lib = build(design)

        def compiled(t, X, theta):
            rc, U = lib.control_raw(t, X, theta)
            return U if rc == OK else np.full_like(U, np.nan)
        return compiled
    law = loop_controller(design)
    n = design.n_robots

    def symbolic(t, X, theta):
        return np.array(law(t, X, np.zeros(2 * n), theta, np.zeros(n))).ravel()
    return symbolic
