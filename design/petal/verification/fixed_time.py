"""A fixed-time design's own checks in verify (docs/verification.md, "Fixed-time reaching"):
its reaching time against T_max = (1/(1 − a) + 1/(b − 1))/K_k, whatever the start, with what
a sampled loop may add to it, and the first-order checks that do not describe it.

Sampled at T with the torque held, each component obeys s_{j+1} = s_j − T r(s_j) + D_j,
r(s) = K sw(s) = K(|s|^a + |s|^b) sgn(s), D_j the held torque's drift the model predicts
(:func:`.bands.held_drift`, never the run's own residual). The law's own reaching time
τ(s) = ∫_band^|s| dσ/r(σ) < T_max falls by at least T a period (r grows with |s|, so the held
rate is the period's largest: the map is never slower than the continuous law), and D_j moves
it by at most |D_j|/r(s̲_j), s̲_j the smaller of |s_j| − T r(|s_j|) and |s_{j+1}| (at least
the band), the slope of τ where the drift acts. The entry is seen at a period's end, so

    t_reach ≤ T_max + T + max_i Σ_{j before reaching} |D_j,i| / r(s̲_j,i).

It assumes the map does not overshoot the band (T r(band) ≤ 2 band, which the default
band 2 K T meets while K T ≤ 1) and models a held torque only: with a sensing delay or noise,
and for a velocity design's held twist, the sampled check is informational (continuous, a
velocity design's ṡ = −λs − K sw(s) only reaches sooner: required).
"""

from __future__ import annotations

import numpy as np

from ..design import LevelGains
from .bands import held_drift
from .report import Check, LevelReport


def _rate(gains: LevelGains, x: np.ndarray) -> np.ndarray:
    """r(|s|) = K(|s|^a + |s|^b) of the fixed-time law."""
    return gains.reaching_rate * sum(np.abs(x) ** p for p in gains.exponents)


def sampling_allowance(run, gains: LevelGains, sl: slice, reach: float, band: float) -> float:
    """T + max_i Σ_j |D_j,i|/r(s̲_j,i) over the periods before ``reach`` (module doc), in s."""
    held = held_drift(run)
    T = run.loop.period
    if held is None:
        return T
    surface = np.abs(held.state[0][:, sl])
    before = held.t_end <= reach + 1e-9 * T
    s_j, s_next = surface[:-1][before], surface[1:][before]
    lower = np.maximum(np.minimum(s_j - T * _rate(gains, s_j), s_next), band)
    moved = (np.abs(held.drift[before][:, sl]) / _rate(gains, lower)).sum(axis=0)
    return T + float(moved.max(initial=0.0))


def fixed_time_figures(run, gains: LevelGains, sl: slice, reach: float | None,
                       band: float) -> dict:
    """The LevelReport fields of a fixed-time level: T_max and, sampled, the allowance."""
    out = {"fixed_time_bound": gains.fixed_time_bound}
    if run.loop.period > 0 and reach is not None:
        out["fixed_time_allowance"] = sampling_allowance(run, gains, sl, reach, band)
        sensing = run.design.simulation.sensing
        out["fixed_time_modelled"] = not (sensing.delay or sensing.position_noise
                                          or sensing.heading_noise or sensing.rate_noise
                                          or sensing.position_quantum
                                          or run.design.actuation.velocity)
    return out


def fixed_time_check(lv: LevelReport, slack_dt: float, dt: float, prefix: str = "") -> Check:
    """``reaching-fixed-time-<level>``: the reaching time within T_max plus the slack (and in
    a sampled run the sampling allowance of the module doc)."""
    sampled = lv.fixed_time_allowance
    limit = lv.fixed_time_bound + sampled + slack_dt * dt
    more = (f" + sampling allowance {sampled:.4g} s (T + max_i Σ|D_j,i|/r(s̲_j,i))"
            if sampled else "")
    why = ("" if lv.fixed_time_modelled else " (informational: the sampling allowance models "
           "a held torque, not a sensing delay or noise, nor a velocity design's held twist)")
    return Check(f"{prefix}reaching-fixed-time-{lv.name}", lv.reaching_time <= limit,
                 lv.reaching_time, limit,
                 f"reaching time against T_max = (1/(1 − a) + 1/(b − 1))/K = "
                 f"{lv.fixed_time_bound:.4g} s whatever s(0){more} + {slack_dt:g} dt, in s{why}",
                 required=lv.fixed_time_modelled)


#: Why a fixed-time level's sampled-data checks are informational (docs/verification.md).
FIXED_TIME_FIRST_ORDER = ("the sampled-data closed form's drift allowance Σ|D|/K is the "
                          "first-order law's, whose |ṡ| = K; the fixed-time law's rate "
                          "K(|s|^a + |s|^b) vanishes at 0: its sampled reaching is checked "
                          "against T_max with its own allowance (reaching-fixed-time)")


def fixed_time_level_checks(checks: list[Check]) -> None:
    """Mark a fixed-time design's sampled-data closed form and drift checks informational,
    with the reason (:data:`FIXED_TIME_FIRST_ORDER`); the continuous closed form (the law's
    quadrature) and ``reaching-fixed-time-<level>`` stay as they are. (The Lyapunov envelope
    and the bound T* = ‖s(0)‖₂/K are not made for a fixed-time level: its rate has no
    uniform floor K, and T_max takes the bound's place, :func:`.levels.level_checks`.)"""
    sampled_levels = {c.name.removeprefix("reaching-drift-") for c in checks
                      if c.name.startswith("reaching-drift-")}
    for check in checks:
        level = check.name.removeprefix("reaching-closed-form-")
        if check.name.startswith("reaching-drift-") or (
                check.name.startswith("reaching-closed-form-") and level in sampled_levels):
            check.make_informational(FIXED_TIME_FIRST_ORDER)
