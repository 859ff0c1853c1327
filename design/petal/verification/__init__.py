"""Verification: what the theory promises, checked numerically on a simulated run
(docs/verification.md).

- :mod:`.verifier` — :func:`verify`, the run and its checks per level
- :mod:`.report` — :class:`Report`, :class:`LevelReport`, :class:`Check` (the JSON fields)
- :mod:`.renderers` — the report as text, HTML and JUnit XML
- :mod:`.reaching` — closed-form reaching times per switching law
- :mod:`.bands` — quasi-sliding bands and torque figures of the sampled loop
- :mod:`.world` — world-frame checks that do not trust the transform Φ_M
- :mod:`.envelope` — the largest sample period, torque limit and noise that still verify
"""

from .report import Check, LevelReport, Report
from .verifier import min_pair_distance, perturbed_robots, robot_pair, verify

__all__ = ["Check", "LevelReport", "Report", "min_pair_distance", "perturbed_robots",
           "robot_pair", "verify"]
