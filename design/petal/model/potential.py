"""Collision avoidance: the Gazi–Passino repulsion in the sliding surfaces (paper §III;
docs/errata.md item 3).

The scalar pair potential U_ij = (b c/2) exp(−‖p_i − p_j‖²/c) has the negative gradient

    f_i = −∇_{p_i} Σ_j U_ij = Σ_j b (p_i − p_j) exp(−‖p_i − p_j‖²/c),

a bounded repulsion whose largest magnitude per pair is b √(c/2) e^(−1/2), at distance √(c/2).
In Z coordinates F_pot = Φ_M f, and every level k that carries it gets the surface

    s_k = λ_k e_k + ė_k − F_pot,k

so that on the surface ė_k = −λ_k e_k + F_pot,k: the potential pushes robots apart (the paper's
+F_pot is attractive) and the formation settles where λ_k e_k = F_pot,k. The equivalent control
carries + dF_pot,k/dt = Φ_M (∂f/∂X) Ẋ, by forward-mode AD (``mode = "exact"``), or leaves it
out and asks the reaching gain to dominate it, δ_k/ε_k > max‖dF_pot,k/dt‖∞ + γ
(``mode = "robust"``).

Optional smooth cut-off radius r_c: each pair's term is multiplied by

    ψ(r) = (1 − r²/r_c²)³  for r < r_c,  0 beyond,

a polynomial in r² (no square root, so smooth at r = 0 and cheap on a single-precision FPU),
C² at r_c (so dF_pot/dt, which the equivalent control uses, stays continuous where a pair
enters the radius) and still a central force, hence the gradient of a pair potential. Beyond
r_c a pair contributes exactly zero, so the generated C skips it: with a cut-off f and ḟ come
from a pair loop over the uniform grid's radius-r_c neighbours, O(n·k) per step
(:mod:`petal.codegen.potential_c`), and give the same result as the all-pairs sum here. Without one
the generated code keeps all n(n−1)/2 pairs inside the CasADi controller (O(n²)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

MODES = ("exact", "robust")


@dataclass(frozen=True)
class PotentialSpec:
    """The ``[potential]`` section, resolved: gains b [1/s], c [m²], cut-off r_c [m] or None,
    the names of the levels whose surfaces carry F_pot, the mode and the robust margin γ."""

    b: float
    c: float
    cutoff: float | None
    levels: tuple[str, ...]
    mode: str = "exact"
    margin: float = 0.0

    def pair_gain(self, r2, backend: str = "casadi"):
        """g(r²) with f_ij = g(‖p_i − p_j‖²) (p_i − p_j): b exp(−r²/c) ψ(r²)."""
        if backend == "casadi":
            g = self.b * ca.exp(-r2 / self.c)
            if self.cutoff is not None:
                q = ca.fmax(0, 1 - r2 / self.cutoff**2)
                g = g * (q * q * q)   # products, not pow(): cheap and exact on an FPU
            return g
        g = self.b * np.exp(-r2 / self.c)
        if self.cutoff is not None:
            g = g * np.maximum(0.0, 1 - r2 / self.cutoff**2) ** 3
        return g

    def peak_push(self) -> tuple[float, float]:
        """Largest |f_ij| of one pair and the distance where it occurs.

        Without a cut-off this is b √(c/2) e^(−1/2) at √(c/2); with one, the maximum of
        r g(r²) on (0, r_c), found on a fine grid and refined by bounded scalar minimisation.
        """
        if self.cutoff is None:
            r = math.sqrt(self.c / 2)
            return self.b * r * math.exp(-0.5), r
        from scipy.optimize import minimize_scalar

        grid = np.linspace(0, self.cutoff, 4001)
        push = grid * self.pair_gain(grid**2, "numpy")
        k = int(np.argmax(push))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        res = minimize_scalar(lambda r: -r * self.pair_gain(r * r, "numpy"), bounds=(lo, hi),
                              method="bounded", options={"xatol": 1e-12})
        return float(-res.fun), float(res.x)


def repulsion(X: ca.SX, spec: PotentialSpec) -> ca.SX:
    """f(X), stacked per robot (2n), summed over all n(n−1)/2 pairs (the reference the
    generated C's pair loop within r_c equals, :mod:`petal.codegen.potential_c`)."""
    n = X.shape[0] // 2
    f = [ca.SX.zeros(2) for _ in range(n)]
    for i in range(n - 1):
        for j in range(i + 1, n):
            d = X[2 * i:2 * i + 2] - X[2 * j:2 * j + 2]
            f_ij = spec.pair_gain(ca.dot(d, d)) * d
            f[i] += f_ij
            f[j] -= f_ij
    return ca.vertcat(*f)


BROADCAST_ROBOTS = 256
"""Up to this many robots :func:`repulsion_numpy` broadcasts every pair at once; above it,
one team's positions take O(n) memory (rows in blocks, or the pairs within the cut-off)."""


def repulsion_numpy(positions: np.ndarray, spec: PotentialSpec) -> np.ndarray:
    """f for positions of shape (..., n, 2), by broadcasting (an independent evaluation).

    One team of more than :data:`BROADCAST_ROBOTS` robots (shape (n, 2)) is summed without an
    n × n array: with a cut-off over the pairs within r_c (a k-d tree; the others add exactly
    zero), else over blocks of rows (O(n²) time, O(n) memory per block)."""
    positions = np.asarray(positions, float)
    n = positions.shape[-2]
    if positions.ndim != 2 or n <= BROADCAST_ROBOTS:
        d = positions[..., :, None, :] - positions[..., None, :, :]   # p_i − p_j
        g = spec.pair_gain(np.sum(d * d, axis=-1), "numpy")
        g = g * (1 - np.eye(n))
        return np.sum(g[..., None] * d, axis=-2)
    f = np.zeros_like(positions)
    if spec.cutoff is not None and np.all(np.isfinite(positions)):
        from scipy.spatial import cKDTree

        i, j = cKDTree(positions).query_pairs(spec.cutoff, output_type="ndarray").T
        d = positions[i] - positions[j]
        fij = spec.pair_gain(np.sum(d * d, axis=-1), "numpy")[:, None] * d
        np.add.at(f, i, fij)
        np.add.at(f, j, -fij)
        return f
    for start in range(0, n, BROADCAST_ROBOTS):
        rows = slice(start, min(n, start + BROADCAST_ROBOTS))
        d = positions[rows, None, :] - positions[None, :, :]
        g = spec.pair_gain(np.sum(d * d, axis=-1), "numpy")
        g[np.arange(rows.stop - start), np.arange(start, rows.stop)] = 0.0   # no self term
        f[rows] = np.sum(g[..., None] * d, axis=-2)
    return f


def pair_potential(r2, spec: PotentialSpec):
    """U_ij = (b c/2) exp(−r²/c) (no cut-off; the scalar the repulsion is the gradient of)."""
    return 0.5 * spec.b * spec.c * np.exp(-np.asarray(r2) / spec.c)
