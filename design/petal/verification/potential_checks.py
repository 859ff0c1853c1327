"""What the collision-avoidance potential achieved on a run and what it could not promise
(docs/verification.md, "With a potential"; docs/errata.md item 3)."""

from __future__ import annotations

import numpy as np

from ..design import Design
from .report import Check, LevelReport


def potential_figures(design: Design, t: np.ndarray, levels: list[LevelReport], closest: dict,
                      series: dict[str, tuple[np.ndarray, float, float]]
                      ) -> tuple[dict, list[Check]]:
    """What the potential achieved and what it could not promise (docs/errata.md item 3):

    * push margin: the largest push of one pair, b√(c/2)e^(−1/2) (or the cut-off's maximum),
      against the attraction λ_k‖e_k‖ it must out-push, taken per 2-vector of the carrying
      levels at the closest approach of the closest pair (informational: the Gaussian is
      bounded, so a negative margin means no guarantee, not necessarily a collision);
    * residual formation error at t_final: ‖e_k‖∞ and ‖F_pot,k/λ_k‖∞ (equal on the surface,
      where λ_k e_k = F_pot,k);
    * robust mode: δ_k/ε_k − max_t‖dF_pot,k/dt‖∞ ≥ γ per carrying level (over λ_k for a
      velocity design, whose surface carries F_pot/λ_k).

    From, per level, the largest ‖e‖ of one 2-vector at each sample of ``t`` and ‖e_k‖∞,
    ‖F_pot,k‖∞ at t_final (``series[name]``, :meth:`.facts.RunFacts.potential_series`; levels
    that carry no potential may be left out)."""
    spec = design.potential
    push, r_push = spec.peak_push()
    pair = closest["robots"]                                  # numbered from 1
    k_close = int(np.searchsorted(t, closest["time"]))        # the time is a sample of t
    gains = {g.name: g for g in design.level_gains()}
    per_level, checks, residual = [], [], []
    attraction_close = 0.0
    for lv in levels:
        if lv.name not in spec.levels:
            continue
        lam = gains[lv.name].lam
        vec, e_final, pot_final = series[lv.name]
        pot_final = pot_final / lam
        attraction_close = max(attraction_close, float(lam * vec[k_close]))
        entry = {"name": lv.name, "attraction_max": float(lam * vec.max()),
                 "attraction_at_closest": float(lam * vec[k_close]),
                 "residual_error": e_final, "potential_over_lambda": pot_final,
                 "rate_max": lv.potential_rate_max}
        residual.append(f"{lv.name} {e_final:.3g} m (F_pot/λ {pot_final:.3g} m)")
        if spec.mode == "robust":
            # relative degree one: s = e − F_pot/λ, so the rate enters ṡ divided by λ
            per = lam if design.actuation.velocity else 1.0
            margin = lv.reaching_rate - lv.potential_rate_max / per
            entry["rate_margin"] = margin
            checks.append(Check(f"potential-rate-margin-{lv.name}", margin >= spec.margin,
                                margin, spec.margin,
                                "δ_k/ε_k − max‖dF_pot,k/dt‖∞" + ("/λ_k" if per != 1.0 else "")
                                + " along the run, against γ", direction="at_least"))
        per_level.append(entry)
    margin = push - attraction_close
    checks.append(Check("potential-push-margin", margin > 0, margin, 0.0,
                        f"peak push {push:.4g} m/s at {r_push:.3g} m against λ‖e‖ "
                        f"{attraction_close:.4g} m/s at the closest approach "
                        f"(robots {pair[0]}, {pair[1]}, t = {t[k_close]:.4g} s)",
                        required=False, direction="above"))
    summary = [f"Potential ({spec.mode}; b = {spec.b:g}, c = {spec.c:g}"
               + (f", cut-off {spec.cutoff:g} m" if spec.cutoff else "")
               + f"): peak push {push:.4g} m/s at {r_push:.3g} m; attraction at the closest "
               f"approach {attraction_close:.4g} m/s.",
               "Residual formation error left by the potential (λ e = F_pot): "
               + ", ".join(residual) + "."]
    return ({"b": spec.b, "c": spec.c, "cutoff": spec.cutoff, "mode": spec.mode,
             "levels": list(spec.levels), "peak_push": push, "peak_push_distance": r_push,
             "attraction_at_closest": attraction_close, "push_margin": margin,
             "closest_time": float(t[k_close]), "per_level": per_level,
             "summary": summary}, checks)
