"""Closed-loop simulation of a design: continuous (the controller at every RK4 stage) or
sampled-data (zero-order hold, torque limits, sensing), on the CasADi or the compiled C backend.

- :mod:`.closed_loop` — :func:`simulate`, fixed-step RK4 of the plant under the controller
- :mod:`.sampled` — the sampled-data loop a firmware runs
- :mod:`.result` — :class:`SimulationResult`, the sliding surfaces along a run, divergence
- :mod:`.initial` — the initial state of a run
- :mod:`.backend` — which backend ``"auto"`` runs
"""

from .closed_loop import rk4_step, simulate
from .initial import default_initial, initial_state
from .result import SimulationResult

__all__ = ["SimulationResult", "default_initial", "initial_state", "rk4_step", "simulate"]
