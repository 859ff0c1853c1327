"""Whole-team checks on one run (docs/verification.md, "Whole team" and "The deployed loop"):
distances, divergence, saturation, peak torque and the nonholonomic constraint, and the summary
lines of the deployed loop."""

from __future__ import annotations

from collections.abc import Callable

from ..design import Design
from ..simulation.pairs import PairMinima
from ..simulation.result import SimulationResult
from .metrics import closest_pair, closest_pairs, robot_pair
from .report import Check, LevelReport
from .world import collision_check


def pair_distance_checks(design: Design, record: PairMinima,
                         when: Callable[[int, int], float],
                         name: str = "min-distance") -> tuple[dict, list[Check]]:
    """``min-distance`` (≥ ``verify.min_distance``) and ``collision`` from the record of the
    pairs that came within R (:class:`~petal.simulation.pairs.PairMinima`) and ``when(i, j)``,
    the time of each pair's closest approach (a recorded or a measured run,
    :meth:`.facts.RunFacts.pair_distances`); the figures: ``min_distance`` (None when no pair
    came within R: it is then "> R m"), ``pair`` (robots from 1, None for one robot or none
    within R) and ``closest`` (:func:`petal.verification.metrics.closest_pairs`)."""
    limit = design.verify.min_distance
    dmin, pair = closest_pair(record)
    robots = robot_pair(design, pair)
    if robots is None:
        checks = [Check(name, True, None, None, "one robot: no pair", direction="none")]
    elif record.count == 0:   # beyond R ≥ the limit (closest_pairs checks R against it)
        dmin, robots = None, None
        checks = [Check(name, record.radius >= limit, None, limit,
                        f"no pair came within R = {record.radius:.4g} m: the closest distance "
                        f"> {record.radius:.4g} m, in m", direction="at_least")]
    else:
        checks = [Check(name, dmin >= limit, dmin, limit,
                        f"robots {robots[0]} and {robots[1]}, in m", direction="at_least")]
    if name == "min-distance":
        checks.append(collision_check(design, record, when))
    figures = {"min_distance": dmin, "pair": robots,
               "closest": closest_pairs(record, limit, when)}
    return figures, checks


def deployment_checks(run: SimulationResult, torque: dict) -> list[Check]:
    """``diverged`` (always) and ``saturation`` (with torque limits) of docs/verification.md."""
    where = "non-finite or |state| > 1e6 (m, m/s, rad, rad/s)"
    checks = [Check("diverged", run.diverged_at is None, run.diverged_at, None,
                    f"the run diverged at t = {run.diverged_at:.4g} s ({where}) and ended there"
                    if run.diverged_at is not None else f"the state stayed bounded ({where})",
                    direction="never")]
    velocity = run.design.actuation.velocity
    if (run.torque_limits and not velocity) or run.design.actuation.limited:
        what = ("a robot's command at a velocity limit (scaled by the controller)" if velocity
                else "a wheel at ±max_torque")
        frac = torque["saturated_fraction_after_reaching"]
        checks.append(Check("saturation", frac == 0.0, frac, 0.0,
                            f"fraction of control samples with {what} "
                            f"{torque['window']} ({torque['saturated_samples_after_reaching']} "
                            "samples): the sliding mode no longer holds there"))
    return checks


def limit_checks(design: Design, peak: float, drift: float, state: str) -> list[Check]:
    """``peak-torque`` (with ``verify.max_torque``) and ``constraint-drift`` on a run's peak
    applied torque and largest constraint residual (``state`` the integrated state)."""
    limit = design.verify.max_torque
    checks = [] if limit is None else [Check("peak-torque", peak <= limit, peak, limit)]
    drift_limit = 1e-1 if state == "six-state" else 1e-6
    checks.append(Check("constraint-drift", drift <= drift_limit, drift, drift_limit,
                        f"|d θ̇ + sθ ẋ − cθ ẏ| of the {state} state"))
    return checks


def sampled_summary(run: SimulationResult, levels: list[LevelReport], torque: dict) -> list[str]:
    """The summary lines of the deployed loop: bands against predictions, chatter, limits."""
    head = run.loop.describe(run.design.gains.switching)
    word, unit = {"twist": ("command", "(m/s, rad/s)"), "wheel_speed": ("command", "rad/s")}.get(
        run.design.actuation.interface, ("torque", "N m"))
    band_unit = "m" if run.design.actuation.velocity else "m/s"
    lines = [head + ": quasi-sliding band " + ", ".join(
        f"{lv.name} {lv.quasi_sliding_band:.3g} {band_unit} (predicted {lv.predicted_band:.3g})"
        for lv in levels) + f"; {word} chatter {torque['torque_chatter']:.3g} {unit} "
        f"{torque['window']}; peak {word} {torque['peak_torque']:.4g} {unit} applied, "
        f"{torque['peak_commanded_torque']:.4g} commanded."]
    if run.torque_limits or run.design.actuation.limited:
        kind = "Velocity" if run.design.actuation.velocity else "Torque"
        lines.append(f"{kind} limits: {100 * torque['saturated_fraction']:.3g} % of the control "
                     f"samples saturated ({100 * torque['saturated_fraction_after_reaching']:.3g}"
                     f" % {torque['window']}).")
    if run.diverged_at is not None:
        lines.append(f"DIVERGED at t = {run.diverged_at:.4g} s: the run ended there.")
    return lines
