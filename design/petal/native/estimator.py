"""The velocity estimators of a host library's sampled loop (``[simulation.sensing]
velocities``, :mod:`petal.law.differentiator`), on numpy arrays: the compiled
``<prefix>_differentiator_step`` per robot (:class:`CompiledDifferentiator`), or the
difference quotient (:class:`DifferenceQuotient`, the same IEEE operations as CasADi's).

Each ``step(p)`` takes the team's measured sample p = [X (2n), θ (n)] and returns the return
code and the estimate [Ẋ̂ (2n), θ̇̂ (n)]; the first call starts the estimator on its sample
(z0 = p, z1 = 0; or p as the previous sample), as the CasADi loop does, and estimates 0.
"""

from __future__ import annotations

import ctypes

import numpy as np

from . import abi


def pose_rows(p: np.ndarray, n: int) -> np.ndarray:
    """(n, 3): each robot's (x, y, θ) from p = [X (2n), θ (n)]."""
    return np.column_stack([p[:2 * n].reshape(n, 2), p[2 * n:3 * n]])


def team_vector(rows: np.ndarray) -> np.ndarray:
    """[X (2n), θ (n)] from per-robot rows (n, 3): :func:`pose_rows` undone."""
    return np.concatenate([rows[:, :2].ravel(), rows[:, 2]])


class CompiledDifferentiator:
    """The generated ``<prefix>_differentiator`` of each robot (docs/c-abi.md): one state
    struct (z0[3], z1[3]: six reals) per robot in this object's memory."""

    def __init__(self, lib: ctypes.CDLL, prefix: str, n: int, T: float):
        ptr = ctypes.c_void_p
        self._init = getattr(lib, f"{prefix}_differentiator_init")
        self._init.restype, self._init.argtypes = ctypes.c_int, [ptr, ptr]
        self._step = getattr(lib, f"{prefix}_differentiator_step")
        self._step.restype = ctypes.c_int
        self._step.argtypes = [ptr, ptr, ctypes.c_double, ptr]
        self.n, self.T = n, T
        self.states = np.zeros((n, 6))
        self.started = False

    def step(self, p: np.ndarray) -> tuple[int, np.ndarray]:
        n = self.n
        rows = np.ascontiguousarray(pose_rows(p, n))
        out = np.zeros((n, 3))
        if not self.started:
            for i in range(n):
                rc = self._init(self.states[i].ctypes.data, rows[i].ctypes.data)
                if rc != abi.OK:
                    return rc, team_vector(out)
            self.started = True
        for i in range(n):
            rc = self._step(self.states[i].ctypes.data, rows[i].ctypes.data, self.T,
                            out[i].ctypes.data)
            if rc != abi.OK:
                return rc, team_vector(out)
        return abi.OK, team_vector(out)


class DifferenceQuotient:
    """v̂_j = (p_j − p_{j−1})/T, v̂_0 = 0 (the baseline of docs/concepts.md)."""

    def __init__(self, T: float):
        self.T, self.previous = T, None

    def step(self, p: np.ndarray) -> tuple[int, np.ndarray]:
        previous = p if self.previous is None else self.previous
        self.previous = p.copy()
        v = (p - previous) / self.T
        return (abi.OK if np.all(np.isfinite(v)) else abi.ERR_NONFINITE_OUTPUT), v
