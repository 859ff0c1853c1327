"""The per-robot problem of the acceleration filter (:mod:`petal.law.barrier`), solved exactly.

min ‖a − a_start,i‖² s.t. g_kᵀ a ≥ b_k (rows in ascending neighbour index, then the walls) is a
strictly convex problem in the plane, solved exactly by the incremental algorithm
(:func:`closest_acceleration`). If the optimum of rows 1..k−1 violates row k, the optimum of
rows 1..k lies on row k's boundary (convexity: the segment between them would cross it), so:
from a = a_start, for k = 1, 2, …, if a violates row k the new optimum lies on row k's line f_k
+ u d_k (f_k = b_k g_k/‖g_k‖², d_k = (−g_ky, g_kx)), where it is the u closest to u* = d_kᵀ
a_start/‖g_k‖² within the interval that rows 1..k−1 leave (each row j: u · g_jᵀd_k ≥ b_j −
g_jᵀf_k; rows with |g_jᵀd_k| ≤ PARALLEL_SINE are parallel, and a parallel row is met on the
whole line or by no point of it). If rows 1..k have no common point (the interval is empty, or a
parallel row is violated), the later row wins: a moves onto row k's line anyway, u clamped
between the earlier rows' bounds, and the residual reports the rows left violated (the walls
come last, so they win over the pairs). O(m²) per robot with m rows, no iteration count, bounded
time, no heap. An earlier fixed 16 Hildreth sweeps stopped short on nearly parallel rows: at
circle-swap's 76 'infeasible' samples (T = 1 ms) every robot's rows were feasible (by LP) and
2000 sweeps converged; the unconverged residual (up to 2.65 m/s²) let the smallest barrier reach
−0.117 m/s. ``iterations`` still sets the velocity filter's sweeps.
"""

from __future__ import annotations

import math

import numpy as np

PARALLEL_SINE = 1e-9   # rows whose unit normals' cross product is at most this are parallel


def closest_acceleration(start, rows, rhs):
    """min ‖a − start‖² s.t. rows[k]ᵀ a ≥ rhs[k], solved exactly by the incremental algorithm
    of the module docstring, over the rows in order. Returns (a, residual =
    max_k max(0, b_k − g_kᵀ a), changed = a ≠ start); a = start bit for bit where no row is
    violated. The same operations in the same order as the CasADi filter and the C template.
    """
    x0, y0 = (float(v) for v in np.asarray(start, float).reshape(2))
    G, b = np.asarray(rows, float).reshape(-1, 2), np.asarray(rhs, float).reshape(-1)
    gx, gy = G[:, 0].tolist(), G[:, 1].tolist()
    gg = [u * u + v * v for u, v in zip(gx, gy, strict=True)]
    x, y = x0, y0
    for k in range(len(b)):
        if not gx[k] * x + gy[k] * y < b[k]:
            continue
        fx, fy = b[k] / gg[k] * gx[k], b[k] / gg[k] * gy[k]   # row k's line: f + u d
        u = (gx[k] * y0 - gy[k] * x0) / gg[k]                  # d = (−g_y, g_x), closest u
        lo, hi = -math.inf, math.inf
        for j in range(k):
            den = gy[j] * gx[k] - gx[j] * gy[k]
            num = b[j] - (gx[j] * fx + gy[j] * fy)
            if den > PARALLEL_SINE:
                lo = max(lo, num / den)
            elif den < -PARALLEL_SINE:
                hi = min(hi, num / den)
        # lo > hi: rows 1..k have no common point; row k is met and u stays between the
        # bounds of the earlier rows it cuts (the residual reports their violation)
        u = min(max(u, lo), hi) if lo <= hi else min(max(u, hi), lo)
        x, y = fx - u * gy[k], fy + u * gx[k]
    a = np.array([x, y])
    residual = max([0.0] + [max(0.0, b[k] - (gx[k] * x + gy[k] * y)) for k in range(len(b))])
    return a, residual, bool(x != x0 or y != y0)
