"""One sweep run: the closed loop of a design with a given plant and initial state, and the
figures and checks of ``petal verify`` on it, as a :class:`RunOutcome` (a row of the table).

The compiled kernel (:mod:`petal.sweeps.kernel`) measures the run while integrating it; this
module turns its measurements into :class:`petal.verify.LevelReport` objects and checks with
the functions ``petal verify`` itself uses (:func:`petal.verify.level_report`,
:func:`~petal.verify.nominal_checks`, :func:`~petal.verify.potential_checks`,
:func:`~petal.verify.apply_required`), so a run's row and ``petal verify --sweep-run`` of
that run agree to rounding. Designs the kernel does not model (the robust potential mode, keys
it does not know) are verified by :func:`petal.verify.verify` on the compiled backend instead.

A sweep run is verify's nominal run only: ``[verify.uncertainty]`` is not run again per run
(vary ``plant.*`` instead), so it is dropped from the run's design (:func:`run_design`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import DesignError

LEVEL_FIGURES = ("reaching_time", "reaching_closed_form", "reaching_bound",
                 "reaching_error_dt", "settling_time", "decay_rate", "lyapunov_worst_violation",
                 "lyapunov_slack_violation", "lyapunov_margin", "chattering_hz", "torque_peak",
                 "potential_rate_max")


@dataclass(frozen=True)
class RunOutcome:
    """A run's verdict (verify's: every required check passed), its figures (None where
    verify reports none) and every check's pass/fail."""

    passed: bool
    figures: dict[str, float | None]
    checks: dict[str, bool]


def outcome_of(levels, checks, *, min_distance: float, peak_torque: float, drift: float,
               potential: dict | None, passed: bool) -> RunOutcome:
    """The row of a run from verify's per-level reports, checks and scalar figures: columns
    ``min_distance``, ``peak_torque``, ``constraint_drift``, ``<level>.<figure>`` for the
    :data:`LEVEL_FIGURES` and, with a potential, ``potential.push_margin``."""
    figures: dict[str, float | None] = {"min_distance": min_distance,
                                        "peak_torque": peak_torque, "constraint_drift": drift}
    for lv in levels:
        for name in LEVEL_FIGURES:
            value = getattr(lv, name)
            figures[f"{lv.name}.{name}"] = None if value is None else float(value)
    if potential is not None:
        figures["potential.push_margin"] = potential["push_margin"]
    return RunOutcome(bool(passed), figures, {c.name: bool(c.passed) for c in checks})


def outcome_from_report(report) -> RunOutcome:
    """The row of a :class:`petal.verify.Report` (``petal verify --sweep-run``)."""
    return outcome_of(report.levels, report.checks, min_distance=report.min_distance,
                      peak_torque=report.peak_torque, drift=report.constraint_drift,
                      potential=report.potential, passed=report.passed)


def run_design(design):
    """The design a sweep run verifies: ``design`` without ``[verify.uncertainty]``."""
    if "uncertainty" not in design.source.get("verify", {}):
        return design
    import json

    from ..design import from_dict

    source = json.loads(json.dumps(design.source))
    del source["verify"]["uncertainty"]
    return from_dict(source)


def prepare(design) -> None:
    """Build (or load from the build cache) the kernel of ``design`` in this process, before
    worker processes fork from it and inherit it instead of each compiling it."""
    from .kernel import check_supported, kernel_for

    design = run_design(design)
    try:
        check_supported(design)
    except DesignError:
        return
    kernel_for(design)


def run_checks(design, plant_robots, initial) -> RunOutcome:
    """Run ``design`` with the simulated ``plant_robots`` from ``initial`` and check it: the
    compiled kernel where it models the design, :func:`petal.verify.verify` otherwise."""
    from .kernel import check_supported

    design = run_design(design)
    try:
        check_supported(design)
    except DesignError:
        from ..verify import verify

        return outcome_from_report(verify(design, backend="c", plant_robots=plant_robots,
                                          initial=initial))
    return kernel_outcome(design, plant_robots, initial)


def kernel_outcome(design, plant_robots, initial) -> RunOutcome:
    """:func:`run_checks` on the compiled kernel (the design must be supported)."""
    from ..plant import Plant
    from ..verify import apply_required, is_robust, level_limits, level_report, nominal_checks
    from .kernel import LIMIT_FIELDS, kernel_for, measured_levels

    sim, spec = design.simulation, design.verify
    dt, rec = sim.dt, sim.record_every
    n_steps = int(round(sim.t_final / dt))
    robots = tuple(plant_robots or design.robots)
    x0 = Plant(sim.state, robots, None, None).initial_state(
        initial.positions, initial.headings, initial.speeds, initial.turn_rates)
    gains = {g.name: g for g in design.level_gains()}
    levels = measured_levels(design)
    limits = np.zeros((len(levels), len(LIMIT_FIELDS)))
    for row, lv in zip(limits, levels, strict=True):
        g = gains[lv.name]
        band, floor = level_limits(g, spec.reaching_band, dt)
        row[:] = (band, floor, spec.settle_tol, spec.reaching_slack * dt, max(g.reaching_rate, 0.0),
                  g.lam)
    raw = kernel_for(design).run(robots, x0, dt, n_steps, rec, limits)
    glob = raw["global"]
    if glob["status"]:
        raise DesignError(f"the closed loop diverged (non-finite state) at t = "
                          f"{glob['step'] * dt:.6g} s")
    last = int(glob["samples"]) - 1
    t_end = n_steps * dt

    def time(j: int) -> float:
        return t_end if j == last else float(j * rec) * dt

    def settled_after(index: float) -> float | None:    # petal.verify.stays_below
        j = int(index)
        return None if j == last else time(j + 1)

    reports = []
    for lv, row, limit in zip(levels, raw["levels"], limits, strict=True):
        g, sl = gains[lv.name], lv.slice()
        band = float(limit[0])
        reach = settled_after(row["last_above"])
        robust = is_robust(design, lv.name)
        per = None
        if reach is not None and not robust:
            per = [settled_after(j) for j in raw["component_last"][sl]]
        violation = row["violation"] if reach is None else row["violation_at"]
        slack = row["slack"] if reach is None else row["slack_at"]
        decay = None
        if reach is not None and row["decay_total"] >= 10 and row["decay_n"] >= 10 and (
                row["decay_t1"] - row["decay_t0"] > 0):
            decay = -float(row["decay_slope"])
        chat = None
        if reach is not None and t_end > reach:
            flips = row["flips"] - row["flips_at"]
            chat = float(flips / ((sl.stop - sl.start) * max(t_end - reach, dt)))
        reports.append(level_report(
            g, dt, band, raw["s0"][sl], reach=reach, component_reach=per,
            violation=float(violation), slack_violation=float(slack),
            settling=settled_after(row["settle_last"]), decay=decay, chattering=chat,
            torque=float(row["torque"]),
            rate_max=float(row["rate"]) if design.potential is not None else None,
            robust=robust))
    pair = (int(glob["pair_i"]), int(glob["pair_j"]))
    dmin, peak, drift = float(glob["min_distance"]), float(glob["peak_torque"]), float(
        glob["drift"])
    checks = nominal_checks(design, reports, dt=dt, t_end=t_end, min_distance=dmin, pair=pair,
                            peak_torque=peak, drift=drift, state=sim.state)
    potential = None
    if design.potential is not None and math.isfinite(dmin):
        from ..verify import potential_checks

        closest = {"robots": [pair[0] + 1, pair[1] + 1], "time": time(int(glob["k_close"]))}
        figures = {lv.name: {k: float(row[k]) for k in ("vector_max", "vector_at_closest",
                                                        "e_final", "potential_final")}
                   for lv, row in zip(levels, raw["levels"], strict=True)}
        potential, more = potential_checks(design, reports, figures, closest)
        checks += more
    passed = apply_required(design, checks)
    return outcome_of(reports, checks, min_distance=dmin, peak_torque=peak, drift=drift,
                      potential=potential, passed=passed)
