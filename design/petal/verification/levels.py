"""Per-level figures and checks on one run (docs/verification.md, "Per level").

Per level k (deepest first, centroid last), K_k = δ_k/ε_k:

* reaching time: first t after which max_i |s_k,i| ≤ band, band = ``reaching_band``·K_k·dt
  (with RK4 and sgn the surface chatters in a band of about K_k·dt/2), against the closed form
  of the switching law (:mod:`.reaching`) and the Lyapunov bound T*_k = ‖s_k(0)‖₂/K_k;
* the comparison envelope V_k(t) ≤ (√V_k(0) − K_k t/√2)² until reaching (from
  V̇ = −K_k‖s‖₁ ≤ −K_k√(2V));
* error settling time (‖e_k‖∞ ≤ tol·max(1, ‖e_k(0)‖∞) from then on) and the sliding-phase decay
  rate (slope of −ln‖e_k‖ after reaching, above the chattering floor);
* chattering (sign changes of s per component and second) and the level's share of the peak
  torque; in a sampled run the drift allowances of :mod:`.bands`.
"""

from __future__ import annotations

import math

import numpy as np

from ..design import LevelGains
from ..simulation.result import SimulationResult
from .bands import annotate_levels, cumulative_drift, drift_allowance, held_drift
from .fixed_time import fixed_time_check, fixed_time_figures
from .metrics import decay_rate, level_torques, stays_below
from .reaching import ReachingLaw, level_law
from .renderers import fig
from .report import Check, LevelReport
from .twisting import twisting_band_scale, twisting_entry_times


def measure_levels(run: SimulationResult, band_factor: float, settle_tol: float,
                   slack_dt: float, torques: dict[str, float] | None = None
                   ) -> list[LevelReport]:
    """Per-level figures (docs/verification.md) on one run (times in steps of the controller:
    dt, or the control period T of a sampled run); ``torques`` the run's
    :func:`~.metrics.level_torques` when already computed."""
    d, t, dt = run.design, run.t, run.loop.step
    torques = level_torques(run) if torques is None else torques
    out = []
    for lv, g in zip(d.topology.levels, d.level_gains(), strict=True):
        data = run.level(lv.name)
        s, e, V = data["s"], data["e"], data["V"]
        if s.shape[1] == 0:
            continue
        K = g.reaching_rate
        band = band_factor * (twisting_band_scale(g, dt) if d.gains.super_twisting else K * dt)
        abs_s = np.abs(s)
        reach = stays_below(t, abs_s.max(axis=1), band)
        # Robust potential mode: dF_pot,k/dt is not cancelled, so |s_i| falls at least at
        # K − max‖dF_pot,k/dt‖∞ and the closed forms become bounds at that rate.
        rate_max = float(np.abs(data["Fpot_dot"]).max()) if "Fpot_dot" in data else None
        robust = (d.potential is not None and d.potential.mode == "robust"
                  and lv.name in d.potential.levels)
        # a velocity design's surface feels dF_pot/dt divided by λ (s = e − F_pot/λ)
        K_eff = (K - rate_max / (g.lam if d.actuation.velocity else 1.0)) if robust else K
        law = level_law(d, g, K_eff, band, run.loop.period)
        closed = law.closed_form(float(abs_s[0].max()))
        bound = law.bound(float(np.linalg.norm(s[0])))
        # componentwise: each component's own reaching vs its own closed form
        comp_err = drift_periods = excess = drift_rel = None
        if reach is not None and d.gains.super_twisting:   # its own map (module doc)
            mapped = (None if robust or d.simulation.sensing.delay
                      else _twisting_entries(run, g, lv.slice(), s[0], band))
            if mapped is not None:
                comp_err = float(np.abs(np.array(_entries(t, abs_s, band)) - mapped).max()) / dt
                closed = float(mapped.max())
        elif reach is not None and not robust:
            # |s_i| enters the band band/K before it crosses 0: compare crossing times
            per = _entries(t, abs_s, band)
            # each component's entry into the band against the law's closed form
            errs = np.array([abs(p - law.entry_time(float(abs_s[0, i])))
                             for i, p in enumerate(per)])
            comp_err = float(errs.max()) / dt
            allow = drift_allowance(run, g, s, per)   # the held command's (sampled loops)
            if allow is not None:   # the sampled-data closed form (petal.verification.bands)
                drift_periods = float(allow.max()) / dt
                excess = float((errs - allow).max()) / dt
                drift_rel = float(errs.max()) / max(closed, dt)
        env_t = t if reach is None else t[t <= reach]
        env_t = env_t[env_t < law.envelope_end(t, abs_s)]   # boundary layer: outside it only
        K_env = max(law.envelope_rate, 0.0)
        lag = slack_dt * dt + cumulative_drift(run, g, s, env_t)
        shifted = np.clip(np.sqrt(V[0]) - K_env * np.maximum(env_t - lag, 0)
                          / math.sqrt(2), 0, None) ** 2
        envelope = np.clip(np.sqrt(V[0]) - K_env * env_t / math.sqrt(2), 0, None) ** 2
        viol = float(np.max(V[:len(env_t)] - envelope)) if len(env_t) else 0.0
        slack_viol = float(np.max(V[:len(env_t)] - shifted)) if len(env_t) else 0.0
        if "Fpot" in data:   # distance to the potential's equilibrium λ e = F_pot
            e = e - data["Fpot"] / g.lam
        err_inf = np.abs(e).max(axis=1)
        settle = stays_below(t, err_inf, settle_tol * max(1.0, float(err_inf[0])))
        floor = max(20 * band / g.lam, 1e-9)
        rate = None if reach is None else decay_rate(t, np.linalg.norm(e, axis=1), reach, floor)
        chat = None
        if reach is not None and t[-1] > reach:
            after = s[t >= reach]
            flips = np.sum(np.diff(np.sign(after), axis=0) != 0)
            chat = float(flips / (after.shape[1] * max(t[-1] - reach, dt)))
        fixed = fixed_time_figures(run, g, lv.slice(), reach, band) if d.gains.fixed_time else {}
        if d.gains.super_twisting:
            fixed["reaching_law"] = TWISTING_MAP
        out.append(level_report(
            g, law, **fixed, reaching_band=band, reaching_time=reach, reaching_closed_form=closed,
            reaching_bound=bound, reaching_error_dt=comp_err, settling_time=settle,
            decay_rate=rate, lyapunov_worst_violation=max(viol, 0.0), chattering_hz=chat,
            torque_peak=torques[lv.name], lyapunov_slack_violation=slack_viol,
            potential_rate_max=rate_max, reaching_rate_effective=K_eff,
            reaching_drift_allowance=drift_periods,
            reaching_error_excess=excess, reaching_drift_relative=drift_rel))
    annotate_levels(run, out)
    return out


def _entries(t: np.ndarray, abs_s: np.ndarray, band: float) -> list[float | None]:
    """Each component's measured entry into the band for good (:func:`.metrics.stays_below`)."""
    return [stays_below(t, abs_s[:, i], band) for i in range(abs_s.shape[1])]


def _twisting_entries(run, gains: LevelGains, sl: slice, s0: np.ndarray,
                      band: float) -> np.ndarray | None:
    """Each component's entry by the level's sampled map from the run's start with the held
    drift (:func:`.twisting.twisting_entry_times`); None without a prediction of the drift."""
    held = held_drift(run)
    if held is None:
        return None
    v0 = (np.zeros(sl.stop - sl.start) if run.integral_samples is None
          else run.integral_samples[0, sl])
    return twisting_entry_times(run.design, gains, s0, v0, held.drift[:, sl], band)


#: The closed form a super-twisting level's ``reaching-closed-form-<level>`` compares with.
TWISTING_MAP = ("super-twisting's sampled map s_j+1 = s_j + T u_j + D̂_j from (s_i(0), v_0) "
                "with the held drift D̂_j")

#: Why a super-twisting level has no map to compare its reaching with.
TWISTING_UNMAPPED = ("the map has no delay line and no robust potential's rate yet, and the run "
                     "has a sensing delay or a robust potential")

#: Why a super-twisting level's other reaching checks are informational (docs/verification.md).
TWISTING_CLOSED_FORMS = ("the bound T* and the Lyapunov envelope are the first-order law's "
                         "ṡ = −K sw(s); super-twisting's (ṡ = −k1|s|^½ sgn s + v) are not "
                         "built here (its closed form is its map: reaching-closed-form)")


FIRST_ORDER_CHECKS = ("reaching-bound-", "lyapunov-envelope-", "reaching-drift-")


def twisting_level_checks(checks: list[Check]) -> None:
    """Mark a super-twisting design's first-order closed-form checks informational, with the
    reason (:data:`TWISTING_CLOSED_FORMS`); ``reaching-<level>`` (the surface reached within
    its band), the order, settling and the band (its own map) stay required."""
    for check in checks:
        if check.name.startswith(FIRST_ORDER_CHECKS):
            check.make_informational(TWISTING_CLOSED_FORMS)


def level_report(gains: LevelGains, law: ReachingLaw, **figures) -> LevelReport:
    """A level's :class:`LevelReport`: its gains, its law's name (``figures`` may name the
    closed form as ``reaching_law`` instead) and the measured ``figures`` (the Lyapunov margin
    T* − reaching time follows from them)."""
    reach, bound = figures["reaching_time"], figures["reaching_bound"]
    figures.setdefault("reaching_law", law.describe())
    return LevelReport(name=gains.name, epsilon=gains.epsilon, lam=gains.lam,
                       delta=gains.delta, reaching_rate=gains.reaching_rate,
                       lyapunov_margin=None if reach is None else bound - reach, **figures)


def levels_to_reach(levels: list[LevelReport]) -> list[LevelReport]:
    """The levels with something to reach: those that start inside their band (s(0) ≈ 0,
    reaching time 0) are left out of the reaching order."""
    return [lv for lv in levels if lv.reaching_time != 0.0]


def level_checks(levels: list[LevelReport], slack_dt: float, dt: float,
                 prefix: str = "", drift_tol: float = 0.05,
                 record_gap: float = 0.0) -> list[Check]:
    """The reaching checks of every level (closed form, bound T*, Lyapunov envelope; in a
    sampled run the drift-allowed closed form and ``reaching-drift``), names led by
    ``prefix``; a level that never reached gets one failed ``reaching-{level}``.

    ``record_gap``: (record_every − 1) RK4 steps in units of ``dt``. A reaching time is seen
    at the recorded samples only, so with ``simulation.record_every`` = k it can read up to
    k − 1 steps late; the slack of the time comparisons grows by that much."""
    checks = []
    seen = f" (+ {record_gap:.3g} for the samples recorded apart)" if record_gap else ""
    slack_dt = slack_dt + record_gap
    for lv in levels:
        if lv.reaching_time is None:
            checks.append(Check(f"{prefix}reaching-{lv.name}", False, None, lv.reaching_bound,
                                "the surface was not reached before t_final"))
            continue
        if lv.reaching_law == TWISTING_MAP and lv.reaching_error_dt is None:
            unmapped = Check(f"{prefix}reaching-closed-form-{lv.name}", True, None, None,
                             "super-twisting's sampled map from the start", direction="none")
            unmapped.make_informational(TWISTING_UNMAPPED)
            checks.append(unmapped)
            continue
        if lv.reaching_error_dt is None:   # robust potential mode: a bound, not a closed form
            limit = lv.reaching_closed_form + slack_dt * dt
            checks.append(Check(f"{prefix}reaching-robust-bound-{lv.name}",
                                lv.reaching_time <= limit, lv.reaching_time, limit,
                                f"reaching time against ‖s(0)‖∞/(δ/ε − max‖dF_pot/dt‖∞) = "
                                f"{lv.reaching_closed_form:.4g} s + {slack_dt:g} dt, in s"))
        elif lv.reaching_error_excess is not None:   # sampled: allow the held-torque drift
            checks.append(Check(f"{prefix}reaching-closed-form-{lv.name}",
                                lv.reaching_error_excess <= slack_dt, lv.reaching_error_excess,
                                slack_dt, "max over components |t_reach,i − ε|s_i(0)|/δ| less "
                                "the held-torque drift Σ|D_i,j|/K (up to "
                                f"{lv.reaching_drift_allowance:.3g}), in control periods T; "
                                f"|Δt| up to {lv.reaching_error_dt:.3g} T{seen}"))
            checks.append(Check(f"{prefix}reaching-drift-{lv.name}",
                                lv.reaching_drift_relative <= drift_tol,
                                lv.reaching_drift_relative, drift_tol,
                                "max over components |t_reach,i − ε|s_i(0)|/δ| relative to "
                                "the level's closed form ε‖s(0)‖∞/δ (verify.reaching_drift)"))
        else:
            checks.append(Check(f"{prefix}reaching-closed-form-{lv.name}",
                                lv.reaching_error_dt <= slack_dt, lv.reaching_error_dt,
                                slack_dt, f"max over components |t_reach,i − {lv.reaching_law}|"
                                f", in steps dt{seen}"))
        if lv.fixed_time_bound is not None:
            checks.append(fixed_time_check(lv, slack_dt, dt, prefix))
            continue
        bound = lv.reaching_bound + slack_dt * dt
        checks.append(Check(f"{prefix}reaching-bound-{lv.name}", lv.reaching_time <= bound,
                            lv.reaching_time, bound,
                            f"reaching time against T* = ‖s(0)‖₂/K = {lv.reaching_bound:.4g} s"
                            f" + {slack_dt:g} dt, K = δ/ε (less max‖dF_pot/dt‖∞ if robust), "
                            "in s"))
        sv = lv.lyapunov_slack_violation
        tol = 1e-9 * max(lv.reaching_bound * lv.reaching_rate, 1.0) ** 2  # rounding of V
        checks.append(Check(f"{prefix}lyapunov-envelope-{lv.name}", sv <= tol, sv, tol,
                            f"max over t < t_reach of V − (√V0 − K(t − {slack_dt:g} dt)⁺/√2)²"
                            f", the envelope delayed by the slack, in m²/s² (undelayed: "
                            f"{lv.lyapunov_worst_violation:.3g}); the limit is V's rounding"))
    return checks


def settled_checks(levels: list[LevelReport], settle_tol: float, t_final: float,
                   with_potential: bool) -> list[Check]:
    """``settled-{level}``: ‖e_k‖∞ (with a potential e_k − F_pot,k/λ_k) settles before
    t_final."""
    target = "e − F_pot/λ" if with_potential else "e"
    return [Check(f"settled-{lv.name}", lv.settling_time is not None, lv.settling_time, t_final,
                  f"‖{target}‖∞ ≤ {settle_tol:g}·max(1, ‖{target}(0)‖∞) from then on")
            for lv in levels]


def reaching_order(levels: list[LevelReport]) -> tuple[bool, str]:
    """Whether the levels that start off their surface reach it in the designed order
    (strictly increasing times, deepest first), and the order as text."""
    moving = levels_to_reach(levels)
    reach = [lv.reaching_time for lv in moving]
    ordered = all(r is not None for r in reach) and all(
        a < b for a, b in zip(reach, reach[1:], strict=False))
    on_surface = [lv.name for lv in levels if lv not in moving]
    text = " < ".join(f"{lv.name} {fig(lv.reaching_time)}" for lv in moving)
    if on_surface:
        text += f"; on the surface at t = 0: {', '.join(on_surface)}"
    return ordered, text


def reaching_order_check(levels: list[LevelReport]) -> Check:
    """``reaching-order`` of one run (no value: in order or not)."""
    ordered, text = reaching_order(levels)
    return Check("reaching-order", ordered, float(ordered), 1.0,
                 f"fraction of starts in order; {text}", direction="at_least")


def level_summary(levels: list[LevelReport], drift_torque: float | None = None) -> list[str]:
    """The summary lines on reaching order, the sliding-phase decay rates and, with
    ``drift_torque``, the peak torque of each level's law next to the share that cancels the
    robots' own dynamics."""
    lines = order_summary(levels) + decay_summary(levels)
    if drift_torque is not None:
        lines.append("Peak torque of each level's law: " + ", ".join(
            f"{lv.name} {lv.torque_peak:.4g}" for lv in levels)
            + f" N m; cancelling the robots' own dynamics (A Ẋ + C): {drift_torque:.4g} N m.")
    return lines


def order_summary(levels: list[LevelReport]) -> list[str]:
    """The reaching order of one run, as a sentence (none when a level never reached)."""
    lines = []
    moving = levels_to_reach(levels)
    if all(lv.reaching_time is not None for lv in moving):
        ordered, _ = reaching_order(levels)
        still = [lv.name for lv in levels if lv not in moving]
        lines.append("Reaching is " + ("ordered " if ordered else "NOT ordered ")
                     + " < ".join(lv.name for lv in moving) + ": " + ", ".join(
                         f"{lv.name} {lv.reaching_time:.4g} s" for lv in moving)
                     + (f" ({', '.join(still)} on the surface at t = 0)" if still else "")
                     + ".")
    return lines


def decay_summary(levels: list[LevelReport]) -> list[str]:
    """Whether the sliding-phase decay rates are one time scale or differ by level."""
    lines = []
    rates = [lv.decay_rate for lv in levels]
    if all(r is not None for r in rates):
        spread = max(rates) / min(rates)
        if spread < 1.5:
            mean = float(np.mean(rates))
            # "(λ)" only where the common rate is every level's λ_k (to 10 %)
            is_lam = all(abs(mean - lv.lam) <= 0.1 * lv.lam for lv in levels)
            lines.append("Sliding-phase decay rates are all about "
                         f"{mean:.3g} 1/s{' (λ)' if is_lam else ''}: after reaching, the "
                         "errors settle on the same time scale whatever ε is; only reaching "
                         "is separated.")
        else:
            lines.append("Sliding-phase decay rates differ by level: " + ", ".join(
                f"{lv.name} {lv.decay_rate:.3g} 1/s" for lv in levels) + ".")
    return lines
