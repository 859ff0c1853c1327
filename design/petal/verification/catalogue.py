"""The names of the checks verify can report (docs/verification.md), known before any run.

A run reports a subset of them: which ones depends on the design's sections and on the run (a
level that reaches its surface reports ``reaching-closed-form-<level>``, ``reaching-bound-…``
and ``lyapunov-envelope-…``; one that never reaches reports ``reaching-<level>``). A name
outside this catalogue can never be reported, so ``[sweep] require`` naming one is refused
before the sweep runs. ``tests/verification/test_catalogue.py`` holds every check the code
constructs to this list.
"""

from __future__ import annotations

TEAM_CHECKS = (
    "collision", "min-distance", "diverged", "saturation", "peak-torque", "constraint-drift",
    "reaching-order", "separation", "world-centroid-tracking", "world-group-centroids",
    "world-shape", "potential-push-margin", "uncertain-min-distance",
    "barrier", "safety-distance", "safety-feasible", "deadlock", "traction", "wheel-slip",
    "potential-shape", "applied-torque-limit", "plant-replay", "uncertain-plant",
    "sensing-replay", "model-agreement", "starts-worst-case", "closest-approach-between-samples",
    "boundary")
"""Checks of the whole team (one each)."""

LEVEL_CHECKS = (
    "reaching-", "reaching-closed-form-", "reaching-bound-", "reaching-robust-bound-",
    "reaching-drift-", "reaching-fixed-time-", "lyapunov-envelope-", "settled-", "re-reaching-",
    "potential-rate-margin-", "uncertain-delta-margin-", "uncertain-reaching-",
    "quasi-sliding-band-")
"""Checks of one level: the prefix, followed by the level's name (``settled-intra``)."""


def check_names(level_names) -> frozenset[str]:
    """Every check name a run of a design with these levels can report."""
    levels = tuple(level_names)
    return frozenset(TEAM_CHECKS) | {prefix + name for prefix in LEVEL_CHECKS
                                     for name in levels}
