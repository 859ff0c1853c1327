"""The worst case over seeded starts (``verify.initial_states = K``, docs/verification.md,
"From several starts").

Each start is verified on its own (:func:`petal.verification.verifier.verify_start`); the
report of K starts (:func:`petal.verification.verifier.worst_case_report`) then gives

* every check: passed when it passed from every start; value, limit and detail of the worst
  start, which is the first start where it failed, else the one whose value comes closest to
  the limit (the smallest value for the checks whose value must stay above their limit,
  ``Check.direction`` ``at_least`` or ``above``, the largest for the others).
  ``reaching-order`` is reported as the fraction of starts in order (limit 1);
* every figure at its worst: the least distance, the largest torques, errors, drift and
  times (a level that never reached or settled from some start has no time: None), the least
  decay rates and time-scale ratios;
* the sections that belong to one run from one start: ``world`` from the start with the
  largest tracking error, ``closest_pairs`` from the closest approach's, and ``potential``,
  ``uncertainty``, ``eigen`` and the run kept for plots from the first start that failed, else
  the first start (the design's own);
* ``starts``: the seeds and, per start, its verdict, failed checks and main figures.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

from .levels import decay_summary
from .report import Check, LevelReport, Report
from .separation import ratio_summary, separation_figures


def worst(values: Sequence[float | None], pick: Callable = max) -> float | None:
    """``pick`` (max or min) of ``values``; None when any is None (a figure missing from some
    start, e.g. a level that never reached, is the worst case)."""
    if any(v is None for v in values):
        return None
    return pick(values)


def merge_check(name: str, found: list[tuple[int, Check]], seeds: list[int]) -> Check:
    """One check over the starts where it ran (``found``: start index and check; start k
    drawn from ``seeds[k]``)."""
    failed = [(k, c) for k, c in found if not c.passed]
    if failed:
        k, chosen = failed[0]
    else:
        valued = [(k, c) for k, c in found if c.value is not None]
        pick = min if found[0][1].direction in ("at_least", "above") else max
        k, chosen = (pick(valued, key=lambda kc: kc[1].value) if valued else found[0])
    note = (f"worst of {len(seeds)} starts: seed {seeds[k]}"
            + (f"; failed from {len(failed)}" if failed else ""))
    return Check(name, not failed, chosen.value, chosen.limit,
                 f"{chosen.detail} [{note}]" if chosen.detail else f"[{note}]",
                 chosen.required, chosen.direction)


def merge_checks(reports: list[Report], seeds: list[int]) -> list[Check]:
    """The checks of every start merged by name, in the order they first appear."""
    by_name: dict[str, list[tuple[int, Check]]] = {}
    for k, report in enumerate(reports):
        for c in report.checks:
            by_name.setdefault(c.name, []).append((k, c))
    out = []
    for name, found in by_name.items():
        if name == "reaching-order":
            out.append(order_check(found, seeds))
        else:
            out.append(merge_check(name, found, seeds))
    return out


def order_check(found: list[tuple[int, Check]], seeds: list[int]) -> Check:
    """``reaching-order`` over the starts: the fraction of starts in order (limit 1)."""
    late = [seeds[k] for k, c in found if not c.passed]
    fraction = 1 - len(late) / len(found)
    detail = f"in the designed order from {len(found) - len(late)} of {len(found)} starts"
    if late:
        k = next(k for k, c in found if not c.passed)
        detail += f"; not from seeds {', '.join(map(str, late))} (seed {seeds[k]}: " \
                  f"{found[k][1].detail})"
    return Check("reaching-order", not late, fraction, 1.0, detail, found[0][1].required,
                 "at_least")


# per LevelReport field: how the starts combine (fields not listed are the design's, from start 0)
LEVEL_RULES: dict[str, Callable] = {
    **{f: max for f in ("reaching_time", "reaching_closed_form", "reaching_bound",
                        "reaching_error_dt", "settling_time", "lyapunov_worst_violation",
                        "chattering_hz", "torque_peak", "lyapunov_slack_violation",
                        "potential_rate_max", "reaching_drift_allowance",
                        "reaching_error_excess", "reaching_drift_relative",
                        "quasi_sliding_band")},
    **{f: min for f in ("decay_rate", "lyapunov_margin", "reaching_rate_effective")},
}


def merge_levels(reports: list[Report]) -> list[LevelReport]:
    """Each level's figures at their worst over the starts (:data:`LEVEL_RULES`)."""
    out = []
    for i, first in enumerate(reports[0].levels):
        mine = [r.levels[i] for r in reports]
        out.append(dataclasses.replace(first, **{
            f: worst([getattr(lv, f) for lv in mine], pick) for f, pick in LEVEL_RULES.items()}))
    return out


def merge_ratios(reports: list[Report]) -> list[dict]:
    """The time-scale ratios at their least (the weakest separation) over the starts."""
    out = []
    for i, first in enumerate(reports[0].ratios):
        mine = [r.ratios[i] for r in reports]
        out.append({**first, **{key: worst([m[key] for m in mine], min)
                                for key in ("reaching", "settling", "decay")}})
    return out


def start_figures(seed: int, report: Report) -> dict:
    """One start's entry in the ``starts`` section."""
    order = next(c for c in report.checks if c.name == "reaching-order")
    return {"seed": seed, "passed": report.passed,
            "failed": [c.name for c in report.failed()], "reaching_order": order.passed,
            "min_distance": report.min_distance, "peak_torque": report.peak_torque,
            "centroid_tracking_error": report.centroid_tracking_error,
            "reaching_times": {lv.name: lv.reaching_time for lv in report.levels}}


def worst_case(reports: list[Report], seeds: list[int]) -> dict:
    """The fields of the report of several starts (module docstring; the orchestrator,
    :func:`petal.verification.verifier.worst_case_report`, makes the report of them);
    ``seeds[k]`` drew ``reports[k]``."""
    checks = merge_checks(reports, seeds)
    levels, ratios = merge_levels(reports), merge_ratios(reports)
    failing = [r for r in reports if not r.passed]
    pick = failing[0] if failing else reports[0]
    closest = min(reports, key=lambda r: r.min_distance)
    tracking = [r.centroid_tracking_error for r in reports]
    far = reports[tracking.index(worst(tracking))] if None not in tracking else pick
    tightest = min(reports, key=_barrier)   # the start closest to breaking the barrier
    spec = reports[0].separation
    separation = None if spec is None else separation_figures(ratios, spec["required"])
    per_start = [start_figures(s, r) for s, r in zip(seeds, reports, strict=True)]
    order = next(c for c in checks if c.name == "reaching-order")
    summary = [f"Verified from {len(reports)} starts (seeds {seeds[0]}–{seeds[-1]} of the "
               "initial-state policy); every figure below is the worst over them."]
    summary += decay_summary(levels) + ratio_summary(ratios, separation)
    summary.append(f"Reaching order: {order.detail}.")
    summary += [f"seed {e['seed']}: " + ("passed" if e["passed"] else
                                          "FAILED: " + ", ".join(e["failed"]))
                for e in per_start]
    diverged = [r.diverged_at for r in reports if r.diverged_at is not None]
    simulation = {**reports[0].simulation,
                  "wall_time": sum(r.simulation.get("wall_time", 0.0) for r in reports)}
    return dict(
        design=pick.design, passed=all(c.passed for c in checks if c.required), levels=levels,
        checks=checks, min_distance=closest.min_distance,
        min_distance_pair=closest.min_distance_pair,
        peak_torque=max(r.peak_torque for r in reports),
        constraint_drift=max(r.constraint_drift for r in reports), ratios=ratios,
        eigen=pick.eigen, summary=summary, uncertainty=pick.uncertainty,
        potential=pick.potential, closest_pairs=closest.closest_pairs, simulation=simulation,
        centroid_tracking_error=worst(tracking), world=far.world,
        peak_commanded_torque=max(r.peak_commanded_torque for r in reports),
        torque_chatter=max(r.torque_chatter for r in reports),
        saturated_fraction=max(r.saturated_fraction for r in reports),
        saturated_fraction_after_reaching=max(r.saturated_fraction_after_reaching
                                              for r in reports),
        diverged_at=min(diverged) if diverged else None, separation=separation,
        starts={"count": len(reports), "seeds": seeds, "in_order": order.value,
                "per_start": per_start},
        run=pick.run, drift_torque_peak=worst([r.drift_torque_peak for r in reports], max),
        safety=tightest.safety, min_barrier=tightest.min_barrier,
        deadlock=any(r.deadlock for r in reports), network=pick.network)


def _barrier(report: Report) -> float:
    """A start's min_barrier for picking the worst (inf without a filter)."""
    return math.inf if report.min_barrier is None else report.min_barrier
