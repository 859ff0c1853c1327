"""The generated C of a design's velocity estimator (``[simulation.sensing] velocities =
"differentiator"``; docs/c-abi.md, "The differentiator"): ``<prefix>_differentiator.h``/``.c``,
the per-robot implicit Levant differentiator a firmware steps once per control period on the
measured pose (x, y, θ), its state in the caller's struct.

The step is written by hand in the template (``templates/differentiator.c.in``), not printed
from the CasADi graph: it is a second road to :func:`petal.law.differentiator.differentiator_step`
(the same closed form, the same order of operations, so a double build gives CasADi's bits;
``tests/codegen/test_differentiator_c.py`` compares them), with the design's gains as
constants. Emitted only for a design that sets ``velocities = "differentiator"``.
"""

from __future__ import annotations

from ..design import Design
from ..law.differentiator import sensing_gains
from .c_printer import CPrinter, literal
from .templating import render


def differentiator_files(design: Design, values: dict, precision: str) -> dict[str, str]:
    """``{<prefix>_differentiator.h, .c}`` of ``design`` (empty unless it differentiates),
    filled with the controller's template ``values`` (banner, prefix, P, real)."""
    sensing = design.simulation.sensing
    if sensing.velocities != "differentiator":
        return {}
    spec = sensing.differentiator
    position, heading = sensing_gains(sensing)
    prefix = values["prefix"]
    filled = {**values, "lipschitz": f"{spec.lipschitz:g}",
              "heading_lipschitz": f"{spec.heading_lipschitz:g}",
              "lambda0": f"{spec.lambda0:g}", "lambda1": f"{spec.lambda1:g}",
              "k1": literal(position.k1, precision), "k2": literal(position.k2, precision),
              "k1_heading": literal(heading.k1, precision),
              "k2_heading": literal(heading.k2, precision),
              # the libm calls of the build's real (sqrtf in float: no double on an M4F)
              **{name: CPrinter(precision).fn(name) for name in ("fmin", "fmax", "sqrt",
                                                                 "fabs")}}
    return {f"{prefix}_differentiator.h": render("differentiator.h.in", filled),
            f"{prefix}_differentiator.c": render("differentiator.c.in", filled)}
