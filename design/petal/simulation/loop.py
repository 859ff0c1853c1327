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
the theory predicts, and the run's summary line.
:func:`control_loop` gives a design's loop; :func:`simulate` runs it.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..design import Design, InitialState, period_steps
from ..design.network import NetworkSettings
from ..errors import DesignError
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
    def band(self, law: str, K: float, phi: float, floor: float, *, drift: float = 0.0,
             bias: float = 0.0, entry: float | None = None, skip: int = 0,
             exponents: tuple = ()) -> float:
        """The quasi-sliding band the theory predicts for a level of reaching rate ``K`` under
        the switching ``law`` (layer ``phi``), at least ``floor`` (docs/verification.md,
        :mod:`petal.verification.bands`). A sampled loop's band comes from its discrete map
        (:func:`map_band`) with ``drift`` the largest per-period drift of the held equivalent
        control, ``bias`` the largest offset of the surface the delayed controller sees,
        ``entry`` the reaching band |s| enters (default 2 K T) and ``skip`` the periods from
        that entry to the band's window; ``exponents`` (a, b) of the fixed-time law."""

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

    def band(self, law, K, phi, floor, *, drift=0.0, bias=0.0, entry=None, skip=0,
             exponents=()):
        """sgn: K dt/2 (RK4 moves s by K dt per step, across 0); the others: the rounding
        level ``floor`` (the law is evaluated at every stage: nothing is held)."""
        return K * self.dt / 2 if law == "sign" else floor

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

    def band(self, law, K, phi, floor, *, drift=0.0, bias=0.0, entry=None, skip=0,
             exponents=()):
        """The largest |s| in the band's window of the sampled map (:func:`map_band`) with
        this loop's delay; without drift, bias or delay, the largest |s| on a period-2 orbit
        of s ↦ s − K T sw(s) (:func:`orbit_band`)."""
        T = self.control_period
        return max(map_band(law, K, T, phi, drift=drift, delay=self.measurement_delay,
                            bias=bias, entry=2 * K * T if entry is None else entry,
                            skip=skip, exponents=exponents), floor)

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


MAP_ENTRIES = 16
MAP_PERIODS = 400
MAP_SKIP = 3   # the band's window opens 3 periods after reaching (petal.verification.bands)


def map_band(law: str, K: float, T: float, phi: float, *, drift: float | np.ndarray = 0.0,
             delay: int = 0, bias: float | np.ndarray = 0.0, entry: float | None = None,
             skip: int = MAP_SKIP, exponents: tuple = ()) -> float:
    """The largest |s| the sampled map of a level's components reaches in the band's window::

        s_{j+1} = s_j − K T sw(s_{j−d} + β_j) + D_j

    (d = ``delay`` periods; implicit: sw = proj(·/(K T))). D is the drift the held torque
    adds in one period (the stale equivalent control:
    :func:`petal.verification.bands.held_drift`), β the offset of the surface a delayed
    controller computes (a stale state against the current reference). ``drift`` and ``bias``
    are either numbers, bounds tried constant of either sign and alternating over
    :data:`MAP_PERIODS` periods after the window opens, or arrays (periods × components) of
    the D_j and β_j themselves from the entry on. The map starts where reaching declares the
    surface reached, |s| ≤ ``entry`` (default 2 K T, ``verify.reaching_band``), arriving from
    above at K T per period (every phase in (entry − K T, entry], the delay line holding that
    descent), and the window opens ``skip`` periods later.

    Without drift, bias or delay this is :func:`orbit_band`'s period-2 orbit (sgn K T, sat
    K T − φ, …) or a contracting law's approach from the entry; the implicit law lands on
    s_{j+1} = D_j; one period of delay makes the implicit map s_{j+1} = s_j − s_{j−1} + D_j
    marginally stable, and its band K T again."""
    from ..law.sliding_mode import switching_function

    reach = K * T
    layer = reach if law == "implicit" else phi
    entry = 2 * reach if entry is None else entry
    phase = (np.arange(MAP_ENTRIES) + 0.5) / MAP_ENTRIES
    if np.ndim(drift) == 2 or np.ndim(bias) == 2:   # the sequences, one column per component
        shape = np.shape(drift) if np.ndim(drift) == 2 else np.shape(bias)
        D = np.repeat(np.broadcast_to(drift, shape), MAP_ENTRIES, axis=1)
        B = np.repeat(np.broadcast_to(bias, shape), MAP_ENTRIES, axis=1)
        start = np.tile(entry - reach * phase, shape[1])
    else:   # bounds: constant of either sign and alternating, both signs of the bias
        n = int(skip) + MAP_PERIODS
        alternate = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)[:, None]
        patterns = [(d, b) for d in (np.ones((n, 1)), -np.ones((n, 1)), alternate)
                    for b in (1.0, -1.0)]
        D = np.hstack([np.repeat(d * drift, MAP_ENTRIES, axis=1) for d, _ in patterns])
        B = np.hstack([np.full((n, MAP_ENTRIES), b * bias) for _, b in patterns])
        start = np.tile(entry - reach * phase, len(patterns))
    s = start
    line = [s + reach * k for k in range(delay, 0, -1)]     # the delay line, oldest first
    worst = 0.0
    for j in range(len(D)):
        seen = line[0] if delay else s
        step = reach * switching_function(seen + B[j], law, layer, backend="numpy",
                                          exponents=exponents)
        if delay:
            line = line[1:] + [s]
        s = s - step + D[j]
        if j + 1 >= skip:
            worst = max(worst, float(np.abs(s).max()))
    return worst


@dataclass(frozen=True)
class Networked(Sampled):
    """The onboard team over ``network`` (:mod:`.onboard`): every robot its own step at its
    own instants, its command held until its next; the samples are the events, the instants
    at which some robot stepped (every period for synchronous clocks)."""

    network: NetworkSettings = NetworkSettings()

    def final_state(self, design, x0, n_steps):
        raise DesignError("network: the firmware's closed-loop check replays the central "
                          "controller; a design with [network] is checked onboard "
                          "(petal generate --onboard) without it")

    def run(self, design, plant, x, *, t_final, n_steps, record_every, backend, robots,
            progress):
        from .onboard import run_networked

        return run_networked(design, plant, x, self, t_final=t_final,
                             record_every=record_every, robots=robots, progress=progress)

    def describe(self, switching):
        net = self.network
        clocks = "synchronous clocks" if net.synchronous else "asynchronous clocks"
        rate = "every period" if net.rate is None else f"{net.rate:g} Hz"
        return (f"Onboard team at T = {self.control_period:g} s ({switching}, zero-order "
                f"hold), messages {rate}, delay {net.delay:g} s, jitter {net.jitter:g} s, "
                f"loss {_loss_text(net.loss)}, {clocks}")


def _loss_text(loss) -> str:
    return f"{loss:g}" if np.ndim(loss) == 0 else "[" + ", ".join(f"{v:g}" for v in loss) + "]"


def control_loop(design: Design, dt: float | None = None) -> ControlLoop:
    """The loop of ``design`` (``simulation.control_period``, its sensing, its ``[network]``)
    with RK4 steps of ``dt`` (default ``simulation.dt``)."""
    spec = design.simulation
    dt = spec.dt if dt is None else dt
    if design.network is not None:   # the onboard team, never the central loop in its place
        from .onboard import check_networked

        check_networked(design)
        return Networked(dt, spec.control_period, period_steps(spec.control_period, dt),
                         network=design.network)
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
