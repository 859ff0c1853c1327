"""Quasi-sliding bands, torque chatter and saturation of a run (docs/verification.md).

Predicted band of level k, from the sampled map of the reaching law with the torque held over
[t_j, t_j + T] (K_k = δ_k/ε_k, d the sensing delay)::

    s_{j+1} = s_j − K_k T sw(s_{j−d} + β_j) + D_j

D_j the drift one period of held torque adds (:func:`held_drift`: the continuous law moves
on while its value at t_j is held, D_j ≈ −½ T² Φ_M B U̇, the model's prediction along the run's
states), β_j the offset of the surface a delayed controller computes. The map is iterated from
the band's entry (:func:`petal.simulation.loop.map_band`). Without drift or delay:

* explicit laws: the largest |s| on a period-2 orbit of that map, where the map does not
  contract to 0: sgn → K_k T (orbits a, a − K_k T for every a in (0, K_k T));
  sat(s/φ) with K_k T ≥ 2φ → K_k T − φ (the orbits left in the saturated region; at
  K_k T = 2φ the linear region's s ↦ −s adds orbits up to φ = K_k T − φ);
  tanh(s/φ) with K_k T > 2φ → the root s* of 2s = K_k T tanh(s/φ) (its only 2-cycle);
  sat and tanh with K_k T < 2φ contract (sat inside its layer at |1 − K_k T/φ| per period,
  so the band includes that approach from the entry, then D φ/(K_k T));
* implicit (σ = proj(s/(K_k T))): s_{j+1} = 0 from any |s_j| ≤ K_k T, so with the drift
  s_{j+1} = D_j: the band is the held equivalent control's drift, O(T²); one period of delay
  makes the map marginally stable and brings it back to the order of K_k T;
* continuous evaluation (T = 0, RK4 at every stage): sgn → K_k dt/2, others the
  rounding level :data:`ROUNDING` · (λ_k‖Z_k‖∞ + ‖Ż_k‖∞) (no map: informational).

``quasi-sliding-band-<level>`` (:func:`band_checks`) requires the measured band within
:data:`BAND_FACTOR` of the prediction where the prediction covers the loop
(:func:`band_uncovered`).

Measured band: max_i |s_k,i| once the loop slides, i.e. after every level that reaches has
reached (plus :data:`SETTLE_PERIODS` periods, the last landing step): before that, the slower
levels' reaching torques disturb the faster ones through the held equivalent control. A level
that never reaches is measured over the last quarter of the run (the report says which).

Sampled-data closed form of reaching: with the torque held, ṡ_k,i = −K_k σ_k,i(t_j) + Δ_k,i(t).
By comparison, the reaching time of component i then differs from ε|s_i(0)|/δ by what the
predicted drifts D̂_i,j of the periods before reaching can move it (:func:`drift_allowance`):
never the run's own residual s_j+1 − s_j + K T σ_j, which grows with any fault of the loop and
would absorb it.
"""

from __future__ import annotations

from dataclasses import dataclass
from weakref import WeakKeyDictionary

import numpy as np

from ..design import Design, LevelGains
from ..law.sliding_mode import switching_function
from ..model.plant import applied_torque, lag_times
from ..model.unicycle import at_velocity_limit
from ..simulation.loop import control_loop
from .twisting import entry_map_band, reaching_terms

ROUNDING = 64 * 2.0**-52
SETTLE_PERIODS = 3
BAND_FACTOR = 2.0
"""``quasi-sliding-band-<level>`` passes when the measured and the predicted band are within
this factor of each other, either way."""


@dataclass(frozen=True)
class HeldDrift:
    """The model's prediction of what one period of held torque leaves out, per period j of
    a sampled run (rows) and component (Z order): ``drift`` D̂_j (:func:`held_drift`), and
    ``bias`` β_j = s(t_j; X_{j−d}) − s(t_{j−d}; X_{j−d}), the offset of the surface a
    controller d periods late computes (a stale state against the current reference; 0
    without a delay); ``t_end`` t_{j+1}."""

    t_end: np.ndarray
    drift: np.ndarray
    bias: np.ndarray
    state: tuple | None = None   # (s_j the controller computed, super-twisting's v_j or None)


_HELD: WeakKeyDictionary = WeakKeyDictionary()


def held_drift(run) -> HeldDrift | None:
    """The drift of every period of a sampled run as the controller's model predicts it from
    the run's states (None for a continuous run, where nothing is held).

    The law makes ṡ_k = −K_k σ_j at t_j; over the period the torque U_j stays while the
    continuous law U(t, x(t), σ_j) it equals at t_j moves on, so ṡ_k = −K_k σ_j + Δ(t) with
    Δ(t) = Φ_M B(θ(t)) (U_j − U(t, x(t), σ_j)) (eq. 6: Z̈ = P Ż + Φ_M B U + R), and

        D̂_j = ∫_{t_j}^{t_j+1} Δ(t) dt  ≈  −½ T² Φ_M B U̇     (−(d + ½) T² … for the state's
                                                              part with a delay of d periods)

    the held equivalent control's drift, of order T² (the implicit law's band). D̂_j is the
    trapezoid rule over the run's records inside the period, with U_j the model's torque
    ``controller_given_switching`` at the state the controller saw (d = ``sensing.delay``
    periods before, noise-free; saturated at the declared torque limits) and σ_j the law's
    switching value at the surface it computes
    there, U(t, x(t), σ_j) the same function along the recorded states. Only the run's
    states enter, never its torques or its surfaces' residuals: a loop that does not hold the
    torque, or a law that does not land where its map says, shows against it."""
    if (run.loop.period <= 0 or run.t_samples is None or len(run.t_samples) < 2
            or run.design.actuation.velocity):   # the model of a held torque
        return None
    if run in _HELD:
        return _HELD[run]
    d, T, delay = run.design, run.loop.period, run.loop.delay
    t_j = run.t_samples
    idx = np.minimum(np.searchsorted(run.t, t_j - 1e-12 * T), len(run.t) - 1)
    late = idx[np.maximum(np.arange(len(idx)) - delay, 0)]
    seen = np.array(d.symbolic.surfaces.map(len(t_j))(
        t_j[None, :], run.X[late].T, run.Xdot[late].T)[2]).T
    layers = np.concatenate([np.full(2 * lv.size, g.reaching_rate * T)
                             for lv, g in zip(d.topology.levels, d.level_gains(),
                                              strict=True)])
    sigma = (reaching_terms(d, seen, run.integral_samples[:len(t_j)])[0]   # u_j: its σ_j
             if d.gains.super_twisting else switching_values(d, seen, layers))
    given = d.symbolic.controller_given_switching
    held = np.array(given.map(len(t_j))(t_j[None, :], run.X[late].T, run.Xdot[late].T,
                                        run.theta[late].T, run.thetadot[late].T, sigma.T)).T
    held = applied_torque(held, run.torque_limits)   # what the motors hold (saturated)
    mismatch = _mismatch_function(d)
    # each record r inside period j, and each period's end t_j+1 with period j's σ and U
    period = np.clip(np.searchsorted(t_j, run.t, "right") - 1, 0, len(t_j) - 2)
    inside = run.t < t_j[-1] - 1e-12 * T

    def delta(rows, of):
        out = mismatch.map(len(rows))(run.t[rows][None, :], run.X[rows].T, run.Xdot[rows].T,
                                      run.theta[rows].T, run.thetadot[rows].T, sigma[of].T,
                                      held[of].T)
        return d.cbt.apply(np.array(out).T)

    rows = np.nonzero(inside)[0]
    at_rows = delta(rows, period[rows])
    at_ends = delta(idx[1:], np.arange(len(t_j) - 1))
    # the trapezoid rule from t_j to t_j+1: each record to the next one of its period, the
    # last one to the period's end
    p = period[rows]
    last = np.append(p[1:] != p[:-1], True)
    t_next = np.where(last, t_j[p + 1], np.append(run.t[rows][1:], 0.0))
    v_next = np.where(last[:, None], at_ends[p], np.vstack([at_rows[1:], at_rows[:1]]))
    pieces = 0.5 * (t_next - run.t[rows])[:, None] * (at_rows + v_next)
    drift = np.zeros((len(t_j) - 1, at_rows.shape[1]))
    np.add.at(drift, p, pieces)
    out = HeldDrift(t_j[1:], drift, (seen - run.s[late])[:-1], (seen, run.integral_samples))
    _HELD[run] = out
    return out


def _mismatch_function(design: Design):
    """(t, X, Xdot, theta, thetadot, sigma, U_held) -> B(θ)(U_held − U(t, x, σ)) per robot in
    X order, U = ``controller_given_switching`` (eq. 1's B of the controller's model)."""
    import casadi as ca

    from ..model.robot import input_matrix

    n = design.n_robots
    t, X, Xdot = ca.SX.sym("t"), ca.SX.sym("X", 2 * n), ca.SX.sym("Xdot", 2 * n)
    theta, thetadot = ca.SX.sym("theta", n), ca.SX.sym("thetadot", n)
    sigma, held = ca.SX.sym("sigma", 2 * n), ca.SX.sym("U_held", 2 * n)
    gap = held - design.symbolic.controller_given_switching(t, X, Xdot, theta, thetadot, sigma)
    out = ca.vertcat(*[ca.mtimes(input_matrix(p, theta[i]), gap[2 * i:2 * i + 2])
                       for i, p in enumerate(design.robots)])
    return ca.Function("held_mismatch", [t, X, Xdot, theta, thetadot, sigma, held], [out])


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
    """The run's (t_j+1, D̂_j) per period and component of ``gains``' level: the drift the
    model predicts (:func:`held_drift`), not the run's own residual, which would absorb any
    fault of the loop (None when continuous). A velocity design has no model prediction yet
    (:func:`held_drift` models a held torque): there it is the run's own residual
    (:func:`_velocity_residual_drift`), and its band check is informational."""
    if run.design.actuation.velocity:
        return _velocity_residual_drift(run, gains, s)
    held = held_drift(run)
    if held is None:
        return None
    level = next(lv for lv in run.design.topology.levels if lv.name == gains.name)
    return held.t_end, held.drift[:, level.slice()]


def _velocity_residual_drift(run, gains: LevelGains, s: np.ndarray):
    """(t_j+1, |D_j|) of a sampled velocity design from the run's own surfaces: its map is
    s_{j+1} = s_j − T(λ s_j + K σ_j) (implicit: divided by 1 + λT), so D_j takes
    λ s_j/K + σ_j (over 1 + λT) for σ_j; what is left is the held twist's arc (the point's
    velocity turns with θ within a period) and the stale Ż_d. Being the run's residual, it
    cannot show a fault of the loop (docs/verification.md, "Robots that take velocity
    commands")."""
    if run.loop.period <= 0:
        return None
    design, T, K = run.design, run.loop.period, gains.reaching_rate
    t_j = run.t_samples
    idx = np.minimum(np.searchsorted(run.t, t_j - 1e-12 * T), len(run.t) - 1)
    s_j = s[idx]
    term = gains.lam * s_j[:-1] / K + switching_values(design, s_j[:-1], K * T)
    if design.gains.switching == "implicit":
        term = term / (1 + gains.lam * T)
    return t_j[1:], np.abs(np.diff(s_j, axis=0) + K * T * term)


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
    """Per component, how far the held torque's predicted drift D̂ (:func:`held_drift`) can
    move its reaching time (seconds; module docstring); None for a continuous run (the law
    is then exact to RK4).

    While a component approaches at the full rate (σ = ±1: sgn, implicit outside its layer
    K T, sat outside φ), s_n = s_0 ∓ n K T + Σ_{j<n} D_j exactly, so the entry into the band
    moves by max_n |Σ_{j<n} D_j| / K_k; where the band lies inside a boundary layer (sat, tanh
    with reaching_band·K T < φ), Σ_j |D_j| / K_k bounds it by comparison."""
    drifts = _period_drift(run, gains, s)
    if drifts is None:
        return None
    t_end, drift = drifts
    d = run.design
    entry = d.verify.reaching_band * gains.reaching_rate * run.loop.period
    signed = d.gains.switching in ("sign", "implicit") or (
        d.gains.switching == "sat" and entry >= d.gains.boundary_layer)
    out = np.zeros(s.shape[1])
    for i, r in enumerate(reach):
        upto = t_end <= (run.t[-1] if r is None else r)
        part = drift[upto, i]
        moved = np.abs(np.cumsum(part)).max(initial=0.0) if signed else np.abs(part).sum()
        out[i] = float(moved) / gains.reaching_rate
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
    """Fill each LevelReport's ``quasi_sliding_band``, ``predicted_band`` and ``band_window``
    (a sampled run's prediction from the discrete map driven by :func:`held_drift`)."""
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
    annotate_bands(d, run.dt, run.t, levels, figures, held_drift(run))


def annotate_bands(design: Design, dt: float, t: np.ndarray, levels,
                   figures: dict[str, tuple[np.ndarray, float, float]],
                   held: HeldDrift | None = None) -> None:
    """:func:`annotate_levels` from, per level name, max_i |s_k,i| at each sample of ``t``
    and max |Z_k|, max |Ż_k| over the run; ``held`` the sampled run's predicted drifts."""
    gains = {g.name: g for g in design.level_gains()}
    loop = control_loop(design, dt)
    step = loop.step
    reached = [lv.reaching_time for lv in levels if lv.reaching_time is not None]
    sliding = max(reached, default=None)
    slices = {lv.name: lv.slice() for lv in design.topology.levels}
    for lv in levels:
        s_max, z_max, zdot_max = figures[lv.name]
        lv.quasi_sliding_band, lv.band_window = measured_band(
            t, s_max, None if lv.reaching_time is None else sliding, step)
        scale = gains[lv.name].lam * z_max + zdot_max
        start = window_start(t, None if lv.reaching_time is None else sliding, step)[0]
        entry = start if lv.reaching_time is None else min(lv.reaching_time, start)
        if design.gains.super_twisting:   # its own map, from the run's (s, v) at the entry
            lv.predicted_band = entry_map_band(design, gains[lv.name], held, start, entry,
                                               slices[lv.name], ROUNDING * max(scale, 1.0))
            continue
        if held is None:
            lv.predicted_band = predicted_band(design, gains[lv.name], dt, scale)
            continue
        rows = held.t_end > entry + 1e-9 * step
        sl = slices[lv.name]
        lv.predicted_band = loop.band(
            design.gains.switching, gains[lv.name].reaching_rate, design.gains.boundary_layer,
            ROUNDING * max(scale, 1.0), drift=held.drift[rows][:, sl],
            bias=held.bias[rows][:, sl], entry=lv.reaching_band,
            skip=int(round((start - entry) / step)))


def band_uncovered(design: Design, period: float, run=None) -> str | None:
    """Why the band prediction does not cover a run's loop (the check is then informational),
    or None where it does: a sampled loop of the nominal law on the controller's own model
    with exact sensing (a delay is in the map)."""
    d = design
    sensing = d.simulation.sensing
    if d.actuation.velocity:
        return ("the prediction models a held torque; a velocity design's held twist (its arc "
                "within a period) is not predicted yet")
    if d.safety.active:
        return "the safety filter changes the law the map describes"
    if period <= 0:   # RK4 stages straddle the switch: K dt/2 is an estimate, not an orbit
        return ("continuous evaluation: no held torque, the band is RK4's (K dt/2 for sgn, "
                "the rounding level for the others), not a sampled map's")
    if run is None:
        return "the run was not recorded"
    if d.gains.super_twisting and sensing.delay:
        return "the super-twisting map has no delay line yet"
    if "engine" in run.meta:
        return "the physics engine's plant is not the controller's model"
    if tuple(run.plant_robots) != tuple(d.robots) or lag_times(run.plant_robots) is not None:
        return "the plant's parameters or its actuator lag are not the controller's model"
    if sensing.position_noise or sensing.heading_noise or sensing.rate_noise or (
            sensing.position_quantum):
        return "the prediction leaves out sensing noise and quantisation"
    return None


def band_checks(levels, uncovered: str | None) -> list:
    """``quasi-sliding-band-<level>``: the measured band against the predicted one
    (:func:`annotate_levels`), value max(measured/predicted, predicted/measured), at most
    :data:`BAND_FACTOR`; informational where ``uncovered`` says why the prediction does not
    cover the loop (continuous evaluation too), and for a level that never reached
    (``reaching-<level>`` fails it)."""
    from .report import Check

    checks = []
    for lv in levels:
        m, p = lv.quasi_sliding_band, lv.predicted_band
        factor = max(m / p, p / m) if m > 0 and p > 0 else float("inf")
        why = uncovered or (None if lv.reaching_time is not None
                            else "the level never reached its surface")
        detail = (f"measured {m:.3g} m/s {lv.band_window}, predicted {p:.3g} m/s from the "
                  "law's sampled map with the held equivalent control's drift; the factor "
                  "between them either way")
        checks.append(Check(f"quasi-sliding-band-{lv.name}", factor <= BAND_FACTOR, factor,
                            BAND_FACTOR, detail + (f" (informational: {why})" if why else ""),
                            required=why is None))
    return checks
