"""Numerical verification of what the theory promises, and of what it does not
(docs/verification.md; the paper's errors in docs/errata.md): :func:`verify` simulates a design
and runs the checks of

* :mod:`.levels` — per level: reaching against the switching law's closed form, the bound T*
  and the Lyapunov envelope, settling, decay rate, chattering, reaching order;
* :mod:`.team` and :mod:`.world` — distances and collision, world-frame tracking and shape,
  divergence, saturation, peak torque, the nonholonomic constraint;
* :mod:`.traction` — whether the floor can give the wheels what the law asks (``traction``);
* :mod:`.separation` — the measured time-scale ratios (reaching and decay), ``separation``
  with ``verify.separation``, and the per-level eigenvalues of the linearised loop;
* :mod:`.potential_checks` — with a potential, what it achieved and could not promise;
* :mod:`.uncertainty` — with ``[verify.uncertainty]``, the perturbed run and its δ margins;
* :mod:`.starts` — with ``verify.initial_states = K > 1``, the same from K seeded starts and
  the worst case of each figure.

A failed required check makes :attr:`Report.passed` false (``petal verify`` exits 1). Every
check that applies is required except the informational ones; ``verify.checks`` adds to them,
and only ``only_checks``/``skip_checks`` (``petal verify --only-checks/--skip-check``) narrow
them, never below the safety checks (:mod:`.report`). With ``verify.plant = "mujoco"`` the run
is the physics engine's (:mod:`petal.engine.loop`) and :mod:`petal.verification.engine_checks` adds
its slip; ``[verify.uncertainty]`` stays on Petal's plant (its margins are the Lagrangian's
accelerations against the model's). With ``[network]`` the run is the onboard team's
(:mod:`petal.simulation.onboard`): every check reads it as it reads a sampled run, the report's
``network`` object gives the ages, the safe-policy periods and the formation error the network
adds against the ideal one, and beyond the ideal network the closed forms (of the central
loop's information) become informational (:func:`.network_checks.network_level_checks`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np

from .._version import __version__
from ..codegen.measuring import measuring_form
from ..design import Design, InitialState
from ..design.summary import cost_warnings
from ..model.robot import RobotParams
from ..progress import Phase
from ..simulation.backend import resolve_backend
from ..simulation.initial import start_states
from ..simulation.loop import simulate
from ..simulation.network_report import network_report
from .bands import band_checks, band_uncovered
from .consistency import consistency_checks, worst_start_check
from .facts import MeasuredFacts, RecordedFacts, RunFacts
from .fixed_time import fixed_time_level_checks
from .levels import (
    level_checks,
    level_summary,
    reaching_order_check,
    settled_checks,
    twisting_level_checks,
)
from .network_checks import network_level_checks
from .potential_checks import potential_figures
from .report import Check, Report, narrow, require_listed
from .safety_checks import (
    limit_level_checks,
    safety_verification,
    treat_level_checks,
    wheel_loop_level_checks,
)
from .separation import (
    eigen_figures_at,
    eigen_note,
    ratio_summary,
    separation_check,
    separation_figures,
    time_scale_ratios,
)
from .starts import worst_case
from .team import deployment_checks, limit_checks, pair_distance_checks, sampled_summary
from .traction import traction_check
from .uncertainty import uncertain_run
from .verdicts import replay_commands
from .world import wheel_loop_figures, world_frame_checks


@np.errstate(over="ignore", invalid="ignore", divide="ignore")   # figures of a diverged run
def verify(design: Design, *, backend: str = "auto", progress: bool = False,
           t_final: float | None = None, plant_robots: tuple[RobotParams, ...] | None = None,
           initial: InitialState | None = None, record: bool = True,
           only_checks: tuple[str, ...] | None = None,
           skip_checks: tuple[str, ...] | None = (), replay: str = "petal verify DESIGN",
           certificates: bool = True) -> Report:
    """Simulate ``design`` and run the checks of docs/verification.md (see the module
    docstring) on ``backend``: ``"auto"`` (default: the compiled C runtime where a C compiler
    is found, else CasADi; :func:`petal.simulation.backend.resolve_backend`), ``"c"`` or
    ``"casadi"``. ``plant_robots`` and ``initial`` (default: the design's) set the simulated
    robots and the initial state, as :func:`petal.simulation.simulate` does (a sweep's run i).

    ``record=False`` with ``backend="c"`` measures the run while it integrates instead of
    recording every step (:mod:`.measured`: the same figures and checks, no ``report.run`` to
    plot, a fraction of the time and memory) wherever the run allows it (continuous
    evaluation, no safety filter, no divergence); elsewhere the run is recorded.

    With ``verify.initial_states = K > 1`` (and no ``initial`` given) the design is verified
    from K seeded starts (:func:`petal.simulation.initial.start_states`) and the report gives
    the worst case of each figure (:func:`petal.verification.starts.worst_case`).

    ``only_checks`` and ``skip_checks`` narrow the required checks (:func:`.report.narrow`:
    the others are informational, the safety checks stay required; the report records it).

    Every check, requirement and certificate gets its verdict class (docs/verdicts.md:
    ``report.verdicts``, ``report.requirements``, ``report.certificates``); ``replay`` is the
    command that replays this verification (the failing start's seed is added to it), and
    ``certificates=False`` leaves the proofs out (a sweep's runs)."""
    backend = resolve_backend(backend)
    if progress and backend == "c":
        for line in cost_warnings(design, measuring_form(design, None) == "structured"):
            print(f"petal verify: note: {line}", file=sys.stderr, flush=True)
    count = design.verify.initial_states
    if plant_robots is None:   # [simulation.plant]: a counterexample's plant errors
        plant_robots = design.simulated_robots()
    if initial is not None or count == 1:
        report = verify_start(design, backend=backend, progress=progress, t_final=t_final,
                              plant_robots=plant_robots, initial=initial, record=record)
        seed = (initial or design.simulation.initial)
        seeds, reports, box = [getattr(seed, "seed", None)], [report], None
    else:
        seeds, states = start_states(design, count)
        reports = []
        for k, (seed, state) in enumerate(zip(seeds, states, strict=True)):
            with Phase(f"verify {design.name}: start {k + 1} of {count} (seed {seed})",
                       progress):
                reports.append(verify_start(design, backend=backend, progress=False,
                                            t_final=t_final, plant_robots=plant_robots,
                                            initial=state, record=record))
        report, box = worst_case_report(reports, seeds), states[0].box
        consistent = worst_start_check(report, reports)
        report.checks.append(consistent)
        report.passed = report.passed and consistent.passed
    report.petal_version, report.design_sha256 = __version__, design.fingerprint()
    report = narrow(report, only_checks, tuple(skip_checks or ()))
    return _with_verdicts(design, report, reports, seeds, replay_commands(replay, seeds, box),
                          certificates, progress)


def _with_verdicts(design: Design, report: Report, reports: list[Report], seeds: list,
                   replays: list[str], certificates: bool, progress: bool) -> Report:
    """The verdict classes of the report's checks, requirements and certificates; a falsified
    requirement or certificate fails the report as a failed check does."""
    from .verdict_entries import check_verdicts, is_falsified, merge_requirements

    report.requirements = merge_requirements([r.requirements for r in reports], seeds,
                                             replays)
    if certificates:
        from ..certificates.report import design_certificates

        with Phase(f"verify {design.name}: certificates (symbolic, interval)", progress):
            report.certificates = design_certificates(design)
    report.verdicts = check_verdicts(report.checks, report.starts, seeds, replays)
    for entry in report.requirements:
        report.verdicts.append({**entry, "kind": "requirement"})
    for entry in report.certificates:
        report.verdicts.append({**entry, "kind": "certificate"})
    if any(is_falsified(e) for e in report.requirements + report.certificates):
        report.passed = False
    return report


def verify_start(design: Design, *, backend: str = "casadi", progress: bool = False,
                 t_final: float | None = None, plant_robots: tuple[RobotParams, ...] | None = None,
                 initial: InitialState | None = None, record: bool = True) -> Report:
    """:func:`verify` from one start (``initial``, default the design's): the run, measured
    where it can be (``record=False`` on the C backend) and else recorded, judged by
    :func:`report_of`."""
    spec = design.verify
    if spec.plant == "mujoco":   # the physics engine's run (petal.engine, docs/crosscheck.md)
        from ..engine.loop import simulate_engine

        facts = RecordedFacts(simulate_engine(design, progress=progress, t_final=t_final,
                                              plant_robots=plant_robots, initial=initial))
    else:
        facts = _measured(design, progress, t_final, plant_robots, initial) if (
            not record and backend == "c") else None
        if facts is None:   # recorded (sampled, safety filter, a diverged or refused run)
            facts = RecordedFacts(simulate(design, backend=backend, progress=progress,
                                           t_final=t_final, plant_robots=plant_robots,
                                           initial=initial))
    uncertainty = None
    if spec.uncertainty:   # on Petal's plant, whichever road the nominal run took
        def uncertainty():
            return uncertain_run(design, backend if facts.run is not None else "c", progress,
                                 t_final, spec.reaching_slack, initial)
    return report_of(design, facts, uncertainty, progress=progress)


def report_of(design: Design, facts: RunFacts,
              uncertainty: Callable[[], tuple[dict, list[Check]]] | None = None, *,
              eigen: bool = True, progress: bool = False) -> Report:
    """The report of one run (docs/verification.md): every figure and check from the run's
    ``facts``, recorded or measured (:mod:`.facts`); ``uncertainty`` gives the figures and
    checks of :func:`~.uncertainty.uncertain_run` with ``[verify.uncertainty]``.
    ``eigen=False`` leaves out the eigen view of the linearised loop (no check reads it; a
    sweep's rows do without it)."""
    spec, run, step = design.verify, facts.run, facts.loop.step
    outputs = "commands" if design.actuation.velocity else "torques"
    phase = Phase(f"verify {design.name}: reaching, settling, {outputs}, distances", progress)
    levels = facts.levels()
    checks = level_checks(levels, spec.reaching_slack, step, drift_tol=spec.reaching_drift,
                          record_gap=facts.record_gap(step))
    if design.gains.super_twisting:
        twisting_level_checks(checks)
    if design.gains.fixed_time:
        fixed_time_level_checks(checks)
    checks.append(reaching_order_check(levels))
    checks += settled_checks(levels, spec.settle_tol, float(facts.t[-1]),
                             design.potential is not None)
    distances, more = pair_distance_checks(design, *facts.pair_distances())
    world, world_checks = world_frame_checks(design, facts.ends())
    phase.done()
    torque = facts.torque(levels)
    drift = facts.constraint_drift()
    checks += (more + world_checks + deployment_checks(facts, torque)
               + limit_checks(design, torque["peak_torque"], drift, facts.state))
    if not design.actuation.velocity:   # its commands are speeds, not torques
        checks.append(traction_check(design, facts.traction()))
    checks += band_checks(levels, band_uncovered(design, facts.loop.period, run))
    checks += consistency_checks(run)
    if run is not None and "engine" in run.meta:
        from .engine_checks import engine_checks

        checks = engine_checks(checks, run.meta["engine"])
    ratios = time_scale_ratios(levels)
    separation = (None if spec.separation is None
                  else separation_figures(ratios, spec.separation))
    if separation is not None:
        checks.append(separation_check(separation))
    eig = {}
    if eigen and not design.actuation.velocity:   # the linearised torque loop
        with Phase(f"verify {design.name}: eigenvalues of the linearised loop, per level block",
                   progress):
            eig = eigen_figures_at(design, float(facts.t[len(facts.t) // 2]), levels)
    drift_share = None if design.actuation.velocity else facts.drift_torque_peak()
    summary = (level_summary(levels, drift_share) + ratio_summary(ratios, separation)
               + sampled_summary(facts, levels, torque) + eigen_note(eig))
    potential = safety = figures = None
    if design.potential is not None and distances["closest"]:   # a lone robot: no pair
        potential, more = potential_figures(design, facts.t, levels, distances["closest"][0],
                                            facts.potential_series(levels))
        checks += more
        summary += potential["summary"]
    if design.safety.active:   # the filter's guarantee, docs/safety.md (recorded runs only)
        with Phase(f"verify {design.name}: the safety filter replayed along the run", progress):
            safety, more = safety_verification(run)
        checks += more + treat_level_checks(checks, levels, run, safety, spec.reaching_slack,
                                            step)
        summary.append(safety.pop("summary"))
    if design.actuation.limited and run is not None:   # reaching under the velocity limits
        checks += limit_level_checks(checks, levels, run, spec.reaching_slack, step)
    wheel = None
    if design.actuation.wheel_loop is not None and run is not None:
        with Phase(f"verify {design.name}: the same start with the ideal wheel loop", progress):
            wheel = wheel_loop_figures(design, run)
        summary.append(wheel.pop("summary"))
        wheel_loop_level_checks(checks)
    network = None
    if design.network is not None and run is not None:   # the onboard team's run
        with Phase(f"verify {design.name}: the same start over the ideal network", progress):
            network = network_report(design, run)
        summary.append(network.pop("summary"))
        if not design.network.ideal:
            network_level_checks(checks)
    if uncertainty is not None:
        figures, more = uncertainty()
        checks += more
        summary.append(figures["summary"])
    summary += require_listed(checks, spec.checks)
    return Report(
        design.name, all(c.passed for c in checks if c.required), levels, checks,
        distances["min_distance"], distances["pair"], torque["peak_torque"], drift, ratios, eig,
        summary, figures, potential, distances["closest"], facts.simulation(torque["window"]),
        centroid_tracking_error=world.centroid_tracking_error, world=world.to_dict(),
        peak_commanded_torque=torque["peak_commanded_torque"],
        torque_chatter=torque["torque_chatter"], saturated_fraction=torque["saturated_fraction"],
        saturated_fraction_after_reaching=torque["saturated_fraction_after_reaching"],
        diverged_at=facts.diverged_at, separation=separation, run=run,
        drift_torque_peak=facts.drift_torque_peak(), safety=safety,
        min_barrier=None if safety is None else safety["min_barrier"],
        deadlock=False if safety is None else safety["deadlock"],
        requirements=facts.requirements(), wheel_loop=wheel, network=network)


def _measured(design: Design, progress: bool, t_final: float | None,
              plant_robots: tuple[RobotParams, ...] | None,
              initial: InitialState | None) -> MeasuredFacts | None:
    """The facts of a measured run (:mod:`petal.simulation.measured`), or None where the run
    must be recorded (sampled, safety filter, a diverged or refused run)."""
    import time

    from ..simulation.measured import measure_run, supported

    if not supported(design):
        return None
    with Phase(f"verify {design.name}: measured C run (generate, compile or cached; "
               "integrate)", progress):
        started = time.perf_counter()
        m = measure_run(design, plant_robots, initial, t_final, remembered=False)
        wall = time.perf_counter() - started
    return None if m is None else MeasuredFacts(design, m, wall)


def worst_case_report(reports: list[Report], seeds: list[int]) -> Report:
    """The report of several starts (:mod:`.starts`: each figure at its worst over them;
    ``seeds[k]`` drew ``reports[k]``)."""
    return Report(**worst_case(reports, seeds))
