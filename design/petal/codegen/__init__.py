"""How a design becomes C, and its builds: one reader of CasADi's instruction list, one printer
per backend with one options object each, every generated file from a template.

- :mod:`.instructions` — the one reader (and interpreter) of an SX function's instruction list
- :mod:`.options` — :class:`CodegenOptions` (scalar C), ``LaneOptions``, ``NumpyOptions``
- :mod:`.c_printer` — the scalar C printer: one statement per instruction, literals, functions
- :mod:`.lanes` — the vector printer: the same statements on four runs at once (host builds)
- :mod:`.numpy_eval` — the numpy evaluator: the same operations on many samples at once
- :mod:`.templating` and ``templates/`` — every generated file and C template, filled
- :mod:`.controller` — the controller and plant model in Petal's ABI, the straight-line form
- :mod:`.structured_c`, :mod:`.team_c` — the structured form: loops over the tree's tables
  around the per-robot step's kernels (shared with :mod:`.onboard_c`)
- :mod:`.forms` — :func:`generate`: the form ``CodegenOptions.form`` asks for
- :mod:`.c_contract`, :mod:`.c_folder` — what the caller must honour; the standalone folder
- :mod:`.potential_c`, :mod:`.safety_c`, :mod:`.filtered_c` — the potential's pair loop, the
  grid and the CBF filter, the filtered controller
- :mod:`.stage`, :mod:`.probe`, :mod:`.lifted_plant` — what host builds add: the fused RK4
  stage, the measuring probe and signals, the plant with its constants as inputs
- :mod:`.host`, :mod:`.measuring` — the host library of a design (``petal.build``) and the
  measuring library of a measured run, compiled through :mod:`petal.native`
"""

from .forms import generate
from .options import CodegenOptions

__all__ = ["CodegenOptions", "generate"]
