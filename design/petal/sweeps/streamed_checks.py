"""The row of a measured run (:mod:`petal.simulation.streamed`): verify's figures and checks
computed from the streamed reductions instead of every recorded sample.

Each function here mirrors one of :mod:`petal.verification` on a continuous run (the only
kind measured; a sampled run's row comes from verify itself), and must stay equal to it: the
tests (``tests/sweeps/test_streamed.py``) compare every column with ``verify`` on small
designs. Every check is verify's own function on the measured figures (``level_checks``,
``reaching_order_check``, ``settled_checks``, ``collision_check``, ``world_frame_checks``,
``deployment_checks``, ``separation_check``, ``require_only``); what is computed here from the
streamed reductions instead of the recorded samples:

* :func:`level_reports` — the figures of ``levels.measure_levels`` (continuous branch; no
  ``annotate_levels``: the bands are not columns of the table);
* :func:`torque_window` — ``bands.torque_figures`` with ``bands.team_window``;
* :func:`potential_figures` — the push margin and checks of ``potential_checks``.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from ..simulation.streamed import TRACE_FIELDS, Measures
from ..verification import Check, LevelReport, robot_pair
from ..verification.bands import window_start
from ..verification.levels import (
    level_checks,
    level_report,
    reaching_order_check,
    settled_checks,
)
from ..verification.metrics import decay_rate, stays_below
from ..verification.reaching import ReachingLaw, law_kind
from ..verification.separation import separation_check, separation_figures, time_scale_ratios
from ..verification.team import deployment_checks
from ..verification.verifier import require_only
from ..verification.world import collision_check, world_frame_checks
from .measure import RunOutcome, outcome_of

_COL = {name: i for i, name in enumerate(TRACE_FIELDS)}


def _after_last(t: np.ndarray, last: int) -> float | None:
    """``stays_below`` from the last sample above the limit (−1: none)."""
    if last < 0:
        return float(t[0])
    return None if last == len(t) - 1 else float(t[last + 1])


def level_reports(design, m: Measures) -> list[LevelReport]:
    """Per-level figures of ``levels.measure_levels`` from the trace (continuous run)."""
    spec, t, dt = design.verify, m.t, m.dt
    s0 = m.probe_part("first", 0)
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


def torque_window(m: Measures, levels: list[LevelReport], dt: float) -> dict:
    """``bands.torque_figures`` of a continuous run (every sample is a control sample)."""
    reach = [lv.reaching_time for lv in levels]
    latest = None if any(r is None for r in reach) else max(reach, default=0.0)
    start, label = window_start(m.t, latest, dt)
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


def closest_pair(m: Measures) -> tuple[int, int]:
    """The closest pair over the run (0-based, i < j): ``closest_pairs(...)[0]``."""
    n = m.pair_min.shape[0]
    iu = np.triu_indices(n, 1)
    k = int(np.argsort(m.pair_min[iu])[0])
    return int(iu[0][k]), int(iu[1][k])


def potential_figures(design, m: Measures, levels: list[LevelReport]) -> tuple[float,
                                                                              list[Check]]:
    """The push margin and the checks of ``potential_checks.potential_report``."""
    spec = design.potential
    push, _ = spec.peak_push()
    i, j = closest_pair(m)
    k_close = int(m.pair_at[i, j])
    index = {lv.name: k for k, lv in enumerate(design.topology.levels)}
    checks, attraction = [], 0.0
    for lv in levels:
        if lv.name not in spec.levels:
            continue
        pair_max = m.trace[k_close, index[lv.name], _COL["e_pair_max"]]
        attraction = max(attraction, float(lv.lam * pair_max))
        if spec.mode == "robust":
            margin = lv.reaching_rate - lv.potential_rate_max
            checks.append(Check(f"potential-rate-margin-{lv.name}", margin >= spec.margin,
                                margin, spec.margin))
    margin = push - attraction
    checks.append(Check("potential-push-margin", margin > 0, margin, 0.0, required=False))
    return margin, checks


def outcome_of_measures(design, m: Measures) -> RunOutcome:
    """The run's row, as ``petal verify`` of the same run gives it: verify's own check
    functions on the figures measured while integrating."""
    spec = design.verify
    dt = m.dt
    levels = level_reports(design, m)
    checks = level_checks(levels, spec.reaching_slack, dt, drift_tol=spec.reaching_drift)
    checks.append(reaching_order_check(levels))
    checks += settled_checks(levels, spec.settle_tol, float(m.t[-1]),
                             design.potential is not None)
    n = design.n_robots
    flat = int(np.argmin(m.pair_min)) if n > 1 else 0
    dmin = float(m.pair_min.flat[flat]) if n > 1 else math.inf
    pair = divmod(flat, n) if n > 1 else (0, 0)
    robots = robot_pair(design, pair)
    checks.append(Check("min-distance", dmin >= spec.min_distance, dmin, spec.min_distance,
                        f"robots {robots[0]} and {robots[1]}" if robots else "one robot: no pair"))
    ends = SimpleNamespace(t=m.t[[0, -1]], dt=dt, X=np.stack([m.outputs_first[:2 * n],
                                                              m.outputs_last[:2 * n]]))
    checks.append(collision_check(design, ends, m.pair_min))
    checks += world_frame_checks(design, ends)[1]
    torque = torque_window(m, levels, dt)
    checks += deployment_checks(SimpleNamespace(diverged_at=None,
                                                torque_limits=design.torque_limits), torque)
    if spec.max_torque is not None:
        checks.append(Check("peak-torque", m.peak_applied <= spec.max_torque, m.peak_applied,
                            spec.max_torque))
    drift_limit = 1e-1 if m.state == "six-state" else 1e-6
    checks.append(Check("constraint-drift", m.drift <= drift_limit, m.drift, drift_limit))
    if spec.separation is not None:
        ratios = time_scale_ratios(levels)
        checks.append(separation_check(separation_figures(ratios, spec.separation)))
    potential = None
    if design.potential is not None and n > 1:
        margin, more = potential_figures(design, m, levels)
        checks += more
        potential = {"push_margin": margin}
    require_only(checks, spec.checks)
    passed = all(c.passed for c in checks if c.required)
    return outcome_of(levels, checks, min_distance=dmin, peak_torque=m.peak_applied,
                      drift=m.drift, potential=potential, passed=passed)


def run_streamed(design, plant_robots, initial) -> RunOutcome:
    """A sweep run's row: measured while integrating when the design allows it
    (:func:`petal.simulation.streamed.supported`), else, and for a run that diverged, by
    :func:`petal.sweeps.measure.run_checks` (verify itself)."""
    from ..simulation.streamed import measure_run, supported
    from .measure import run_checks, run_design

    checked = run_design(design)
    if supported(checked):
        m = measure_run(checked, plant_robots, initial)
        if m is not None:
            return outcome_of_measures(checked, m)
    return run_checks(design, plant_robots, initial)
