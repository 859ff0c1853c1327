"""The ``barrier(i, j)`` signal of a design with a ``[safety]`` filter: its value on a run
against the braking barrier of docs/safety.md computed here sample by sample, the ``barrier``
check's value as a requirement, and a falsification of barrier requirements on a safety
design (the filter's promise holds for starts at least D apart; a start closer than D is a
counterexample the falsifier must find)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from petal.falsification import falsify
from petal.requirements.signals import recorded_signals
from petal.requirements.spec import all_signals
from petal.simulation import simulate
from petal.verification import verify

from ..sweeps.real import small_design

D, A_MAX = 1.0, 1.0      # [safety] distance and max_acceleration, written out below


def safety_design(box: float, requirements: dict):
    return small_design(safety={"method": "cbf", "distance": D, "max_acceleration": A_MAX},
                        simulation={"initial": {"seed": 3, "box": [box, box]}},
                        requirements=requirements)


def braking_barrier(P, V, i: int, j: int) -> list[float]:
    """h_ij = √(4 a_max max(0, r − D)) + n̂ᵀ(ṗ_i − ṗ_j), n̂ = (p_i − p_j)/r, per sample, in
    plain floats (docs/safety.md, "The barrier")."""
    out = []
    for p, v in zip(P, V, strict=True):
        dx, dy = p[i][0] - p[j][0], p[i][1] - p[j][1]
        r = math.hypot(dx, dy)
        v_n = (dx * (v[i][0] - v[j][0]) + dy * (v[i][1] - v[j][1])) / r
        out.append(math.sqrt(4 * A_MAX * max(0.0, r - D)) + v_n)
    return out


def test_the_barrier_signal_is_the_braking_barrier_of_the_run():
    design = safety_design(12.0, {"pair": "always(barrier(1, 3) >= 0)",
                                  "least": "always(min_pair_barrier >= 0)"})
    run = simulate(design, backend="c")
    signals = recorded_signals(design, run, all_signals(design.requirements))
    P = run.X.reshape(len(run.t), -1, 2).tolist()
    V = run.Xdot.reshape(len(run.t), -1, 2).tolist()
    by_name = {str(s): v for s, v in signals.items()}
    np.testing.assert_allclose(by_name["barrier(1, 3)"], braking_barrier(P, V, 0, 2),
                               rtol=1e-12, atol=1e-12)
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    least = np.min([braking_barrier(P, V, i, j) for i, j in pairs], axis=0)
    np.testing.assert_allclose(by_name["min_pair_barrier"], least, rtol=1e-12, atol=1e-12)
    # the signal moves: the robots approach and brake (not a constant that would match anyway)
    assert np.ptp(least) > 0.5 and least.min() < least[0]
    # verify's `barrier` check (min over pairs and samples of h_ij) is the requirement's value
    report = verify(design, backend="c", record=True, certificates=False)
    check = {c.name: c for c in report.checks}["barrier"]
    entry = {e["name"]: e for e in report.requirements}["least"]
    assert entry["robustness"] == pytest.approx(check.value, abs=1e-12)
    assert entry["robustness"] == pytest.approx(least.min(), abs=1e-12)


def test_falsifying_barrier_requirements_on_a_safety_design():
    # a 4 m box: some starts put two robots within D. At rest h = √(4 a_max max(0, r − D))
    # is then 0, outside the premise h ≥ 0 with r ≥ D of the filter's guarantee, and they
    # break the barrier (h = v_n < 0) as soon as they approach: a counterexample to find.
    design = safety_design(4.0, {
        "kept": "always(min_pair_barrier >= -1e-6)",
        "premise": f"min_pair_distance >= {D} -> always(min_pair_barrier >= -1e-6)"})
    found = falsify(design, requirement="kept", budget=24, seed=0)
    assert found.falsified and found.best.value < -1e-6
    p = found.best.inputs.positions
    assert min(math.dist(p[i], p[j]) for i in range(4) for j in range(i + 1, 4)) < D
    # under the filter's premise (every pair starts at least D apart, at rest) no run of the
    # budget breaks the barrier: the verdict a search can give is `tested`, not falsified
    held = falsify(design, requirement="premise", budget=24, seed=0)
    assert not held.falsified and held.simulations == 24 and held.best.value >= 0
