"""Petal: symbolic-to-C sliding-mode formation control for hierarchical teams of wheeled robots.

>>> import petal
>>> design = petal.load("sarkar-kar-3x3")
>>> design.controller        # casadi.Function (t, X, Xdot, theta, thetadot) -> U

The functions here live in modules named for what they are: ``petal.build`` in
:mod:`petal.codegen.host` (the compiled host library), ``petal.simulate`` in
:mod:`petal.simulation`, ``petal.verify`` in :mod:`petal.verification`, ``petal.sweep`` in
:mod:`petal.sweeps`.
"""

from ._version import __version__
from .codegen.host import build
from .design import Design, load, new_design, preset_names
from .errors import BuildError, DesignError, PetalError, ToolchainError
from .simulation import simulate
from .sweeps import run_sweep as sweep
from .verification import verify

__all__ = ["BuildError", "Design", "DesignError", "PetalError", "ToolchainError", "__version__",
           "build", "load", "new_design", "preset_names", "simulate", "sweep", "verify"]
