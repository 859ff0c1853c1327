"""Traction: the ground force each wheel needs, against what friction gives
(docs/crosscheck.md).

Petal's plant (:mod:`petal.model.lagrangian`) rolls without slip whatever the torques: the ground
supplies any force. A real wheel takes at most μ times its normal load. Per wheel w of robot
i, the ground force the plant needs has two parts:

* along the wheel, F_∥ = τ_w / r (the wheels are massless in eq. (1): all of the motor's torque
  reaches the ground);
* across it, half of the lateral constraint force λ_i = m θ̇ v of the Lagrangian (its
  multiplier, the centripetal force of the axle midpoint; v = cθ ẋ + sθ ẏ is the forward
  speed): the caster is frictionless and the two wheels sit on one axle line, so they share λ
  (the split the MuJoCo plant's symmetric contacts give).

Load split: eq. (1)'s robot has its centre of mass on the axle midpoint, so the wheels carry the
whole weight, N = m g / 2 each, and the caster none (the MuJoCo plant is built that way,
:mod:`petal.engine.mjcf`). The traction ratio of a wheel is

    ρ_w = √(F_∥² + (λ_i/2)²) / (μ N)        (friction circle; ρ ≤ 1: the ground can give it)

Driving straight (θ̇ = 0) it is |τ_w| / (r μ N). The check ``traction``
(:mod:`petal.verification.traction`) and the measuring probe (:mod:`petal.codegen.measuring`)
read it.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import ModuleType
from typing import Any

import numpy as np


def wheel_ratios(scales: Sequence[Any], torque: Sequence[Any], theta: Any, thetadot: Any,
                 xdot: Any, ydot: Any, ops: ModuleType = np) -> tuple[Any, Any]:
    """(ρ_r, ρ_l) of one robot (module docstring): ρ = √((a τ)² + (b θ̇ v)²) with its
    :attr:`~petal.model.robot.RobotParams.traction_scales` (a, b) = (1/(r μ N), m/(2 μ N)), from
    its applied torques (τ_r, τ_l), heading, turn rate and controlled-point velocity (ẋ, ẏ).
    ``ops`` is ``numpy`` (arrays) or ``casadi`` (SX, the measuring probe's): one formula for
    both roads."""
    along, across = scales
    lateral = across * thetadot * (ops.cos(theta) * xdot + ops.sin(theta) * ydot)
    return tuple(ops.sqrt((along * tau) ** 2 + lateral ** 2) for tau in (torque[0], torque[1]))


def traction_ratios(robots: Sequence, applied: np.ndarray, theta: np.ndarray,
                    thetadot: np.ndarray, Xdot: np.ndarray) -> np.ndarray:
    """ρ of every wheel at every sample, (T, 2n) in U's layout (robot i's right, then left),
    from the applied torques (T, 2n), θ and θ̇ (T, n) and Ẋ (T, 2n) of ``robots``."""
    out = np.empty(np.shape(applied))
    for i, robot in enumerate(robots):
        out[:, 2 * i], out[:, 2 * i + 1] = wheel_ratios(
            robot.traction_scales, (applied[:, 2 * i], applied[:, 2 * i + 1]), theta[:, i],
            thetadot[:, i], Xdot[:, 2 * i], Xdot[:, 2 * i + 1])
    return out
