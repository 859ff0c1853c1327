"""The wheel-contact traps of a differential-drive robot in MuJoCo, measured: Petal's MJCF
(petal.engine.mjcf) against the variants users report in the MuJoCo and Gazebo trackers.

    python scripts/engine_traps.py

One robot of the default parameters drives straight (τ_r = τ_l = 0.05 N m) and another spins in
place (τ_r = −τ_l) for 0.4 s from rest at a 1 ms step; each row gives the forward speed and the
turn rate against eq. (1)'s closed forms v = 2τt/(m r) and θ̇ = 2Rτt/(J r). The table is
docs/crosscheck.md's ("Modelling choices, measured"); tests/engine/test_mjcf.py re-runs this
script and finds every row there.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np

import petal
from petal.design import InitialState
from petal.engine.loop import EngineState, TeamIndex, set_start
from petal.engine.mjcf import team_mjcf

TORQUE, SECONDS, DT = 0.05, 0.4, 1e-3


def _cylinder(root: ET.Element) -> None:
    for tyre in root.iter("geom"):
        if tyre.get("name", "").endswith("_tyre"):
            r = float(tyre.get("size"))
            tyre.set("type", "cylinder")
            tyre.set("size", repr(r))
            tyre.set("fromto", f"0 {-r / 5} 0 0 {r / 5} 0")


def _wide_capsule(root: ET.Element) -> None:
    for tyre in root.iter("geom"):
        if tyre.get("name", "").endswith("_tyre"):
            r = float(tyre.get("size"))
            tyre.set("fromto", f"0 {-r / 10} 0 0 {r / 10} 0")


def _loaded_casters(priority: bool):
    def change(root: ET.Element) -> None:
        for caster in root.iter("geom"):
            if caster.get("name", "").endswith("_caster"):
                x = float(caster.get("pos").split()[0])
                rho = float(caster.get("size"))   # r/2: resting on the floor at −r + ρ = −ρ
                caster.set("pos", f"{x} 0 {-rho}")
                if not priority:
                    del caster.attrib["priority"]
                    caster.set("friction", "0.8 0 0")
                    caster.set("condim", "3")
    return change


def _default_contacts(root: ET.Element) -> None:
    root.find("default").find("geom").attrib.pop("solref")


VARIANTS = [
    ("Petal's MJCF: capsule tyres (h = r/1000), casters clear of the floor, priority 2",
     lambda root: None),
    ("capsule tyres with h = r/10", _wide_capsule),
    ("cylinder tyres (half-width r/5)", _cylinder),
    ("casters on the floor, with priority (frictionless contact)", _loaded_casters(True)),
    ("casters on the floor, without priority (the floor's μ)", _loaded_casters(False)),
    ("MuJoCo's default contact softness (solref 0.02 s)", _default_contacts),
]


def measure(change) -> tuple[float, float]:
    """(forward speed error, turn-rate error) against the closed forms, relative."""
    design = petal.new_design("traps", [2], [[0.0, 0.0], [5.0, 0.0]])
    start = InitialState(np.array([[0.0, 0.0], [5.0, 0.0]]), np.zeros(2), np.zeros(2),
                         np.zeros(2))
    root = ET.fromstring(team_mjcf(design, initial=start, dt=DT))
    change(root)
    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    data = mujoco.MjData(model)
    index = TeamIndex.of(model, design.robots)
    set_start(model, data, index, start)
    data.ctrl[:] = [TORQUE, TORQUE, TORQUE, -TORQUE]
    for _ in range(round(SECONDS / DT)):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    state = EngineState.read(data, index, start.headings)
    p = design.robots[0]
    speed = float(np.hypot(*state.Xdot[:2]))
    v = 2 * TORQUE * SECONDS / (p.mass * p.wheel_radius)
    w = 2 * p.axle * TORQUE * SECONDS / (p.J * p.wheel_radius)
    return speed / v - 1, float(state.thetadot[1]) / w - 1


def percent(x: float) -> str:
    """A relative error in per cent, two significant digits (whole per cents from 10 %)."""
    return f"{100 * x:+.0f} %" if abs(x) >= 0.1 else f"{100 * x:+.2g} %"


def rows() -> list[str]:
    """The table's rows (Markdown)."""
    return [f"| {label} | {percent(speed)} | {percent(turn)} |"
            for label, change in VARIANTS for speed, turn in [measure(change)]]


def main() -> None:
    print("| MJCF | forward speed vs eq. (1) | turn rate vs eq. (1) |")
    print("|---|---|---|")
    print("\n".join(rows()))


if __name__ == "__main__":
    main()
