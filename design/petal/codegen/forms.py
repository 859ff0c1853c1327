"""Which form of the generated C a design gets (``CodegenOptions.form``, ``petal generate
--form``): the straight line of :mod:`.controller` (the default) or the structured form of
:mod:`.structured_c`, or (``"auto"``) the structured one from
:data:`.structured_c.CROSSOVER` robots on, for a design it carries.
"""

from __future__ import annotations

from ..design import Design
from ..model.plant import Plant
from . import controller
from .controller import GeneratedCode
from .options import CodegenOptions
from .structured_c import generate_structured


def generate(design: Design, options: CodegenOptions | None = None,
             plant: Plant | None = None) -> GeneratedCode:
    """Emit the controller and the plant model of ``design`` as C99 in the form ``options``
    asks for (default :class:`CodegenOptions`: double, the design's prefix, straight)."""
    options = (options or CodegenOptions()).checked()
    if options.form != "straight":
        structured = generate_structured(design, options, plant)
        if structured is not None:
            return structured
    return controller.generate(design, options, plant)
