"""The search's guide (petal.falsification.guide): a pair distance's closest approach between
samples recovered from three samples, against the closed form of two robots in uniform
motion; the guide equals the robustness where nothing is refined."""

from __future__ import annotations

import math

import numpy as np

from petal.falsification.guide import closest_approach, guided
from petal.requirements.spec import monitor

from ..sweeps.real import small_design


def test_closest_approach_of_uniform_motion_is_the_closed_form():
    rng = np.random.default_rng(7)
    for _ in range(50):
        offset, speed = rng.uniform(0, 0.01), rng.uniform(0.5, 4.0)   # m, m/s
        spacing, phase = rng.uniform(1e-3, 1e-2), rng.uniform(0, 1)    # s, of a spacing
        t = np.arange(-20, 21) * spacing + phase * spacing              # t* = 0 in between
        d = np.sqrt(offset**2 + (speed * t) ** 2)
        refined = closest_approach(t, d)
        # b = |Δp × Δv| / |Δv| with Δp(0) = (0, b), Δv = (v, 0): the pass's closed form
        assert math.isclose(refined.min(), offset, rel_tol=1e-6, abs_tol=1e-9)
        assert np.all(refined <= d) and refined.min() < d.min()
        # only the samples next to the pass are refined; far from it d² is not convex there
        assert np.count_nonzero(refined < d) <= 2


def test_the_guide_is_the_robustness_where_nothing_is_refined():
    design = small_design(requirements={"speed": "always(max_speed <= 3)",
                                        "near": "always(min_pair_distance >= 0.5)"})
    t = np.linspace(0, 3, 301)
    speed = 1 + np.sin(t)
    distance = np.hypot(0.1, 2 * (t - 1.234))   # a pass between samples, 0.1 m apart
    signals = {r.signal: (speed if r.kind == "speed" else distance)
               for q in design.requirements for r in q.signals}
    exact = {o.name: o.value for o in monitor(design.requirements, t, signals, 3.0)}
    guide = guided(design, design.requirements, t, signals, 3.0)
    assert guide["speed"] == exact["speed"]
    assert guide["near"] < exact["near"] and math.isclose(guide["near"], 0.1 - 0.5,
                                                          rel_tol=1e-9)
