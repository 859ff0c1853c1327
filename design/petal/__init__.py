"""Petal: symbolic-to-C sliding-mode formation control for hierarchical teams of wheeled robots.

>>> import petal
>>> design = petal.load("sarkar-kar-3x3")
>>> design.controller        # casadi.Function (t, X, Xdot, theta, thetadot) -> U
"""

from .design import Design, load, preset_names
from .errors import DesignError

__version__ = "0.1.0"

__all__ = ["Design", "DesignError", "load", "preset_names", "__version__"]
