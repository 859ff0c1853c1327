"""Barrier-function safety: a CBF filter that keeps every constrained pair of robots apart.

:mod:`.barrier` holds the math (braking-distance barrier, its derivative, the guarantee and its
premises) and an independent numpy reference; :mod:`.casadi_filter` the same filter as a CasADi
SX expression; :mod:`.c_source` heap-free, reentrant C99 of the filter and of a uniform-grid
neighbour search.
"""

from .barrier import (
    SafetySpec,
    acceleration_bound,
    barrier_values,
    default_max_acceleration,
    filter_accelerations,
    filter_robot,
)
from .c_source import cbf_c_source, grid_c_source
from .casadi_filter import filter_expression, filter_function

__all__ = ["SafetySpec", "acceleration_bound", "barrier_values", "cbf_c_source",
           "default_max_acceleration", "filter_accelerations", "filter_expression",
           "filter_function", "filter_robot", "grid_c_source"]
