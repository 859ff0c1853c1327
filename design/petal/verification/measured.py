"""Verification of a measured run (:mod:`petal.simulation.measured`): the report of
:func:`petal.verification.verify` from the reductions the compiled loop computed while it
integrated (``runtime/petal_measure.c``), without recording every step.

Every check is verify's own function (``level_checks``, ``reaching_order_check``,
``settled_checks``, ``pair_distance_checks``, ``world_frame_checks``, ``deployment_checks``,
``limit_checks``, ``traction_check``, ``separation_check``, ``require_listed``) and every
summary line verify's own
(``level_summary``, ``ratio_summary``, ``sampled_summary``, ``potential_figures``,
``annotate_bands``, ``eigen_figures_at``); what is computed here from the streamed reductions
instead of from the recorded samples is

* :func:`level_reports`: the figures of ``levels.measure_levels`` (continuous branch), from the
  per-sample trace of each level (max/min |s|, V, the error norms, sign changes) and the
  per-component last exits from the reaching band;
* :func:`torque_window`: ``bands.torque_figures`` over the same ``bands.team_window``;
* the closest pairs' times, from the sample that first attains each pair's minimum.

A measured run is continuous (every RK4 stage evaluates the law) and carries no safety filter
(:func:`petal.simulation.measured.supported`); verify records those runs. The tests
(``tests/verification/test_measured.py``, ``tests/sweeps/test_streamed.py``) hold every figure
and check of this report equal to the recorded report of the same run.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from types import SimpleNamespace

import numpy as np

from ..design import Design
from ..native.abi import TRACE_FIELDS
from ..simulation.loop import Continuous
from ..simulation.measured import Measures
from .bands import annotate_bands, team_window
from .levels import level_checks, level_report, level_summary, reaching_order_check, settled_checks
from .metrics import decay_rate, stays_below
from .potential_checks import potential_figures
from .reaching import ReachingLaw, law_kind
from .report import Check, LevelReport, Report, require_listed
from .separation import (
    eigen_figures_at,
    eigen_note,
    ratio_summary,
    separation_check,
    separation_figures,
    time_scale_ratios,
)
from .team import deployment_checks, limit_checks, pair_distance_checks, sampled_summary
from .traction import traction_check
from .world import world_frame_checks

_COL = {name: i for i, name in enumerate(TRACE_FIELDS)}


def _after_last(t: np.ndarray, last: int) -> float | None:
    """``stays_below`` from the last sample above the limit (−1: none)."""
    if last < 0:
        return float(t[0])
    return None if last == len(t) - 1 else float(t[last + 1])


def level_reports(design: Design, m: Measures) -> list[LevelReport]:
    """Per-level figures of ``levels.measure_levels`` from the trace (continuous run)."""
    spec, t, dt = design.verify, m.t, m.dt
    s0 = m.probe_part("first", "s")
    out = []
    for k, (lv, g) in enumerate(zip(design.topology.levels, design.level_gains(), strict=True)):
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
        law = ReachingLaw(law_kind(design.gains.switching), K_eff, design.gains.boundary_layer,
                          band)
        abs_s0 = np.abs(s0[sl])
        closed = law.closed_form(float(abs_s0.max()))
        bound = law.bound(float(np.linalg.norm(s0[sl])))
        comp_err = None
        if reach is not None and not robust:
            per = [_after_last(t, int(i)) for i in m.last_above[sl]]
            errs = np.array([abs(p - law.entry_time(float(x))) for p, x in zip(per, abs_s0,
                                                                                strict=True)])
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
        rate = None if reach is None else decay_rate(t, trace[:, _COL["r_norm"]], reach, floor)
        chat = None
        if reach is not None and t[-1] > reach:
            start = int(np.searchsorted(t, reach, "left"))   # first sample with t ≥ reach
            flips = float(trace[start + 1:, _COL["flips"]].sum())
            chat = float(flips / ((sl.stop - sl.start) * max(t[-1] - reach, dt)))
        out.append(level_report(
            g, law, reaching_band=band, reaching_time=reach, reaching_closed_form=closed,
            reaching_bound=bound, reaching_error_dt=comp_err, settling_time=settle,
            decay_rate=rate, lyapunov_worst_violation=max(viol, 0.0), chattering_hz=chat,
            torque_peak=float(m.torque_peak[k]), lyapunov_slack_violation=slack_viol,
            potential_rate_max=rate_max, reaching_rate_effective=K_eff))
    return out


def torque_window(design: Design, m: Measures, levels: list[LevelReport]) -> dict:
    """``bands.torque_figures`` of a continuous run (every sample is a control sample)."""
    start, label = team_window(m.dt, m.t, levels)   # a measured run is continuous: dt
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


def _level_series(design: Design, m: Measures, column: str) -> dict[str, np.ndarray]:
    index = {lv.name: k for k, lv in enumerate(design.topology.levels)}
    return {name: m.trace[:, k, _COL[column]] for name, k in index.items()}


def _distances(design: Design, m: Measures) -> tuple[dict, list[Check]]:
    """``team.distance_checks`` from the per-pair minima and the samples attaining them."""
    return pair_distance_checks(design, m.pair_min,
                                lambda i, j: float(m.t[int(m.pair_at[i, j])]))


def measured_report(design: Design, m: Measures, wall_time: float = 0.0,
                    uncertainty: tuple[dict, list[Check]] | None = None,
                    eigen: bool = True) -> Report:
    """The :class:`~petal.verification.report.Report` of ``verify`` for the measured run ``m``
    of ``design`` (no recorded run: ``report.run`` is None); ``uncertainty`` the figures and
    checks of :func:`~petal.verification.uncertainty.uncertain_run` when the design has
    ``[verify.uncertainty]``. ``eigen=False`` leaves out the eigen view of the linearised
    loop (no check reads it; a sweep's rows do without its 0.07 s per run)."""
    spec, dt, n = design.verify, m.dt, design.n_robots
    levels = level_reports(design, m)
    s_max = _level_series(design, m, "s_max")
    index = {lv.name: k for k, lv in enumerate(design.topology.levels)}
    annotate_bands(design, dt, m.t, levels, {
        lv.name: (s_max[lv.name], float(m.z_peak[index[lv.name]]),
                  float(m.zdot_peak[index[lv.name]])) for lv in levels})
    checks = level_checks(levels, spec.reaching_slack, dt, drift_tol=spec.reaching_drift,
                          record_gap=design.simulation.record_every - 1)
    checks.append(reaching_order_check(levels))
    checks += settled_checks(levels, spec.settle_tol, float(m.t[-1]),
                             design.potential is not None)
    distances, more = _distances(design, m)
    ends = SimpleNamespace(t=m.t[[0, -1]], dt=dt, X=np.stack([m.outputs_first[:2 * n],
                                                              m.outputs_last[:2 * n]]))
    world, world_checks = world_frame_checks(design, ends)
    torque = torque_window(design, m, levels)
    facts = SimpleNamespace(design=design, dt=dt, loop=Continuous(dt), diverged_at=None,
                            torque_limits=design.torque_limits)
    checks += more + world_checks + deployment_checks(facts, torque)
    checks += limit_checks(design, m.peak_applied, m.drift, m.state)
    checks.append(traction_check(design, m.traction))
    ratios = time_scale_ratios(levels)
    separation = (None if spec.separation is None
                  else separation_figures(ratios, spec.separation))
    if separation is not None:
        checks.append(separation_check(separation))
    eig = {} if not eigen else eigen_figures_at(design, float(m.t[len(m.t) // 2]), levels)
    summary = (level_summary(levels, m.drift_torque_peak) + ratio_summary(ratios, separation)
               + sampled_summary(facts, levels, torque) + eigen_note(eig))
    potential = None
    if design.potential is not None and distances["closest"]:   # a lone robot: no pair
        e_pair = _level_series(design, m, "e_pair_max")
        e_last, f_last = m.probe_part("last", "e"), m.probe_part("last", "F_pot")
        series = {lv.name: (e_pair[lv.name], float(np.abs(e_last[lv.slice()]).max()),
                            float(np.abs(f_last[lv.slice()]).max()))
                  for lv in design.topology.levels if lv.name in design.potential.levels
                  and lv.size}
        potential, more = potential_figures(design, m.t, levels, distances["closest"][0],
                                            series)
        checks += more
        summary += potential["summary"]
    figures = None
    if uncertainty is not None:
        figures, more = uncertainty
        checks += more
        summary.append(figures["summary"])
    summary += require_listed(checks, spec.checks)
    simulation = {"t_final": float(m.t[-1]), "dt": dt, "state": m.state, "backend": "c",
                  "wall_time": wall_time, "samples": len(m.t), "control_period": 0.0,
                  "sensing": asdict(design.simulation.sensing),
                  "torque_limits": list(design.torque_limits), "band_window": torque["window"],
                  "plant": design.verify.plant, "measured": True}
    return Report(
        design.name, all(c.passed for c in checks if c.required), levels, checks,
        distances["min_distance"], distances["pair"], torque["peak_torque"], m.drift, ratios,
        eig, summary, figures, potential, distances["closest"], simulation,
        centroid_tracking_error=world.centroid_tracking_error, world=world.to_dict(),
        peak_commanded_torque=torque["peak_commanded_torque"],
        torque_chatter=torque["torque_chatter"], saturated_fraction=torque["saturated_fraction"],
        saturated_fraction_after_reaching=torque["saturated_fraction_after_reaching"],
        diverged_at=None, separation=separation, run=None,
        drift_torque_peak=m.drift_torque_peak)
