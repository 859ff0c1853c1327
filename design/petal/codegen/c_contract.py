"""What the caller of the generated controller must honour, stated once for the header and
the README (docs/c-abi.md, "What the caller must honour").

``petal verify`` checks a closed loop with assumptions the firmware has to reproduce: the
period and the times at which the law is called, the measurement delay, the torque limit of
the motors, the layout and sign conventions of every array, and whether the safety filter is
already inside ``<prefix>_control``. :func:`call_contract` collects them from a design;
:func:`header_lines` writes them as macros with their comments into ``<prefix>.h``, and
:func:`readme_section` as a table into the folder's ``README.md``, so that a firmware
engineer copies nothing by hand.

The controller does not saturate: with ``robot.max_torque`` the verified plant clips each wheel
torque at ±max_torque, and the caller must clip the same way (``<PREFIX>_MAX_TORQUE``).
A continuous design (``simulation.control_period = 0``) states period 0: it was verified with
the law evaluated at every RK4 stage, so the period a controller reaches must be checked with
``simulation.control_period`` (``petal verify``, ``petal envelope``).
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass

import numpy as np

from .._escape import c_comment
from .c_printer import short_literal

#: Largest finite real of each precision: the "limit" of a robot without one in a team where
#: others have one (clipping to it changes no finite torque).
LARGEST = {"double": float(np.finfo(np.float64).max), "float": float(np.finfo(np.float32).max)}


@dataclass(frozen=True)
class CallContract:
    """The numbers and conventions a caller of ``<prefix>_control`` must honour.

    ``control_period`` [s] is T (0: continuous); ``delay`` the measurement delay in periods
    that verification assumed; ``torque_limits`` the per-robot ``robot.max_torque`` [N m]
    (None: no limit; () when no robot has one); ``safety_filter`` whether ``_control`` applies
    the CBF filter; ``switching`` the law's switching function (``implicit`` assumes T).
    """

    prefix: str
    precision: str
    n_robots: int
    control_period: float
    delay: int
    switching: str
    torque_limits: tuple[float | None, ...]
    safety_filter: bool
    dt: float
    interface: str = "torque"      # robot.interface: what U holds
    velocity_limits: tuple = ()    # (name, per-robot limits) of a velocity design's limits

    @property
    def uniform_limit(self) -> float | None:
        """The one torque limit of every robot, or None (no limit, or limits that differ)."""
        limits = set(self.torque_limits)
        return limits.pop() if len(limits) == 1 and None not in limits else None

    def limits_or_largest(self) -> list[float]:
        """Per robot: its torque limit, the largest finite real where it has none."""
        return [LARGEST[self.precision] if v is None else v for v in self.torque_limits]


def call_contract(design, prefix: str, precision: str) -> CallContract:
    """The :class:`CallContract` of ``design`` for the code of ``prefix`` and ``precision``."""
    spec = design.simulation
    act = design.actuation
    limits = tuple((name, tuple(getattr(act, name))) for name in ("max_speed", "max_turn_rate",
                                                                  "max_wheel_speed")
                   if getattr(act, name))
    return CallContract(prefix=prefix, precision=precision, n_robots=design.n_robots,
                        control_period=spec.control_period,
                        delay=spec.sensing.delay if spec.control_period > 0 else 0,
                        switching=design.gains.switching,
                        # a velocity design's max_torque is its wheel loop's, not the caller's
                        torque_limits=() if act.velocity else tuple(design.torque_limits),
                        safety_filter=design.safety.active, dt=spec.dt,
                        interface=act.interface, velocity_limits=limits)


def _comment(text: str) -> list[str]:
    """``text`` as a C block comment wrapped at 96 columns (ASCII only, from Petal's text)."""
    words, lines, line = c_comment(text).split(), [], "/*"
    for word in words:
        if len(line) + 1 + len(word) > 96:
            lines.append(line)
            line = " *"
        line += " " + word
    lines.append(line + " */")
    return lines


def period_text(c: CallContract) -> str:
    """What the control period means for the caller (header comment and README)."""
    if c.control_period == 0:
        return (f"Continuous design: petal verify evaluated the law at every RK4 stage "
                f"(dt = {c.dt:g} s), so no period was verified. Call {c.prefix}_control as "
                "often as you can, and verify the period you reach with "
                "simulation.control_period (petal verify, petal envelope).")
    text = (f"Call {c.prefix}_control once every T = {c.control_period:g} s, at t = j T "
            f"(j = 0, 1, ...), and hold U until the next call (zero-order hold): the loop "
            f"petal verify checked, with a measurement delay of {c.delay} periods.")
    if c.switching == "implicit":
        text += (" The implicit law is only right when called every T: its layer K_k T has "
                 "this T compiled in, and at another period it is a different law.")
    if c.switching in ("super-twisting", "implicit-super-twisting"):
        text += (f" The super-twisting law has T compiled in (its integral's step T k2) and "
                 f"carries its state v from one call to the next: zero v before the first "
                 f"call, pass the same v every period, and do not call {c.prefix}_control "
                 "between periods (each call advances v).")
    return text


def torque_text(c: CallContract) -> str:
    """What the torque limit means for the caller (a velocity design: its speed limits)."""
    if c.interface != "torque":
        return (f"{c.prefix}_control commands speeds, not torques: it scales each command onto "
                "the velocity limits below (robot.max_speed, max_turn_rate, max_wheel_speed; "
                "none where the design sets none); the robot's own wheel loop applies the "
                "torques.")
    if not c.torque_limits:
        return (f"No robot.max_torque in the design: petal verify checked unsaturated motors. "
                f"{c.prefix}_control does not saturate: clip to your motors' limit, and set "
                "robot.max_torque to it to verify that loop.")
    return (f"The verified plant clips each wheel torque at +-robot.max_torque [N m]. "
            f"{c.prefix}_control does not saturate (it may return larger torques): clip "
            f"U[2i] and U[2i+1] to +-{c.prefix.upper()}_MAX_TORQUE_OF_ROBOT[i] before the "
            "motor driver (a robot without a limit: the largest finite real).")


LAYOUT_TEXT = (
    "Layouts: robot i = 0..n-1 is the design's robot i+1, in the order of topology.groups "
    "(group by group). X, Xdot: positions [m] and velocities [m/s] of the controlled points "
    "(a distance robot.offset ahead of the wheel axis), [x_1, y_1, x_2, y_2, ...]. theta: "
    "headings [rad], from the world x axis, counter-clockwise positive. thetadot: turn rates "
    "[rad/s], counter-clockwise positive. U: wheel torques [N m], robot 1's (tau_r, tau_l) "
    "first, [tau_r1, tau_l1, tau_r2, tau_l2, ...]; a positive torque drives its wheel forward, "
    "and tau_r > tau_l turns the robot counter-clockwise (J thetaddot = (R/r)(tau_r - tau_l)). "
    "t: seconds on the design's clock, t = 0 where the desired centroid trajectory "
    "(trajectory.centroid) starts.")


VELOCITY_OUTPUT = {
    "twist": "U: twists, robot 1's (v, omega) first, [v_1, omega_1, v_2, omega_2, ...]: forward "
             "speed [m/s] of the wheel axis and turn rate [rad/s], counter-clockwise positive.",
    "wheel_speed": "U: wheel speeds [rad/s], robot 1's (omega_r, omega_l) first, [omega_r1, "
                   "omega_l1, ...]; v = r (omega_r + omega_l)/2, omega = r (omega_r - "
                   "omega_l)/R.",
}


def layout_text(c: CallContract) -> str:
    """The layouts paragraph: a velocity design's U holds its commands, and it reads X and
    theta only."""
    if c.interface == "torque":
        return LAYOUT_TEXT
    head, _, tail = LAYOUT_TEXT.partition(" U: wheel torques")
    return (head + " " + VELOCITY_OUTPUT[c.interface] + " t: " + tail.partition(". t: ")[2]
            + " The controller reads X and theta only (Xdot and thetadot are not inputs).")


def _call_paragraph(c: CallContract, P: str) -> str:
    """The README's paragraph on saturation, time and the period (torque: as it always was)."""
    if c.interface == "torque":
        head = ("The controller does not saturate and does not know the time by itself: pass "
                "the `t` of each\ncall.")
    else:
        head = ("The controller scales its commands onto the velocity limits and does not know "
                "the time by\nitself: pass the `t` of each call.")
    return f"{head} It is only the verified law when it is called as `{P}_CONTROL_PERIOD` says."


def _output_index_lines(c: CallContract) -> list[str]:
    """Where robot i's pair is in U, named after what it holds: the wheel torques (torque),
    (v, ω) (twist) or the wheel speeds (wheel_speed)."""
    P = c.prefix.upper()
    lines = [f"#define {P}_TAU_R_INDEX(i) (2 * (i))   /* tau_r of robot i in U */",
             f"#define {P}_TAU_L_INDEX(i) (2 * (i) + 1)   /* tau_l of robot i in U */"]
    if c.interface == "torque":
        return lines
    first, second = (("V", "v [m/s]"), ("OMEGA", "omega [rad/s]")) if c.interface == "twist" \
        else (("WHEEL_R", "omega_r [rad/s]"), ("WHEEL_L", "omega_l [rad/s]"))
    return [f"#define {P}_{first[0]}_INDEX(i) (2 * (i))   /* {first[1]} of robot i in U */",
            f"#define {P}_{second[0]}_INDEX(i) (2 * (i) + 1)   /* {second[1]} of robot i in U */"]


def velocity_limit_lines(c: CallContract) -> list[str]:
    """Macros of a velocity design's limits (per robot; the largest finite real where a robot
    has none): the controller keeps U within them."""
    lines = []
    for name, values in c.velocity_limits:
        per_robot = ", ".join(short_literal(LARGEST[c.precision] if v is None else v,
                                            c.precision) for v in values)
        lines.append(f"#define {c.prefix.upper()}_{name.upper()}_OF_ROBOT {{{per_robot}}}   "
                     "/* robot i at [i]; U is within it */")
    return [*_comment("Velocity limits (robot.max_speed, max_turn_rate, max_wheel_speed): "
                      f"{c.prefix}_control scales each command within them, 2^-20 below "
                      "(docs/c-abi.md)."), *lines, ""] if lines else []


def header_lines(c: CallContract) -> list[str]:
    """The macros of ``<prefix>.h`` stating the contract, each with its comment."""
    P, n = c.prefix.upper(), c.n_robots

    def const(value: float) -> str:
        return short_literal(value, c.precision)

    lines = [*_comment(layout_text(c)),
             f"#define {P}_X_LEN {2 * n}", f"#define {P}_XDOT_LEN {2 * n}",
             f"#define {P}_THETA_LEN {n}", f"#define {P}_THETADOT_LEN {n}",
             f"#define {P}_U_LEN {2 * n}",
             f"#define {P}_X_INDEX(i) (2 * (i))       /* x of robot i in X, Xdot (y: next) */",
             *_output_index_lines(c), "",
             *_comment(f"Control period [s]. {period_text(c)}"),
             f"#define {P}_CONTROL_PERIOD {const(c.control_period)}"]
    if c.control_period > 0:
        lines.append(f"#define {P}_MEASUREMENT_DELAY {c.delay}   /* periods, as verified */")
    lines += ["", *_comment(f"Torque limit. {torque_text(c)}"),
              f"#define {P}_HAS_TORQUE_LIMIT {1 if c.torque_limits else 0}"]
    if c.uniform_limit is not None:
        lines.append(f"#define {P}_MAX_TORQUE {const(c.uniform_limit)}   /* N m, every "
                     "robot */")
    if c.torque_limits:
        per_robot = ", ".join(map(const, c.limits_or_largest()))
        lines.append(f"#define {P}_MAX_TORQUE_OF_ROBOT {{{per_robot}}}   /* N m, robot i at [i] */")
    inspect = ("the velocity filter is not exported" if c.interface != "torque" else
               f"{c.prefix}_safety_filter is exported to inspect it")
    filtered = ("applies the CBF safety filter ([safety] method = \"cbf\"): U is already "
                f"filtered, do not filter again ({inspect})") if c.safety_filter else \
        "applies no safety filter ([safety] method = \"none\")"
    lines += ["", f"#define {P}_SAFETY_FILTER {1 if c.safety_filter else 0}   "
              f"/* {c.prefix}_control {filtered} */", ""]
    return lines + velocity_limit_lines(c)


def readme_section(c: CallContract) -> str:
    """The README's section "What the caller must honour" (Markdown)."""
    P, n = c.prefix.upper(), c.n_robots
    T = "0 (continuous)" if c.control_period == 0 else f"{c.control_period:g} s"
    if c.torque_limits:
        limit = (f"{c.uniform_limit:g} N m" if c.uniform_limit is not None else
                 ", ".join("none" if v is None else f"{v:g}" for v in c.torque_limits)
                 + " N m (per robot)")
    else:
        limit = "none"
    rows = [(f"`{P}_CONTROL_PERIOD`", T, period_text(c))]
    if c.control_period > 0:
        rows.append((f"`{P}_MEASUREMENT_DELAY`", f"{c.delay} periods",
                     "the measurement delay petal verify assumed"))
    rows += [(f"`{P}_HAS_TORQUE_LIMIT`, `{P}_MAX_TORQUE_OF_ROBOT`"
              + (f", `{P}_MAX_TORQUE`" if c.uniform_limit is not None else ""),
              limit, torque_text(c)),
             (f"`{P}_SAFETY_FILTER`", "1" if c.safety_filter else "0",
              "the CBF filter is inside the controller: do not filter again" if c.safety_filter
              else "no safety filter in the controller"),
             (f"`{P}_X_LEN`, `{P}_XDOT_LEN`", str(2 * n), "x, y per robot"),
             (f"`{P}_THETA_LEN`, `{P}_THETADOT_LEN`", str(n), "one per robot"),
             (f"`{P}_U_LEN`", str(2 * n), {"twist": "v, ω", "wheel_speed": "ω_r, ω_l"}.get(
                 c.interface, "τ_r, τ_l") + " per robot, robot 1's first")]
    table = "\n".join(f"| {a} | {b} | {text} |" for a, b, text in rows)
    return f"""\
## What the caller must honour

Every number below is a macro of `{c.prefix}.h`: use the macros, not copies.

| macro | value | meaning |
|---|---|---|
{table}

{textwrap.fill(layout_text(c), 96)}

{_call_paragraph(c, P)}
"""
