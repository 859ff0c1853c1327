"""The facts of one run that verification judges: one interface, two roads to it.

:func:`petal.verification.verifier.report_of` builds every check and the report from a
:class:`RunFacts`, whichever road the run took:

* :class:`RecordedFacts` — a recorded run (:class:`petal.simulation.SimulationResult`, on
  either backend, continuous or sampled, Petal's plant or the physics engine): every figure
  from the recorded samples;
* :class:`MeasuredFacts` — a run measured while it integrated
  (:class:`petal.simulation.measured.Measures`, the compiled measuring loop): the same figures
  from the loop's reductions (per level and sample the trace, per component the last exit from
  the reaching band, per pair the closest approach, the peaks), without recording every step.

The tests (``tests/verification/test_measured.py``, ``tests/sweeps/test_measured_rows.py``) hold
every figure and check of the two equal on the same run.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict
from types import SimpleNamespace

import numpy as np

from ..design import Design
from ..native.abi import TRACE_FIELDS
from ..simulation.loop import Continuous, ControlLoop
from ..simulation.measured import Measures
from ..simulation.pairs import PairMinima, design_pair_radius
from ..simulation.result import SimulationResult
from .bands import annotate_bands, team_window, torque_figures
from .levels import level_report, measure_levels
from .metrics import approach_times, decay_rate, level_torques, pair_minima, stays_below
from .reaching import ReachingLaw, law_kind
from .report import LevelReport
from .traction import run_traction
from .verdict_entries import measured_requirements, recorded_requirements

_COL = {name: i for i, name in enumerate(TRACE_FIELDS)}


class RunFacts(ABC):
    """What a run gives verification: the loop it closed, its sample times, the per-level
    figures, and each quantity a check compares (the methods below)."""

    design: Design
    loop: ControlLoop
    t: np.ndarray             # sample times
    run: SimulationResult | None = None   # the recorded run (for plots), None when measured

    @property
    def dt(self) -> float:
        return self.loop.dt

    @abstractmethod
    def levels(self) -> list[LevelReport]:
        """Every level's figures (reaching, envelope, settling, decay, chatter, bands)."""

    @abstractmethod
    def drift_torque_peak(self) -> float:
        """Peak |τ| of the share of U cancelling the robots' own dynamics (A Ẋ + C)."""

    @abstractmethod
    def pair_distances(self) -> tuple[PairMinima, Callable[[int, int], float]]:
        """The record of the pairs within R (:mod:`petal.simulation.pairs`: their least
        distances) and the time of each pair's closest approach."""

    @abstractmethod
    def ends(self) -> SimpleNamespace:
        """The run's first and last samples for the world-frame checks: ``t``, ``dt`` and the
        positions ``X`` (2 × 2n)."""

    @abstractmethod
    def torque(self, levels: list[LevelReport]) -> dict:
        """Torque chatter, saturated fractions and peaks (:func:`.bands.torque_figures`)."""

    @abstractmethod
    def constraint_drift(self) -> float:
        """max |d θ̇ − (−sθ ẋ + cθ ẏ)| over the run."""

    @abstractmethod
    def traction(self) -> np.ndarray:
        """The largest traction ratio ρ of a wheel at each sample."""

    @abstractmethod
    def potential_series(self, levels: list[LevelReport]) -> dict[str, tuple]:
        """Per level carrying the potential: the largest ‖e‖ of a 2-vector at each sample, and
        ‖e_k‖∞, ‖F_pot,k‖∞ at t_final (:func:`.potential_checks.potential_figures`)."""

    @abstractmethod
    def requirements(self) -> list[dict]:
        """Each ``[requirements]`` entry's robustness on the run."""

    @property
    def diverged_at(self) -> float | None:
        return None

    @property
    def torque_limits(self) -> tuple:
        return self.design.torque_limits

    @abstractmethod
    def record_gap(self, step: float) -> float:
        """(record_every − 1) RK4 steps in units of the controller's ``step``: how late a
        reaching time can read at the samples (:func:`.levels.level_checks`)."""

    def simulation(self, band_window: str) -> dict:
        """The report's ``simulation`` section (``band_window``: where the bands were
        measured)."""
        return {"t_final": float(self.t[-1]), "dt": self.dt, "state": self.state,
                "backend": self.backend, "wall_time": self.wall_time, "samples": len(self.t),
                "control_period": self.loop.period,
                "sensing": asdict(self.design.simulation.sensing),
                "torque_limits": list(self.torque_limits), "band_window": band_window,
                "plant": self.design.verify.plant}


class RecordedFacts(RunFacts):
    """The facts of a recorded run."""

    def __init__(self, run: SimulationResult):
        self.run, self.design, self.loop, self.t = run, run.design, run.loop, run.t
        self.state, self.backend, self.wall_time = run.state, run.backend, run.wall_time
        self._shares = level_torques(run)

    @property
    def diverged_at(self) -> float | None:
        return self.run.diverged_at

    @property
    def torque_limits(self) -> tuple:
        return self.run.torque_limits

    def levels(self):
        spec = self.design.verify
        return measure_levels(self.run, spec.reaching_band, spec.settle_tol,
                              spec.reaching_slack, self._shares)

    def drift_torque_peak(self):
        return self._shares["drift"]

    def pair_distances(self):
        run = self.run
        record = pair_minima(run.X, design_pair_radius(self.design, run.X[0]))
        return record, approach_times(run.t, record)

    def ends(self):
        return self.run

    def torque(self, levels):
        return torque_figures(self.run, levels)

    def constraint_drift(self):
        return float(self.run.constraint_drift().max())

    def traction(self):
        return run_traction(self.run)

    def potential_series(self, levels):
        run, series = self.run, {}
        for lv in levels:
            if lv.name not in self.design.potential.levels:
                continue
            data = run.level(lv.name)
            vec = np.linalg.norm(data["e"].reshape(len(run.t), -1, 2), axis=2)
            series[lv.name] = (vec.max(axis=1), float(np.abs(data["e"][-1]).max()),
                               float(np.abs(data["Fpot"][-1]).max()))
        return series

    def requirements(self):
        return recorded_requirements(self.design, self.run)

    def record_gap(self, step):
        return (self.design.simulation.record_every - 1) * self.run.dt / step

    def simulation(self, band_window):
        out = super().simulation(band_window)
        if "engine" in self.run.meta:
            out["wheel_slip"] = {k: v for k, v in self.run.meta["engine"].items()
                                 if k != "per_sample"}
        return out


class MeasuredFacts(RunFacts):
    """The facts of a measured run ``m`` of ``design`` (continuous, Petal's plant, no safety
    filter: :func:`petal.simulation.measured.supported`), ``wall_time`` its wall time."""

    def __init__(self, design: Design, m: Measures, wall_time: float = 0.0):
        self.design, self.m, self.t = design, m, m.t
        self.loop = Continuous(m.dt)
        self.state, self.backend, self.wall_time = m.state, "c", wall_time

    def levels(self):
        levels = self._level_reports()
        m, index = self.m, {lv.name: k for k, lv in enumerate(self.design.topology.levels)}
        s_max = self._series("s_max")
        annotate_bands(self.design, m.dt, m.t, levels, {
            lv.name: (s_max[lv.name], float(m.z_peak[index[lv.name]]),
                      float(m.zdot_peak[index[lv.name]])) for lv in levels})
        return levels

    def _level_reports(self) -> list[LevelReport]:
        """Per-level figures of :func:`.levels.measure_levels` (continuous branch) from the
        trace of each level and the per-component last exits from the reaching band."""
        design, m = self.design, self.m
        spec, t, dt = design.verify, m.t, m.dt
        s0 = m.probe_part("first", "s")
        out = []
        for k, (lv, g) in enumerate(zip(design.topology.levels, design.level_gains(),
                                        strict=True)):
            sl = lv.slice()
            if sl.stop == sl.start:
                continue
            trace = m.trace[:, k]
            K = g.reaching_rate
            band = spec.reaching_band * K * dt
            reach = stays_below(t, trace[:, _COL["s_max"]], band)
            rate_max = float(m.rate_max[k]) if design.potential is not None else None
            robust = (design.potential is not None and design.potential.mode == "robust"
                      and lv.name in design.potential.levels)
            K_eff = K - rate_max if robust else K
            law = ReachingLaw(law_kind(design.gains.switching), K_eff,
                              design.gains.boundary_layer, band, exponents=g.exponents)
            abs_s0 = np.abs(s0[sl])
            closed = law.closed_form(float(abs_s0.max()))
            bound = law.bound(float(np.linalg.norm(s0[sl])))
            comp_err = None
            if reach is not None and not robust:
                per = [_after_last(t, int(i)) for i in m.last_above[sl]]
                errs = np.array([abs(p - law.entry_time(float(x)))
                                 for p, x in zip(per, abs_s0, strict=True)])
                comp_err = float(errs.max()) / dt
            env_t = t if reach is None else t[t <= reach]
            env_t = env_t[env_t < law.envelope_end(t, trace[:, [_COL["s_min"]]])]
            K_env = max(law.envelope_rate, 0.0)
            lag = spec.reaching_slack * dt
            V = trace[:, _COL["V"]]
            shifted = np.clip(np.sqrt(V[0]) - K_env * np.maximum(env_t - lag, 0)
                              / math.sqrt(2), 0, None) ** 2
            envelope = np.clip(np.sqrt(V[0]) - K_env * env_t / math.sqrt(2), 0, None) ** 2
            viol = float(np.max(V[:len(env_t)] - envelope)) if len(env_t) else 0.0
            slack_viol = float(np.max(V[:len(env_t)] - shifted)) if len(env_t) else 0.0
            err_inf = trace[:, _COL["r_max"]]
            settle = stays_below(t, err_inf, spec.settle_tol * max(1.0, float(err_inf[0])))
            floor = max(20 * band / g.lam, 1e-9)
            rate = (None if reach is None
                    else decay_rate(t, trace[:, _COL["r_norm"]], reach, floor))
            chat = None
            if reach is not None and t[-1] > reach:
                start = int(np.searchsorted(t, reach, "left"))   # first sample with t ≥ reach
                flips = float(trace[start + 1:, _COL["flips"]].sum())
                chat = float(flips / ((sl.stop - sl.start) * max(t[-1] - reach, dt)))
            out.append(level_report(
                g, law, reaching_band=band, reaching_time=reach, reaching_closed_form=closed,
                reaching_bound=bound, reaching_error_dt=comp_err, settling_time=settle,
                decay_rate=rate, lyapunov_worst_violation=max(viol, 0.0),
                chattering_hz=chat, torque_peak=float(m.torque_peak[k]),
                lyapunov_slack_violation=slack_viol, potential_rate_max=rate_max,
                reaching_rate_effective=K_eff,
                fixed_time_bound=g.fixed_time_bound if design.gains.fixed_time else None))
        return out

    def _series(self, column: str) -> dict[str, np.ndarray]:
        index = {lv.name: k for k, lv in enumerate(self.design.topology.levels)}
        return {name: self.m.trace[:, k, _COL[column]] for name, k in index.items()}

    def drift_torque_peak(self):
        return self.m.drift_torque_peak

    def pair_distances(self):
        return self.m.pairs, approach_times(self.m.t, self.m.pairs)

    def ends(self):
        m, n = self.m, self.design.n_robots
        return SimpleNamespace(t=m.t[[0, -1]], dt=m.dt,
                               X=np.stack([m.outputs_first[:2 * n], m.outputs_last[:2 * n]]))

    def torque(self, levels):
        """:func:`.bands.torque_figures` of a continuous run (every sample a control sample)."""
        m = self.m
        start, label = team_window(m.dt, m.t, levels)
        after = m.t >= start
        change = m.torque_change[1:][after[1:]]
        saturated = m.saturated > 0
        return {"torque_chatter": float(change.max()) if change.size else 0.0,
                "saturated_fraction": float(saturated.mean()),
                "saturated_fraction_after_reaching": float(saturated[after].mean())
                if after.any() else 0.0,
                "saturated_samples_after_reaching": int(saturated[after].sum()),
                "peak_torque": m.peak_applied, "peak_commanded_torque": m.peak_commanded,
                "window": label, "window_start": start}

    def constraint_drift(self):
        return self.m.drift

    def traction(self):
        return self.m.traction

    def potential_series(self, levels):
        m, spec = self.m, self.design.potential
        e_pair = self._series("e_pair_max")
        e_last, f_last = m.probe_part("last", "e"), m.probe_part("last", "F_pot")
        return {lv.name: (e_pair[lv.name], float(np.abs(e_last[lv.slice()]).max()),
                          float(np.abs(f_last[lv.slice()]).max()))
                for lv in self.design.topology.levels if lv.name in spec.levels and lv.size}

    def requirements(self):
        return measured_requirements(self.design, self.m)

    def record_gap(self, step):
        return self.design.simulation.record_every - 1   # the step is dt: whole steps

    def simulation(self, band_window):
        return {**super().simulation(band_window), "measured": True}


def _after_last(t: np.ndarray, last: int) -> float | None:
    """``stays_below`` from the last sample above the limit (−1: none)."""
    if last < 0:
        return float(t[0])
    return None if last == len(t) - 1 else float(t[last + 1])
