"""The arena's walls in the CBF filter of :mod:`petal.law.barrier` (``[safety] boundary``).

Walls (``boundary`` = [x_min, x_max, y_min, y_max], off by default). Robot i's disc of radius
r_i stays inside the rectangle when its controlled point stays in
[x_min + r_i, x_max − r_i] × [y_min + r_i, y_max − r_i]. Per wall (in the order x_min, x_max,
y_min, y_max) with inward normal n̂_w (+x̂, −x̂, +ŷ, −ŷ), gap w = distance from the point to its
shifted wall and v_n = n̂_wᵀṗ_i, the same braking barrier for one robot alone (deceleration
a_max, stopping distance v_n²/(2 a_max)):

    h_iw = √(2 a_max max(0, w)) + v_n,   ḣ_iw = n̂_wᵀa_i + a_max v_n / √(2 a_max w),

and robot i's row is the whole constraint ḣ ≥ −γ h³ (the wall takes no half):
n̂_wᵀa_i ≥ −(a_max v_n / s_w + γ h_iw³). On {h ≥ 0, w > 0}, v_n ≥ −s_w gives a row met by
a_i = a_max n̂_w, as for a pair; the guarantee's premises and the 1 µm floor of s_w are the
pairs'. The wall rows follow the pair rows, are always active and take no right-hand-rule turn.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DesignError

if TYPE_CHECKING:
    from .barrier import SafetySpec


def finite_value(value, key: str) -> float:
    """``value`` as a float, or a DesignError naming ``safety: key`` if it is not a finite
    number (bools refused)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DesignError(f"safety: {key} must be a finite number, got {value!r}")
    return float(value)


WALL_NORMALS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))
"""Inward normals of the walls x_min, x_max, y_min, y_max, in the rows' order."""


def checked_boundary(boundary, radii) -> tuple[float, float, float, float]:
    """``boundary`` as four finite floats [x_min, x_max, y_min, y_max], wide and high enough
    for the largest disc (x_max − x_min > 2 max r_i, likewise in y), else a DesignError."""
    if isinstance(boundary, str | bytes) or not hasattr(boundary, "__len__") or len(boundary) != 4:
        raise DesignError(f"safety: boundary must be [x_min, x_max, y_min, y_max], "
                          f"got {str(boundary)[:60]!r}")
    x_min, x_max, y_min, y_max = (finite_value(v, f"boundary[{k}]")
                                  for k, v in enumerate(boundary))
    width = 2.0 * max(radii)
    if not (x_max - x_min > width and y_max - y_min > width):
        raise DesignError(f"safety: boundary [{x_min:g}, {x_max:g}, {y_min:g}, {y_max:g}] must "
                          f"have x_min < x_max and y_min < y_max with room for a robot's disc "
                          f"(more than {width:g} m across)")
    return (x_min, x_max, y_min, y_max)


def wall_gaps(P, spec: SafetySpec) -> np.ndarray:
    """w per robot and wall ((..., n, 4), walls x_min, x_max, y_min, y_max): how far each
    controlled point is inside its shifted wall (< 0: the disc crosses the wall); P (..., n, 2)."""
    P = np.asarray(P, float)
    lim = np.array([spec.wall_limits(i) for i in range(spec.n_robots)])
    x, y = P[..., 0], P[..., 1]
    return np.stack([x - lim[:, 0], lim[:, 1] - x, y - lim[:, 2], lim[:, 3] - y], axis=-1)


def robot_gaps(p, i: int, spec: SafetySpec) -> np.ndarray:
    """Robot i's four gaps w (walls x_min, x_max, y_min, y_max) at its point p."""
    x_lo, x_hi, y_lo, y_hi = spec.wall_limits(i)
    return np.array([p[0] - x_lo, x_hi - p[0], p[1] - y_lo, y_hi - p[1]])


def wall_rows(X, Xdot, i: int, spec: SafetySpec):
    """Robot i's four wall rows (g_w, b_w) (module docstring, Walls); empty without a
    boundary. b_w = −(a_max v_n / max(s_w, floor) + γ h_iw³), computed in the C template's order."""
    if spec.boundary is None:
        return np.zeros((0, 2)), np.zeros(0)
    c = spec.constants()
    P, V = np.asarray(X, float).reshape(-1, 2), np.asarray(Xdot, float).reshape(-1, 2)
    w = robot_gaps(P[i], i, spec)
    v_n = np.array([V[i, 0], -V[i, 0], V[i, 1], -V[i, 1]])
    s = np.sqrt(c["two_a"] * np.maximum(0.0, w))
    h = s + v_n
    rhs = -(c["max_a"] * v_n / np.maximum(s, c["s_floor_wall"]) + c["gamma"] * (h * h * h))
    return np.array(WALL_NORMALS), rhs
