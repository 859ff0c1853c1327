"""The certificates of a design as verify reports them: ``symbolic-<level>`` and
``interval-<level>`` entries ``{name, verdict, assumptions, …}`` (docs/verdicts.md)."""

from __future__ import annotations

from .interval import interval_certificates
from .symbolic import symbolic_certificates


def design_certificates(design, plant_robots=None) -> list[dict]:
    """Every certificate of ``design``: the symbolic identity per level (against
    ``plant_robots`` when given: a seeded model mismatch), then the interval bound per level
    over the ``[certificate]`` boxes."""
    return symbolic_certificates(design, plant_robots) + interval_certificates(design)
