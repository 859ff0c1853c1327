"""Closed-loop simulation of a design: continuous (the controller at every RK4 stage) or
sampled-data (zero-order hold, torque limits, sensing), on the CasADi or the compiled C backend,
recorded or measured while it integrates.

- :mod:`.loop` — :func:`simulate`, and the loop object (:class:`~.loop.Continuous`,
  :class:`~.loop.Sampled`) that owns everything the two kinds of run do differently
- :mod:`.continuous`, :mod:`.sampled` — the two loops' runs (CasADi and C), :mod:`.rk4` the
  one RK4 step both take
- :mod:`.measured` — a run measured while it integrates (the compiled measuring loop)
- :mod:`.result` — :class:`SimulationResult`, the sliding surfaces along a run, divergence
- :mod:`.initial` — the initial state of a run
- :mod:`.backend` — which backend ``"auto"`` runs
"""

from .continuous import rk4_step
from .initial import default_initial, initial_state
from .loop import simulate
from .result import SimulationResult

__all__ = ["SimulationResult", "default_initial", "initial_state", "rk4_step", "simulate"]
