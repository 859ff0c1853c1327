"""Petal: symbolic-to-C sliding-mode formation control for hierarchical teams of wheeled robots.

>>> import petal
>>> design = petal.load("sarkar-kar-3x3")
>>> design.controller        # casadi.Function (t, X, Xdot, theta, thetadot) -> U
"""

from ._version import __version__

# Functions under their modules' names: petal.build(design), petal.simulate(...), petal.verify(...);
# petal.sweep(design, runs=..., out=...) is petal.sweeps.run_sweep
from .build import build  # noqa: E402
from .design import Design, load, new_design, preset_names
from .errors import DesignError
from .simulate import simulate  # noqa: E402
from .sweeps import run_sweep as sweep  # noqa: E402
from .verify import verify  # noqa: E402

__all__ = ["Design", "DesignError", "build", "load", "new_design", "preset_names", "simulate",
           "sweep", "verify", "__version__"]
