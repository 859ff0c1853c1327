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
is the physics engine's (:mod:`petal.engine.loop`) and :mod:`petal.engine.checks` adds its slip;
``[verify.uncertainty]`` stays on Petal's plant (its margins are the Lagrangian's accelerations
against the model's).
"""

from __future__ import annotations

import sys
from dataclasses import asdict

import numpy as np

from .._version import __version__
from ..design import Design, InitialState
from ..design.summary import cost_warnings
from ..model.robot import RobotParams
from ..progress import Phase
from ..simulation.backend import resolve_backend
from ..simulation.initial import start_states
from ..simulation.loop import simulate
from ..verdicts import replay_commands
from .bands import torque_figures
from .levels import (
    level_checks,
    level_summary,
    measure_levels,
    reaching_order_check,
    settled_checks,
)
from .metrics import level_torques
from .potential_checks import potential_report
from .report import Report, narrow, require_listed
from .safety_checks import safety_verification, treat_level_checks
from .separation import (
    eigen_figures,
    eigen_note,
    ratio_summary,
    separation_check,
    separation_figures,
    time_scale_ratios,
)
from .starts import worst_case
from .team import deployment_checks, distance_checks, sampled_summary, torque_and_constraint_checks
from .traction import run_traction, traction_check
from .uncertainty import uncertain_run
from .verdict_entries import measured_requirements, recorded_requirements
from .world import world_frame_checks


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
        for line in cost_warnings(design):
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
        report, box = worst_case(reports, seeds), states[0].box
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
    """:func:`verify` from one start (``initial``, default the design's)."""
    spec = design.verify
    if spec.plant == "mujoco":   # the physics engine's run (petal.engine, docs/crosscheck.md)
        from ..engine.loop import simulate_engine

        run = simulate_engine(design, progress=progress, t_final=t_final,
                              plant_robots=plant_robots, initial=initial)
    else:
        if not record and backend == "c":
            report = _measured(design, progress, t_final, plant_robots, initial)
            if report is not None:
                return report
        run = simulate(design, backend=backend, progress=progress, t_final=t_final,
                       plant_robots=plant_robots, initial=initial)
    step = Phase(f"verify {design.name}: reaching, settling, torques, distances", progress)
    shares = level_torques(run)
    levels = measure_levels(run, spec.reaching_band, spec.settle_tol, spec.reaching_slack,
                            shares)
    spacing = run.loop.step
    checks = level_checks(levels, spec.reaching_slack, spacing, drift_tol=spec.reaching_drift,
                          record_gap=(design.simulation.record_every - 1) * run.dt / spacing)
    checks.append(reaching_order_check(levels))
    checks += settled_checks(levels, spec.settle_tol, float(run.t[-1]),
                             design.potential is not None)
    distances, more = distance_checks(design, run)
    world, world_checks = world_frame_checks(design, run)
    step.done()
    torque = torque_figures(run, levels)
    drift, limits = torque_and_constraint_checks(run, torque["peak_torque"])
    checks += more + world_checks + deployment_checks(run, torque) + limits
    checks.append(traction_check(design, run_traction(run)))
    if "engine" in run.meta:
        from ..engine.checks import engine_checks

        checks = engine_checks(checks, run.meta["engine"])

    ratios = time_scale_ratios(levels)
    separation = (None if spec.separation is None
                  else separation_figures(ratios, spec.separation))
    if separation is not None:
        checks.append(separation_check(separation))
    with Phase(f"verify {design.name}: eigenvalues of the linearised loop, per level block",
               progress):
        eig = eigen_figures(run, levels)
    summary = (level_summary(levels, shares["drift"]) + ratio_summary(ratios, separation)
               + sampled_summary(run, levels, torque) + eigen_note(eig))
    potential = uncertainty = safety = None
    if design.potential is not None and distances["closest"]:   # a lone robot: no pair
        potential, more = potential_report(run, levels, distances["closest"][0])
        checks += more
        summary += potential["summary"]
    if design.safety.active:   # the filter's guarantee, docs/safety.md
        with Phase(f"verify {design.name}: the safety filter replayed along the run", progress):
            safety, more = safety_verification(run)
        checks += more + treat_level_checks(checks, levels, run, safety, spec.reaching_slack,
                                            run.loop.step)
        summary.append(safety.pop("summary"))
    if spec.uncertainty:
        uncertainty, more = uncertain_run(design, backend, progress, t_final,
                                          spec.reaching_slack, initial)
        checks += more
        summary.append(uncertainty["summary"])
    summary += require_listed(checks, spec.checks)
    requirements = recorded_requirements(design, run)
    simulation = {"t_final": float(run.t[-1]), "dt": run.dt, "state": run.state,
                  "backend": run.backend, "wall_time": run.wall_time, "samples": len(run.t),
                  "control_period": run.control_period,
                  "sensing": asdict(design.simulation.sensing),
                  "torque_limits": list(run.torque_limits), "band_window": torque["window"],
                  "plant": spec.plant}
    if "engine" in run.meta:
        simulation["wheel_slip"] = {k: v for k, v in run.meta["engine"].items()
                                    if k != "per_sample"}
    return Report(
        design.name, all(c.passed for c in checks if c.required), levels, checks,
        distances["min_distance"], distances["pair"], torque["peak_torque"], drift, ratios, eig,
        summary, uncertainty, potential, distances["closest"], simulation,
        centroid_tracking_error=world.centroid_tracking_error, world=world.to_dict(),
        peak_commanded_torque=torque["peak_commanded_torque"],
        torque_chatter=torque["torque_chatter"], saturated_fraction=torque["saturated_fraction"],
        saturated_fraction_after_reaching=torque["saturated_fraction_after_reaching"],
        diverged_at=run.diverged_at, separation=separation, run=run,
        drift_torque_peak=shares["drift"], safety=safety,
        min_barrier=None if safety is None else safety["min_barrier"],
        deadlock=False if safety is None else safety["deadlock"], requirements=requirements)


def _measured(design: Design, progress: bool, t_final: float | None,
              plant_robots: tuple[RobotParams, ...] | None,
              initial: InitialState | None) -> Report | None:
    """The report of a measured run (:mod:`.measured`), or None where the run must be
    recorded (sampled, safety filter, a diverged or refused run)."""
    import time

    from ..simulation.measured import measure_run, supported
    from .measured import measured_report

    if not supported(design):
        return None
    with Phase(f"verify {design.name}: measured C run (generate, compile or cached; "
               "integrate)", progress):
        started = time.perf_counter()
        m = measure_run(design, plant_robots, initial, t_final, remembered=False)
        wall = time.perf_counter() - started
    if m is None:
        return None
    uncertainty = None
    if design.verify.uncertainty:
        uncertainty = uncertain_run(design, "c", progress, t_final,
                                    design.verify.reaching_slack, initial)
    with Phase(f"verify {design.name}: figures and checks of the measured run, eigenvalues",
               progress):
        report = measured_report(design, m, wall, uncertainty)
    report.requirements = measured_requirements(design, m)
    return report
