"""Numerical verification of what the theory promises, and of what it does not
(docs/verification.md; the paper's errors in docs/errata.md).

Per level k (deepest first, centroid last) along a simulated run:

* reaching time: first t after which max_i |s_k,i| ≤ band, band = ``reaching_band``·K_k·dt
  (K_k = δ_k/ε_k: with RK4 and sgn the surface chatters in a band of about K_k·dt/2),
  against the closed form ε_k‖s_k(0)‖∞/δ_k and the Lyapunov bound T*_k = ε_k‖s_k(0)‖₂/δ_k;
* the comparison envelope V_k(t) ≤ (√V_k(0) − δ_k t/(√2 ε_k))² until reaching (from
  V̇ = −(δ/ε)‖s‖₁ ≤ −(δ/ε)√(2V));
* error settling time (‖e_k‖∞ ≤ tol·max(1, ‖e_k(0)‖∞) from then on) and the sliding-phase decay
  rate (slope of −ln‖e_k‖ after reaching, above the chattering floor): with equal λ_k the
  levels settle on the same time scale whatever ε is (docs/errata.md item 1) and the report says so;
* the eigenvalues of the linearized boundary-layer loop (python-control ``StateSpace``);
* minimum inter-robot distance, peak torque, constraint drift, chattering;
* the sampled loop (``simulation.control_period`` > 0, :mod:`petal.simulation.sampled`):
  reaching in units of the period T (band ``reaching_band``·K_k·T), each level's measured
  quasi-sliding band next to the predicted one (:mod:`.bands`), the torque chatter, the
  saturated fraction of the control samples with ``robot.max_torque`` (check ``saturation``)
  and divergence (check ``diverged``: a non-finite or exploding state ends the run early);
* with ``[verify.uncertainty]``, the same run with a perturbed plant and the δ margin it needs.

A failed required check makes :attr:`Report.passed` false (``petal verify`` exits 1).
"""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np

from ..analysis import eigen_view, linearized_loop
from ..design import Design
from ..robot import RobotParams
from ..simulation.closed_loop import simulate
from ..simulation.progress import Phase
from ..simulation.result import SimulationResult
from ..sx_numpy import evaluate
from .bands import (
    annotate_levels,
    cumulative_drift,
    drift_allowance,
    resolution,
    torque_figures,
)
from .reaching import ReachingLaw, law_kind
from .renderers import fig
from .report import Check, LevelReport, Report
from .safety_checks import safety_verification, treat_level_checks

# ---------------------------------------------------------------------------------------------
# Measurements on a run


def stays_below(t: np.ndarray, value: np.ndarray, limit: float) -> float | None:
    """First time after which ``value`` stays ≤ ``limit`` until the end (None if never)."""
    above = np.nonzero(value > limit)[0]
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return None
    return float(t[above[-1] + 1])


def decay_rate(t: np.ndarray, err_norm: np.ndarray, start: float, floor: float) -> float | None:
    """Slope of −ln‖e‖ over [start, first time ‖e‖ ≤ floor], by least squares."""
    mask = (t >= start) & (err_norm > floor)
    idx = np.nonzero(mask)[0]
    if idx.size < 10:
        return None
    # the contiguous stretch right after reaching
    stop = idx[0] + np.argmax(np.diff(np.concatenate([idx, [idx[-1] + 2]])) > 1)
    seg = idx[0], stop + 1
    tt, yy = t[seg[0]:seg[1]], np.log(err_norm[seg[0]:seg[1]])
    if len(tt) < 10 or tt[-1] - tt[0] <= 0:
        return None
    return float(-np.polyfit(tt, yy, 1)[0])


def min_pair_distance(X: np.ndarray) -> tuple[float, tuple[int, int], np.ndarray]:
    """Minimum distance over the run, the pair attaining it, and the per-pair minima (n × n)."""
    n = X.shape[1] // 2
    p = X.reshape(len(X), n, 2)
    per_pair = np.full((n, n), np.inf)
    for i in range(n - 1):
        d = np.linalg.norm(p[:, i + 1:, :] - p[:, i:i + 1, :], axis=2).min(axis=0)
        per_pair[i, i + 1:] = d
        per_pair[i + 1:, i] = d
    if n < 2:
        return math.inf, (0, 0), per_pair
    i, j = np.unravel_index(np.argmin(per_pair), per_pair.shape)
    return float(per_pair[i, j]), (int(min(i, j)), int(max(i, j))), per_pair


def robot_pair(design: Design, pair: tuple[int, int]) -> tuple[int, int] | None:
    """A pair of :func:`min_pair_distance` (0-based indices) as users read it: robots
    numbered from 1, as in the design file's overrides; ``None`` when there is no pair."""
    return None if design.n_robots < 2 else (pair[0] + 1, pair[1] + 1)


def closest_pairs(run: SimulationResult, per_pair: np.ndarray, limit: float,
                  count: int = 5) -> list[dict]:
    """The ``count`` closest pairs over the run (and every pair below ``limit``), with the
    time of closest approach; robots numbered from 1."""
    n = per_pair.shape[0]
    iu = np.triu_indices(n, 1)
    order = np.argsort(per_pair[iu])
    picked = [k for r, k in enumerate(order) if r < count or per_pair[iu][k] < limit]
    p = run.X.reshape(len(run.t), n, 2)
    out = []
    for k in picked:
        i, j = int(iu[0][k]), int(iu[1][k])
        dist = np.linalg.norm(p[:, i] - p[:, j], axis=1)
        out.append({"robots": [i + 1, j + 1], "min_distance": float(dist.min()),
                    "time": float(run.t[int(np.argmin(dist))]),
                    "below_limit": bool(dist.min() < limit)})
    return out


def potential_report(run: SimulationResult, levels: list[LevelReport],
                     closest: dict) -> tuple[dict, list[Check]]:
    """What the potential achieved and what it could not promise (docs/errata.md item 3).

    * push margin: the largest push of one pair, b√(c/2)e^(−1/2) (or the cut-off's maximum),
      against the attraction λ_k‖e_k‖ it must out-push, taken per 2-vector of the carrying
      levels at the closest approach of the closest pair (informational: the Gaussian is
      bounded, so a negative margin means no guarantee, not necessarily a collision);
    * residual formation error at t_final: ‖e_k‖∞ and ‖F_pot,k/λ_k‖∞ (equal on the surface,
      where λ_k e_k = F_pot,k);
    * robust mode: δ_k/ε_k − max_t‖dF_pot,k/dt‖∞ ≥ γ per carrying level.
    """
    d = run.design
    spec = d.potential
    push, r_push = spec.peak_push()
    pair = closest["robots"]                                  # numbered from 1
    k_close = int(np.searchsorted(run.t, closest["time"]))    # the time is a sample of run.t
    gains = {g.name: g for g in d.level_gains()}
    per_level, checks, residual = [], [], []
    attraction_close = 0.0
    for lv in levels:
        if lv.name not in spec.levels:
            continue
        data = run.level(lv.name)
        lam = gains[lv.name].lam
        vec = np.linalg.norm(data["e"].reshape(len(run.t), -1, 2), axis=2)
        attraction_close = max(attraction_close, float(lam * vec[k_close].max()))
        e_final = float(np.abs(data["e"][-1]).max())
        pot_final = float(np.abs(data["Fpot"][-1]).max() / lam)
        entry = {"name": lv.name, "attraction_max": float(lam * vec.max()),
                 "attraction_at_closest": float(lam * vec[k_close].max()),
                 "residual_error": e_final, "potential_over_lambda": pot_final,
                 "rate_max": lv.potential_rate_max}
        residual.append(f"{lv.name} {e_final:.3g} m (F_pot/λ {pot_final:.3g} m)")
        if spec.mode == "robust":
            margin = lv.reaching_rate - lv.potential_rate_max
            entry["rate_margin"] = margin
            checks.append(Check(f"potential-rate-margin-{lv.name}", margin >= spec.margin,
                                margin, spec.margin,
                                "δ_k/ε_k − max‖dF_pot,k/dt‖∞ along the run, against γ"))
        per_level.append(entry)
    margin = push - attraction_close
    checks.append(Check("potential-push-margin", margin > 0, margin, 0.0,
                        f"peak push {push:.4g} m/s at {r_push:.3g} m against λ‖e‖ "
                        f"{attraction_close:.4g} m/s at the closest approach "
                        f"(robots {pair[0]}, {pair[1]}, t = {run.t[k_close]:.4g} s)",
                        required=False))
    summary = [f"Potential ({spec.mode}; b = {spec.b:g}, c = {spec.c:g}"
               + (f", cut-off {spec.cutoff:g} m" if spec.cutoff else "")
               + f"): peak push {push:.4g} m/s at {r_push:.3g} m; attraction at the closest "
               f"approach {attraction_close:.4g} m/s.",
               "Residual formation error left by the potential (λ e = F_pot): "
               + ", ".join(residual) + "."]
    return ({"b": spec.b, "c": spec.c, "cutoff": spec.cutoff, "mode": spec.mode,
             "levels": list(spec.levels), "peak_push": push, "peak_push_distance": r_push,
             "attraction_at_closest": attraction_close, "push_margin": margin,
             "closest_time": float(run.t[k_close]), "per_level": per_level,
             "summary": summary}, checks)


def _numpy_B(p: RobotParams, theta: np.ndarray) -> np.ndarray:
    s, c = np.sin(theta), np.cos(theta)
    a, b = 1 / (p.mass * p.wheel_radius), p.offset * p.axle / (p.J * p.wheel_radius)
    return np.array([[a * c - b * s, a * c + b * s], [a * s + b * c, a * s - b * c]])


def model_mismatch(run: SimulationResult) -> np.ndarray:
    """Δ = Φ_M (Ẍ_plant − Ẍ_model) along the run, in Z order: what the reaching gain must
    dominate (K_k > |Δ_k,i|) when the plant differs from the controller's model."""
    diff = np.zeros_like(run.X)
    for i, (true, nom) in enumerate(zip(run.plant_robots, run.design.robots, strict=True)):
        th, w = run.theta[:, i], run.thetadot[:, i]
        u = run.U[:, 2 * i:2 * i + 2]
        dB = _numpy_B(true, th) - _numpy_B(nom, th)
        dC = -(true.offset - nom.offset) * w**2 * np.array([np.cos(th), np.sin(th)])
        diff[:, 2 * i:2 * i + 2] = (np.einsum("abt,tb->ta", dB, u) + dC.T)
    return run.design.cbt.apply(diff)


def level_torques(run: SimulationResult) -> dict[str, float]:
    """Peak |τ| of each level's share of U = B⁻¹ Φ_M⁻¹ F (F split by level)."""
    d = run.design
    F, = evaluate(d.symbolic.virtual_input, run.t, run.X, run.Xdot, run.theta, run.thetadot)
    inv = d.cbt.inverse_coefficients()
    out = {}
    for lv in d.topology.levels:
        cols = list(range(lv.offset, lv.offset + lv.size))
        Fk = F[:, lv.slice()].reshape(len(run.t), lv.size, 2)
        acc = np.einsum("rk,tkc->trc", inv[:, cols], Fk)
        peak = 0.0
        for i, p in enumerate(d.robots):
            th = run.theta[:, i]
            s, c = np.sin(th), np.cos(th)
            k = p.J / (p.offset * p.axle)
            ax, ay = acc[:, i, 0], acc[:, i, 1]
            tr = 0.5 * p.wheel_radius * ((p.mass * c - k * s) * ax + (p.mass * s + k * c) * ay)
            tl = 0.5 * p.wheel_radius * ((p.mass * c + k * s) * ax + (p.mass * s - k * c) * ay)
            peak = max(peak, float(np.abs(tr).max()), float(np.abs(tl).max()))
        out[lv.name] = peak
    return out


# ---------------------------------------------------------------------------------------------
# The verification run


def measure_levels(run: SimulationResult, band_factor: float, settle_tol: float,
                   slack_dt: float) -> list[LevelReport]:
    """Per-level figures (docs/verification.md) on one run (times in steps of the controller:
    dt, or the control period T of a sampled run)."""
    d, t, dt = run.design, run.t, resolution(run.design, run.dt)
    torques = level_torques(run)
    out = []
    for lv, g in zip(d.topology.levels, d.level_gains(), strict=True):
        data = run.level(lv.name)
        s, e, V = data["s"], data["e"], data["V"]
        if s.shape[1] == 0:
            continue
        K = g.reaching_rate
        band = band_factor * K * dt
        abs_s = np.abs(s)
        reach = stays_below(t, abs_s.max(axis=1), band)
        # Robust potential mode: dF_pot,k/dt is not cancelled, so |s_i| falls at least at
        # K − max‖dF_pot,k/dt‖∞ and the closed forms become bounds at that rate.
        rate_max = float(np.abs(data["Fpot_dot"]).max()) if "Fpot_dot" in data else None
        robust = (d.potential is not None and d.potential.mode == "robust"
                  and lv.name in d.potential.levels)
        K_eff = K - rate_max if robust else K
        law = ReachingLaw(law_kind(d.gains.switching), K_eff, d.gains.boundary_layer, band)
        closed = law.closed_form(float(abs_s[0].max()))
        bound = law.bound(float(np.linalg.norm(s[0])))
        # componentwise: each component's own reaching vs its own closed form
        comp_err = drift_periods = excess = drift_rel = None
        if reach is not None and not robust:
            # |s_i| enters the band band/K before it crosses 0: compare crossing times
            per = [stays_below(t, abs_s[:, i], band) for i in range(s.shape[1])]
            # each component's entry into the band against the law's closed form
            errs = np.array([abs(p - law.entry_time(float(abs_s[0, i])))
                             for i, p in enumerate(per)])
            comp_err = float(errs.max()) / dt
            if run.control_period > 0:   # the sampled-data closed form (petal.verification.bands)
                allow = drift_allowance(run, g, s, per)
                drift_periods = float(allow.max()) / dt
                excess = float((errs - allow).max()) / dt
                drift_rel = float(errs.max()) / max(closed, dt)
        env_t = t if reach is None else t[t <= reach]
        env_t = env_t[env_t < law.envelope_end(t, abs_s)]   # boundary layer: outside it only
        K_env = max(law.envelope_rate, 0.0)
        lag = slack_dt * dt + (cumulative_drift(run, g, s, env_t) if run.control_period > 0
                               else 0.0)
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
        out.append(LevelReport(
            name=lv.name, epsilon=g.epsilon, lam=g.lam, delta=g.delta, reaching_rate=K,
            reaching_band=band, reaching_time=reach, reaching_closed_form=closed,
            reaching_bound=bound, reaching_error_dt=comp_err, settling_time=settle,
            decay_rate=rate, lyapunov_worst_violation=max(viol, 0.0),
            lyapunov_margin=None if reach is None else bound - reach,
            chattering_hz=chat, torque_peak=torques[lv.name],
            lyapunov_slack_violation=slack_viol, potential_rate_max=rate_max,
            reaching_rate_effective=K_eff, reaching_law=law.describe(),
            reaching_drift_allowance=drift_periods,
            reaching_error_excess=excess, reaching_drift_relative=drift_rel))
    annotate_levels(run, out)
    return out


def levels_to_reach(levels: list[LevelReport]) -> list[LevelReport]:
    """The levels with something to reach: those that start inside their band (s(0) ≈ 0,
    reaching time 0) are left out of the reaching order."""
    return [lv for lv in levels if lv.reaching_time != 0.0]


def _level_checks(levels: list[LevelReport], slack_dt: float, dt: float,
                  prefix: str = "", drift_tol: float = 0.05) -> list[Check]:
    checks = []
    for lv in levels:
        if lv.reaching_time is None:
            checks.append(Check(f"{prefix}reaching-{lv.name}", False, None, lv.reaching_bound,
                                "the surface was not reached before t_final"))
            continue
        if lv.reaching_error_dt is None:   # robust potential mode: a bound, not a closed form
            checks.append(Check(f"{prefix}reaching-robust-bound-{lv.name}",
                                lv.reaching_time <= lv.reaching_closed_form + slack_dt * dt,
                                lv.reaching_time, lv.reaching_closed_form,
                                "‖s(0)‖∞/(δ/ε − max‖dF_pot/dt‖∞)"))
        elif lv.reaching_error_excess is not None:   # sampled: allow the held-torque drift
            checks.append(Check(f"{prefix}reaching-closed-form-{lv.name}",
                                lv.reaching_error_excess <= slack_dt, lv.reaching_error_excess,
                                slack_dt, "max over components |t_reach,i − ε|s_i(0)|/δ| less "
                                "the held-torque drift Σ|D_i,j|/K (up to "
                                f"{lv.reaching_drift_allowance:.3g}), in control periods T; "
                                f"|Δt| up to {lv.reaching_error_dt:.3g} T"))
            checks.append(Check(f"{prefix}reaching-drift-{lv.name}",
                                lv.reaching_drift_relative <= drift_tol,
                                lv.reaching_drift_relative, drift_tol,
                                "max over components |t_reach,i − ε|s_i(0)|/δ| relative to "
                                "the level's closed form ε‖s(0)‖∞/δ (verify.reaching_drift)"))
        else:
            checks.append(Check(f"{prefix}reaching-closed-form-{lv.name}",
                                lv.reaching_error_dt <= slack_dt, lv.reaching_error_dt,
                                slack_dt, f"max over components |t_reach,i − {lv.reaching_law}|"
                                ", in steps dt"))
        checks.append(Check(f"{prefix}reaching-bound-{lv.name}",
                            lv.reaching_time <= lv.reaching_bound + slack_dt * dt,
                            lv.reaching_time, lv.reaching_bound,
                            "T* = ‖s(0)‖₂/K, K = δ/ε (less max‖dF_pot/dt‖∞ if robust)"))
        sv = lv.lyapunov_slack_violation
        tol = 1e-9 * max(lv.reaching_bound * lv.reaching_rate, 1.0) ** 2  # rounding of V
        checks.append(Check(f"{prefix}lyapunov-envelope-{lv.name}", sv <= tol,
                            lv.lyapunov_worst_violation, 0.0,
                            f"V ≤ (√V0 − δt/(√2ε))² until reaching, {slack_dt:g} dt slack"))
    return checks


def verify(design: Design, *, backend: str = "casadi", progress: bool = False,
           t_final: float | None = None, plant_robots=None, initial=None) -> Report:
    """Simulate ``design`` and run the checks of docs/verification.md (see the module
    docstring). ``plant_robots`` and ``initial`` (default: the design's) set the simulated
    robots and the initial state of the nominal run, as :func:`petal.simulation.simulate` does
    (a sweep's run i)."""
    spec = design.verify
    run = simulate(design, backend=backend, progress=progress, t_final=t_final,
                   plant_robots=plant_robots, initial=initial)
    slack = spec.reaching_slack
    step = Phase(f"verify {design.name}: reaching, settling, torques, distances", progress)
    levels = measure_levels(run, spec.reaching_band, spec.settle_tol, slack)
    checks = _level_checks(levels, slack, resolution(design, run.dt),
                           drift_tol=spec.reaching_drift)
    moving = levels_to_reach(levels)
    reach = [lv.reaching_time for lv in moving]
    ordered = all(r is not None for r in reach) and all(a < b for a, b in zip(reach, reach[1:],
                                                                              strict=False))
    on_surface = [lv.name for lv in levels if lv not in moving]
    checks.append(Check("reaching-order", ordered, None, None,
                        " < ".join(f"{lv.name} {fig(lv.reaching_time)}" for lv in moving)
                        + (f"; on the surface at t = 0: {', '.join(on_surface)}"
                           if on_surface else "")))
    target = "e − F_pot/λ" if design.potential is not None else "e"
    for lv in levels:
        checks.append(Check(f"settled-{lv.name}", lv.settling_time is not None, lv.settling_time,
                            run.t[-1], f"‖{target}‖∞ ≤ {spec.settle_tol:g}·max(1, ‖{target}(0)‖∞)"
                            " from then on"))
    dmin, pair, per_pair = min_pair_distance(run.X)
    robots = robot_pair(design, pair)
    checks.append(Check("min-distance", dmin >= spec.min_distance, dmin, spec.min_distance,
                        f"robots {robots[0]} and {robots[1]}" if robots else "one robot: no pair"))
    closest = closest_pairs(run, per_pair, spec.min_distance)
    from .world import collision_check, world_frame_checks
    checks.append(collision_check(design, run, per_pair))
    world, more = world_frame_checks(design, run)
    checks += more
    step.done()
    torque = torque_figures(run, levels)
    peak = torque["peak_torque"]
    checks += deployment_checks(run, torque)
    if spec.max_torque is not None:
        checks.append(Check("peak-torque", peak <= spec.max_torque, peak, spec.max_torque))
    drift = float(run.constraint_drift().max())
    drift_limit = 1e-1 if run.state == "six-state" else 1e-6
    checks.append(Check("constraint-drift", drift <= drift_limit, drift, drift_limit,
                        f"|d θ̇ + sθ ẋ − cθ ẏ| of the {run.state} state"))

    ratios = []
    for fast, slow in zip(levels, levels[1:], strict=False):
        def ratio(a, b):
            return None if a is None or b is None or a == 0 else b / a
        ratios.append({"faster": fast.name, "slower": slow.name,
                       "designed": slow.epsilon / fast.epsilon,
                       "reaching": ratio(fast.reaching_time, slow.reaching_time),
                       "settling": ratio(fast.settling_time, slow.settling_time),
                       "decay": ratio(slow.decay_rate, fast.decay_rate)})
    mid = len(run.t) // 2
    lin = linearized_loop(design, float(run.t[mid]), run.theta[mid], run.thetadot[mid])
    eig = eigen_view(design, lin)
    for lv in levels:
        info = eig["levels"].get(lv.name, {})
        lv.eigenvalues_slow, lv.eigenvalues_fast = info.get("slowest"), info.get("fastest")

    summary = _summary_lines(levels, ratios) + sampled_summary(run, levels, torque)
    potential = None
    if design.potential is not None and closest:   # a lone robot has no pair to repel
        potential, more = potential_report(run, levels, closest[0])
        checks += more
        summary += potential["summary"]
    safety = None
    if design.safety.active:   # the filter's guarantee, docs/safety.md
        safety, more = safety_verification(run)
        checks += more + treat_level_checks(checks, levels, run, safety, slack,
                                            resolution(design, run.dt))
        summary.append(safety.pop("summary"))
    uncertainty = None
    if spec.uncertainty:
        uncertainty, more = _uncertain_run(design, backend, progress, t_final, slack)
        checks += more
        summary.append(uncertainty["summary"])
    if spec.checks is not None:
        known = {c.name for c in checks}
        unknown = sorted(set(spec.checks) - known)
        if unknown:
            from ..errors import DesignError

            raise DesignError(f"verify.checks: unknown check {unknown[0]!r} "
                              f"(known: {', '.join(sorted(known))})")
        for c in checks:
            c.required = c.name in spec.checks
        skipped = [c.name for c in checks if not c.required]
        if skipped:   # said loudly: these checks ran but cannot fail the verdict
            summary.append(f"Not required by verify.checks ({len(skipped)} of {len(checks)} "
                           f"checks, informational only): {', '.join(skipped)}.")
    passed = all(c.passed for c in checks if c.required)
    report = Report(design.name, passed, levels, checks, dmin, robots, peak, drift, ratios, eig,
                    summary, uncertainty, potential, closest,
                    {"t_final": float(run.t[-1]), "dt": run.dt, "state": run.state,
                     "backend": backend, "wall_time": run.wall_time, "samples": len(run.t),
                     "control_period": run.control_period,
                     "sensing": asdict(design.simulation.sensing),
                     "torque_limits": list(run.torque_limits),
                     "band_window": torque["window"]},
                    peak_commanded_torque=torque["peak_commanded_torque"],
                    torque_chatter=torque["torque_chatter"],
                    saturated_fraction=torque["saturated_fraction"],
                    saturated_fraction_after_reaching=torque[
                        "saturated_fraction_after_reaching"],
                    diverged_at=run.diverged_at, safety=safety,
                    min_barrier=None if safety is None else safety["min_barrier"],
                    deadlock=False if safety is None else safety["deadlock"])
    report.centroid_tracking_error, report.world = world.centroid_tracking_error, world.to_dict()
    report.run = run  # the nominal run, for plots (not part of the JSON report)
    return report


def deployment_checks(run: SimulationResult, torque: dict) -> list[Check]:
    """``diverged`` (always) and ``saturation`` (with torque limits) of docs/verification.md."""
    where = "non-finite or |state| > 1e6 (m, m/s, rad, rad/s)"
    checks = [Check("diverged", run.diverged_at is None, run.diverged_at, None,
                    f"the run diverged at t = {run.diverged_at:.4g} s ({where}) and ended there"
                    if run.diverged_at is not None else f"the state stayed bounded ({where})")]
    if run.torque_limits:
        frac = torque["saturated_fraction_after_reaching"]
        checks.append(Check("saturation", frac == 0.0, frac, 0.0,
                            f"fraction of control samples with a wheel at ±max_torque "
                            f"{torque['window']} ({torque['saturated_samples_after_reaching']} "
                            "samples): the sliding mode no longer holds there"))
    return checks


def sampled_summary(run: SimulationResult, levels: list[LevelReport], torque: dict) -> list[str]:
    """The summary lines of the deployed loop: bands against predictions, chatter, limits."""
    d = run.design
    T = run.control_period
    head = (f"Sampled at T = {T:g} s ({d.gains.switching}, zero-order hold)" if T > 0 else
            f"Continuous evaluation (every RK4 stage, dt = {run.dt:g} s, {d.gains.switching})")
    lines = [head + ": quasi-sliding band " + ", ".join(
        f"{lv.name} {lv.quasi_sliding_band:.3g} m/s (predicted {lv.predicted_band:.3g})"
        for lv in levels) + f"; torque chatter {torque['torque_chatter']:.3g} N m "
        f"{torque['window']}; peak torque {torque['peak_torque']:.4g} N m applied, "
        f"{torque['peak_commanded_torque']:.4g} commanded."]
    if run.torque_limits:
        lines.append(f"Torque limits: {100 * torque['saturated_fraction']:.3g} % of the control "
                     f"samples saturated ({100 * torque['saturated_fraction_after_reaching']:.3g}"
                     f" % {torque['window']}).")
    if run.diverged_at is not None:
        lines.append(f"DIVERGED at t = {run.diverged_at:.4g} s: the run ended there.")
    return lines


def _summary_lines(levels: list[LevelReport], ratios: list[dict]) -> list[str]:
    lines = []
    moving = levels_to_reach(levels)
    reach = [lv.reaching_time for lv in moving]
    if all(r is not None for r in reach):
        order = all(a < b for a, b in zip(reach, reach[1:], strict=False))
        still = [lv.name for lv in levels if lv not in moving]
        lines.append("Reaching is " + ("ordered " if order else "NOT ordered ")
                     + " < ".join(lv.name for lv in moving) + ": " + ", ".join(
                         f"{lv.name} {lv.reaching_time:.4g} s" for lv in moving)
                     + (f" ({', '.join(still)} on the surface at t = 0)" if still else "")
                     + ".")
    rates = [lv.decay_rate for lv in levels]
    if all(r is not None for r in rates):
        spread = max(rates) / min(rates)
        if spread < 1.5:
            lines.append("Sliding-phase decay rates are all about "
                         f"{np.mean(rates):.3g} 1/s (λ): after reaching, the errors settle on "
                         "the same time scale whatever ε is; only reaching is separated.")
        else:
            lines.append("Sliding-phase decay rates differ by level: " + ", ".join(
                f"{lv.name} {lv.decay_rate:.3g} 1/s" for lv in levels) + ".")
    for r in ratios:
        lines.append(f"{r['slower']}/{r['faster']}: designed ratio {r['designed']:.3g}, "
                     f"reaching {fig(r['reaching'])}, settling {fig(r['settling'])}, "
                     f"decay {fig(r['decay'])}.")
    return lines


def perturbed_robots(design: Design) -> tuple[RobotParams, ...]:
    """The plant's parameters: each off by ± the relative error of ``[verify.uncertainty]``,
    the sign drawn per robot and parameter from ``verify.uncertainty.seed``."""
    rng = np.random.default_rng(design.verify.uncertainty_seed)
    errors = design.verify.uncertainty
    out = []
    for p in design.robots:
        signs = {k: float(rng.choice([-1.0, 1.0])) for k in errors}
        out.append(p.perturbed(errors, signs))
    return tuple(out)


def _uncertain_run(design, backend, progress, t_final, slack):
    robots = perturbed_robots(design)
    for i, p in enumerate(robots):
        if p.J <= 0:
            from ..errors import DesignError

            raise DesignError(f"verify.uncertainty: the perturbed {design.topology.robot_name(i)}"
                              f" has J = {p.J:.4g} ≤ 0; reduce the inertia/mass/offset errors")
    run = simulate(design, backend=backend, progress=progress, t_final=t_final,
                   plant_robots=robots)
    spec = design.verify
    step = Phase(f"verify {design.name}: the perturbed plant's levels and margins", progress)
    levels = measure_levels(run, spec.reaching_band, spec.settle_tol, slack)
    mismatch = np.abs(model_mismatch(run))
    step.done()
    checks, per_level = [], []
    slices = {level.name: level.slice() for level in design.topology.levels}
    for lv in levels:
        worst = float(mismatch[:, slices[lv.name]].max())
        needed = worst * lv.epsilon
        per_level.append({"name": lv.name, "max_mismatch": worst, "reaching_rate":
                          lv.reaching_rate, "delta": lv.delta, "delta_needed": needed,
                          "reaching_time": lv.reaching_time, "settling_time": lv.settling_time})
        checks.append(Check(f"uncertain-delta-margin-{lv.name}", lv.delta > needed,
                            lv.delta - needed, 0.0,
                            "δ_k − ε_k max|Δ_k| with Δ = Φ_M(Ẍ_plant − Ẍ_model)"))
        checks.append(Check(f"uncertain-reaching-{lv.name}", lv.reaching_time is not None,
                            lv.reaching_time, float(run.t[-1]),
                            "surface reached and held (band as nominal) under uncertainty"))
    dmin, pair, _ = min_pair_distance(run.X)
    robots = robot_pair(design, pair)
    checks.append(Check("uncertain-min-distance", dmin >= spec.min_distance, dmin,
                        spec.min_distance,
                        f"robots {robots[0]} and {robots[1]}" if robots else "one robot: no pair"))
    worst_level = min(per_level, key=lambda r: r["delta"] - r["delta_needed"])
    summary = (f"Uncertainty {spec.uncertainty}: tightest δ margin at {worst_level['name']} "
               f"(δ = {worst_level['delta']:.4g}, needed {worst_level['delta_needed']:.4g}).")
    return {"relative_errors": spec.uncertainty, "levels": per_level, "min_distance": dmin,
            "summary": summary}, checks
