"""The barrier guarantee for the loop that runs (issue 32, item 4) and the two safety checks that
used to be unable to fail (item 3): each shown failing on a seeded fault.

* Sampled rows (docs/safety.md, "Sampling"): with a control period T the pair rows use
  α(h) = min(γ e³, κ e/T), e = h − σ, σ = 2 a_max T. Seeded fault: the continuous rows (period 0)
  in a loop sampled at 10 ms, where the head-on preset's barrier goes negative.
* The presets at T = 1 ms keep min h ≥ 0 and no infeasible sample (the acceptance of item 4).
* ``safety-feasible`` is required at safe states (seeded fault: a solver that never moves).
* ``deadlock`` counts a jam that drifts slowly together (seeded: a synthetic drift at 0.09 m/s).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

import petal
from petal.design import from_dict
from petal.law import filtered_law
from petal.law import safety_filter as casadi_filter
from petal.verification import safety_checks

from .test_safety_checks import _check, head_on_pair


def sampled(preset: str, period: float, **sections):
    source = copy.deepcopy(petal.load(preset).source)
    source.setdefault("simulation", {})["control_period"] = period
    for key, value in sections.items():
        source.setdefault(key, {}).update(value)
    return from_dict(source)


def test_sampled_rows_keep_the_head_on_barrier_at_ten_milliseconds(monkeypatch):
    """T = 10 ms: with the sampled rows min h = 0.0153 m/s; with the continuous rows (the seeded
    fault: the filter ignores its period) the held torque overshoots to −0.084 m/s."""
    r = petal.verify(sampled("head-on", 0.01), backend="c")
    assert _check(r, "barrier").passed and r.min_barrier > 0.005, r.min_barrier
    assert _check(r, "safety-distance").passed

    continuous = filtered_law.barrier_spec_of
    monkeypatch.setattr(filtered_law, "barrier_spec_of",
                        lambda d: dataclasses.replace(continuous(d), period=0.0))
    fault = petal.verify(sampled("head-on", 0.01), backend="c")
    assert not _check(fault, "barrier").passed and fault.min_barrier < -0.01
    assert not fault.passed


@pytest.mark.parametrize("preset", ["head-on", "circle-swap"])
def test_presets_at_one_millisecond_keep_the_barrier(preset):
    """Acceptance: min h ≥ 0 at T = 1 ms (circle-swap measured −0.117 before: 16 Hildreth sweeps
    left residuals up to 2.65 m/s² at safe states), and no infeasible sample."""
    r = petal.verify(sampled(preset, 0.001), backend="c")
    assert _check(r, "barrier").passed and r.min_barrier >= 0.0, r.min_barrier
    assert _check(r, "safety-feasible").passed and r.safety["infeasible_samples"] == 0
    assert _check(r, "safety-feasible").required


def test_the_torque_limited_circle_swap_keeps_the_barrier():
    """docs/safety.md's example: robot.max_torque = 20 N m (a_max 1 m/s² by default)."""
    r = petal.verify(sampled("circle-swap", 0.001, robot={"max_torque": 20.0}), backend="c")
    assert _check(r, "barrier").passed and r.min_barrier >= 0.0, r.min_barrier
    assert _check(r, "collision").passed


def test_an_unsolved_filter_fails_safety_feasible(monkeypatch):
    """Seeded fault: the per-robot solve never moves the start. Its residual at safe states
    (the pair approaching, every h ≥ 0) fails the now required ``safety-feasible``."""
    monkeypatch.setattr(casadi_filter, "incremental_solve", lambda rows, mask, ax, ay, c: (ax, ay))
    r = petal.verify(head_on_pair(), backend="casadi", t_final=3.0)
    check = _check(r, "safety-feasible")
    assert check.required and not check.passed and check.value > 0 and not r.passed
    assert r.safety["infeasible_safe_samples"] > 0


def _jam(drift: float, toward_slot: bool):
    """Two robots 0.42 m apart for 6 s with the filter acting at every sample, drifting at
    ``drift`` m/s: side by side (their slots 1 m ahead along x stay 1 m ahead: a jam) or toward
    their slots."""
    t = np.arange(0.0, 6.0, 0.01)
    P = np.zeros((len(t), 2, 2))
    P[:, 1, 1] = 0.42
    if toward_slot:
        P[:, :, 0] += drift * t[:, None]
        slot = np.maximum(1.0 - drift * t, 0.0)[:, None].repeat(2, axis=1)
    else:
        P[:, :, 1] += drift * t[:, None]
        slot = np.ones((len(t), 2))
    return t, P, slot, np.ones((len(t), 2), dtype=bool)


def test_a_jam_drifting_together_slowly_is_a_deadlock():
    """Seeded fault: a jam drifting at 0.09 m/s (faster than the stall speed 0.05 m/s, so
    a displacement test lets it pass) without getting closer to the slots: stalled for the
    whole run, a deadlock. The same robots moving toward their slots at 0.09 m/s are not."""
    t, P, slot, changed = _jam(0.09, toward_slot=False)
    stalls = safety_checks._stalls(t, P, slot, changed)
    assert {s["robot"] for s in stalls} == {1, 2}
    assert all(s["end"] >= t[-1] - 1e-9 for s in stalls)       # to the end: a deadlock
    assert np.linalg.norm(P[100] - P[0], axis=1).min() > safety_checks.STALL_SPEED
    assert not safety_checks._stalls(*_jam(0.09, toward_slot=True))
