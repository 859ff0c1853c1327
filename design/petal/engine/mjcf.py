"""The team's MJCF, from the design alone (docs/crosscheck.md, "From the design to the MJCF").

Per robot i (numbers only in every name: ``robot{i}``, ``robot{i}_right``, …; no string from
the design reaches the XML but the model's name, through :func:`petal._escape.one_line` and
ElementTree's escaping):

* a chassis body with a free joint, its origin at the axle midpoint q = p − d[cθ, sθ] at the
  wheels' height r. Eq. (1)'s robot has its centre of mass on the axle midpoint
  (:mod:`petal.model.lagrangian`); the chassis's sits there in the plane, at the height of the wheel
  contacts (z = 0), where the traction forces act: then traction tilts nothing, the loads stay
  m g/2 per wheel (:mod:`petal.verification.traction`) and the chassis hangs below its axle,
  stable without the casters. Mass and yaw inertia are what is left of m and J = I − m d² once
  the wheels have theirs (:class:`RobotBody`): the engine's robot has the design's m and J;
* two wheel bodies on hinges at ±R across the axle (R is each wheel's distance from the
  midpoint, as in eq. (1)), right wheel at −R n, spinning about the chassis's y axis so that a
  positive torque drives forward; capsule wheels of radius r across the axle with a short
  cylindrical part (:data:`WHEEL_HALF_WIDTH` r): a capsule touches the floor at its two end
  spheres, which scrub μ N h against turning (measured: 13 % of the yaw response at h = r/10,
  a cylinder's rim 30 %), so h is kept small; contact ``priority`` 1 so that the contact takes
  the robot's own μ (``robot.friction``), not the floor's;
* two frictionless spherical casters on the chassis's axis, at ±max(R, r) fore and aft, a hair
  above the floor (:data:`CASTER_CLEARANCE` r): they carry no load at rest (the centre of mass
  is on the axle) and only catch a tilt. Their contact priority 2 and friction 0 make every
  caster contact frictionless: without priority the contact takes the floor's μ, and a loaded
  caster drags the robot to a crawl;
* a site at the controlled point (d, 0, 0), and a visual disc of ``robot.radius`` centred on
  it (no contact: robots pass through each other, as in Petal's plant; ``collision`` reports);
* the actuators of the robot's interface (:data:`ACTUATORS`): for ``torque`` one ``motor`` per
  wheel hinge, gear 1, with ``ctrlrange`` ±``robot.max_torque`` when the design has one.

The floor is a plane with friction ``robot.friction`` (the team's least); gravity
:data:`petal.model.robot.STANDARD_GRAVITY`; the step ``simulation.dt``; elliptic friction cones
(the friction circle of the traction check); contacts as stiff as the step allows (time
constant 2 dt, MuJoCo's smallest stable one: a softer contact sinks the wheel and shortens
its rolling radius, 0.2 % at MuJoCo's default). Numbers are written with :func:`repr` of a
checked finite float (shortest round trip), never pasted from the design file.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .._escape import one_line, short_repr
from ..design import Design, InitialState
from ..errors import DesignError
from ..model.robot import STANDARD_GRAVITY, RobotParams

WHEEL_MASS_FRACTION = 0.01
"""Each wheel's share of m (at most; less where the yaw inertia J would not keep 90 %)."""
WHEEL_HALF_WIDTH = 1e-3
"""h / r: half the length of a wheel capsule's cylindrical part, relative to r."""
CASTER_RADIUS = 0.5
"""Caster sphere radius, relative to r."""
CASTER_CLEARANCE = 0.02
"""Caster gap above the floor at rest, relative to r."""
CONTACT_TIME_CONSTANT = 2.0
"""Contact stiffness: solref time constant in engine steps dt (MuJoCo's stable minimum)."""


@dataclass(frozen=True)
class RobotBody:
    """The engine's bodies of one robot, from its :class:`~petal.model.robot.RobotParams` (SI
    units).

    Wheels: mass ``wheel_mass`` m_w, inertia ``wheel_spin`` I_s = m_w r²/2 about the axle (a
    solid disc) and ``wheel_tilt`` = 0.3 m_w r² about its diameters (a disc of some width). A
    spinning wheel adds I_s/r² to the mass the motors accelerate and I_s R²/r² to the yaw
    inertia (its speed is (v ± R θ̇)/r), so the chassis takes ``chassis_mass`` =
    m − 2 m_w − 2 I_s/r² and ``chassis_yaw`` J_c = J − 2(m_w R² + 0.3 m_w r²) − 2 I_s R²/r²:
    the rolling robot then has eq. (1)'s m and J exactly. ``chassis_tilt`` = 0.6 J_c about its
    horizontal axes (a plate of some thickness). The wheel mass is
    :data:`WHEEL_MASS_FRACTION` m, or less where J_c would fall below 0.9 J."""

    wheel_mass: float
    wheel_spin: float
    wheel_tilt: float
    chassis_mass: float
    chassis_yaw: float
    chassis_tilt: float
    caster_distance: float

    @classmethod
    def of(cls, p: RobotParams) -> RobotBody:
        r, R, J = p.wheel_radius, p.axle, p.J
        # yaw inertia the wheels take per unit of their mass: both at R, their own tilt
        # inertia, and their spin's share I_s R²/r² each
        yaw_per_mass = 2 * R * R + 0.6 * r * r + R * R
        m_w = min(WHEEL_MASS_FRACTION * p.mass, 0.1 * J / yaw_per_mass)
        spin = m_w * r * r / 2
        chassis_yaw = J - m_w * yaw_per_mass
        return cls(m_w, spin, 0.3 * m_w * r * r, p.mass - 2 * m_w - 2 * spin / (r * r),
                   chassis_yaw, 0.6 * chassis_yaw, max(R, r))


SENSORS: tuple[tuple[str, str, Callable[[int], tuple[str, ...]]], ...] = (
    ("framepos", "site", lambda i: (f"robot{i}_point",)),
    ("framelinvel", "site", lambda i: (f"robot{i}_point",)),
    ("framexaxis", "xbody", lambda i: (f"robot{i}",)),
    ("frameangvel", "xbody", lambda i: (f"robot{i}",)),
    ("framelinvel", "xbody", lambda i: (f"robot{i}_right_wheel", f"robot{i}_left_wheel")),
    ("frameangvel", "xbody", lambda i: (f"robot{i}_right_wheel", f"robot{i}_left_wheel")),
)
"""The sensors the loop reads, in this order, each a 3-vector in world coordinates for every
robot in turn: the controlled point's position and velocity, the chassis's x axis (the
heading) and angular velocity, each wheel's centre velocity and angular velocity (the slip)."""


def robot_interface(design: Design) -> str:
    """The robot's command interface: ``robot.interface`` of the design file (``"torque"``,
    the only one Petal has today, when absent)."""
    interface = design.source.get("robot", {}).get("interface", "torque")
    return interface if isinstance(interface, str) else short_repr(interface)


def _num(value: float, what: str) -> str:
    """A finite float as MJCF writes it (shortest round trip); anything else is refused."""
    x = float(value)
    if not math.isfinite(x):
        raise DesignError(f"mjcf: {what} must be finite, got {x!r}")
    return repr(x)


def _vec(values: Sequence[float], what: str) -> str:
    return " ".join(_num(v, what) for v in values)


def _torque_motors(actuators: ET.Element, i: int, limit: float | None) -> None:
    """The ``torque`` interface: a motor per wheel hinge (gear 1), saturating at the limit."""
    for side in ("right", "left"):
        attrs = {"name": f"robot{i}_{side}_motor", "joint": f"robot{i}_{side}", "gear": "1"}
        if limit is not None:
            attrs |= {"ctrllimited": "true", "ctrlrange": _vec((-limit, limit), "max_torque")}
        ET.SubElement(actuators, "motor", attrs)


ACTUATORS: dict[str, Callable[[ET.Element, int, float | None], None]] = {
    "torque": _torque_motors}
"""The actuator section per ``robot.interface``; velocity interfaces (velocity actuators, or
Petal's wheel loop driving the motors) plug in here and in :data:`petal.engine.loop.COMMANDS`."""


def actuator_builder(design: Design) -> Callable[[ET.Element, int, float | None], None]:
    """The :data:`ACTUATORS` entry of the design's interface; others are refused (one line)."""
    interface = robot_interface(design)
    if interface not in ACTUATORS:
        raise DesignError(f"robot.interface = {one_line(repr(interface))}: the MuJoCo plant "
                          f"drives {', '.join(ACTUATORS)} interfaces only")
    return ACTUATORS[interface]


def _robot(world: ET.Element, i: int, p: RobotParams, position: np.ndarray,
           heading: float) -> None:
    body = RobotBody.of(p)
    r, R, d = p.wheel_radius, p.axle, p.offset
    axle = position - d * np.array([math.cos(heading), math.sin(heading)])
    chassis = ET.SubElement(world, "body", {
        "name": f"robot{i}", "pos": _vec((axle[0], axle[1], r), "position"),
        "quat": _vec((math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)), "heading")})
    ET.SubElement(chassis, "freejoint", {"name": f"robot{i}_free"})
    ET.SubElement(chassis, "inertial", {
        "pos": _vec((0.0, 0.0, -r), "wheel_radius"), "mass": _num(body.chassis_mass, "mass"),
        "diaginertia": _vec((body.chassis_tilt, body.chassis_tilt, body.chassis_yaw),
                            "inertia")})
    ET.SubElement(chassis, "site", {"name": f"robot{i}_point", "pos": _vec((d, 0, 0), "offset"),
                                    "size": _num(r / 4, "wheel_radius")})
    ET.SubElement(chassis, "geom", {
        "name": f"robot{i}_disc", "type": "cylinder", "pos": _vec((d, 0, r), "offset"),
        "size": _vec((p.radius, r / 10), "radius"), "contype": "0", "conaffinity": "0",
        "group": "1", "rgba": "0.5 0.6 0.8 0.3"})
    rho = CASTER_RADIUS * r
    for where, x in (("front", body.caster_distance), ("rear", -body.caster_distance)):
        ET.SubElement(chassis, "geom", {
            "name": f"robot{i}_{where}_caster", "type": "sphere", "size": _num(rho, "caster"),
            "pos": _vec((x, 0.0, -r + rho + CASTER_CLEARANCE * r), "caster"),
            "friction": "0 0 0", "condim": "1", "priority": "2", "contype": "1",
            "conaffinity": "0"})
    h = WHEEL_HALF_WIDTH * r
    for side, y in (("right", -R), ("left", R)):
        wheel = ET.SubElement(chassis, "body", {"name": f"robot{i}_{side}_wheel",
                                                "pos": _vec((0.0, y, 0.0), "axle")})
        ET.SubElement(wheel, "joint", {"name": f"robot{i}_{side}", "type": "hinge",
                                       "axis": "0 1 0"})
        ET.SubElement(wheel, "inertial", {
            "pos": "0 0 0", "mass": _num(body.wheel_mass, "mass"),
            "diaginertia": _vec((body.wheel_tilt, body.wheel_spin, body.wheel_tilt), "mass")})
        ET.SubElement(wheel, "geom", {
            "name": f"robot{i}_{side}_tyre", "type": "capsule", "size": _num(r, "wheel_radius"),
            "fromto": _vec((0.0, -h, 0.0, 0.0, h, 0.0), "wheel_radius"),
            "friction": _vec((p.friction, 0.0, 0.0), "friction"), "condim": "3",
            "priority": "1", "contype": "1", "conaffinity": "0"})


def team_mjcf(design: Design, robots: Sequence[RobotParams] | None = None,
              initial: InitialState | None = None, dt: float | None = None) -> str:
    """The MJCF of ``design``'s team (module docstring) with the simulated ``robots`` (default
    the design's), placed at ``initial`` (default the design's start), stepping at ``dt``
    (default ``simulation.dt``)."""
    from ..simulation.initial import default_initial

    robots = tuple(robots or design.robots)
    initial = initial or design.simulation.initial or default_initial(design)
    dt = design.simulation.dt if dt is None else dt
    actuate = actuator_builder(design)
    limits = design.torque_limits or (None,) * len(robots)
    root = ET.Element("mujoco", {"model": one_line(design.name)})
    ET.SubElement(root, "compiler", {"angle": "radian", "inertiafromgeom": "false"})
    ET.SubElement(root, "option", {
        "timestep": _num(dt, "simulation.dt"), "integrator": "implicitfast",
        "cone": "elliptic", "gravity": _vec((0.0, 0.0, -STANDARD_GRAVITY), "gravity")})
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", {"solref": _vec((CONTACT_TIME_CONSTANT * dt, 1.0),
                                                   "simulation.dt")})
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "geom", {
        "name": "floor", "type": "plane", "size": "0 0 1", "contype": "0", "conaffinity": "1",
        "friction": _vec((min(p.friction for p in robots), 0.0, 0.0), "friction"),
        "condim": "3"})
    for i, p in enumerate(robots, start=1):
        _robot(world, i, p, initial.positions[i - 1], float(initial.headings[i - 1]))
    actuators = ET.SubElement(root, "actuator")
    for i, limit in enumerate(limits, start=1):
        actuate(actuators, i, limit)
    sensors = ET.SubElement(root, "sensor")
    for kind, objtype, name in SENSORS:
        for i in range(1, len(robots) + 1):
            for part in name(i):
                ET.SubElement(sensors, kind, {"name": f"{part}_{kind}", "objtype": objtype,
                                              "objname": part})
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"
