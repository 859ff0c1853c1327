"""Verification: what the theory promises, checked numerically on a simulated run
(docs/verification.md).

- :mod:`.verifier` — :func:`verify`: the orchestration of the run and its checks
- :mod:`.metrics` — measurements on a run (times below a limit, decay rates, distances, torques)
- :mod:`.levels` — per-level figures and checks (reaching, envelope, settling, order)
- :mod:`.team` — whole-team checks (distances, divergence, saturation, torque, constraint)
- :mod:`.separation` — time-scale ratios, the ``separation`` check, the per-level eigen view
- :mod:`.uncertainty` — the perturbed plant and the δ margins along reaching and sliding
- :mod:`.potential_checks` — what the collision-avoidance potential achieved
- :mod:`.starts` — the worst case over ``verify.initial_states`` seeded starts
- :mod:`.report` — :class:`Report`, :class:`LevelReport`, :class:`Check` (the JSON fields)
- :mod:`.renderers` — the report as text, HTML and JUnit XML
- :mod:`.reaching` — closed-form reaching times per switching law
- :mod:`.bands` — quasi-sliding bands and torque figures of the sampled loop
- :mod:`.world` — world-frame checks that do not trust the transform Φ_M
- :mod:`.envelope` — the largest sample period, torque limit and noise that still verify
- :mod:`.catalogue` — the name of every check a run can report, known before the run
- :mod:`.consistency`, :mod:`.sensing_replay` — what the run says of itself: the plant, the
  torque and the measurement re-derived from its records
- :mod:`.network_checks` — the onboard team over a network: which checks stay required
- :mod:`.bisection` — the envelope's bracketing and geometric bisection
- :mod:`.fixed_time`, :mod:`.differentiator`, :mod:`.twisting` — the checks of the
  fixed-time law, the velocity estimator and super-twisting
"""

from .metrics import min_pair_distance, robot_pair
from .report import Check, LevelReport, Report, check_names
from .uncertainty import perturbed_robots
from .verifier import verify

__all__ = ["Check", "LevelReport", "Report", "check_names", "min_pair_distance",
           "perturbed_robots", "robot_pair", "verify"]
