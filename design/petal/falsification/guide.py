"""What the search follows: the requirements' robustness with each distance refined between
samples to its estimated closest approach (docs/verdicts.md, "Falsification").

A counterexample is a run whose robustness ρ on its samples is negative, as ``petal verify``
computes it; the search is guided by ρ̃, the same monitor on signals where every pair
distance's minimum between samples is recovered. Why: two robots passing each other at
relative speed v move v·Δt between samples (Δt the record's spacing, 2–40 mm at 1–4 m/s and
Δt = 2–10 ms). The sampled minimum distance is then √(b² + (v Δt φ)²), b the distance of
closest approach and φ ∈ [0, ½] the phase of the samples against the instant of closest
approach: a landscape of ridges at the scale of millimetres that stalls a local search a
fraction of a millimetre short of a close-pass threshold. With a locally constant relative
velocity the squared distance is exactly quadratic in time,

    d²(t) = b² + v² (t − t*)²,

so the parabola through d² at three consecutive samples has its vertex at (t*, b²). ρ̃
replaces each sample of a distance by that vertex where the vertex lies between its two
neighbours (and is lower): ρ̃ then varies with b alone, smoothly, the search narrows onto a
crossing, and the sampled runs around it, each with its own phase, fall under the threshold.

Refined: ``distance(i, j)`` and ``min_pair_distance``; ``clearance(i, j)`` and
``min_pair_clearance`` (a distance less r_i + r_j; the aggregate when every robot has one
radius). Every other signal is the sampled one, and where nothing is refined ρ̃ = ρ.
"""

from __future__ import annotations

import numpy as np

from ..requirements.spec import monitor


def closest_approach(t: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Per sample, the least of its distance and the vertex of the parabola through the
    squared distance at it and its two neighbours (module docstring), where that parabola is
    convex and its vertex lies between the neighbours; the first and last sample as given."""
    d = np.asarray(distance, float)
    out = d.copy()
    if len(d) < 3:
        return out
    q = d * d
    h1, h2 = np.diff(t)[:-1], np.diff(t)[1:]
    q0, q1, q2 = q[:-2], q[1:-1], q[2:]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a = ((q2 - q1) / h2 + (q0 - q1) / h1) / (h1 + h2)
        b = (q2 - q1) / h2 - a * h2
        vertex = -b / (2 * a)
        lowest = q1 - b * b / (4 * a)
    inside = np.isfinite(lowest) & (a > 0) & (vertex >= -h1) & (vertex <= h2)
    refined = np.sqrt(np.maximum(np.where(inside, lowest, q1), 0.0))
    out[1:-1] = np.minimum(d[1:-1], refined)
    return out


def refined_signals(design, resolved, t: np.ndarray, values: dict) -> dict:
    """``values`` (signal -> samples) with each pair distance's samples refined
    (:func:`closest_approach`); the others as they are."""
    out = dict(values)
    radii = [r.radius for r in design.robots]
    for r in resolved:
        if r.kind not in ("distance", "clearance") or r.aggregate == "max":
            continue
        if r.kind == "distance":
            offset = 0.0
        elif r.aggregate:
            if len(set(radii)) > 1:
                continue     # the closest pair's r_i + r_j is not known from the aggregate
            offset = 2 * radii[0]
        else:
            i, j = r.members[0]
            offset = radii[i] + radii[j]
        x = np.asarray(values[r.signal], float)
        out[r.signal] = closest_approach(t, x + offset) - offset
    return out


def guided(design, requirements, t: np.ndarray, values: dict, t_final: float) -> dict:
    """Each requirement's ρ̃ (None where it is not monitored) on samples ``t`` of
    ``values``."""
    resolved = [s for r in requirements for s in r.signals]
    refined = refined_signals(design, resolved, t, values)
    return {o.name: o.value for o in monitor(requirements, t, refined, t_final)}
