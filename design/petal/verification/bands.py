"""Quasi-sliding bands, torque chatter and saturation of a run (docs/verification.md).

Predicted band of level k, from the nominal sampled map of the reaching law
(ṡ_k = −K_k sw(s_k(t_j)) held over [t_j, t_j + T], K_k = δ_k/ε_k)::

    s_{j+1} = s_j − K_k T sw(s_j)

* explicit laws: the largest |s| on a period-2 orbit of that map, where the map does not
  contract to 0: sgn → K_k T (orbits a, a − K_k T for every a in (0, K_k T));
  sat(s/φ) with K_k T ≥ 2φ → K_k T − φ (the orbits left in the saturated region; at
  K_k T = 2φ the linear region's s ↦ −s adds orbits up to φ = K_k T − φ);
  tanh(s/φ) with K_k T > 2φ → the root s* of 2s = K_k T tanh(s/φ) (its only 2-cycle);
* implicit (σ = proj(s/(K_k T))): s_{j+1} = 0 from any |s_j| ≤ K_k T, and so do sat and tanh
  when K_k T < 2φ (the map contracts; for sat inside its layer at the rate |1 − K_k T/φ| per
  period, so the measured band then includes that approach): nominally the band is the
  rounding level,
  :data:`ROUNDING` · (λ_k‖Z_k‖∞ + ‖Ż_k‖∞). What the nominal map leaves out sets the measured
  band then: the held equivalent control goes stale within a period, an O(T²) drift of s;
* continuous evaluation (T = 0, RK4 at every stage): sgn → K_k dt/2, others the
  rounding level.

Measured band: max_i |s_k,i| once the loop slides, i.e. after every level that reaches has
reached (plus :data:`SETTLE_PERIODS` periods, the last landing step): before that, the slower
levels' reaching torques disturb the faster ones through the held equivalent control. A level
that never reaches is measured over the last quarter of the run (the report says which).

Sampled-data closed form of reaching: with the torque held, ṡ_k,i = −K_k σ_k,i(t_j) + Δ_k,i(t),
where Δ collects what the nominal law leaves out (the stale equivalent control, sensing errors,
saturation). By comparison, the reaching time of component i then differs from ε|s_i(0)|/δ by
at most Σ_j |D_i,j| / K_k, D_i,j = s_i(t_{j+1}) − s_i(t_j) + K_k T σ_i,j the drift of one period
before reaching; :func:`drift_allowance` measures it on the run and verify allows it.
"""

from __future__ import annotations

import numpy as np

from ..design import Design, LevelGains
from ..law.sliding_mode import switching_function
from ..simulation.loop import control_loop

ROUNDING = 64 * 2.0**-52
SETTLE_PERIODS = 3


def predicted_band(design: Design, gains: LevelGains, dt: float, scale: float) -> float:
    """The band the theory predicts for ``gains``' level (module docstring) in the design's
    loop with RK4 steps of ``dt`` (:meth:`petal.simulation.loop.ControlLoop.band`); ``scale``
    is λ_k‖Z_k‖∞ + ‖Ż_k‖∞, the size of the terms s is computed from."""
    return control_loop(design, dt).band(design.gains.switching, gains.reaching_rate,
                                         design.gains.boundary_layer,
                                         ROUNDING * max(scale, 1.0))


def window_start(t: np.ndarray, reach: float | None, step: float) -> tuple[float, str]:
    """Where a level's band is measured from, and how the report names it."""
    if reach is not None and reach + SETTLE_PERIODS * step < t[-1]:
        return reach + SETTLE_PERIODS * step, "after reaching"
    return t[0] + 0.75 * (t[-1] - t[0]), "last quarter (not reached)"


def measured_band(t: np.ndarray, s: np.ndarray, reach: float | None,
                  step: float) -> tuple[float, str]:
    """max_i |s_k,i| over the band window, and the window's name."""
    start, label = window_start(t, reach, step)
    return float(np.abs(s[t >= start]).max()), label


def team_window(step: float, t: np.ndarray, levels) -> tuple[float, str]:
    """After every level reached (the latest reaching time plus the settling periods of the
    controller's ``step``), or the last quarter of the run (sample times ``t``) when one did
    not."""
    reach = [lv.reaching_time for lv in levels]
    latest = None if any(r is None for r in reach) else max(reach, default=0.0)
    return window_start(t, latest, step)


def switching_values(design: Design, s: np.ndarray,
                     implicit_layer: float | np.ndarray | None = None) -> np.ndarray:
    """σ = sw(s) of the design's law, elementwise (numpy), as the controller computes it;
    ``implicit_layer`` is K_k T for the implicit law (a number, or one per component)."""
    law = design.gains.switching
    layer = implicit_layer if law == "implicit" else design.gains.boundary_layer
    return switching_function(np.asarray(s, float), law, layer, backend="numpy")


def _period_drift(run, gains: LevelGains, s: np.ndarray):
    """The run's loop's (t_j+1, |D_j|) per period and component (None when continuous). A
    velocity design's map is s_{j+1} = s_j − T(λ s_j + K σ_j) (implicit: divided by 1 + λT),
    so its D_j takes λ s_j/K + σ_j (over 1 + λT) for σ_j: what is left is the held twist's
    arc (the point's velocity turns with θ within a period) and the stale Ż_d."""
    design = run.design

    def reaching_term(s_j, layer):
        sigma = switching_values(design, s_j, layer)
        if not design.actuation.velocity:
            return sigma
        term = gains.lam * s_j / gains.reaching_rate + sigma
        if design.gains.switching == "implicit":
            term = term / (1 + gains.lam * run.loop.period)
        return term

    return run.loop.period_drifts(run, gains.reaching_rate, s, reaching_term)


def cumulative_drift(run, gains: LevelGains, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A(t) = Σ_{t_j+1 ≤ t} ‖D_j‖₂ / K_k: the delay the held-torque drift can add to the
    Lyapunov envelope, since d‖s‖₂/dt ≤ −K_k + ‖Δ‖₂ gives
    √(2V(t)) ≤ √(2V(0)) − K_k (t − A(t)); zero for a continuous run."""
    drifts = _period_drift(run, gains, s)
    if drifts is None:
        return np.zeros_like(t, dtype=float)
    t_end, drift = drifts
    total = np.concatenate([[0.0], np.cumsum(np.linalg.norm(drift, axis=1))])
    return total[np.searchsorted(t_end, t, "right")] / gains.reaching_rate


def drift_allowance(run, gains: LevelGains, s: np.ndarray,
                    reach: list[float | None]) -> np.ndarray | None:
    """Per component, Σ_j |D_i,j| / K_k over the periods before its reaching time (seconds;
    module docstring); None for a continuous run (the law is then exact to RK4)."""
    drifts = _period_drift(run, gains, s)
    if drifts is None:
        return None
    t_end, drift = drifts
    out = np.zeros(s.shape[1])
    for i, r in enumerate(reach):
        upto = t_end <= (run.t[-1] if r is None else r)
        out[i] = float(drift[upto, i].sum()) / gains.reaching_rate
    return out


def torque_figures(run, levels) -> dict:
    """Torque chatter max_j |U(t_j) − U(t_{j−1})| (applied, after reaching), the saturated
    fractions of the control samples (overall and after reaching) and the peaks."""
    t_s, commanded = run.control_samples()
    applied = run.applied_samples()
    start, label = team_window(run.loop.step, run.t, levels)
    after = t_s >= start
    steps = np.abs(np.diff(applied, axis=0))
    after_steps = steps[after[1:]] if len(steps) else steps
    chatter = float(after_steps.max()) if after_steps.size else 0.0
    if run.design.actuation.velocity:   # the controller scales onto its limits itself
        saturated = at_velocity_limit(run.design, commanded)
    else:
        saturated = np.any(np.abs(commanded) > np.abs(applied), axis=1)
    return {"torque_chatter": chatter,
            "saturated_fraction": float(saturated.mean()) if saturated.size else 0.0,
            "saturated_fraction_after_reaching": float(saturated[after].mean())
            if after.any() else 0.0,
            "saturated_samples_after_reaching": int(saturated[after].sum()),
            "peak_torque": float(np.abs(applied).max()),
            "peak_commanded_torque": float(np.abs(commanded).max()),
            "window": label, "window_start": start}


def annotate_levels(run, levels) -> None:
    """Fill each LevelReport's ``quasi_sliding_band``, ``predicted_band`` and ``band_window``."""
    d = run.design
    Z = d.cbt.apply(run.X)
    Zdot = d.cbt.apply(run.Xdot)
    figures = {}
    for level in d.topology.levels:
        sl = level.slice()
        if sl.stop > sl.start:
            figures[level.name] = (np.abs(run.level(level.name)["s"]).max(axis=1),
                                   float(np.abs(Z[:, sl]).max()),
                                   float(np.abs(Zdot[:, sl]).max()))
    annotate_bands(d, run.dt, run.t, levels, figures)


def annotate_bands(design: Design, dt: float, t: np.ndarray, levels,
                   figures: dict[str, tuple[np.ndarray, float, float]]) -> None:
    """:func:`annotate_levels` from, per level name, max_i |s_k,i| at each sample of ``t``
    and max |Z_k|, max |Ż_k| over the run."""
    gains = {g.name: g for g in design.level_gains()}
    step = control_loop(design, dt).step
    reached = [lv.reaching_time for lv in levels if lv.reaching_time is not None]
    sliding = max(reached, default=None)
    for lv in levels:
        s_max, z_max, zdot_max = figures[lv.name]
        lv.quasi_sliding_band, lv.band_window = measured_band(
            t, s_max, None if lv.reaching_time is None else sliding, step)
        scale = gains[lv.name].lam * z_max + zdot_max
        lv.predicted_band = predicted_band(design, gains[lv.name], dt, scale)


def at_velocity_limit(design: Design, U: np.ndarray) -> np.ndarray:
    """Per control sample (rows of ``U``), whether some robot's command is at one of its
    velocity limits: the controller scaled it onto (1 − LIMIT_MARGIN)·limit
    (:func:`petal.model.unicycle.limit_factor`), or it is beyond (a plant clips it)."""
    from ..model.unicycle import LIMIT_MARGIN, twist_of_wheels, wheel_speeds

    act, U = design.actuation, np.atleast_2d(U)
    hit = np.zeros(len(U), bool)
    edge = (1 - LIMIT_MARGIN) * (1 - 1e-9)
    for i, robot in enumerate(design.robots):
        a, b = U[:, 2 * i], U[:, 2 * i + 1]
        if act.interface == "twist":
            v, w = a, b
            wheels = np.maximum(*map(np.abs, wheel_speeds(robot.axle, robot.wheel_radius, a, b)))
        else:
            v, w = twist_of_wheels(robot.axle, robot.wheel_radius, a, b)
            wheels = np.maximum(np.abs(a), np.abs(b))
        for value, limit in zip((np.abs(v), np.abs(w), wheels), act.limits(i), strict=True):
            if limit is not None:
                hit |= value >= edge * limit
    return hit
