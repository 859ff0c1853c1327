"""One sweep run: the closed loop of a design with a given plant and initial state, and the
figures and checks of ``petal verify`` on it, as a :class:`RunOutcome` (a row of the table).

Two roads lead to a row. A sweep measures its runs while they integrate
(:func:`petal.sweeps.measured_rows.run_measured`: the figures of verify without recording
every step); :func:`run_checks` is :func:`petal.verification.verify` itself on the compiled
backend with the run's plant robots and initial state, the road of sampled-data runs, of runs
that diverge and of ``petal verify --sweep-run`` (a replay). The tests hold the two equal,
column by column. A plant that differs from the model (``plant.*`` varied) runs on the
design's lifted plant, compiled once (:mod:`petal.codegen.lifted_plant`: its constants are part of
the state), with the same bits as that plant compiled on its own; a sampled-data run compiles its
plant (the build cache keys by the generated code).

A sweep run is verify's nominal run only: ``[verify.uncertainty]`` is not run again per run
(vary ``plant.*`` instead), so it is dropped from the run's design (:func:`run_design`).
"""

from __future__ import annotations

from dataclasses import dataclass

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
               potential: dict | None, passed: bool, requirements=(),
               network: dict | None = None) -> RunOutcome:
    """The row of a run from verify's per-level reports, checks and scalar figures: columns
    ``min_distance``, ``peak_torque``, ``constraint_drift``, ``<level>.<figure>`` for the
    :data:`LEVEL_FIGURES` and, with a potential, ``potential.push_margin``; per requirement
    (docs/verdicts.md) its robustness ``requirement.<name>`` and a check
    ``requirement:<name>`` (robustness ≥ 0; none where it was not monitored), which a
    violated requirement fails the run by, as in verify. With ``[network]`` (the report's
    ``network`` object): ``network.added_formation_error_max`` and ``…_final`` (m),
    ``network.age_mean`` and ``network.age_max`` (s, the worst robot's) and
    ``network.safe_policy_periods`` (the team's sum)."""
    figures: dict[str, float | None] = {"min_distance": min_distance,
                                        "peak_torque": peak_torque, "constraint_drift": drift}
    for lv in levels:
        for name in LEVEL_FIGURES:
            value = getattr(lv, name)
            figures[f"{lv.name}.{name}"] = None if value is None else float(value)
    if potential is not None:
        figures["potential.push_margin"] = potential["push_margin"]
    if network is not None:
        figures.update(network_columns(network))
    outcome = {c.name: bool(c.passed) for c in checks}
    for entry in requirements:
        rho = entry["robustness"]
        figures[f"requirement.{entry['name']}"] = rho
        if rho is not None:
            outcome[f"requirement:{entry['name']}"] = bool(rho >= 0)
            passed = passed and rho >= 0
    return RunOutcome(bool(passed), figures, outcome)


def network_columns(network: dict) -> dict[str, float | None]:
    """The sweep row's columns of a report's ``network`` object (:func:`outcome_of`)."""
    robots = network["robots"]

    def worst(key):
        values = [r[key] for r in robots if r[key] is not None]
        return max(values) if values else None

    return {"network.added_formation_error_max": network["added_formation_error_max"],
            "network.added_formation_error_final": network["added_formation_error_final"],
            "network.age_mean": worst("age_mean"), "network.age_max": worst("age_max"),
            "network.safe_policy_periods": float(sum(r["safe_policy_periods"] for r in robots))}


def outcome_from_report(report) -> RunOutcome:
    """The row of a :class:`petal.verification.Report` (``petal verify --sweep-run``)."""
    return outcome_of(report.levels, report.checks, min_distance=report.min_distance,
                      peak_torque=report.peak_torque, drift=report.constraint_drift,
                      potential=report.potential, passed=report.passed,
                      requirements=report.requirements, network=report.network)


def run_design(design):
    """The design a sweep run verifies: ``design`` without ``[verify.uncertainty]``."""
    if "uncertainty" not in design.source.get("verify", {}):
        return design
    import json

    from ..design import from_dict

    source = json.loads(json.dumps(design.source))
    del source["verify"]["uncertainty"]
    return from_dict(source)


def prepare(design, lifted: bool = False, tuned: bool = False, lanes: bool = False) -> None:
    """Build (or load from the build cache) in this process, before worker processes fork from
    it and inherit it, what the runs of ``design`` use: the host build of the controller and
    nominal plant when its runs are verify's (sampled-data, safety filter), else the
    measuring library of the runs: with ``lifted`` (a sweep that varies ``plant.*``, whose
    runs all have a plant other than the model) the lifted plant's, else the model's;
    ``tuned``: for this CPU; ``lanes``: with the lanes (:mod:`petal.codegen.lanes`)."""
    from ..codegen.host import build
    from ..codegen.measuring import library_for, lifted_library
    from ..simulation.measured import supported

    checked = run_design(design)
    if not supported(checked):
        build(checked)   # every run is verify's (a run that diverged builds it when it does)
    elif lifted:
        lifted_library(checked, tuned, lanes)
    else:
        library_for(checked, tuple(checked.robots), tuned, lanes)


def run_checks(design, plant_robots, initial) -> RunOutcome:
    """Run ``design`` with the simulated ``plant_robots`` from ``initial`` and check it with
    :func:`petal.verification.verify` on the compiled backend."""
    from ..verification import verify

    return outcome_from_report(verify(run_design(design), backend="c",
                                      plant_robots=plant_robots, initial=initial,
                                      certificates=False))
