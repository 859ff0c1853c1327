"""What the robots take as commands (``robot.interface`` and its keys, docs/design-file.md):
parsed and validated into :class:`Actuation`.

``interface = "torque"`` (the default) is the paper's robot: the controller's output is the
wheel torques of eq. (1). ``"twist"`` and ``"wheel_speed"`` are robots with their own
velocity loop (ROS 2's ``diff_drive_controller``, the Robotarium's GRITSbots): the controller
commands (v, ω) or (ω_r, ω_l) per robot, by the relative-degree-one law of
:mod:`petal.law.sliding_mode` (docs/concepts.md, "Robots that take velocity commands"). Their
limits (``max_speed``, ``max_turn_rate``, ``max_wheel_speed``, per robot) are honoured by the
controller (:func:`petal.model.unicycle.command_factor`) and enforced by the plant as firmware
does; ``wheel_loop`` is the robot's own loop in the verified plant: ``"ideal"`` (unicycle
kinematics) or a :class:`WheelLoop` PI at its own rate.

Errors are one-line :class:`~petal.errors.DesignError` messages naming the key.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .._escape import one_line, short_repr
from ..errors import DesignError
from .schema import number, positive
from .values import checked_number

if TYPE_CHECKING:
    from ..model.robot import RobotParams

LIMIT_KEYS = ("max_speed", "max_turn_rate", "max_wheel_speed")
"""[robot] keys of the velocity limits (per robot, through the overrides)."""
TEAM_KEYS = ("interface", "limit_scaling", "wheel_loop")
"""[robot] keys that hold for the whole team (refused in ``robot.overrides``)."""
ACTUATION_KEYS = LIMIT_KEYS + TEAM_KEYS
WHEEL_LOOP_KEYS = ("rate", "kp", "ki", "max_torque")
_WHEEL_LOOP_ENTRY = positive(None, "", "", 1e9)
_INTEGRAL_ENTRY = number(None, "", "", low=0.0, high=1e9)   # ki = 0: a P loop


@dataclass(frozen=True)
class WheelLoop:
    """A robot's discrete wheel-speed PI (``robot.wheel_loop`` as a table): at ``rate`` [Hz]
    each wheel's torque is τ = sat(kp e + ki ∫e) with e = ω_ref − ω the wheel-speed error,
    held over the wheel period and saturated at ±``max_torque`` [N m] (None: unsaturated);
    kp [N m s], ki [N m]. :func:`default_pi_gains` gives kp and ki when the file leaves them
    out."""

    rate: float
    kp: float
    ki: float
    max_torque: float | None = None

    @property
    def period(self) -> float:
        """T_w = 1/rate [s]."""
        return 1.0 / self.rate


@dataclass(frozen=True)
class Actuation:
    """The resolved interface: ``interface`` ("torque", "twist" or "wheel_speed"), the limits
    per robot (one tuple entry per robot, None where unlimited; () when no robot has that
    limit), ``limit_scaling`` ("robot" or "team") and ``wheel_loop`` (None: ideal)."""

    interface: str = "torque"
    max_speed: tuple[float | None, ...] = ()
    max_turn_rate: tuple[float | None, ...] = ()
    max_wheel_speed: tuple[float | None, ...] = ()
    limit_scaling: str = "robot"
    wheel_loop: WheelLoop | None = None

    @property
    def velocity(self) -> bool:
        """True for the velocity interfaces (twist, wheel_speed): the relative-degree-one law."""
        return self.interface != "torque"

    @property
    def limited(self) -> bool:
        """True when some robot has a velocity limit."""
        return bool(self.max_speed or self.max_turn_rate or self.max_wheel_speed)

    def limits(self, i: int) -> tuple[float | None, float | None, float | None]:
        """(max_speed, max_turn_rate, max_wheel_speed) of robot ``i`` (None: unlimited)."""
        return tuple(values[i] if values else None for values in
                     (self.max_speed, self.max_turn_rate, self.max_wheel_speed))


TORQUE = Actuation()


def default_pi_gains(robot: RobotParams, rate: float) -> tuple[float, float]:
    """(kp, ki) of the wheel-speed PI at ``rate`` for ``robot`` (docs/concepts.md, "The
    robot's wheel loop").

    Per wheel the Lagrangian plant's wheel speeds move in two modes: the common one
    ω̇_c = 2 τ_c/(m r²) = b_c τ_c and the differential one ω̇_d = R² τ_d/(J r²) = b_d τ_d. A
    proportional gain at period T places the poles 1 − T b kp of both; kp = 2/(T (b_c + b_d))
    makes their magnitudes equal, (b_c − b_d)/(b_c + b_d) per period (0.44 for the default
    robot: a step within 2 % after 5 periods), the fastest step one gain gives both modes. The
    integral ki = kp/(200 T) removes a steady error over about 200 periods and, so slow, leaves
    the step's settling alone (measured on the default robot at 50 Hz: 0.085 s for v, 0.089 s
    for ω; a PI placing both modes' poles at best reaches a spectral radius of 0.66 per period,
    0.19 s). Both scale with the rate (kp ∝ 1/T, ki ∝ 1/T²), so the poles and the settling in
    periods do not depend on it."""
    period = 1.0 / rate
    b_common, b_diff = wheel_mode_gains(robot)
    kp = 2.0 / (period * (b_common + b_diff))
    return kp, kp / (200.0 * period)


def wheel_mode_gains(robot: RobotParams) -> tuple[float, float]:
    """(b_c, b_d): ω̇_c = b_c τ_c = 2 τ_c/(m r²) and ω̇_d = b_d τ_d = R² τ_d/(J r²), the wheel
    speeds' common and differential modes on the Lagrangian plant (:func:`default_pi_gains`)."""
    return (2.0 / (robot.mass * robot.wheel_radius ** 2),
            robot.axle ** 2 / (robot.J * robot.wheel_radius ** 2))


def _per_robot(values: Sequence[dict], key: str) -> tuple[float | None, ...]:
    column = tuple(v[key] for v in values)
    return column if any(x is not None for x in column) else ()


def _wheel_loop(value: Any, robots: Sequence[RobotParams], torque_limits: tuple,
                control_period: float, dt: float) -> WheelLoop | None:
    w = "robot.wheel_loop"
    if value == "ideal":
        return None
    if not isinstance(value, dict):
        raise DesignError(f'{w}: expected "ideal" or a table {{rate, kp, ki, max_torque}}, got '
                          f"{short_repr(value)}")
    for key in value:
        if key not in WHEEL_LOOP_KEYS:
            raise DesignError(f"{w}.{one_line(str(key))[:40]}: unknown key (known: "
                              f"{', '.join(WHEEL_LOOP_KEYS)})")
    if "rate" not in value:
        raise DesignError(f"{w}.rate: required (the wheel loop's rate in Hz)")
    got = {k: checked_number(v, f"{w}.{k}", _INTEGRAL_ENTRY if k == "ki" else _WHEEL_LOOP_ENTRY)
           for k, v in value.items()}
    rate = got["rate"]
    if control_period <= 0:
        raise DesignError(f"{w}: a PI wheel loop needs simulation.control_period > 0 (the "
                          "firmware's loop runs at its rate below the controller's)")
    if rate * control_period < 1 - 1e-9:
        raise DesignError(f"{w}.rate: {rate:g} Hz is below the control rate "
                          f"{1 / control_period:g} Hz (1/simulation.control_period)")
    for what, ratio in (("simulation.dt", 1.0 / (rate * dt)),
                        ("simulation.control_period", rate * control_period)):
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            big, small = ((f"1/rate = {1 / rate:g} s", what) if what == "simulation.dt"
                          else (what, f"1/rate = {1 / rate:g} s"))
            raise DesignError(f"{w}.rate: {big} is not a whole multiple of {small}")
    # one gain pair for the team: the robot whose wheels answer fastest sets the defaults, so
    # that every robot's proportional poles stay inside the unit circle
    fastest = max(robots, key=lambda r: sum(wheel_mode_gains(r)))
    kp, ki = default_pi_gains(fastest, rate)
    kp = got.get("kp", kp)
    for i, robot in enumerate(robots):
        for mode, b in zip(("common", "differential"), wheel_mode_gains(robot), strict=True):
            pole = 1 - b * kp / rate
            if not abs(pole) < 1:
                raise DesignError(
                    f"{w}.kp: {kp:g} makes robot {i + 1}'s {mode} wheel mode unstable (pole "
                    f"1 − T b kp = {pole:.3g} at {rate:g} Hz, b = {b:.4g}; it needs "
                    f"kp < {2 * rate / b:.4g})")
    limits = {t for t in torque_limits if t is not None}
    max_torque = got.get("max_torque", min(limits) if limits else None)
    return WheelLoop(rate, kp, got.get("ki", ki), max_torque)


def parse_actuation(robot_values: Sequence[dict], defaults: dict, robots: Sequence[RobotParams],
                    torque_limits: tuple, control_period: float, dt: float) -> Actuation:
    """The :class:`Actuation` of the ``[robot]`` values of every robot (``robot_values``, the
    overrides applied) and the team-wide ``defaults``."""
    interface = defaults["interface"]
    spec = Actuation(interface, *(_per_robot(robot_values, k) for k in LIMIT_KEYS),
                     defaults["limit_scaling"])
    if interface == "torque":
        for key in LIMIT_KEYS:
            if getattr(spec, key):
                raise DesignError(f"robot.{key}: a velocity limit needs robot.interface = "
                                  '"twist" or "wheel_speed" (the torque law does not read it; '
                                  "robot.max_torque limits torques)")
        if defaults["wheel_loop"] != "ideal":
            raise DesignError('robot.wheel_loop: needs robot.interface = "twist" or '
                              '"wheel_speed" (a torque robot has no wheel-speed loop)')
        return spec
    loop = _wheel_loop(defaults["wheel_loop"], robots, torque_limits, control_period, dt)
    if loop is not None and not math.isfinite(loop.kp + loop.ki):
        raise DesignError("robot.wheel_loop: the default gains are not finite for this robot")
    return Actuation(interface, spec.max_speed, spec.max_turn_rate, spec.max_wheel_speed,
                     spec.limit_scaling, loop)


def velocity_potential(spec: Any, data: dict) -> Any:
    """The potential of a velocity design: its relative-degree-one law carries F_pot in the
    surface s_k = e_k − F_pot,k/λ_k and cannot cancel dF_pot/dt (it depends on Ẋ, the command
    itself: an algebraic loop), so the mode is "robust"; ``mode = "exact"`` written in the file
    is refused, the default is read as "robust"."""
    import dataclasses

    if spec.cutoff is not None:
        raise DesignError("potential.cutoff: the grid pair loop is not available with a "
                          "velocity interface yet; leave the cut-off out (all pairs)")
    if data.get("potential", {}).get("mode") == "exact":
        raise DesignError('potential.mode: "exact" cancels dF_pot/dt, which a velocity '
                          "interface cannot (it depends on the command itself); use "
                          '"robust" (the default for robot.interface = "'
                          f'{data.get("robot", {}).get("interface")}")')
    return dataclasses.replace(spec, mode="robust")


def velocity_verify_keys(verify: Any) -> None:
    """Refuse the ``[verify]`` keys that judge wheel torques, which a velocity design's report
    does not have: its commands are speeds (the PI wheel loop's torques are reported in
    ``wheel_loop``, not checked)."""
    if verify.max_torque is not None:
        raise DesignError('verify.max_torque: bounds wheel torques; a robot.interface = "twist" '
                          'or "wheel_speed" design commands speeds (limit them with '
                          "robot.max_speed, max_turn_rate or max_wheel_speed)")
    if verify.require_traction:
        raise DesignError('verify.require_traction: the traction check reads wheel torques, '
                          'which a robot.interface = "twist" or "wheel_speed" design does not '
                          "command (not available for velocity designs yet)")

