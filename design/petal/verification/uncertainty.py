"""The run with a perturbed plant (``[verify.uncertainty]``) and the δ margin it needs
(docs/verification.md, "With [verify.uncertainty]").

With the plant off the controller's model, each component of level k obeys

    ṡ_k,i = −K_k sw(s_k,i) + Δ_k,i(t),   K_k = δ_k/ε_k,   Δ = Φ_M (Ẍ_plant − Ẍ_model),

Δ the matched disturbance: what the equivalent control, computed on the model, leaves
uncancelled. For sgn, while s_i ≠ 0, d|s_i|/dt = −K_k + sgn(s_i) Δ_i ≤ −(K_k − |Δ_i|), so:

* **reaching phase** (t < t_reach): K_k > |Δ_i| there is sufficient for reaching, not
  necessary: |s_i| reaches the band by the first T with ∫₀ᵀ (K_k − |Δ_i|) dt ≥ |s_i(0)| − b
  (the comparison bound of its first entry, reported), which the initial transient may delay
  without preventing it;
* **sliding phase** (t ≥ t_reach): on s_i = 0 the equivalent switching value is Δ_i/K_k, and
  the surface is held while |Δ_i| < K_k (Filippov). K_k > max |Δ_i| along the sliding phase is
  the sufficient condition for holding the surface; ``uncertain-delta-margin-{level}`` checks it
  as δ_k − ε_k max_{t ≥ t_reach} |Δ_k,i| > 0, and states the reaching phase's figure next to it.
  Δ is averaged over the time b/K_k the reaching rate takes to cross the band b
  (:func:`band_average`): holding is judged at the band's resolution, as reaching is.

``uncertain-reaching-{level}`` requires the surface reached and then held over at least the last
:data:`HOLD_FRACTION` of the run: t_reach ≤ (1 − HOLD_FRACTION)·t_final, so that entering the
band in the last samples does not count as reaching. A level that does not reach and hold that
long has no sliding phase; its margin is then measured over the whole run.

Ẍ_plant is measured on the run, as each interval's effective acceleration, and Ẍ_model is
eq. (1) of :mod:`petal.model.robot` with the controller's parameters and the torque that produced
Ẍ_plant in the independent plant (:func:`petal.model.lagrangian.casadi_point_acceleration`, true
parameters): any model error counts in Δ, saturation does not (``saturation`` checks it).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..codegen.numpy_eval import evaluate
from ..design import Design, InitialState
from ..errors import DesignError
from ..model.lagrangian import PARAMETER_NAMES, casadi_point_acceleration
from ..model.robot import RobotParams, centripetal_term, drift_matrix, input_matrix
from ..progress import Phase
from ..simulation.loop import simulate
from ..simulation.result import SimulationResult
from .consistency import uncertain_plant_check
from .levels import measure_levels
from .metrics import min_pair_distance, robot_pair
from .report import Check, LevelReport

HOLD_FRACTION = 0.25   # uncertain-reaching: the surface held over at least this part of the run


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


def mismatch_function(model: tuple[RobotParams, ...],
                      plant: tuple[RobotParams, ...]) -> ca.Function:
    """``f(θ, θ̇, Ẋ, Ẍ) -> Ẍ − Ẍ_model(u)`` (robot order), where u is the torque that gives the
    plant the acceleration Ẍ (the Lagrangian's p̈ = a₀ + B_plant u solved for u) and Ẍ_model(u)
    eq. (1) of the controller's model with that torque."""
    n = len(model)
    th, w = ca.SX.sym("theta", n), ca.SX.sym("thetadot", n)
    v, acc, u = ca.SX.sym("Xdot", 2 * n), ca.SX.sym("Xddot", 2 * n), ca.SX.sym("u", 2)
    diff = []
    for i, (nom, true) in enumerate(zip(model, plant, strict=True)):
        sl = slice(2 * i, 2 * i + 2)
        params = [float(getattr(true, name)) for name in PARAMETER_NAMES]
        actual = casadi_point_acceleration(params, th[i], w[i], v[sl], u)   # affine in u
        free = ca.substitute(actual, u, ca.DM.zeros(2))
        gain = ca.jacobian(actual, u)
        det = gain[0, 0] * gain[1, 1] - gain[0, 1] * gain[1, 0]
        inverse = ca.vertcat(ca.horzcat(gain[1, 1], -gain[0, 1]),
                             ca.horzcat(-gain[1, 0], gain[0, 0])) / det
        torque = ca.mtimes(inverse, acc[sl] - free)
        modelled = (ca.mtimes(drift_matrix(nom, th[i], w[i]), v[sl])
                    + ca.mtimes(input_matrix(nom, th[i]), torque)
                    + centripetal_term(nom, th[i], w[i]))
        diff.append(acc[sl] - modelled)
    return ca.Function("model_mismatch", [th, w, v, acc], [ca.vertcat(*diff)])


def model_mismatch(run: SimulationResult) -> np.ndarray:
    """Δ = Φ_M (Ẍ − Ẍ_model(u)) along the run, in Z order, one row per recorded interval
    [t_j, t_j+1) (the last row repeats the one before): what the reaching gain must dominate
    (K_k > |Δ_k,i|) when the plant differs from the controller's model.

    Ẍ is the interval's effective acceleration (Ẋ_j+1 − Ẋ_j)/(t_j+1 − t_j), for RK4 the
    weighted mean of its stages', and u the effective torque that produces it. The torque
    recorded at t_j is one stage's: where a fast level chatters it flips sign between the
    stages, and its Δ would be the chattering's, not the disturbance the slower levels feel.
    """
    f = mismatch_function(run.design.robots, run.plant_robots)
    if len(run.t) < 2:
        return np.zeros_like(run.X)
    acc = np.diff(run.Xdot, axis=0) / np.diff(run.t)[:, None]
    diff, = evaluate(f, run.theta[:-1], run.thetadot[:-1], run.Xdot[:-1], acc)
    diff = np.vstack([diff, diff[-1:]])
    return run.design.cbt.apply(diff)


def comparison_bound(t: np.ndarray, abs_s0: np.ndarray, band: float, K: float,
                     abs_mismatch: np.ndarray) -> float | None:
    """max_i of the first T with ∫₀ᵀ (K − |Δ_i|) dt ≥ |s_i(0)| − band: by comparison, with sgn
    each |s_i| has entered the band at least once by then (it may leave it again where
    |Δ_i| > K); None when some component's integral never gets there."""
    dt = np.diff(t, prepend=t[0])
    worst = 0.0
    for i, x in enumerate(abs_s0):
        if x <= band:
            continue
        gained = np.cumsum((K - abs_mismatch[:, i]) * dt)
        hit = np.nonzero(gained >= x - band)[0]
        if hit.size == 0:
            return None
        worst = max(worst, float(t[hit[0]]))
    return worst


def band_average(t: np.ndarray, mismatch: np.ndarray, band: float, K: float) -> np.ndarray:
    """|Δ| averaged (signed, per component) over the time b/K that the reaching rate takes to
    cross the band b: the resolution at which "the surface is held" is judged, as reaching is
    (a one-interval spike of Δ above K moves s by far less than the band)."""
    step = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    width = max(1, int(round(band / (K * step))))
    if width == 1 or len(t) < width:
        return np.abs(mismatch)
    kernel = np.ones(width) / width
    smooth = np.stack([np.convolve(col, kernel, mode="same") for col in mismatch.T], axis=1)
    return np.abs(smooth)


def level_margin(run: SimulationResult, lv: LevelReport, mismatch: np.ndarray) -> dict:
    """The δ needed along the reaching and the sliding phase of one level (module docstring);
    ``mismatch`` is the level's Δ_k (signed, samples × components)."""
    t = run.t
    hold_from = (1 - HOLD_FRACTION) * float(t[-1])
    # a sliding phase is one held over the last quarter at least; without one, the whole run
    # stands for both phases (K > |Δ| throughout: sufficient for reaching and holding)
    reached = lv.reaching_time is not None and lv.reaching_time <= hold_from
    start = lv.reaching_time if reached else float(t[0])
    size = band_average(t, mismatch, lv.reaching_band, lv.reaching_rate)
    sliding, reaching = (size[t >= start], size[t < start]) if reached else (size, size)
    worst_sliding = float(sliding.max()) if sliding.size else 0.0
    worst_reaching = float(reaching.max()) if reaching.size else 0.0
    s0 = np.abs(run.level(lv.name)["s"][0])
    bound = (comparison_bound(t, s0, lv.reaching_band, lv.reaching_rate, np.abs(mismatch))
             if run.design.gains.switching == "sign" else None)
    return {"name": lv.name, "reaching_rate": lv.reaching_rate, "delta": lv.delta,
            "sliding_phase": reached,
            "reaching_time": lv.reaching_time, "settling_time": lv.settling_time,
            "sliding_from": start, "sliding_window": "after reaching" if reached
            else "the whole run (not reached and held over the last quarter)",
            "max_mismatch_sliding": worst_sliding, "max_mismatch_reaching": worst_reaching,
            "delta_needed": worst_sliding * lv.epsilon,   # the one checked (sliding phase)
            "delta_needed_sliding": worst_sliding * lv.epsilon,
            "delta_needed_reaching": worst_reaching * lv.epsilon,
            "max_mismatch": max(worst_sliding, worst_reaching),
            "first_entry_bound": bound, "hold_from": hold_from}


def margin_checks(entry: dict) -> list[Check]:
    """``uncertain-delta-margin-{level}`` (sliding phase, the sufficient condition for holding)
    and ``uncertain-reaching-{level}`` (reached with the hold margin)."""
    name, delta = entry["name"], entry["delta"]
    margin = delta - entry["delta_needed_sliding"]
    reach, hold_from = entry["reaching_time"], entry["hold_from"]
    if entry["sliding_phase"]:
        what = (f"δ_k − ε_k max|Δ_k| along the sliding phase (t ≥ {entry['sliding_from']:.4g} s),"
                " Δ = Φ_M(Ẍ_plant − Ẍ_model): sufficient for holding the surface; the reaching "
                f"phase needs δ {entry['delta_needed_reaching']:.4g} for K > |Δ| there "
                "(sufficient, not required: reaching is checked by uncertain-reaching)")
    else:
        what = ("no sliding phase held over the last quarter: δ_k − ε_k max|Δ_k| over the whole "
                "run, Δ = Φ_M(Ẍ_plant − Ẍ_model) (K > |Δ| throughout is sufficient for reaching "
                "and holding)")
    return [
        Check(f"uncertain-delta-margin-{name}", margin > 0, margin, 0.0, what,
              direction="above"),
        Check(f"uncertain-reaching-{name}", reach is not None and reach <= hold_from, reach,
              hold_from, f"surface reached (band as nominal) and held over at least the last "
              f"{HOLD_FRACTION:.0%} of the run under uncertainty"),
    ]


def uncertain_run(design: Design, backend: str, progress: bool, t_final: float | None,
                  slack: float, initial: InitialState | None = None) -> tuple[dict, list[Check]]:
    """The perturbed run from ``initial`` (default the design's), its margins and checks, and
    the ``uncertainty`` section of the report."""
    robots = perturbed_robots(design)
    for i, p in enumerate(robots):
        if p.J <= 0:
            raise DesignError(f"verify.uncertainty: the perturbed {design.topology.robot_name(i)}"
                              f" has J = {p.J:.4g} ≤ 0; reduce the inertia/mass/offset errors")
    run = simulate(design, backend=backend, progress=progress, t_final=t_final,
                   plant_robots=robots, initial=initial)
    spec = design.verify
    step = Phase(f"verify {design.name}: the perturbed plant's levels and margins", progress)
    levels = measure_levels(run, spec.reaching_band, spec.settle_tol, slack)
    mismatch = model_mismatch(run)
    slices = {level.name: level.slice() for level in design.topology.levels}
    per_level = [level_margin(run, lv, mismatch[:, slices[lv.name]]) for lv in levels]
    step.done()
    checks = [c for entry in per_level for c in margin_checks(entry)]
    checks.append(uncertain_plant_check(run, design.robots))
    dmin, pair, _ = min_pair_distance(run.X)
    robots_close = robot_pair(design, pair)
    checks.append(Check("uncertain-min-distance", dmin >= spec.min_distance, dmin,
                        spec.min_distance, f"robots {robots_close[0]} and {robots_close[1]}, "
                        "in m", direction="at_least") if robots_close else
                  Check("uncertain-min-distance", True, None, None, "one robot: no pair",
                        direction="none"))
    tight = min(per_level, key=lambda r: r["delta"] - r["delta_needed_sliding"])
    summary = (f"Uncertainty {spec.uncertainty}: tightest δ margin along the sliding phase at "
               f"{tight['name']} (δ = {tight['delta']:.4g}, needed "
               f"{tight['delta_needed_sliding']:.4g}; the reaching phase would need "
               f"{tight['delta_needed_reaching']:.4g} for K > |Δ| throughout, which is "
               "sufficient for reaching, not necessary).")
    return {"relative_errors": spec.uncertainty, "levels": per_level, "min_distance": dmin,
            "hold_fraction": HOLD_FRACTION, "summary": summary}, checks
