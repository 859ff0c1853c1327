"""The velocity estimator on the target (``[simulation.sensing] velocities = "differentiator"``;
docs/verification.md, "The differentiator on the target"): the float
``<prefix>_differentiator_step`` of one robot against the host's double step
(:func:`petal.law.differentiator.differentiator_step`, the law's closed form) on sampled states
and measurements, within a float bound.

Test rows, one robot's [z0 (3), z1 (3), p (3)] each (x, y, θ), rounded to float
(:func:`estimator_rows`): from the host double closed-loop run, the estimator's state before
period j and the measurement p_j it steps on (the run's measured positions and headings by the
declared sensing, the estimator replayed from its start on them), and random rows: p a random
state's pose (:func:`.float_bound.sample_states`), z0 = p + d and z1 with d, z1 uniform in
±R0, ±R1 per kind (positions, headings), R0 = max(2 max|z0 − p|, 4 k2 T²) and
R1 = max(2 max|z1|, k2 T) over the run (k2 T² · :data:`.float_bound.RANGE_PERIODS` and
k2 T · RANGE_PERIODS without one), so that both the band |w| ≤ k2 T² and the outside are met.

The bound (:func:`step_bound`). The step is the implicit super-twisting step on σ = z0 − p:
with w = z0 − p + T z1, ς = proj_[−1,1](w / (k2 T²)), a = k1² T² + 4(|w| − k2 T²) and
r = max((√a⁺ − k1 T)/2, 0),

    z1⁺ = z1 − T k2 ς,    z0⁺ = z0 + T(−k1 r ς + z1⁺),

whose Lipschitz constants in w are those of the implicit super-twisting bound
(:func:`.float_bound.reaching_error`): ∂z1⁺/∂w = −1/T inside the band and 0 outside, and
|∂z0⁺/∂w| ≤ 1 (z0⁺ = p inside; k1 T/(2r + k1 T) outside). Both sides step the same float
inputs with the same float T; the target's float errors, to first order and with ρ = 64 u as
the controller's bound (every chain here is at most 15 roundings, k1 and k2 rounded included):

    Δw  = ρ (|z0 − p| + T |z1|)      (z0 − p of two floats is one rounding of the difference)
    Δς  = min(2, (Δw + ρ |w|) / (k2 T²))
    Δz1 = T k2 Δς + ρ (|z1| + T k2)
    δa  = 4 Δw + ρ (k1² T² + 4 |w| + 4 k2 T²),   Δ√ = √(a + δa)⁺ − √(a − δa)⁺ + ρ √(a + δa)⁺
    Δr  = (Δ√ + ρ (√a⁺ + k1 T)) / 2
    Δz0 = T Δz1 + T k1 (Δr + r Δς) + ρ (|z0| + T (k1 r + |z1⁺|))

(√ is monotone: Δ√ is its width over a ± δa, clamped at 0 as the code clamps). A reference
with another L moves z1⁺ by T ΔK2 outside the band, far beyond Δz1.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..design import Design
from ..law.differentiator import (
    DifferentiatorGains,
    differentiator_step,
    sensing_gains,
)
from .firmware import ESTIMATOR_WIDTH, estimator_period
from .float_bound import RANGE_PERIODS, RHO

if TYPE_CHECKING:
    from ..simulation.result import SimulationResult

CHECK = "differentiator-within-float-bound"


def row_gains(design: Design, n_rows: int) -> DifferentiatorGains:
    """k1, k2 (n_rows × 3) of every row's x, y, θ: L for positions, L_θ for headings."""
    position, heading = sensing_gains(design.simulation.sensing)
    return DifferentiatorGains(np.tile([position.k1, position.k1, heading.k1], (n_rows, 1)),
                               np.tile([position.k2, position.k2, heading.k2], (n_rows, 1)))


def _robot_rows(z0: np.ndarray, z1: np.ndarray, p: np.ndarray, n: int) -> np.ndarray:
    """Per-robot rows [z0, z1, p] (K n × 9) of team rows (K × 3n each, [X (2n), θ (n)])."""
    def poses(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a[:, :2 * n].reshape(-1, n, 2), a[:, 2 * n:, None]], axis=2)

    return np.concatenate([poses(z0), poses(z1), poses(p)], axis=2).reshape(-1, ESTIMATOR_WIDTH)


def replayed_states(design: Design, run: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """(state_j, p_j) of every period of ``run``: the measured [X, θ] the estimator stepped on
    (the declared sensing: :func:`petal.verification.sensing_replay.declared_measurements`)
    and its state [z0 (3n), z1 (3n)] before that step, replayed in double from its start (the
    law's ``mapaccum``; every period must have been recorded)."""
    from ..verification.sensing_replay import declared_measurements, replayed_estimator

    usable, seen = declared_measurements(run)
    if not usable.all():
        raise ValueError("the run did not record every period start")
    start, after, _, p = replayed_estimator(design, run.loop.period, seen)
    return np.vstack([start, after[:-1]]), p


def estimator_rows(design: Design, run: SimulationResult | None, n_trajectory: int,
                   random_poses: np.ndarray,
                   seed: int = 0) -> np.ndarray:
    """The test rows (module doc), float-rounded: ``n_trajectory`` periods of ``run`` (None:
    none), every robot of each, then every robot of each random pose (rows [X (2n), θ (n)])."""
    n, T = design.n_robots, estimator_period(design)
    position, heading = sensing_gains(design.simulation.sensing)
    k2 = np.array([position.k2] * 2 * n + [heading.k2] * n)
    kinds = (slice(0, 2 * n), slice(2 * n, 3 * n))
    r0, r1 = k2 * T * T * RANGE_PERIODS, k2 * T * RANGE_PERIODS
    parts = []
    if run is not None and n_trajectory:
        states, p = replayed_states(design, run)
        z0, z1 = states[:, :3 * n], states[:, 3 * n:]
        idx = np.unique(np.linspace(0, len(p) - 1, n_trajectory).astype(int))
        parts.append(_robot_rows(z0[idx], z1[idx], p[idx], n))
        for sl in kinds:
            k2_kind = float(k2[sl][0])
            r0[sl] = max(2 * float(np.abs(z0[:, sl] - p[:, sl]).max()), 4 * k2_kind * T * T)
            r1[sl] = max(2 * float(np.abs(z1[:, sl]).max()), k2_kind * T)
    if len(random_poses):
        rng = np.random.default_rng(seed + 1)   # not the states' stream
        p = np.asarray(random_poses, float)
        z0 = p + rng.uniform(-1, 1, p.shape) * r0
        z1 = rng.uniform(-1, 1, p.shape) * r1
        parts.append(_robot_rows(z0, z1, p, n))
    rows = np.vstack(parts) if parts else np.zeros((0, ESTIMATOR_WIDTH))
    return np.asarray(np.array(rows, np.float32), np.float64)


def firmware_estimator_rows(design: Design, vectors: np.ndarray, n_random: int,
                            run: SimulationResult | None,
                            n_trajectory: int, seed: int = 0) -> np.ndarray | None:
    """The differentiator's test rows (:func:`.differentiator.estimator_rows`: periods of
    ``run`` and the random vectors' poses), None for a design that does not differentiate."""
    if design.simulation.sensing.velocities != "differentiator":
        return None
    n = design.n_robots
    tail = vectors[len(vectors) - n_random:]
    poses = np.hstack([tail[:, 1:1 + 2 * n], tail[:, 1 + 4 * n:1 + 5 * n]])
    return estimator_rows(design, run, n_trajectory, poses, seed)


def reference_step(design: Design, rows: np.ndarray) -> np.ndarray:
    """[z0⁺, z1⁺] (K_e × 6) of the host's double step on every row (the float T)."""
    z0, z1, p = rows[:, :3], rows[:, 3:6], rows[:, 6:]
    z0n, z1n = differentiator_step(z0, z1, p, row_gains(design, len(rows)),
                                   estimator_period(design), backend="numpy")
    return np.hstack([z0n, z1n])


def step_bound(design: Design, rows: np.ndarray, rho: float = RHO) -> np.ndarray:
    """The bound (K_e × 6) of |[z0⁺, z1⁺]_target − [z0⁺, z1⁺]_ref| (module doc)."""
    T = estimator_period(design)
    g = row_gains(design, len(rows))
    k1, k2 = g.k1, g.k2
    z0, z1, p = rows[:, :3], rows[:, 3:6], rows[:, 6:]
    w = z0 - p + T * z1
    reach = k2 * T * T
    dw = rho * (np.abs(z0 - p) + T * np.abs(z1))   # z0 − p of two floats: one rounding
    dsel = np.minimum(2.0, (dw + rho * np.abs(w)) / reach)
    dz1 = T * k2 * dsel + rho * (np.abs(z1) + T * k2)
    a = (k1 * T) ** 2 + 4 * (np.abs(w) - reach)
    da = 4 * dw + rho * ((k1 * T) ** 2 + 4 * np.abs(w) + 4 * reach)
    high = np.sqrt(np.maximum(a + da, 0))
    droot = high - np.sqrt(np.maximum(a - da, 0)) + rho * high
    root = np.sqrt(np.maximum(a, 0))
    r = np.maximum((root - k1 * T) / 2, 0)
    dr = (droot + rho * (root + k1 * T)) / 2
    z1n = z1 - T * k2 * np.clip(w / reach, -1, 1)
    dz0 = T * dz1 + T * k1 * (dr + r * dsel) + rho * (np.abs(z0) + T * (k1 * r + np.abs(z1n)))
    return np.hstack([dz0, dz1])


def differentiator_compare(design: Design, rows: np.ndarray, out) -> tuple[dict, dict]:
    """(the check, the report's figures) of the target's steps ``out``
    (:class:`.qemu.EstimatorOutput`) on ``rows`` against :func:`reference_step`."""
    err = np.abs(out.next_state - reference_step(design, rows))
    bound = step_bound(design, rows)
    ratio = float((err / np.maximum(bound, np.finfo(np.float32).tiny)).max())
    codes = int(np.count_nonzero(out.rc))
    check = {"name": CHECK, "passed": ratio <= 1.0 and codes == 0, "value": ratio,
             "limit": 1.0,
             "detail": f"{len(rows)} steps of one robot's estimator, max |Δz0| "
                       f"{err[:, :3].max():.3g}, max |Δz1| {err[:, 3:].max():.3g}; "
                       f"{codes} non-zero return codes"}
    figures = {"estimator_calls": len(rows), "estimator_error": float(err.max()),
               "estimator_rate_error": float(err[:, 3:].max()),
               "estimator_bound_ratio": ratio,
               "estimator_instructions_per_call": out.instructions_per_call,
               "estimator_instructions_max": float(out.instructions.max()),
               "estimator_stack_bytes": out.stack_bytes}
    return check, figures
