"""What the sampled controller sees of the robots (``[simulation.sensing]``, docs/design-file.md):
the measurement's errors and where the torque law's velocities come from (docs/concepts.md,
"Velocities from positions")."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DifferentiatorSpec:
    """``[simulation.sensing.differentiator]``: Levant's robust exact differentiator of the
    measured positions and headings (docs/concepts.md, "Velocities from positions"): L and L_θ
    bound |ẍ|, |ÿ| [m/s²] and |θ̈| [rad/s²], the gains k1 = λ1 √L, k2 = λ0 L, and ``settle``
    [s], the stated time after which verify judges the estimate against its bound."""

    lipschitz: float
    heading_lipschitz: float
    lambda0: float = 1.1
    lambda1: float = 1.5
    settle: float = 0.5


@dataclass(frozen=True)
class SensingSpec:
    """What the sampled controller sees (``[simulation.sensing]``): Gaussian errors (std) on
    positions [m], headings [rad], velocities and turn rates [m/s, rad/s], a delay in whole
    control periods, an optional position quantum [m], the noise seed, and where the
    velocities the torque law reads come from (``velocities``: measured, or estimated from the
    measured positions by the differentiator of ``differentiator`` or the difference
    quotient)."""

    position_noise: float = 0.0
    heading_noise: float = 0.0
    rate_noise: float = 0.0
    delay: int = 0
    position_quantum: float | None = None
    seed: int = 0
    velocities: str = "measured"
    differentiator: DifferentiatorSpec | None = None

    @property
    def active(self) -> bool:
        """True when the measurement differs from the true state in any way."""
        return bool(self.position_noise or self.heading_noise or self.rate_noise or self.delay
                    or self.position_quantum or self.estimated)

    @property
    def estimated(self) -> bool:
        """True when the controller's velocities are estimated from positions."""
        return self.velocities != "measured"
