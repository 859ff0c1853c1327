"""One RK4 step, written once for both loops (the C runtime's ``petal_rk4_rest`` in
``runtime/petal.h`` is the same arithmetic, term by term)::

    k1 = f(x, t),  k2 = f(x + (dt/2) k1, t + dt/2),  k3 = f(x + (dt/2) k2, t + dt/2),
    k4 = f(x + dt k3, t + dt),  x+ = x + (dt/6) (k1 + 2 k2 + 2 k3 + k4)

The continuous loop's field is the plant under the controller (its first stage also gives the
step's outputs and control); the sampled loop's is the plant alone with the torque held.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def rk4_update(field: Callable[[Any, Any], Any], x: Any, t: Any, dt: float, k1: Any) -> Any:
    """x advanced by one RK4 step of ``field(x, t)`` from the first stage ``k1 = field(x, t)``
    (computed by the caller, who may want more of it than the derivative)."""
    k2 = field(x + (dt / 2) * k1, t + dt / 2)
    k3 = field(x + (dt / 2) * k2, t + dt / 2)
    k4 = field(x + dt * k3, t + dt)
    return x + (dt / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
