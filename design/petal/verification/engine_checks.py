"""What ``petal verify`` reads differently on the engine's run (``verify.plant = "mujoco"``,
docs/crosscheck.md): every check of Petal's plant runs on it as on a sampled run, and

* ``constraint-drift`` becomes informational: the engine's wheels are held by friction, not by
  a constraint, so d θ̇ − (−sθ ẋ + cθ ẏ) is the axle's side slip there (soft contacts creep at
  a fraction of a mm/s even when they hold), not an integration error;
* ``traction`` becomes informational even with ``verify.require_traction``: it stands in for
  friction on Petal's plant, and the engine has the friction itself (what the floor cannot
  give, the wheels lose in slip, and the formation checks see it);
* ``wheel-slip`` (informational) reports the largest contact-point speed of a wheel over the
  floor and the fraction of samples in which a wheel slides faster than
  :data:`petal.engine.loop.SLIP_SPEED`.

Whether the slip matters is for the formation checks to say (reaching, settling, the world
frame): ``petal envelope --friction`` bisects on them.
"""

from __future__ import annotations

from .report import Check


def engine_checks(checks: list[Check], slip: dict) -> list[Check]:
    """``checks`` of an engine run with ``constraint-drift`` and ``traction`` made
    informational, and the ``wheel-slip`` check of the run's slip figures
    (:func:`petal.engine.loop.wheel_slip`)."""
    for check in checks:
        if check.name == "constraint-drift":
            check.required = False
            check.detail += (" (on the engine: the axle's side slip, wheels held by friction "
                             "rather than a constraint; informational)")
        elif check.name == "traction":
            check.required = False
            check.detail += " (on the engine friction is physics: informational, see wheel-slip)"
    peak = slip["peak"]
    where = (f", robot {slip['peak_robot']} {slip['peak_wheel']} wheel at "
             f"t = {slip['peak_time']:.4g} s" if "peak_robot" in slip else "")
    return [*checks, Check(
        "wheel-slip", peak <= slip["threshold"], peak, slip["threshold"],
        f"largest contact-point speed over the floor [m/s]{where}; "
        f"{100 * slip['slipping_fraction']:.3g} % of the samples with a wheel sliding faster "
        f"than {slip['threshold']:g} m/s", required=False)]
