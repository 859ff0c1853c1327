"""The code generator's arguments of ``petal generate`` (:mod:`petal.apps.cli` runs it): the
symbol prefix, the form of the C (:data:`petal.codegen.options.FORMS`) and the per-robot
step."""

from __future__ import annotations

import argparse

from .options import FORMS


def add_generate_arguments(p: argparse.ArgumentParser) -> None:
    """``--prefix``, ``--form`` and ``--onboard`` of ``petal generate``."""
    p.add_argument("--prefix", help="C symbol prefix (default: from the design name)")
    p.add_argument("--form", choices=FORMS, default="straight",
                   help="<prefix>_control and the plant model as the CasADi law unrolled "
                        "(straight, the default), as loops over constant tables around small "
                        "kernels (structured: size independent of n, O(n) per call), or "
                        "structured from petal.codegen.structured_c.CROSSOVER robots (auto)")
    p.add_argument("--onboard", action="store_true",
                   help="also emit <prefix>_robot.h/.c: the per-robot step every robot runs "
                        "from its own measurement and its teammates' messages (torque, twist "
                        "and wheel-speed designs)")


def add_build_form_argument(p: argparse.ArgumentParser) -> None:
    """``--form`` of ``petal build``: forced, or (default) what the build picks."""
    p.add_argument("--form", choices=FORMS, default=None,
                   help="the controller's C (see `petal generate --form`); default: host "
                        "builds pick it (structured from 30 robots where it carries the "
                        "design), the cortex-m4 library is the straight line")
