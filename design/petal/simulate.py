"""Closed-loop simulation: fixed-step RK4 of the plant of eq. (1) under the derived controller.

The Python backend evaluates one RK4 step as a CasADi function (plant and controller called as
SX functions inside an MX graph) and runs it with ``mapaccum`` over chunks of steps; the C
backend (``backend="c"``) runs the same plant and controller, compiled, in ``runtime/``'s
stepper with the same operation order. Time is t_k = k·dt in both, never accumulated.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ._io import atomic_path, one_line
from .design import Design, InitialState
from .errors import DesignError
from .limits import MAX_STEPS, check_recording
from .plant import Plant, build_plant
from .robot import RobotParams
from .sx_numpy import evaluate

CHUNK = 2000


def rk4_step(controller: ca.Function, plant: Plant, dt: float) -> ca.Function:
    """step(x, t) -> (x_next, X, Xdot, theta, thetadot, U): one RK4 step; outputs at (x, t)."""
    x, t = ca.MX.sym("x", plant.n_states), ca.MX.sym("t")

    def f(xs, ts):
        outs = plant.output(xs)
        u = controller(ts, *outs)
        return plant.rhs(xs, u), outs, u

    k1, outs, u = f(x, t)
    k2 = f(x + (dt / 2) * k1, t + dt / 2)[0]
    k3 = f(x + (dt / 2) * k2, t + dt / 2)[0]
    k4 = f(x + dt * k3, t + dt)[0]
    x_next = x + (dt / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4_step", [x, t], [x_next, *outs, u], ["x", "t"],
                       ["x_next", "X", "Xdot", "theta", "thetadot", "U"])


@dataclass(eq=False)
class SimulationResult:
    """A recorded closed-loop run. Arrays have time along axis 0.

    ``t`` (T,), ``X``/``Xdot``/``U`` (T, 2n), ``theta``/``thetadot`` (T, n), ``x_final`` the
    integrated state at ``t_final``; per level (see :meth:`level`) ``e``, ``edot``, ``s``
    (T, 2n in Z order) and V_k = ½‖s_k‖². With a potential, ``potential`` and
    ``potential_rate`` hold F_pot and its exact rate dF_pot/dt (T, 2n, Z order).
    """

    design: Design
    t: np.ndarray
    X: np.ndarray
    Xdot: np.ndarray
    theta: np.ndarray
    thetadot: np.ndarray
    U: np.ndarray
    e: np.ndarray
    edot: np.ndarray
    s: np.ndarray
    x_final: np.ndarray
    dt: float
    state: str
    backend: str
    plant_robots: tuple[RobotParams, ...]
    wall_time: float = 0.0
    meta: dict = field(default_factory=dict)
    potential: np.ndarray | None = None
    potential_rate: np.ndarray | None = None
    control_period: float = 0.0               # T (s); 0: evaluated at every RK4 stage
    t_samples: np.ndarray | None = None       # sampled runs: t_j of every control period
    U_samples: np.ndarray | None = None       # … and the controller's torque U_j (P, 2n)
    torque_limits: tuple = ()                 # the plant's ±max_torque per robot (or None)
    diverged_at: float | None = None          # the run ended early here (petal.sampling)

    def control_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """(t_j, U_j): the controller's samples, commanded (records when continuous)."""
        if self.U_samples is None:
            return self.t, self.U
        return self.t_samples, self.U_samples

    def applied_samples(self) -> np.ndarray:
        """The torques the motors applied at the control samples (saturated at the limits)."""
        from .plant import applied_torque

        return applied_torque(self.control_samples()[1], self.torque_limits)

    def level(self, name: str) -> dict[str, np.ndarray]:
        """e_k, ė_k, s_k and V_k of the level called ``name`` (``"intra"``, ``"centroid"``…)."""
        for lv in self.design.topology.levels:
            if lv.name == name:
                sl = lv.slice()
                s = self.s[:, sl]
                out = {"e": self.e[:, sl], "edot": self.edot[:, sl], "s": s,
                       "V": 0.5 * np.sum(s * s, axis=1)}
                if self.potential is not None:
                    out["Fpot"] = self.potential[:, sl]
                    out["Fpot_dot"] = self.potential_rate[:, sl]
                return out
        raise KeyError(name)

    def constraint_drift(self) -> np.ndarray:
        """|d θ̇ − (−sθ ẋ + cθ ẏ)| per sample and robot: 0 up to rounding when exact."""
        d = np.array([p.offset for p in self.plant_robots])
        vx, vy = self.Xdot[:, 0::2], self.Xdot[:, 1::2]
        return np.abs(d * self.thetadot - (-np.sin(self.theta) * vx + np.cos(self.theta) * vy))

    def save(self, path: str | Path) -> None:
        """Write the arrays to a ``.npz`` file (written whole, then renamed)."""
        arrays = {k: getattr(self, k) for k in ("t", "X", "Xdot", "theta", "thetadot", "U", "e",
                                                  "edot", "s", "x_final")}
        for lv in self.design.topology.levels:
            arrays[f"V_{lv.name}"] = self.level(lv.name)["V"]
        if self.potential is not None:
            arrays["Fpot"], arrays["Fpot_dot"] = self.potential, self.potential_rate
        with atomic_path(path) as tmp, open(tmp, "wb") as f:   # a file object: no suffix added
            np.savez_compressed(f, dt=self.dt, **arrays)


def default_initial(design: Design) -> InitialState:
    """Seeded random initial state when the design gives none: positions in a box twice the
    formation's extent, random headings, at rest."""
    rng = np.random.default_rng(0)
    n = design.n_robots
    extent = max(float(np.ptp(design.basis, axis=0).max()), 1.0)
    centre = np.array([float(e.evaluate(0.0, "numpy")) for e in design.trajectory])
    return InitialState(centre + (rng.random((n, 2)) - 0.5) * 2 * extent,
                        rng.uniform(-np.pi, np.pi, n), np.zeros(n), np.zeros(n))


def initial_state(design: Design) -> np.ndarray:
    """The plant state x(0) of the design's ``[simulation.initial]`` (or :func:`default_initial`)
    in the layout of ``simulation.state``."""
    plant = build_plant(design.robots, design.simulation.state)
    init = design.simulation.initial or default_initial(design)
    return np.asarray(plant.initial_state(init.positions, init.headings, init.speeds,
                                          init.turn_rates), float).ravel()


class Progress:
    """A one-line progress report on stderr (a bar on a terminal, every 10 % in logs)."""

    def __init__(self, total: float, label: str, enabled: bool):
        self.total, self.label, self.enabled = total, one_line(label), enabled
        self.tty = sys.stderr.isatty()
        self.last = -1
        self.start = time.perf_counter()

    def update(self, done: float) -> None:
        if not self.enabled:
            return
        frac = min(done / self.total, 1.0)
        step = int(frac * (50 if self.tty else 10))
        if step == self.last:
            return
        self.last = step
        elapsed = time.perf_counter() - self.start
        if self.tty:
            bar = "#" * int(frac * 30)
            sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% "
                             f"t={done:.3g}/{self.total:.3g} s ({elapsed:.1f} s wall)")
            if frac >= 1.0:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(f"{self.label}: {100 * frac:.0f}% (t = {done:.3g} s, "
                             f"{elapsed:.1f} s wall)\n")
        sys.stderr.flush()


class Phase:
    """One line on stderr for a step that takes a while outside the progress bar: ``text …``
    when it starts, `` 0.4 s`` when :meth:`done` (or the ``with`` block) ends it; nothing at
    all when not ``enabled``."""

    def __init__(self, text: str, enabled: bool):
        self.enabled, self.start = enabled, time.perf_counter()
        if enabled:
            sys.stderr.write(f"{one_line(text)} …")   # design names are data: one line
            sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            self.enabled = False
            sys.stderr.write(f" {time.perf_counter() - self.start:.1f} s\n")
            sys.stderr.flush()

    def __enter__(self) -> Phase:
        return self

    def __exit__(self, *exc) -> None:
        self.done()


def simulate(design: Design, *, t_final: float | None = None, dt: float | None = None,
             initial: InitialState | None = None, plant_robots=None, backend: str = "casadi",
             record_every: int | None = None, progress: bool = False) -> SimulationResult:
    """Simulate the closed loop of ``design`` with fixed-step RK4.

    ``plant_robots`` (default: the design's) lets the plant differ from the controller's model
    (robustness runs). ``backend`` is ``"casadi"`` or ``"c"`` (compiled, see :mod:`petal.build`).
    With ``simulation.control_period`` > 0 the loop is sampled-data (:mod:`petal.sampling`).
    """
    spec = design.simulation
    t_final = spec.t_final if t_final is None else t_final
    dt = spec.dt if dt is None else dt
    record_every = spec.record_every if record_every is None else record_every
    initial = initial or spec.initial or default_initial(design)
    robots = tuple(plant_robots or design.robots)
    plant = build_plant(robots, spec.state, design.torque_limits)
    x = plant.initial_state(initial.positions, initial.headings, initial.speeds,
                            initial.turn_rates)
    n_steps = _step_count(t_final, dt)
    check_recording(design.n_robots, n_steps, record_every)
    if spec.control_period > 0:
        from .sampling import simulate_sampled

        return simulate_sampled(design, t_final=t_final, dt=dt, initial=initial, robots=robots,
                                backend=backend, record_every=record_every, progress=progress)
    bar = Progress(n_steps * dt, f"simulate {design.name}", progress)
    started = time.perf_counter()
    if backend == "casadi":
        chunks, x = _run_casadi(design, plant, x, dt, n_steps, record_every, bar)
    elif backend == "c":
        from .build import build

        with Phase(f"simulate {one_line(design.name)}: C backend (generate, compile or cached)",
                   progress):
            lib = build(design, plant_robots=robots, state=spec.state)
        chunks, x = lib.run(x, dt, n_steps, record_every, progress=bar, stop_on_nonfinite=True)
    else:
        raise DesignError(f"--backend: {one_line(repr(backend))} is not casadi or c")
    wall = time.perf_counter() - started
    samples = len(range(0, n_steps, record_every)) + 1
    with Phase(f"simulate {design.name}: sliding surfaces at {samples} samples", progress):
        return _result(design, plant, chunks, x, n_steps, dt, record_every, backend, robots,
                       wall)


def _result(design, plant, chunks, x, n_steps, dt, record_every, backend, robots, wall):
    """The :class:`SimulationResult` of recorded chunks: the final sample appended, the
    surfaces evaluated at every sample."""
    spec = design.simulation
    rec = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    diverged = _diverged_rows(rec, n_steps, record_every)
    if diverged is not None:   # ended early (petal.sampling.DIVERGENCE_LIMIT): keep the rest
        rec = {k: v[:diverged] for k, v in rec.items()}
        times = np.arange(0, diverged) * record_every * dt
    else:   # the final sample, so that records span [0, t_final]
        outs = [np.array(v).ravel() for v in plant.output(x)]
        u_final = np.array(design.controller(n_steps * dt, *outs)).ravel()
        times = np.concatenate([np.arange(0, n_steps, record_every) * dt, [n_steps * dt]])
        fields_ = dict(zip(("X", "Xdot", "theta", "thetadot"), outs, strict=True))
        for key, last in {**fields_, "U": u_final}.items():
            rec[key] = np.vstack([rec[key], last[None, :]])
    e, edot, s, fpot, fpot_dot = _surfaces(design, times, rec["X"], rec["Xdot"])
    return SimulationResult(design, times, rec["X"], rec["Xdot"], rec["theta"], rec["thetadot"],
                            rec["U"], e, edot, s, x, dt, spec.state, backend, robots, wall,
                            potential=fpot, potential_rate=fpot_dot,
                            torque_limits=design.torque_limits,
                            diverged_at=None if diverged is None
                            else float(diverged * record_every * dt))


def _diverged_rows(rec: dict, n_steps: int, record_every: int) -> int | None:
    """Rows before the first bad record (petal.sampling.first_bad_row), or before the end of
    a run that stopped short; None for a complete, bounded run."""
    from .sampling import first_bad_row

    bad = first_bad_row(rec)
    expected = len(range(0, n_steps, record_every))
    if bad is None and len(rec["X"]) == expected:
        return None
    return max(1, len(rec["X"]) if bad is None else bad)


def _step_count(t_final: float, dt: float) -> int:
    """Number of RK4 steps of a run, refusing one shorter than a step or beyond MAX_STEPS."""
    if not (math.isfinite(t_final) and t_final > 0):
        raise DesignError(f"--t-final: expected a finite time > 0 s, got {t_final!r}")
    ratio = t_final / dt
    if not ratio <= MAX_STEPS:
        raise DesignError(f"--t-final: {t_final:g} s is {ratio:.3g} steps of dt = {dt:g} s, "
                          f"more than MAX_STEPS = {MAX_STEPS:.3g}")
    n_steps = int(round(ratio))
    if n_steps < 1:
        raise DesignError(f"--t-final: {t_final:g} s is shorter than one step (dt = {dt:g} s)")
    return n_steps


def _run_casadi(design, plant, x, dt, n_steps, record_every, bar):
    step = rk4_step(design.controller, plant, dt)
    chunk_fns: dict[int, ca.Function] = {}
    chunks, k = [], 0
    names = ("X", "Xdot", "theta", "thetadot", "U")
    while k < n_steps:
        n = min(CHUNK, n_steps - k)
        if n not in chunk_fns:
            chunk_fns[n] = step.mapaccum("rk4_chunk", n)
        out = chunk_fns[n](x, dt * np.arange(k, k + n, dtype=float)[None, :])
        x_all = np.array(out[0])
        keep = np.arange((-k) % record_every, n, record_every)
        chunks.append({name: np.array(v).T[keep] for name, v in zip(names, out[1:],
                                                                    strict=True)})
        x = x_all[:, -1]
        k += n
        bar.update(k * dt)
        from .sampling import first_bad_row

        if first_bad_row(chunks[-1]) is not None:   # diverged: stop here
            break
    return chunks, x


def _surfaces(design: Design, t: np.ndarray, X: np.ndarray, Xdot: np.ndarray):
    """e, ė, s (and F_pot, dF_pot/dt with a potential) at every sample (see petal.sx_numpy)."""
    wanted = (0, 1, 2) if design.potential is None else (0, 1, 2, 6, 7)
    out = evaluate(design.symbolic.surfaces, t, X, Xdot, outputs=wanted)
    return (*out, None, None) if design.potential is None else tuple(out)
