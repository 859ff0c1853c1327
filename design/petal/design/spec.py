"""What a design is: frozen data for the team, formation, trajectory, gains, robots, the
simulation and the verification settings (docs/design-file.md).

:mod:`petal.design.loader` builds a :class:`Design` from a design file and validates every
value, so every later stage can trust it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .. import expr
from .._io import atomic_write_text
from ..errors import DesignError
from ..model.cbt import CBT
from ..model.potential import PotentialSpec
from ..model.robot import RobotParams
from ..model.topology import Topology
from .actuation import TORQUE, Actuation
from .fixed_time import FIXED_TIME, fixed_time_bound
from .html import design_html
from .network import NetworkSettings
from .safety import NO_SAFETY, SafetySettings, StartWalls
from .sensing import SensingSpec
from .summary import text_summary
from .toml_writer import to_toml
from .twisting import SUPER_TWISTING, super_twisting_gains


@dataclass(frozen=True)
class LevelGains:
    """Resolved gains of one level k: λ_k, δ_k and its time-scale factor ε_k (ε_c = 1); with
    ``gains.switching`` super-twisting also k1_k, k2_k (0 for the first-order laws) and the
    Lipschitz bound L_k their default was chosen for (:func:`super_twisting_gains`); with
    ``gains.switching = "fixed-time"`` the exponents (a, b) of its reaching law (() for the
    other laws, :mod:`petal.design.fixed_time`)."""

    name: str
    lam: float
    delta: float
    epsilon: float
    k1: float = 0.0
    k2: float = 0.0
    lipschitz: float = 0.0
    exponents: tuple[float, float] | tuple[()] = ()

    @property
    def reaching_rate(self) -> float:
        """K_k = δ_k / ε_k, the |ṡ| of the reaching phase."""
        return self.delta / self.epsilon

    @property
    def fixed_time_bound(self) -> float:
        """T_max,k = (1/(1 − a) + 1/(b − 1))/K_k of the fixed-time law (inf for the others)."""
        if not self.exponents:
            return float("inf")
        return fixed_time_bound(self.reaching_rate, *self.exponents)


@dataclass(frozen=True)
class Gains:
    """Gains as written: λ and δ per level (leaves up, centroid last), ε from the root down."""

    lam: tuple[float, ...]
    delta: tuple[float, ...]
    epsilon: tuple[float, ...]
    switching: str = "sign"
    boundary_layer: float = 0.05
    time_scaled: bool = False
    k1: tuple[float, ...] | None = None          # super-twisting, per level as written
    k2: tuple[float, ...] | None = None
    lipschitz: tuple[float, ...] = ()            # L per level as written (super-twisting)
    exponents: tuple[float, float] = (0.5, 1.5)  # (a, b) of the fixed-time law

    @property
    def super_twisting(self) -> bool:
        """Whether the law is super-twisting (explicit or implicit): a law with an integral
        state per component of Z (:mod:`petal.law.sliding_mode`)."""
        return self.switching in SUPER_TWISTING

    @property
    def fixed_time(self) -> bool:
        """Whether the reaching law is the fixed-time ṡ = −K(sig(s)^a + sig(s)^b)."""
        return self.switching == FIXED_TIME


@dataclass(frozen=True)
class InitialState:
    """p(0), θ(0), v(0), θ̇(0) per robot (arrays of shape (n, 2), (n,), (n,), (n,)); ``seed``
    and ``box`` [m] when drawn at random (:func:`random_initial`), None when given."""

    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray
    turn_rates: np.ndarray
    seed: int | None = None
    box: tuple[float, float] | None = None

    @classmethod
    def random(cls, rng: np.random.Generator, centre: np.ndarray,
               box: tuple[float, float] | None, n: int,
               walls: StartWalls | None = None) -> InitialState:
        """The one random-start policy (``[simulation.initial]`` seed/box, the default start,
        every sweep run): positions uniform in the ``box`` (width, height) centred on
        ``centre``, headings uniform in [−π, π), at rest; drawn in that order from ``rng``.

        With ``walls`` (a design with ``[safety] boundary``, :func:`start_walls`) robot by
        robot, each position uniform in the box ∩ its rectangle ``walls.region[i]`` and
        redrawn until it is more than ``walls.spacing[i][j]`` from every robot placed before
        it (at most ``walls.max_tries`` draws in all; a DesignError when the team does not
        fit), then the headings: a start the filter's barriers and walls hold from t = 0."""
        if walls is None:
            positions = np.asarray(centre, float) + (rng.random((n, 2)) - 0.5) * np.asarray(box)
            return cls(positions, rng.uniform(-math.pi, math.pi, n), np.zeros(n), np.zeros(n))
        placed: list[np.ndarray] = []
        for _ in range(walls.max_tries):
            i = len(placed)
            if i == n:
                break
            x_lo, x_hi, y_lo, y_hi = walls.region[i]
            if box is not None:
                half = 0.5 * np.asarray(box, float)
                x_lo, x_hi = max(x_lo, centre[0] - half[0]), min(x_hi, centre[0] + half[0])
                y_lo, y_hi = max(y_lo, centre[1] - half[1]), min(y_hi, centre[1] + half[1])
            if not (x_lo <= x_hi and y_lo <= y_hi):
                raise DesignError(f"simulation.initial.box: no room for robot {i + 1} inside "
                                  "both the box and the safety boundary")
            p = rng.uniform([x_lo, y_lo], [x_hi, y_hi])
            if all(np.linalg.norm(p - q) > walls.spacing[i][j] for j, q in enumerate(placed)):
                placed.append(p)
        if len(placed) < n:
            raise DesignError(f"simulation.initial: {n} robots do not fit inside the safety "
                              f"boundary {walls.spacing_text} (placed {len(placed)} in "
                              f"{walls.max_tries} draws)")
        return cls(np.array(placed), rng.uniform(-math.pi, math.pi, n), np.zeros(n),
                   np.zeros(n))


def random_initial(n: int, centre: np.ndarray, seed: int, box: tuple[float, float],
                   walls: StartWalls | None = None) -> InitialState:
    """The random start of ``[simulation.initial]`` (seed, box): :meth:`InitialState.random`
    from ``numpy.random.default_rng(seed)``, remembering its seed and box."""
    start = InitialState.random(np.random.default_rng(seed), centre, box, n, walls)
    return dataclasses.replace(start, seed=seed, box=(float(box[0]), float(box[1])))


@dataclass(frozen=True)
class SimulationSpec:
    t_final: float = 20.0
    dt: float = 1e-4
    record_every: int = 1
    state: str = "constraint-exact"
    initial: InitialState | None = None
    control_period: float = 0.0
    sensing: SensingSpec = SensingSpec()

    @property
    def steps_per_period(self) -> int:
        """m = T/dt, RK4 steps per control period (0 when continuous)."""
        return period_steps(self.control_period, self.dt) if self.control_period > 0 else 0


@dataclass(frozen=True)
class VerifySpec:
    settle_tol: float = 0.01
    reaching_band: float = 2.0
    reaching_slack: float = 3.0
    reaching_drift: float = 0.05
    min_distance: float = 0.0
    max_torque: float | None = None
    checks: tuple[str, ...] | None = None
    uncertainty: dict = field(default_factory=dict)
    uncertainty_seed: int = 0
    separation: float | None = None
    initial_states: int = 1
    shape_tolerance: float | None = None
    plant: str = "lagrangian"          # or "mujoco": the physics engine (petal.engine)
    require_traction: bool = False     # `traction` required, not informational


@dataclass(frozen=True)
class TargetSpec:
    """The microcontroller a control call is budgeted on (``[target]``): ``clock_hz`` [Hz] and
    ``max_load``, the share of one control period a call may take."""

    clock_hz: float = 168e6
    max_load: float = 0.5

    def budget(self, period: float) -> float:
        """Instructions one control call may take per ``period`` [s]: max_load · period ·
        clock_hz, counting one cycle per instruction (so the instruction count, a lower bound
        of the cycles, must stay under it)."""
        return self.max_load * period * self.clock_hz


@dataclass(frozen=True, eq=False)
class Design:
    """A complete formation-control design (frozen).

    ``basis`` is the paper's ξ, shape (n, 2); ``trajectory`` the two expressions of z_cd(t);
    ``robots`` one :class:`RobotParams` per robot, in robot order; ``potential`` the
    collision-avoidance term (:mod:`petal.model.potential`), None when off.
    """

    name: str
    topology: Topology
    cbt: CBT
    basis: np.ndarray
    trajectory: tuple[expr.Expression, expr.Expression]
    gains: Gains
    robots: tuple[RobotParams, ...]
    simulation: SimulationSpec
    verify: VerifySpec
    description: str = ""
    source: dict = field(default_factory=dict, repr=False)
    potential: PotentialSpec | None = None
    torque_limits: tuple[float | None, ...] = ()
    sweep: Any = None   # petal.design.sweep.SweepSpec of the [sweep] section, None without one
    safety: SafetySettings = NO_SAFETY   # [safety] (petal.design.safety); method "none" without
    target: TargetSpec = TargetSpec()    # [target]: the MCU the control call is budgeted on
    # The loader that built this design (petal.design.loader.from_dict): copies with changed
    # keys are validated exactly as the original.
    rebuild: Callable[[dict], Design] | None = field(default=None, repr=False)
    # [requirements] (petal.requirements.spec.Requirement), checked against this design
    requirements: tuple = ()
    # [certificate] (petal.design.certificate.CertificateSpec), None without the section
    certificate: Any = None
    # [simulation.plant]: (parameter, one relative error per robot) of the simulated robots
    plant_errors: tuple = ()
    # robot.interface and its limits and wheel loop (petal.design.actuation); torque by default
    actuation: Actuation = TORQUE
    # [network]: the onboard team's messages (petal.design.network); None: the central loop
    network: NetworkSettings | None = None

    @property
    def n_robots(self) -> int:
        return self.topology.n_robots

    def level_gains(self) -> tuple[LevelGains, ...]:
        """λ_k, δ_k, ε_k per level, deepest first, centroid last (docs/concepts.md)."""
        out = []
        for i, level in enumerate(self.topology.levels):
            eps = 1.0 if level.depth is None else math.prod(self.gains.epsilon[:level.depth + 1])
            lam, delta = self.gains.lam[i], self.gains.delta[i]
            if self.gains.time_scaled:
                lam, delta = lam / eps, delta / eps
            k1 = k2 = lipschitz = 0.0
            if self.gains.super_twisting:
                # L_k = L/ε_k as K_k = δ_k/ε_k (and L/ε_k² with time_scaled, as δ_k/ε_k²):
                # the faster level rejects the larger perturbation rate
                scale = eps * eps if self.gains.time_scaled else eps
                lipschitz = self.gains.lipschitz[i] / scale
                k1, k2 = super_twisting_gains(lipschitz)
                if self.gains.k1 is not None:
                    k1 = self.gains.k1[i]
                if self.gains.k2 is not None:
                    k2 = self.gains.k2[i]
            out.append(LevelGains(level.name, lam, delta, eps, k1, k2, lipschitz,
                                  self.gains.exponents if self.gains.fixed_time else ()))
        return tuple(out)

    @cached_property
    def symbolic(self):
        """The CasADi derivation (:class:`petal.law.derive.Derivation`), built on first use."""
        from ..law.derive import derive

        return derive(self)

    @property
    def controller(self):
        """``casadi.Function`` controller(t, X, Xdot, theta, thetadot) -> U (docs/concepts.md)."""
        return self.symbolic.controller

    def simulated_robots(self) -> tuple[RobotParams, ...] | None:
        """``[simulation.plant]``: the simulated robots, each parameter the model's times
        (1 + its error); None without the section (the plant is the model)."""
        if not self.plant_errors:
            return None
        from ..model.robot import perturbed_robots

        return perturbed_robots(self.robots, self.plant_errors, "simulation.plant")

    def desired_shape(self) -> np.ndarray:
        """Z_d's shape part Φ_M ξ (all levels but the centroid), as a 2(n−1) vector."""
        return self.cbt.apply(self.basis.reshape(-1))[:-2]

    def fingerprint(self) -> str:
        """sha256 of the design's canonical content (not of the file's bytes)."""
        blob = json.dumps(self.source, sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    def with_gains(self, **changes: Any) -> Design:
        """A copy with gains changed, e.g. ``design.with_gains(epsilon=[0.05, 0.1])``."""
        source = json.loads(json.dumps(self.source))
        source.setdefault("gains", {}).update(changes)
        return self.rebuild(source)

    def replace_source(self, section: str, **changes: Any) -> Design:
        """A copy with keys of one design-file section changed (dotted section names)."""
        source = json.loads(json.dumps(self.source))
        section_table(source, section, section).update(changes)
        return self.rebuild(source)

    def to_toml(self) -> str:
        """The design as a TOML design file (what :func:`load` reads back)."""
        return to_toml(self.source)

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_toml` to ``path`` (whole, then renamed)."""
        return atomic_write_text(path, self.to_toml())

    def summary(self) -> str:
        """The design in text: team, levels and gains, switching, controller size."""
        return text_summary(self)

    def _repr_html_(self) -> str:
        return design_html(self)

    def __repr__(self) -> str:
        sizes = "/".join(str(2 * lv.size) for lv in self.topology.levels)
        return (f"<Design {self.name!r}: {self.n_robots} robots, "
                f"{len(self.topology.groups)} groups, {len(self.topology.levels)} levels "
                f"(Z sizes {sizes})>")


def section_table(source: dict, section: str, where: str) -> dict:
    """The table of dotted ``section`` inside design data ``source`` ("" is the top level),
    created where missing; ``where`` names the caller's key in the error."""
    table = source
    for part in section.split(".") if section else []:
        table = table.setdefault(part, {})
        if not isinstance(table, dict):
            raise DesignError(f"{where}: {part!r} is not a section")
    return table


def period_steps(period: float, dt: float) -> int:
    """m = T/dt, RK4 steps per control period; refused unless dt divides T to rounding,
    |T/dt − round(T/dt)| ≤ 1e-9·T/dt."""
    ratio = period / dt
    m = int(round(ratio))
    if m < 1 or abs(ratio - m) > 1e-9 * ratio:
        raise DesignError(f"simulation.control_period: {period:g} s is not a whole multiple of "
                          f"simulation.dt = {dt:g} s (T/dt = {ratio:.12g}); the torque is held "
                          "over whole RK4 steps")
    return m


def replace(design: Design, **changes: Any) -> Design:
    """``dataclasses.replace`` for designs (drops cached derivations)."""
    return dataclasses.replace(design, **changes)
