"""``petal target-check``: build the test firmware, run it on QEMU and compare every torque and
the closed loop with the host's double reference (the bound in :mod:`.float_bound`). A
super-twisting design's calls read a sampled integral state v and their v_{j+1} is compared
too; its closed loop carries v on both sides. A design whose velocities are estimated from
positions (``[simulation.sensing] velocities``) has its closed loop step the estimator every
period on the measured positions and headings, on both sides, the controller reading its
estimates; the differentiator's own step is compared row by row too (:mod:`.differentiator`)."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._escape import one_line
from .._version import __version__
from ..design import Design, replace
from ..errors import DesignError
from ..simulation.loop import control_loop
from ..verification.twisting import reaching_terms
from .budget import budget_check
from .differentiator import differentiator_compare, firmware_estimator_rows
from .firmware import build_firmware, check_form
from .float_bound import (
    FLOOR,
    RHO,
    U_FLOAT,
    double_surfaces,
    integral_bound,
    integrals_of,
    reference_commands,
    sample_states,
    switching_of,
    switching_sensitivity,
    trajectory_run,
    twisting_sensitivity,
)
from .qemu import TargetOutput, run_firmware
from .report import TargetReport
from .toolchain import find_toolchain

if TYPE_CHECKING:
    from ..simulation.result import SimulationResult


def firmware_inputs(design: Design, n_trajectory: int = 150, n_random: int = 100,
                    loop_time: float = 0.05, seed: int = 0,
                    run: SimulationResult | None = None
                    ) -> tuple[np.ndarray, np.ndarray, int]:
    """Test vectors (:func:`sample_states`, of ``run`` when given), the closed-loop start (the
    design's initial state, rounded to float) and the number of RK4 steps covering
    ``loop_time``."""
    from ..simulation import initial_state

    vectors = sample_states(design, n_trajectory, n_random, seed, run=run)
    x0 = np.asarray(np.float32(initial_state(design, folder=True)), np.float64)
    loop = control_loop(design)   # whole control periods (RK4 steps when continuous)
    return vectors, x0, max(1, int(round(loop_time / loop.step))) * loop.rk4_steps


def target_check(design: Design, *, n_trajectory: int = 150, n_random: int = 100,
                 loop_time: float = 0.05, seed: int = 0, folder: str | Path | None = None,
                 force: bool = False, progress: bool = False,
                 onboard: bool = False, form: str = "straight") -> TargetReport:
    """Build, run on QEMU and compare with the host double reference (module docstring),
    the controller's C in ``form`` (``CodegenOptions.form``; the report's ``form`` says which
    one auto wrote); with ``onboard`` also the per-robot step on the same states, every robot
    (:mod:`.onboard`), its checks joining the report's and its figures in ``report.onboard``."""

    if onboard:
        from ..law.onboard import check_onboard

        check_onboard(design)
    # The central controller's C is the same with or without [network]; its closed-loop check
    # replays the central loop, so it runs on the design without its network (the per-robot
    # step, --onboard, keeps the network's max_age).
    central = design if design.network is None else replace(design, network=None)
    check_form(central, form)
    if n_trajectory < 0 or n_random < 0 or n_trajectory + n_random < 1:
        raise DesignError(f"target-check: state counts must be ≥ 0 and not both 0 "
                          f"(trajectory {n_trajectory}, random {n_random})")
    tc = find_toolchain()
    say = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    say(f"target-check {one_line(design.name)}: host vectors")
    run = trajectory_run(central) if n_trajectory else None
    vectors, x0, steps = firmware_inputs(central, n_trajectory, n_random, loop_time, seed, run)
    rows = firmware_estimator_rows(central, vectors, n_random, run, n_trajectory, seed)
    spec = design.simulation
    with tempfile.TemporaryDirectory(prefix="petal-target-") as scratch:
        out_dir = Path(folder) if folder else Path(scratch) / "firmware"
        say(f"target-check {one_line(design.name)}: building firmware")
        fw = build_firmware(central, out_dir, vectors, x0, spec.dt, steps, tc, force=force,
                            label=f"--keep {folder}" if folder else None,
                            estimator_rows=rows, form=form)
        say(f"target-check {one_line(design.name)}: running {len(vectors)} vectors and "
            f"{steps} steps on qemu-system-arm (mps2-an386)")
        out = run_firmware(fw)
        report = compare(central, vectors, out, x0, steps, n_random, rows)
        report.form = fw.form
        if onboard:
            from .onboard import build_robot_firmware, onboard_compare, run_robot_firmware

            say(f"target-check {one_line(design.name)}: building the per-robot step's firmware")
            robot_fw = build_robot_firmware(design, Path(scratch) / "onboard", vectors,
                                            toolchain=tc)   # --keep keeps the central one
            say(f"target-check {one_line(design.name)}: stepping {design.n_robots} robots on "
                f"{len(vectors)} states on qemu-system-arm")
            figures = onboard_compare(design, vectors, run_robot_firmware(robot_fw),
                                      robot_fw.numbers)
            report.checks.extend(figures["checks"])
            report.onboard = {k: v for k, v in figures.items() if k != "checks"}
            report.passed = all(c["passed"] for c in report.checks if c.get("required", True))
    return report


def estimated_rate_allowance(scale: float, T: float) -> float:
    """What a loop that estimates its velocities adds to the closed-loop tolerance: 2 u S / T
    (S = max‖x‖∞). The float plant's positions differ from the double one's by their rounding,
    u S; the estimator, stepped on them, is Lipschitz with 1/T in each of the two samples a
    period differences (the differentiator in its band, z1⁺ = −(z0 − p)/T with z0 = the
    previous sample, as the quotient), and the controller puts the rates where the estimate
    says within a period; each period's estimate is a new difference, so this does not grow
    with the steps as the rounding of the state does."""
    return 2 * U_FLOAT * scale / T


def compare(design: Design, vectors: np.ndarray, out: TargetOutput, x0: np.ndarray, steps: int,
            n_random: int = 0, estimator_rows: np.ndarray | None = None) -> TargetReport:
    """The checks of :func:`target_check` on a decoded target report (module docstring);
    ``estimator_rows``: the differentiator's test rows the firmware stepped."""
    spec = design.simulation
    K, n_traj = len(vectors), len(vectors) - n_random
    twisting = design.gains.super_twisting
    if twisting:   # the target's own reaching term u(s_target, v) and the v_{j+1} it gives
        sigma, v_ref = reaching_terms(design, out.s, integrals_of(vectors, design.n_robots))
    else:
        sigma = switching_of(design, out.s)
    U_ref, scale = reference_commands(design, vectors, sigma)
    s_double = double_surfaces(design, vectors)
    flips = (np.sign(s_double) != np.sign(out.s)
             if design.gains.switching in ("sign", "super-twisting") else
             np.zeros_like(out.s, bool))
    err = np.abs(out.U - U_ref).max(axis=1)
    bound = RHO * scale + FLOOR
    if twisting:
        bound = bound + twisting_sensitivity(design, vectors, out.s)
    elif design.gains.switching != "sign":
        bound = bound + switching_sensitivity(design, vectors)
    ratio = float((err / bound).max())

    x_host = control_loop(design).final_state(design, x0, steps)
    loop_err = float(np.abs(out.x_final - x_host).max())
    size = max(float(np.abs(x_host).max()), float(np.abs(x0).max()))
    loop_tol = 4 * steps * U_FLOAT * size
    if spec.sensing.estimated:   # float's rounding of the positions, differenced over T
        loop_tol += estimated_rate_allowance(size, spec.control_period)
    checks = [
        {"name": "torques-within-float-bound", "passed": ratio <= 1.0, "value": ratio,
         "limit": 1.0},
        {"name": "control-return-codes", "passed": bool(np.all(out.rc == 0)),
         "value": float(np.count_nonzero(out.rc)), "limit": 0.0},
        {"name": "closed-loop-final-state", "passed": out.loop_rc == 0 and loop_err <= loop_tol,
         "value": loop_err, "limit": loop_tol},
        {"name": "states-compared", "passed": K >= 200, "value": float(K), "limit": 200.0},
    ]
    period_work = float(out.instructions.max())
    estimator = {}
    if estimator_rows is not None:
        if out.estimator is None or len(out.estimator.rc) != len(estimator_rows):
            raise ValueError("the firmware did not step the estimator's test rows")
        check, estimator = differentiator_compare(design, estimator_rows, out.estimator)
        checks.insert(1, check)
        # a period's work: the control call and every robot's estimator step
        period_work += design.n_robots * estimator["estimator_instructions_max"]
    checks.append(budget_check(design, period_work))
    integral = {}
    if twisting:
        v_err = np.abs(out.v_next - v_ref)
        v_ratio = float((v_err / integral_bound(design, vectors, out.s)).max())
        checks.insert(1, {"name": "integrals-within-float-bound", "passed": v_ratio <= 1.0,
                          "value": v_ratio, "limit": 1.0})
        integral = {"integral_words": out.v_next.shape[1],
                    "integral_error": float(v_err.max()), "integral_bound_ratio": v_ratio}
    return TargetReport(
        design=design.name, petal_version=__version__, design_sha256=design.fingerprint(),
        n_vectors=K, passed=all(c["passed"] for c in checks if c.get("required", True)),
        n_trajectory=n_traj, n_random=n_random, worst_bound_ratio=ratio,
        max_error=float(err.max()), max_relative_error=float((err / scale).max()),
        switching_flips=int(flips.sum()), states_with_flips=int(flips.any(axis=1).sum()),
        loop_steps=steps, loop_error=loop_err, loop_tolerance=loop_tol,
        stack_bytes=out.stack_bytes, instructions_per_call=out.instructions_per_call,
        instructions_max=float(out.instructions.max()), checks=checks,
        error_per_state=err.tolist(), bound_per_state=bound.tolist(),
        control_period=spec.control_period, velocity=design.actuation.velocity, **integral,
        velocities=spec.sensing.velocities, estimator=estimator or None,
        bound=f"‖ΔU‖∞ ≤ {RHO:.3g}·(‖U_eq‖∞ + ‖U_sw‖∞) + {FLOOR:g} "
              + ("(m/s, rad/s)" if design.actuation.velocity else "N m")
              + (" + Σ_k |∂U/∂u_k| Δu_k (u the reaching term of s and v)" if twisting else ""))
