"""Numerical verification of what the theory promises, and of what it does not (SPEC §4–§5).

Per level k (deepest first, centroid last) along a simulated run:

* reaching time: first t after which max_i |s_k,i| ≤ band, band = ``reaching_band``·K_k·dt
  (K_k = δ_k/ε_k: with RK4 and sgn the surface chatters in a band of about K_k·dt/2, SPEC §5),
  against the closed form ε_k‖s_k(0)‖∞/δ_k and the Lyapunov bound T*_k = ε_k‖s_k(0)‖₂/δ_k;
* the comparison envelope V_k(t) ≤ (√V_k(0) − δ_k t/(√2 ε_k))² until reaching (from
  V̇ = −(δ/ε)‖s‖₁ ≤ −(δ/ε)√(2V));
* error settling time (‖e_k‖∞ ≤ tol·max(1, ‖e_k(0)‖∞) from then on) and the sliding-phase decay
  rate (slope of −ln‖e_k‖ after reaching, above the chattering floor): with equal λ_k the
  levels settle on the same time scale whatever ε is (SPEC §4.1) and the report says so;
* the eigenvalues of the linearized boundary-layer loop (python-control ``StateSpace``);
* minimum inter-robot distance, peak torque, constraint drift, chattering;
* with ``[verify.uncertainty]``, the same run with a perturbed plant and the δ margin it needs.

A failed required check makes :attr:`Report.passed` false (``petal verify`` exits 1).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .analysis import eigen_view, linearized_loop
from .design import Design, LevelGains
from .robot import RobotParams
from .simulate import SimulationResult, simulate


@dataclass
class Check:
    name: str
    passed: bool
    value: float | None
    limit: float | None
    detail: str = ""
    required: bool = True


@dataclass
class LevelReport:
    name: str
    epsilon: float
    lam: float
    delta: float
    reaching_rate: float
    reaching_band: float
    reaching_time: float | None
    reaching_closed_form: float
    reaching_bound: float
    reaching_error_dt: float | None
    settling_time: float | None
    decay_rate: float | None
    lyapunov_worst_violation: float
    lyapunov_margin: float | None
    chattering_hz: float | None
    torque_peak: float
    lyapunov_slack_violation: float = 0.0   # V − envelope delayed by reaching_slack·dt
    eigenvalues_slow: float | None = None
    eigenvalues_fast: float | None = None
    potential_rate_max: float | None = None      # max_t ‖dF_pot,k/dt‖∞
    reaching_rate_effective: float | None = None  # K, or K − max‖dF_pot,k/dt‖∞ (robust)


@dataclass
class Report:
    design: str
    passed: bool
    levels: list[LevelReport]
    checks: list[Check]
    min_distance: float
    min_distance_pair: tuple[int, int]
    peak_torque: float
    constraint_drift: float
    ratios: list[dict]
    eigen: dict
    summary: list[str]
    uncertainty: dict | None = None
    potential: dict | None = None
    closest_pairs: list[dict] = field(default_factory=list)
    simulation: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return _jsonable(asdict(self))

    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.required and not c.passed]

    def __repr__(self) -> str:
        failed = self.failed()
        return (f"<Report {self.design!r}: {'passed' if self.passed else 'FAILED'}, "
                f"{len(self.checks)} checks" + (f", failed: {', '.join(c.name for c in failed)}"
                                                 if failed else "") + ">")

    def write_json(self, path: str | Path) -> None:
        _write_atomic(path, json.dumps(self.to_dict(), indent=2))

    def write_junit(self, path: str | Path) -> None:
        """JUnit XML: one test case per check, failures carry value, limit and detail."""
        cases = []
        for c in self.checks:
            body = ""
            if not c.passed and c.required:
                body = (f"<failure message={quoteattr(f'value {c.value} limit {c.limit}')}>"
                        f"{_xml_text(c.detail)}</failure>")
            elif not c.passed:
                body = f"<skipped message={quoteattr('not required: ' + c.detail)}/>"
            cases.append(f'  <testcase classname={quoteattr("petal.verify." + self.design)} '
                         f'name={quoteattr(c.name)} time="0">{body}</testcase>')
        n_fail = sum(1 for c in self.checks if c.required and not c.passed)
        n_skip = sum(1 for c in self.checks if not c.required and not c.passed)
        xml = ('<?xml version="1.0" encoding="UTF-8"?>\n'
               f'<testsuite name={quoteattr("petal verify " + self.design)} '
               f'tests="{len(self.checks)}" failures="{n_fail}" errors="0" skipped="{n_skip}">\n'
               + "\n".join(cases) + "\n</testsuite>\n")
        _write_atomic(path, xml)

    def __str__(self) -> str:
        lines = [f"petal verify {self.design}: {'PASSED' if self.passed else 'FAILED'}"]
        lines.append(f"{'level':<10}{'eps':>8}{'reach[s]':>10}{'closed':>10}{'T*':>10}"
                     f"{'settle[s]':>11}{'decay[1/s]':>12}{'lyap viol':>11}")
        for lv in self.levels:
            lines.append(f"{lv.name:<10}{lv.epsilon:>8.3g}{_fmt(lv.reaching_time):>10}"
                         f"{lv.reaching_closed_form:>10.4g}{lv.reaching_bound:>10.4g}"
                         f"{_fmt(lv.settling_time):>11}{_fmt(lv.decay_rate):>12}"
                         f"{lv.lyapunov_worst_violation:>11.3g}")
        lines += self.summary
        for c in self.checks:
            mark = "ok  " if c.passed else ("FAIL" if c.required else "info")
            lines.append(f"  [{mark}] {c.name}: value {_fmt(c.value)} limit {_fmt(c.limit)}"
                         + (f"  ({c.detail})" if c.detail else ""))
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><td>{lv.name}</td><td>{lv.epsilon:.3g}</td>"
                       f"<td>{_fmt(lv.reaching_time)}</td><td>{lv.reaching_bound:.4g}</td>"
                       f"<td>{_fmt(lv.settling_time)}</td><td>{_fmt(lv.decay_rate)}</td></tr>"
                       for lv in self.levels)
        checks = "".join(f"<tr><td>{c.name}</td><td>{'✔' if c.passed else '✘'}</td>"
                         f"<td>{_fmt(c.value)}</td><td>{_fmt(c.limit)}</td></tr>"
                         for c in self.checks)
        return (f"<b>petal verify {self.design}: {'passed' if self.passed else 'FAILED'}</b>"
                "<table><tr><th>level</th><th>ε</th><th>reaching [s]</th><th>T* [s]</th>"
                f"<th>settling [s]</th><th>decay [1/s]</th></tr>{rows}</table>"
                "<table><tr><th>check</th><th></th><th>value</th><th>limit</th></tr>"
                f"{checks}</table><p>{'<br>'.join(self.summary)}</p>")


def _fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _xml_text(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _write_atomic(path: str | Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(text)
    tmp.replace(path)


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
    """What the potential achieved and what it could not promise (SPEC §4.3); see
    :func:`potential_checks` (this measures its inputs on the recorded run)."""
    k_close = int(np.searchsorted(run.t, closest["time"]))    # the time is a sample of run.t
    figures = {}
    for lv in levels:
        if lv.name not in run.design.potential.levels:
            continue
        data = run.level(lv.name)
        vec = np.linalg.norm(data["e"].reshape(len(run.t), -1, 2), axis=2)
        figures[lv.name] = {"vector_max": float(vec.max()),
                            "vector_at_closest": float(vec[k_close].max()),
                            "e_final": float(np.abs(data["e"][-1]).max()),
                            "potential_final": float(np.abs(data["Fpot"][-1]).max())}
    return potential_checks(run.design, levels, figures, closest)


def potential_checks(d: Design, levels: list[LevelReport], figures: dict[str, dict],
                     closest: dict) -> tuple[dict, list[Check]]:
    """What the potential achieved and what it could not promise (SPEC §4.3).

    ``figures[level]`` holds, per carrying level, ``vector_max`` and ``vector_at_closest``
    (max_i ‖e_k,i‖ over the run and at the closest approach of the closest pair), ``e_final``
    (‖e_k‖∞ at t_final) and ``potential_final`` (‖F_pot,k‖∞ at t_final).

    * push margin: the largest push of one pair, b√(c/2)e^(−1/2) (or the cut-off's maximum),
      against the attraction λ_k‖e_k‖ it must out-push, taken per 2-vector of the carrying
      levels at the closest approach of the closest pair (informational: the Gaussian is
      bounded, so a negative margin means no guarantee, not necessarily a collision);
    * residual formation error at t_final: ‖e_k‖∞ and ‖F_pot,k/λ_k‖∞ (equal on the surface,
      where λ_k e_k = F_pot,k);
    * robust mode: δ_k/ε_k − max_t‖dF_pot,k/dt‖∞ ≥ γ per carrying level.
    """
    spec = d.potential
    push, r_push = spec.peak_push()
    pair = closest["robots"]                                  # numbered from 1
    gains = {g.name: g for g in d.level_gains()}
    per_level, checks, residual = [], [], []
    attraction_close = 0.0
    for lv in levels:
        if lv.name not in spec.levels:
            continue
        fig = figures[lv.name]
        lam = gains[lv.name].lam
        attraction_close = max(attraction_close, float(lam * fig["vector_at_closest"]))
        e_final = fig["e_final"]
        pot_final = fig["potential_final"] / lam
        entry = {"name": lv.name, "attraction_max": float(lam * fig["vector_max"]),
                 "attraction_at_closest": float(lam * fig["vector_at_closest"]),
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
    t_close = closest["time"]
    checks.append(Check("potential-push-margin", margin > 0, margin, 0.0,
                        f"peak push {push:.4g} m/s at {r_push:.3g} m against λ‖e‖ "
                        f"{attraction_close:.4g} m/s at the closest approach "
                        f"(robots {pair[0]}, {pair[1]}, t = {t_close:.4g} s)",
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
             "closest_time": float(t_close), "per_level": per_level,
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
    f = d.symbolic.virtual_input.map(len(run.t))
    F = np.array(f(run.t[None, :], run.X.T, run.Xdot.T, run.theta.T, run.thetadot.T)).T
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


def level_limits(g: LevelGains, band_factor: float, dt: float) -> tuple[float, float]:
    """(reaching band, decay-rate floor) of a level: band = band_factor·K·dt, and the error
    norm below which the sliding-phase decay is no longer fitted, max(20·band/λ, 1e-9)."""
    band = band_factor * g.reaching_rate * dt
    return band, max(20 * band / g.lam, 1e-9)


def measure_levels(run: SimulationResult, band_factor: float, settle_tol: float,
                   slack_dt: float) -> list[LevelReport]:
    """Per-level figures of SPEC §5 on one run."""
    d, t, dt = run.design, run.t, run.dt
    torques = level_torques(run)
    out = []
    for lv, g in zip(d.topology.levels, d.level_gains(), strict=True):
        data = run.level(lv.name)
        s, e, V = data["s"], data["e"], data["V"]
        if s.shape[1] == 0:
            continue
        band, floor = level_limits(g, band_factor, dt)
        abs_s = np.abs(s)
        reach = stays_below(t, abs_s.max(axis=1), band)
        # Robust potential mode: dF_pot,k/dt is not cancelled, so |s_i| falls at least at
        # K − max‖dF_pot,k/dt‖∞ and the closed forms become bounds at that rate.
        rate_max = float(np.abs(data["Fpot_dot"]).max()) if "Fpot_dot" in data else None
        robust = is_robust(d, lv.name)
        K_eff = g.reaching_rate - rate_max if robust else g.reaching_rate
        per = None
        if reach is not None and not robust:
            per = [stays_below(t, abs_s[:, i], band) for i in range(s.shape[1])]
        env_t = t if reach is None else t[t <= reach]
        K_env = max(K_eff, 0.0)
        shifted = np.clip(np.sqrt(V[0]) - K_env * np.maximum(env_t - slack_dt * dt, 0)
                          / math.sqrt(2), 0, None) ** 2
        envelope = np.clip(np.sqrt(V[0]) - K_env * env_t / math.sqrt(2), 0, None) ** 2
        viol = float(np.max(V[:len(env_t)] - envelope)) if len(env_t) else 0.0
        slack_viol = float(np.max(V[:len(env_t)] - shifted)) if len(env_t) else 0.0
        if "Fpot" in data:   # distance to the potential's equilibrium λ e = F_pot
            e = e - data["Fpot"] / g.lam
        err_inf = np.abs(e).max(axis=1)
        settle = stays_below(t, err_inf, settle_tol * max(1.0, float(err_inf[0])))
        rate = None if reach is None else decay_rate(t, np.linalg.norm(e, axis=1), reach, floor)
        chat = None
        if reach is not None and t[-1] > reach:
            after = s[t >= reach]
            flips = np.sum(np.diff(np.sign(after), axis=0) != 0)
            chat = float(flips / (after.shape[1] * max(t[-1] - reach, dt)))
        out.append(level_report(g, dt, band, s[0], reach=reach, component_reach=per,
                                violation=viol, slack_violation=slack_viol, settling=settle,
                                decay=rate, chattering=chat, torque=torques[lv.name],
                                rate_max=rate_max, robust=robust))
    return out


def is_robust(d: Design, level: str) -> bool:
    """Whether ``level`` carries a potential in the robust mode (its rate is not cancelled)."""
    return (d.potential is not None and d.potential.mode == "robust"
            and level in d.potential.levels)


def level_report(g: LevelGains, dt: float, band: float, s0: np.ndarray, *,
                 reach: float | None, component_reach: list[float] | None, violation: float,
                 slack_violation: float, settling: float | None, decay: float | None,
                 chattering: float | None, torque: float, rate_max: float | None,
                 robust: bool) -> LevelReport:
    """A level's :class:`LevelReport` from what was measured on its run: ``s0`` = s_k(0),
    the reaching time, each component's (None in the robust mode), the Lyapunov envelope
    violations, settling, decay and chattering, the peak torque, max‖dF_pot,k/dt‖∞."""
    K = g.reaching_rate
    K_eff = K - rate_max if robust else K
    abs0 = np.abs(s0)
    closed = float(abs0.max() / K_eff) if K_eff > 0 else math.inf
    bound = float(np.linalg.norm(s0) / K_eff) if K_eff > 0 else math.inf
    comp_err = None
    if component_reach is not None:
        # |s_i| enters the band band/K before it crosses 0: compare crossing times
        comp_err = max(abs(p + min(band, abs0[i]) / K - abs0[i] / K)
                       for i, p in enumerate(component_reach)) / dt
    return LevelReport(
        name=g.name, epsilon=g.epsilon, lam=g.lam, delta=g.delta, reaching_rate=K,
        reaching_band=band, reaching_time=reach, reaching_closed_form=closed,
        reaching_bound=bound, reaching_error_dt=comp_err, settling_time=settling,
        decay_rate=decay, lyapunov_worst_violation=max(violation, 0.0),
        lyapunov_margin=None if reach is None else bound - reach,
        chattering_hz=chattering, torque_peak=torque,
        lyapunov_slack_violation=slack_violation, potential_rate_max=rate_max,
        reaching_rate_effective=K_eff)


def levels_to_reach(levels: list[LevelReport]) -> list[LevelReport]:
    """The levels with something to reach: those that start inside their band (s(0) ≈ 0,
    reaching time 0) are left out of the reaching order."""
    return [lv for lv in levels if lv.reaching_time != 0.0]


def _level_checks(levels: list[LevelReport], slack_dt: float, dt: float,
                  prefix: str = "") -> list[Check]:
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
        else:
            checks.append(Check(f"{prefix}reaching-closed-form-{lv.name}",
                                lv.reaching_error_dt <= slack_dt, lv.reaching_error_dt,
                                slack_dt, "max over components |t_reach,i − ε|s_i(0)|/δ|, "
                                "in steps dt"))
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


def nominal_checks(design: Design, levels: list[LevelReport], *, dt: float, t_end: float,
                   min_distance: float, pair: tuple[int, int], peak_torque: float,
                   drift: float, state: str) -> list[Check]:
    """The checks of one run from its figures: per level reaching, bound and envelope, the
    reaching order, settling, minimum distance, peak torque (with ``verify.max_torque``) and
    constraint drift."""
    spec = design.verify
    slack = spec.reaching_slack
    checks = _level_checks(levels, slack, dt)
    moving = levels_to_reach(levels)
    reach = [lv.reaching_time for lv in moving]
    ordered = all(r is not None for r in reach) and all(a < b for a, b in zip(reach, reach[1:],
                                                                              strict=False))
    on_surface = [lv.name for lv in levels if lv not in moving]
    checks.append(Check("reaching-order", ordered, None, None,
                        " < ".join(f"{lv.name} {_fmt(lv.reaching_time)}" for lv in moving)
                        + (f"; on the surface at t = 0: {', '.join(on_surface)}"
                           if on_surface else "")))
    target = "e − F_pot/λ" if design.potential is not None else "e"
    for lv in levels:
        checks.append(Check(f"settled-{lv.name}", lv.settling_time is not None, lv.settling_time,
                            t_end, f"‖{target}‖∞ ≤ {spec.settle_tol:g}·max(1, ‖{target}(0)‖∞)"
                            " from then on"))
    checks.append(Check("min-distance", min_distance >= spec.min_distance, min_distance,
                        spec.min_distance, f"robots {pair[0] + 1} and {pair[1] + 1}"))
    if spec.max_torque is not None:
        checks.append(Check("peak-torque", peak_torque <= spec.max_torque, peak_torque,
                            spec.max_torque))
    drift_limit = 1e-1 if state == "six-state" else 1e-6
    checks.append(Check("constraint-drift", drift <= drift_limit, drift, drift_limit,
                        f"|d θ̇ + sθ ẋ − cθ ẏ| of the {state} state"))
    return checks


def apply_required(design: Design, checks: list[Check]) -> bool:
    """Mark the checks ``verify.checks`` requires (all by default); True when they all pass.
    Raises DesignError for a name in ``verify.checks`` that is not among ``checks``."""
    spec = design.verify
    if spec.checks is not None:
        known = {c.name for c in checks}
        unknown = sorted(set(spec.checks) - known)
        if unknown:
            from .errors import DesignError

            raise DesignError(f"verify.checks: unknown check {unknown[0]!r} "
                              f"(known: {', '.join(sorted(known))})")
        for c in checks:
            c.required = c.name in spec.checks
    return all(c.passed for c in checks if c.required)


def verify(design: Design, *, backend: str = "casadi", progress: bool = False,
           t_final: float | None = None, plant_robots=None, initial=None) -> Report:
    """Simulate ``design`` and run the checks of SPEC §5 (see the module docstring).

    ``plant_robots`` and ``initial`` (default: the design's) set the simulated robots and the
    initial state of the nominal run, as :func:`petal.simulate.simulate` (a sweep's run i).
    """
    spec = design.verify
    run = simulate(design, backend=backend, progress=progress, t_final=t_final,
                   plant_robots=plant_robots, initial=initial)
    slack = spec.reaching_slack
    levels = measure_levels(run, spec.reaching_band, spec.settle_tol, slack)
    dmin, pair, per_pair = min_pair_distance(run.X)
    closest = closest_pairs(run, per_pair, spec.min_distance)
    peak = float(np.abs(run.U).max())
    drift = float(run.constraint_drift().max())
    checks = nominal_checks(design, levels, dt=run.dt, t_end=float(run.t[-1]),
                            min_distance=dmin, pair=pair, peak_torque=peak, drift=drift,
                            state=run.state)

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

    summary = _summary_lines(levels, ratios)
    potential = None
    if design.potential is not None and closest:   # a lone robot has no pair to repel
        potential, more = potential_report(run, levels, closest[0])
        checks += more
        summary += potential["summary"]
    uncertainty = None
    if spec.uncertainty:
        uncertainty, more = _uncertain_run(design, backend, progress, t_final, slack)
        checks += more
        summary.append(uncertainty["summary"])
    passed = apply_required(design, checks)
    report = Report(design.name, passed, levels, checks, dmin, pair, peak, drift, ratios, eig,
                    summary, uncertainty, potential, closest,
                    {"t_final": float(run.t[-1]), "dt": run.dt, "state": run.state,
                     "backend": backend, "wall_time": run.wall_time, "samples": len(run.t)})
    report.run = run  # the nominal run, for plots (not part of the JSON report)
    return report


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
                     f"reaching {_fmt(r['reaching'])}, settling {_fmt(r['settling'])}, "
                     f"decay {_fmt(r['decay'])}.")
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
            from .errors import DesignError

            raise DesignError(f"verify.uncertainty: the perturbed {design.topology.robot_name(i)}"
                              f" has J = {p.J:.4g} ≤ 0; reduce the inertia/mass/offset errors")
    run = simulate(design, backend=backend, progress=progress, t_final=t_final,
                   plant_robots=robots)
    spec = design.verify
    levels = measure_levels(run, spec.reaching_band, spec.settle_tol, slack)
    mismatch = np.abs(model_mismatch(run))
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
    checks.append(Check("uncertain-min-distance", dmin >= spec.min_distance, dmin,
                        spec.min_distance, f"robots {pair[0] + 1} and {pair[1] + 1}"))
    worst_level = min(per_level, key=lambda r: r["delta"] - r["delta_needed"])
    summary = (f"Uncertainty {spec.uncertainty}: tightest δ margin at {worst_level['name']} "
               f"(δ = {worst_level['delta']:.4g}, needed {worst_level['delta_needed']:.4g}).")
    return {"relative_errors": spec.uncertainty, "levels": per_level, "min_distance": dmin,
            "summary": summary}, checks
