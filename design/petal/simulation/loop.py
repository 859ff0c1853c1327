"""The loop a run closes: one object for the two ways the controller meets the plant.

* :class:`Continuous` — the controller at every RK4 stage (``simulation.control_period`` = 0),
  the plant and the law integrated together at dt (:mod:`.continuous`);
* :class:`Sampled` — the controller once per control period T = m·dt on the delayed, noisy,
  quantised measurement, its torque held over the period's m RK4 steps of the plant
  (:mod:`.sampled`, and the physics engine's loop, :mod:`petal.engine.loop`).

Everything that differs between them is a method here, so that simulation and verification ask
the loop instead of testing the period: how a run is integrated (:meth:`ControlLoop.run`), the
controller's samples of a run, the controller's time step, the delay and quantum the
controller sees, whether the compiled measuring loop can measure it, the quasi-sliding band
the theory predicts, the drift of the held torque within a period, and the run's summary line.
:func:`control_loop` gives a design's loop; :func:`simulate` runs it.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..design import Design, InitialState, period_steps
from ..limits import check_recording
from .backend import resolve_backend
from .continuous import run_continuous, step_count
from .initial import default_initial
from .sampled import compiled_final_state, run_sampled
from .wheel_loop import run_wheel_loop, verified_plant

if TYPE_CHECKING:
    from .result import SimulationResult


class ControlLoop(ABC):
    """How the controller closes the loop of a run integrated with RK4 steps of ``dt``."""

    dt: float

    @property
    @abstractmethod
    def period(self) -> float:
        """T [s]: the controller's period, 0 when it is evaluated at every RK4 stage."""

    @property
    @abstractmethod
    def step(self) -> float:
        """The controller's time step: T, or the RK4 step dt (what reaching times and bands
        are resolved to)."""

    @property
    @abstractmethod
    def delay(self) -> int:
        """Whole periods of measurement delay the controller sees."""

    @property
    @abstractmethod
    def measurable(self) -> bool:
        """Whether the compiled measuring loop (``runtime/petal_measure.c``) can run it."""

    @property
    @abstractmethod
    def rk4_steps(self) -> int:
        """RK4 steps of the plant per controller step (1 when continuous, m = T/dt)."""

    @abstractmethod
    def final_state(self, design: Design, x0: np.ndarray, n_steps: int) -> np.ndarray:
        """The plant state after ``n_steps`` RK4 steps of the compiled loop from ``x0`` (no
        noise): the host reference of the firmware's closed-loop check."""

    @abstractmethod
    def run(self, design: Design, plant, x: np.ndarray, *, t_final: float, n_steps: int,
            record_every: int, backend: str, robots: tuple,
            progress: bool) -> SimulationResult:
        """Integrate ``design``'s loop on ``plant`` from the plant state ``x``."""

    @abstractmethod
    def samples(self, run: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
        """(t_j, U_j): the controller's samples of ``run``, commanded."""

    @abstractmethod
    def band(self, law: str, K: float, phi: float, floor: float) -> float:
        """The quasi-sliding band the theory predicts for a level of reaching rate ``K`` under
        the switching ``law`` (layer ``phi``), at least ``floor`` (docs/verification.md,
        :mod:`petal.verification.bands`)."""

    @abstractmethod
    def period_drifts(self, run: SimulationResult, K: float, s: np.ndarray,
                      sigma) -> tuple[np.ndarray, np.ndarray] | None:
        """(t_j+1, |D_j|) per period and component, D_j = s(t_j+1) − s(t_j) + K T σ_j the drift
        of one period of held torque (``sigma(s_j, K T)`` the law's switching value); None
        where the law is not held (continuous: exact to RK4)."""

    @abstractmethod
    def describe(self, switching: str) -> str:
        """How the controller was applied, the head of the run's summary line."""


@dataclass(frozen=True)
class Continuous(ControlLoop):
    """The controller at every RK4 stage of dt."""

    dt: float

    @property
    def period(self) -> float:
        return 0.0

    @property
    def step(self) -> float:
        return self.dt

    @property
    def delay(self) -> int:
        return 0

    @property
    def measurable(self) -> bool:
        return True

    @property
    def rk4_steps(self) -> int:
        return 1

    def final_state(self, design, x0, n_steps):
        from ..codegen.host import build

        return build(design).simulate(x0, self.dt, n_steps)["x_final"]

    def run(self, design, plant, x, *, t_final, n_steps, record_every, backend, robots,
            progress):
        return run_continuous(design, plant, x, self, n_steps=n_steps,
                              record_every=record_every, backend=backend, robots=robots,
                              progress=progress)

    def samples(self, run):
        return run.t, run.U

    def band(self, law, K, phi, floor):
        """sgn: K dt/2 (RK4 moves s by K dt per step, across 0); the others: the rounding
        level ``floor``."""
        return K * self.dt / 2 if law == "sign" else floor

    def period_drifts(self, run, K, s, sigma):
        return None

    def describe(self, switching):
        return f"Continuous evaluation (every RK4 stage, dt = {self.dt:g} s, {switching})"


@dataclass(frozen=True)
class Sampled(ControlLoop):
    """The controller once per period T = ``steps``·dt, on the measurement of ``delay``
    periods before (quantised to ``quantum`` [m] when set), its torque held."""

    dt: float
    control_period: float
    steps: int
    measurement_delay: int = 0
    quantum: float | None = None

    @property
    def period(self) -> float:
        return self.control_period

    @property
    def step(self) -> float:
        return self.control_period

    @property
    def delay(self) -> int:
        return self.measurement_delay

    @property
    def measurable(self) -> bool:
        return False

    @property
    def rk4_steps(self) -> int:
        return self.steps

    def final_state(self, design, x0, n_steps):
        return compiled_final_state(design, x0, n_steps // self.steps)

    def run(self, design, plant, x, *, t_final, n_steps, record_every, backend, robots,
            progress):
        if design.actuation.wheel_loop is not None:   # the robot's PI in the plant
            return run_wheel_loop(design, x, self, t_final=t_final, record_every=record_every,
                                  backend=backend, robots=robots, progress=progress)
        return run_sampled(design, plant, x, self, t_final=t_final,
                           record_every=record_every, backend=backend, robots=robots,
                           progress=progress)

    def samples(self, run):
        return run.t_samples, run.U_samples

    def band(self, law, K, phi, floor):
        """The largest |s| on a period-2 orbit of the sampled map s ↦ s − K T sw(s)."""
        return max(orbit_band(law, K, self.control_period, phi), floor)

    def period_drifts(self, run, K, s, sigma):
        T = self.control_period
        t_j = run.t_samples
        idx = np.minimum(np.searchsorted(run.t, t_j - 1e-12 * T), len(run.t) - 1)
        s_j = s[idx]
        return t_j[1:], np.abs(np.diff(s_j, axis=0) + K * T * sigma(s_j[:-1], K * T))

    def describe(self, switching):
        return f"Sampled at T = {self.control_period:g} s ({switching}, zero-order hold)"


def orbit_band(law: str, K: float, T: float, phi: float) -> float:
    """Largest |s| on a period-2 orbit of s ↦ s − K T sw(s); 0 where the map contracts
    (docs/verification.md: sgn → K T; sat(s/φ) with K T ≥ 2φ → K T − φ; tanh(s/φ) with
    K T > 2φ → the root s* of 2s = K T tanh(s/φ); implicit → 0)."""
    reach = K * T
    edge = 2 * phi * (1 - 1e-9)    # K T = 2φ to rounding: sat's linear region flips s to −s
    if law == "sign":
        return reach
    if law == "sat":
        return reach - phi if reach >= edge else 0.0
    if law == "tanh":
        if reach <= edge:
            return 0.0
        s = reach / 2          # fixed point of s = (K T / 2) tanh(s/φ), from above
        for _ in range(200):
            s = 0.5 * reach * math.tanh(s / phi)
        return s
    return 0.0                 # implicit: lands on s = 0


def control_loop(design: Design, dt: float | None = None) -> ControlLoop:
    """The loop of ``design`` (``simulation.control_period``, its sensing) with RK4 steps of
    ``dt`` (default ``simulation.dt``)."""
    spec = design.simulation
    dt = spec.dt if dt is None else dt
    if spec.control_period <= 0:
        return Continuous(dt)
    return Sampled(dt, spec.control_period, period_steps(spec.control_period, dt),
                   spec.sensing.delay, spec.sensing.position_quantum)


def simulate(design: Design, *, t_final: float | None = None, dt: float | None = None,
             initial: InitialState | None = None, plant_robots=None, backend: str = "auto",
             record_every: int | None = None, progress: bool = False) -> SimulationResult:
    """Simulate the closed loop of ``design`` with fixed-step RK4 (its :func:`control_loop`).

    ``plant_robots`` (default: the design's) lets the plant differ from the controller's model
    (robustness runs). ``backend`` is ``"auto"`` (the compiled C runtime where a C compiler is
    found, else CasADi: :func:`.backend.resolve_backend`), ``"c"`` (:mod:`petal.codegen.host`)
    or ``"casadi"``. With ``simulation.control_period`` > 0 the loop is sampled-data
    (:mod:`.sampled`).
    """
    backend = resolve_backend(backend)
    spec = design.simulation
    t_final = spec.t_final if t_final is None else t_final
    dt = spec.dt if dt is None else dt
    record_every = spec.record_every if record_every is None else record_every
    initial = initial or spec.initial or default_initial(design)
    robots = tuple(plant_robots or design.robots)
    plant = verified_plant(design, robots)
    x = plant.initial_state(initial.positions, initial.headings, initial.speeds,
                            initial.turn_rates)
    n_steps = step_count(t_final, dt)
    check_recording(design.n_robots, n_steps, record_every)
    return control_loop(design, dt).run(design, plant, x, t_final=t_final, n_steps=n_steps,
                                        record_every=record_every, backend=backend,
                                        robots=robots, progress=progress)
