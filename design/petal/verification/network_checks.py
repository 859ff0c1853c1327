"""The checks of a run of the onboard team over a network that is not ideal
(:mod:`petal.simulation.onboard`, docs/c-abi.md, "Verification under the network")."""

from __future__ import annotations

from .report import Check
from .safety_checks import DEFERRED


def network_level_checks(checks: list[Check]) -> None:
    """Over a network that is not ideal (:attr:`petal.design.network.NetworkSettings.ideal`)
    each robot acts on its teammates' information as old as the network makes it (extrapolated,
    or its safe policy), which the closed forms (of the central loop, every robot on the same
    instant's state) leave out: every level's closed-form, bound, envelope, drift, order and
    quasi-sliding band checks become informational; reaching at all, settling and the
    world-frame, collision, torque and saturation checks stay required, and the report's
    ``network`` object gives what the network adds against the ideal one
    (:func:`petal.simulation.network_report.network_report`)."""
    for c in checks:
        if c.name.startswith((*DEFERRED, "quasi-sliding-band-")) or c.name == "reaching-order":
            c.make_informational("the robots act on teammates' messages as old as the network "
                                 "makes them; the closed form is the central loop's, every "
                                 "robot on the same instant's state")
