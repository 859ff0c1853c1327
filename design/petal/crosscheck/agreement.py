"""``petal crosscheck``: the engine against Petal's Lagrangian plant on the same run
(docs/crosscheck.md, "The agreement report").

Both plants run the same loop: the design's compiled controller at its control period (a
continuous design at the engine step dt, so that both hold the torque over dt alike), the same
start, sensing and noise. Per level the report gives the formation-error RMS
√(mean_t ‖e_k(t)‖²) and the settling time of ``petal verify``, and for the team the peak
applied torque, the largest distance between a robot's positions in the two runs, and the
engine's wheel slip. The check ``plant-agreement`` holds when, against Petal's plant, every
level's RMS is within :data:`TOLERANCES` ``formation_rms`` (relative), every settling time
within ``settling_time`` (a level that settles in one plant only disagrees), the peak torque
within ``peak_torque``, and no robot ever more than ``position`` × the largest initial error
‖e_k(0)‖∞ of a level (at least 1 cm) from where Petal's plant has it. ``petal crosscheck``
passes when that check and every required check of verify on the engine pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._escape import one_line
from .._io import atomic_write_text, dumps_json
from ..design import Design
from ..verification.report import Check, Report

TOLERANCES = {"formation_rms": 0.01, "settling_time": 0.02, "peak_torque": 0.02,
              "position": 0.01}
POSITION_FLOOR = 0.01
"""m: the least position difference ``plant-agreement`` allows."""
"""Relative agreement ``plant-agreement`` requires, against Petal's plant."""


def relative_difference(engine: float | None, lagrangian: float | None) -> float | None:
    """|engine − lagrangian| / |lagrangian| (0 when both are 0; None when either is None)."""
    if engine is None or lagrangian is None:
        return None
    if lagrangian == 0:
        return 0.0 if engine == 0 else math.inf
    return abs(engine - lagrangian) / abs(lagrangian)


@dataclass(frozen=True)
class LevelAgreement:
    """One level in both plants: formation-error RMS [m] and settling time [s] (None: did
    not settle), with their relative differences."""

    name: str
    rms_engine: float
    rms_lagrangian: float
    rms_difference: float | None
    settling_engine: float | None
    settling_lagrangian: float | None
    settling_difference: float | None


@dataclass
class Agreement:
    """The agreement report of one design (module docstring); ``engine`` and ``lagrangian``
    are the two plants' verify reports (with their runs, for the figures)."""

    design: str
    engine: Report
    lagrangian: Report
    levels: list[LevelAgreement]
    peak_torque_engine: float
    peak_torque_lagrangian: float
    peak_torque_difference: float | None
    max_position_difference: float
    position_difference_at: dict
    position_limit: float
    wheel_slip: dict
    check: Check
    tolerances: dict = field(default_factory=lambda: dict(TOLERANCES))

    @property
    def passed(self) -> bool:
        """``plant-agreement`` and every required check of verify on the engine."""
        return self.check.passed and self.engine.passed

    def failed(self) -> list[str]:
        """Names of the failed required checks (the engine's, then ``plant-agreement``)."""
        return [c.name for c in self.engine.failed()] + ([] if self.check.passed
                                                         else [self.check.name])

    def to_dict(self) -> dict:
        return {"design": self.design, "passed": self.passed, "tolerances": self.tolerances,
                "plant_agreement": self.check, "levels": self.levels,
                "peak_torque": {"engine": self.peak_torque_engine,
                                "lagrangian": self.peak_torque_lagrangian,
                                "difference": self.peak_torque_difference},
                "max_position_difference": self.max_position_difference,
                "position_limit": self.position_limit,
                "position_difference_at": self.position_difference_at,
                "wheel_slip": self.wheel_slip,
                "engine": self.engine.to_dict(), "lagrangian": self.lagrangian.to_dict()}

    def write_json(self, path: str | Path) -> None:
        """Strict JSON (non-finite figures as ``null``)."""
        atomic_write_text(path, dumps_json(self.to_dict()))

    def __str__(self) -> str:
        def fig(v, fmt=".4g"):
            return "-" if v is None else format(v, fmt)

        def pct(v):
            return "-" if v is None else f"{100 * v:.3g} %"

        at = self.position_difference_at
        slip = self.wheel_slip
        lines = [f"petal crosscheck {one_line(self.design)} (engine mujoco): "
                 f"{'PASSED' if self.passed else 'FAILED'}; engine verify "
                 f"{'passed' if self.engine.passed else 'FAILED'}, Petal's plant "
                 f"{'passed' if self.lagrangian.passed else 'FAILED'}",
                 f"{'level':<10}{'RMS engine':>12}{'RMS Petal':>12}{'diff':>10}"
                 f"{'settle eng':>12}{'settle Pet':>12}{'diff':>10}"]
        for lv in self.levels:
            lines.append(f"{lv.name:<10}{lv.rms_engine:>12.4g}{lv.rms_lagrangian:>12.4g}"
                         f"{pct(lv.rms_difference):>10}{fig(lv.settling_engine):>12}"
                         f"{fig(lv.settling_lagrangian):>12}{pct(lv.settling_difference):>10}")
        lines += [f"peak torque: engine {self.peak_torque_engine:.4g} N m, Petal's plant "
                  f"{self.peak_torque_lagrangian:.4g} N m ({pct(self.peak_torque_difference)})",
                  f"largest position difference: {self.max_position_difference:.4g} m "
                  f"(robot {at['robot']} at t = {at['t']:.4g} s; allowed "
                  f"{self.position_limit:.3g} m)",
                  f"engine wheel slip: peak {slip['peak']:.3g} m/s, RMS {slip['rms']:.3g} m/s, "
                  f"{100 * slip['slipping_fraction']:.3g} % of the samples over "
                  f"{slip['threshold']:g} m/s"]
        traction = next(c for c in self.lagrangian.checks if c.name == "traction")
        lines.append(f"traction in Petal's plant: largest ratio {traction.value:.4g} "
                     f"({traction.detail})")
        mark = "ok  " if self.check.passed else "FAIL"
        lines.append(f"  [{mark}] {self.check.name}: {self.check.detail}")
        for c in self.engine.checks:
            if c.required and not c.passed:
                lines.append(f"  [FAIL] engine {c.name}: value {fig(c.value)} limit "
                             f"{fig(c.limit)}")
        return "\n".join(lines)


def same_loop(design: Design) -> Design:
    """The loop both plants run: the design's, a continuous one sampled at the engine step."""
    if design.simulation.control_period > 0:
        return design
    return design.replace_source("simulation", control_period=design.simulation.dt)


def formation_rms(run, level: str) -> float:
    """√(mean over samples of ‖e_k(t)‖²) of one level of a run [m]."""
    e = run.level(level)["e"]
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def position_difference(engine_run, lagrangian_run) -> tuple[float, dict]:
    """The largest ‖p_i(engine) − p_i(Petal)‖ over the common samples, and where it was."""
    n = engine_run.design.n_robots
    rows = min(len(engine_run.t), len(lagrangian_run.t))
    gap = (engine_run.X[:rows] - lagrangian_run.X[:rows]).reshape(rows, n, 2)
    distance = np.hypot(gap[..., 0], gap[..., 1])
    k, i = np.unravel_index(int(np.argmax(distance)), distance.shape)
    return float(distance[k, i]), {"t": float(engine_run.t[k]), "robot": int(i) + 1}


def position_limit(lagrangian_run) -> float:
    """The position difference ``plant-agreement`` allows [m] (module docstring)."""
    scale = max(float(np.abs(lagrangian_run.level(lv.name)["e"][0]).max())
                for lv in lagrangian_run.design.topology.levels if lv.size)
    return max(POSITION_FLOOR, TOLERANCES["position"] * scale)


def agreement_check(levels: list[LevelAgreement], torque_difference: float | None,
                    gap: float, gap_limit: float) -> Check:
    """``plant-agreement`` (module docstring): value the largest relative difference."""
    tol = TOLERANCES
    misses, worst = [], 0.0
    for lv in levels:
        if lv.rms_difference is None or lv.rms_difference > tol["formation_rms"]:
            misses.append(f"{lv.name} RMS")
        if (lv.settling_engine is None) != (lv.settling_lagrangian is None) or (
                lv.settling_difference is not None
                and lv.settling_difference > tol["settling_time"]):
            misses.append(f"{lv.name} settling")
        worst = max([worst] + [d for d in (lv.rms_difference, lv.settling_difference)
                               if d is not None])
    if torque_difference is None or torque_difference > tol["peak_torque"]:
        misses.append("peak torque")
    if not gap <= gap_limit:
        misses.append(f"positions ({gap:.3g} m apart)")
    worst = max(worst, torque_difference if torque_difference is not None else math.inf)
    detail = (f"against Petal's plant: formation-error RMS within "
              f"{100 * tol['formation_rms']:g} %, settling within "
              f"{100 * tol['settling_time']:g} %, peak torque within "
              f"{100 * tol['peak_torque']:g} %, positions within {gap_limit:.3g} m"
              + (f"; outside: {', '.join(misses)}" if misses else ""))
    return Check("plant-agreement", not misses, worst, None, detail)


def crosscheck(design: Design, *, t_final: float | None = None,
               progress: bool = False) -> Agreement:
    """Run ``design`` on MuJoCo and on Petal's Lagrangian plant in the same loop from the
    design's own start and compare them (module docstring)."""
    from ..verification.verifier import verify_start

    loop = same_loop(design)
    engine = verify_start(loop.replace_source("verify", plant="mujoco"), progress=progress,
                          t_final=t_final)
    lagrangian = verify_start(loop.replace_source("verify", plant="lagrangian"), backend="c",
                              progress=progress, t_final=t_final)
    levels = []
    for mine, theirs in zip(engine.levels, lagrangian.levels, strict=True):
        rms = formation_rms(engine.run, mine.name), formation_rms(lagrangian.run, mine.name)
        levels.append(LevelAgreement(mine.name, *rms, relative_difference(*rms),
                                     mine.settling_time, theirs.settling_time,
                                     relative_difference(mine.settling_time,
                                                         theirs.settling_time)))
    torque = relative_difference(engine.peak_torque, lagrangian.peak_torque)
    gap, at = position_difference(engine.run, lagrangian.run)
    limit = position_limit(lagrangian.run)
    slip = engine.simulation["wheel_slip"]
    return Agreement(design.name, engine, lagrangian, levels, engine.peak_torque,
                     lagrangian.peak_torque, torque, gap, at, limit, slip,
                     agreement_check(levels, torque, gap, limit))
