"""The check ``traction`` (docs/crosscheck.md): whether the floor can give each wheel the force
the law asks of it, from the traction ratios ρ of :mod:`petal.model.traction` at every sample.
It reports the fraction of samples in which some wheel has ρ > 1 and the largest ρ over the
run; it passes when that is ≤ 1. It is informational unless ``verify.require_traction``
(docs/crosscheck.md argues why).
"""

from __future__ import annotations

import numpy as np

from ..model.traction import traction_ratios
from .report import Check


def run_traction(run) -> np.ndarray:
    """The largest ρ of a recorded run's wheels at each sample (T,): the torque applied at each
    record (held, saturated at the limits) against the true state there."""
    from ..model.plant import applied_torque

    rho = traction_ratios(run.plant_robots, applied_torque(run.U, run.torque_limits),
                          run.theta, run.thetadot, run.Xdot)
    return rho.max(axis=1)


def traction_check(design, per_sample: np.ndarray) -> Check:
    """``traction`` from the largest ρ at each sample: passes when no wheel ever needs more than
    the floor gives (max ρ ≤ 1); the detail gives the fraction of samples over 1. Required
    only with ``verify.require_traction``."""
    per_sample = np.asarray(per_sample, float)
    largest = float(per_sample.max())
    over = float(np.mean(per_sample > 1.0))
    mu = sorted({r.friction for r in design.robots})
    floor = f"μ = {mu[0]:g}" if len(mu) == 1 else f"μ = {mu[0]:g} to {mu[-1]:g}"
    return Check("traction", largest <= 1.0, largest, 1.0,
                 f"largest wheel ground force over μ m g/2 ({floor}, the wheels carrying the "
                 f"whole weight); {100 * over:.3g} % of the samples over 1",
                 required=design.verify.require_traction)
