"""A recorded closed-loop run, the sliding surfaces along it, and when it diverged."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._io import atomic_path
from ..codegen.numpy_eval import evaluate
from ..design import Design
from ..model.robot import RobotParams

if TYPE_CHECKING:
    from .loop import ControlLoop

DIVERGENCE_LIMIT = 1e6   # m, m/s, rad, rad/s: a recorded state beyond this has diverged
FIELDS = ("X", "Xdot", "theta", "thetadot")


def with_command_rates(plant, rec: dict) -> dict:
    """``rec`` with Ẋ and θ̇ taken from the applied command where the plant is kinematic (its
    state has no velocity: :attr:`petal.model.plant.Plant.rates`), as it is otherwise."""
    if plant.rates is None:
        return rec
    Xdot, thetadot = plant.rates(rec["theta"], rec["U"])
    return {**rec, "Xdot": Xdot, "thetadot": thetadot}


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
    loop: ControlLoop | None = None           # the loop the run closed (petal.simulation.loop)
    t_samples: np.ndarray | None = None       # sampled runs: t_j of every control period
    U_samples: np.ndarray | None = None       # … and the controller's torque U_j (P, 2n)
    torque_limits: tuple = ()                 # the plant's ±max_torque per robot (or None)
    diverged_at: float | None = None          # the run ended early here (petal.simulation.sampled)
    integral_samples: np.ndarray | None = None  # super-twisting: the v_j each period read (P, 2n)
    # estimated velocities (simulation.sensing.velocities): [Ẋ̂, θ̇̂] each period's law read (P, 3n)
    velocity_estimates: np.ndarray | None = None

    def integral_at(self, times: np.ndarray) -> np.ndarray | None:
        """The super-twisting integral state v the controller held at ``times`` (that of the
        period each time falls in; None for a stateless law)."""
        if self.integral_samples is None:
            return None
        T = self.control_period
        j = np.clip(np.floor(np.asarray(times) / T + 1e-9).astype(int), 0,
                    len(self.integral_samples) - 1)
        return self.integral_samples[j]

    @property
    def control_period(self) -> float:
        """T (s) of the run's loop; 0: the controller was evaluated at every RK4 stage."""
        return self.loop.period

    def control_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """(t_j, U_j): the controller's samples, commanded (the records when continuous)."""
        return self.loop.samples(self)

    def applied_samples(self) -> np.ndarray:
        """The torques the motors applied at the control samples (saturated at the limits); a
        velocity design's commands (the controller scales them into the robots' limits)."""
        from ..model.plant import applied_torque

        if self.design.actuation.velocity:   # within its limits already (the controller's)
            return self.control_samples()[1]
        return applied_torque(self.control_samples()[1], self.torque_limits)

    def level(self, name: str) -> dict[str, np.ndarray]:
        """e_k, ė_k, s_k and V_k of the level called ``name`` (``"intra"``, ``"centroid"``…)."""
        for lv in self.design.topology.levels:
            if lv.name == name:
                sl = lv.slice()
                s = self.s[:, sl]
                with np.errstate(over="ignore"):   # V of a diverged run may be inf
                    V = 0.5 * np.sum(s * s, axis=1)
                out = {"e": self.e[:, sl], "edot": self.edot[:, sl], "s": s, "V": V}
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

    def save(self, path: str | Path, dtype: type = np.float64, progress: bool = False) -> int:
        """Write the arrays to a ``.npz`` file (written whole, then renamed; uncompressed: zlib
        took 24 s for 200,001 samples of the paper's case and saved a third); ``dtype``
        ``np.float32`` halves it (``t`` and ``dt`` stay double). ``progress`` says the size
        before writing. Returns the file's size in bytes."""
        from ..progress import Phase

        arrays = {k: getattr(self, k) for k in ("X", "Xdot", "theta", "thetadot", "U", "e",
                                                  "edot", "s", "x_final")}
        for lv in self.design.topology.levels:
            arrays[f"V_{lv.name}"] = self.level(lv.name)["V"]
        if self.potential is not None:
            arrays["Fpot"], arrays["Fpot_dot"] = self.potential, self.potential_rate
        arrays = {k: np.asarray(v, dtype) for k, v in arrays.items()}
        with Phase(f"simulate {self.design.name}: writing {len(self.t):,} samples "
                   f"({self.saved_size(dtype) / 1e6:.0f} MB; --record-every N and --npz-float32 "
                   f"make it smaller) to {path}", progress), \
                atomic_path(path) as tmp, open(tmp, "wb") as f:   # a file object: no suffix
            np.savez(f, dt=self.dt, t=self.t, **arrays)
        return Path(path).stat().st_size

    def saved_size(self, dtype: type = np.float64) -> int:
        """About the bytes :meth:`save` writes (the arrays' own size)."""
        columns = sum(getattr(self, k).shape[1] for k in ("X", "Xdot", "theta", "thetadot",
                                                            "U", "e", "edot", "s"))
        columns += len(self.design.topology.levels)
        if self.potential is not None:
            columns += 2 * self.potential.shape[1]
        return len(self.t) * (columns * np.dtype(dtype).itemsize + 8)


def first_bad_row(rec: dict[str, np.ndarray]) -> int | None:
    """Index of the first record whose state is non-finite or beyond DIVERGENCE_LIMIT."""
    bad = np.zeros(len(rec["X"]), bool)
    for key in FIELDS:
        v = rec[key]
        bad |= ~np.all(np.isfinite(v) & (np.abs(v) <= DIVERGENCE_LIMIT), axis=1)
    idx = np.nonzero(bad)[0]
    return int(idx[0]) if idx.size else None


def sliding_surfaces(design: Design, t: np.ndarray, X: np.ndarray, Xdot: np.ndarray):
    """e, ė, s (and F_pot, dF_pot/dt with a potential) at every sample (see
    petal.codegen.numpy_eval)."""
    wanted = (0, 1, 2) if design.potential is None else (0, 1, 2, 6, 7)
    out = evaluate(design.symbolic.surfaces, t, X, Xdot, outputs=wanted)
    return (*out, None, None) if design.potential is None else tuple(out)
