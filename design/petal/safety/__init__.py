"""Barrier-function safety: a CBF filter that keeps every constrained pair of robots apart.

:mod:`.barrier` holds the math (braking-distance barrier, its derivative, the guarantee and its
premises) and an independent numpy reference; :mod:`.casadi_filter` the same filter as a CasADi
SX expression; :mod:`.c_source` heap-free, reentrant C99 of the filter and of a uniform-grid
neighbour search; :mod:`.spec` the ``[safety]`` section; :mod:`.loop` and :mod:`.c_loop` the
filter between the sliding-mode law and the torque map, in CasADi and in the generated C
(docs/safety.md).
"""

from .barrier import SafetySpec, barrier_values, filter_accelerations
from .c_source import cbf_c_source, grid_c_source
from .casadi_filter import filter_expression, filter_function
from .spec import NO_SAFETY, SafetySettings, parse_safety

__all__ = ["NO_SAFETY", "SafetySettings", "SafetySpec", "barrier_values", "cbf_c_source",
           "filter_accelerations", "filter_expression", "filter_function", "grid_c_source",
           "parse_safety"]
