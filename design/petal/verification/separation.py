"""Time-scale separation as measured, and as a check (docs/verification.md, "Time scales").

For consecutive levels (faster k, slower k+1) the run gives two ratios, reported separately:

* reaching: t_reach,k+1 / t_reach,k, the ratio of reaching times (the designed ratio is
  ε_k/ε_k+1 when the surfaces start equally far, since K_k = δ_k/ε_k);
* decay: r_k / r_k+1 of the sliding-phase decay rates (slopes of −ln‖e‖ after reaching, which
  are λ_k): with equal λ_k the errors settle together whatever ε is (docs/errata.md item 1).

With ``verify.separation = ρ`` the check ``separation`` requires every decay ratio ≥ ρ: the
time-scale claim made about the sliding phase, not only about reaching. The eigenvalues of the
linearised boundary-layer loop are reported per level block
(:func:`petal.law.analysis.level_eigen_view`, from the loop's sparse Jacobian).
"""

from __future__ import annotations

from ..design import Design
from ..law.analysis import level_eigen_view
from .renderers import fig
from .report import Check, LevelReport


def _ratio(numerator: float | None, denominator: float | None) -> float | None:
    if numerator is None or denominator is None or denominator == 0:
        return None
    return numerator / denominator


def time_scale_ratios(levels: list[LevelReport]) -> list[dict]:
    """Per pair of consecutive levels (faster, slower): the designed ratio ε_slower/ε_faster
    and the measured reaching and settling ratios (slower over faster, in time) and decay
    ratio (faster over slower, in rate); None where a figure is missing."""
    return [{"faster": fast.name, "slower": slow.name,
             "designed": slow.epsilon / fast.epsilon,
             "reaching": _ratio(slow.reaching_time, fast.reaching_time),
             "settling": _ratio(slow.settling_time, fast.settling_time),
             "decay": _ratio(fast.decay_rate, slow.decay_rate)}
            for fast, slow in zip(levels, levels[1:], strict=False)]


def separation_figures(ratios: list[dict], required: float) -> dict:
    """The ``separation`` section of the report: the required ratio ρ and the measured decay and
    reaching ratios per pair, with their minima (None where a pair has no figure)."""
    decay = [r["decay"] for r in ratios]
    reaching = [r["reaching"] for r in ratios]
    return {"required": required,
            "pairs": [f"{r['slower']}/{r['faster']}" for r in ratios],
            "decay": decay, "reaching": reaching,
            "min_decay": None if None in decay or not decay else min(decay),
            "min_reaching": None if None in reaching or not reaching else min(reaching)}


def separation_check(figures: dict) -> Check:
    """``separation``: every decay ratio between consecutive levels ≥ ρ (a missing decay rate
    fails); the reaching ratios are stated next to it."""
    pairs = figures["pairs"]
    worst = figures["min_decay"]
    passed = bool(pairs) and worst is not None and worst >= figures["required"]
    detail = ("decay-rate ratios " + ", ".join(
        f"{p} {fig(v)}" for p, v in zip(pairs, figures["decay"], strict=True))
        + "; reaching-time ratios (not checked) " + ", ".join(
        f"{p} {fig(v)}" for p, v in zip(pairs, figures["reaching"], strict=True)))
    return Check("separation", passed, worst, figures["required"], detail, direction="at_least")


def ratio_summary(ratios: list[dict], separation: dict | None) -> list[str]:
    """One summary line per pair of levels, and one for ``verify.separation``."""
    lines = [f"{r['slower']}/{r['faster']}: designed ratio {r['designed']:.3g}, "
             f"reaching {fig(r['reaching'])}, settling {fig(r['settling'])}, "
             f"decay {fig(r['decay'])}." for r in ratios]
    if separation is not None:
        lines.append(f"Separation (verify.separation = {separation['required']:g}): smallest "
                     f"decay-rate ratio {fig(separation['min_decay'])}, smallest reaching-time "
                     f"ratio {fig(separation['min_reaching'])}.")
    return lines


def eigen_figures_at(design: Design, t: float, levels: list[LevelReport]) -> dict:
    """The per-level eigen view of the loop linearised on the desired trajectory at time ``t``
    (verify takes the run's middle sample's; the plant as the model: the headings drop out,
    :func:`petal.law.analysis.boundary_layer_rhs`); each level report gets its slowest and
    fastest |Re λ|; ``"note"`` says what was not computed."""
    eig = level_eigen_view(design, t)
    for lv in levels:
        info = eig["levels"].get(lv.name, {})
        lv.eigenvalues_slow, lv.eigenvalues_fast = info.get("slowest"), info.get("fastest")
    return eig


def eigen_note(eig: dict) -> list[str]:
    """The summary line saying which eigen figures were not computed (none when all were)."""
    return [eig["note"]] if eig.get("note") else []
