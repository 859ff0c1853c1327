"""Sampled-data claims that can fail (issue 32 item 1, docs/verification.md, "The deployed
loop"): the quasi-sliding band predicted from each law's discrete map with the held
equivalent control's drift, the required ``quasi-sliding-band-<level>`` check, and the sampled
closed forms whose allowance is the model's prediction, each failing on a seeded fault.

The faults are monkeypatches of this test only (never left in the package)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import petal.law.sliding_mode as sliding_mode
import petal.simulation.sampled as sampled
from petal.apps.cli import load_with_overrides
from petal.simulation.loop import map_band, orbit_band
from petal.simulation.rk4 import rk4_update
from petal.verification import verify
from petal.verification.bands import BAND_FACTOR, held_drift

from ..simulation.test_sampled import small


def band_checks(report):
    return {c.name: c for c in report.checks if c.name.startswith("quasi-sliding-band-")}


def test_map_band_without_drift_is_the_period_2_orbit():
    """Two roads: the iterated map against the closed-form orbits (sgn K T, sat K T − φ at
    K T ≥ 2φ), the implicit map landing on 0, and one period of delay bringing the implicit
    band back to K T."""
    for law, K, T, phi in [("sign", 100.0, 1e-3, 0.05), ("sat", 100.0, 1e-3, 0.04)]:
        assert map_band(law, K, T, phi) == pytest.approx(orbit_band(law, K, T, phi), rel=0.05)
    assert map_band("implicit", 100.0, 1e-3, 0.05) == 0.0
    assert map_band("implicit", 100.0, 1e-3, 0.05, drift=3e-7) == pytest.approx(3e-7)
    assert map_band("implicit", 100.0, 2e-3, 0.05, delay=1) == pytest.approx(0.2, rel=0.05)
    # a contracting sat layer (K T < 2φ): the approach from the entry 2 K T, 3 periods on
    assert map_band("sat", 10.0, 1e-3, 0.05) == pytest.approx(0.02 * 0.8**3, rel=0.1)


def test_held_drift_is_the_runs_own_to_second_order():
    """D̂ (the model's held equivalent control along the run's states) against the run's
    residual s_j+1 − s_j + K T σ_j, which the implicit law makes s_j+1 itself."""
    d = small("implicit")
    report = verify(d, backend="c", certificates=False)
    run = report.run
    held = held_drift(run)
    T = d.simulation.control_period
    idx = np.searchsorted(run.t, run.t_samples - 1e-12 * T)
    after = run.t_samples[1:] > 3.0
    residual = run.s[idx][1:][after]   # implicit: σ_j = s_j/(K T), s_j+1 = D_j
    predicted = held.drift[after]
    scale = np.abs(residual).max()
    assert scale > 1e-9
    assert np.abs(predicted - residual).max() <= 0.05 * scale


@pytest.mark.slow
@pytest.mark.parametrize("period", [1e-3, 2e-3, 5e-3])
@pytest.mark.parametrize("law", ["sign", "sat", "implicit"])
def test_paper_band_within_factor_2(law, period):
    """Acceptance: on the paper's case the predicted band of every level is within a factor 2
    of the measured one (8 s, the centroid reaches by 5 s)."""
    d = load_with_overrides("sarkar-kar-3x3", [f"simulation.control_period={period}",
                                               f'gains.switching="{law}"',
                                               "simulation.t_final=8.0"])
    report = verify(d, backend="c", certificates=False)
    for lv in report.levels:
        if lv.reaching_time is None:
            continue
        ratio = lv.quasi_sliding_band / lv.predicted_band
        assert 1 / BAND_FACTOR <= ratio <= BAND_FACTOR, (lv.name, ratio)
    for check in band_checks(report).values():
        assert check.required == (check.value is not None and "never reached"
                                  not in check.detail)


def test_band_check_is_required_and_passes_on_the_nominal_loop():
    report = verify(small("implicit"), backend="c", certificates=False)
    checks = band_checks(report)
    assert set(checks) == {f"quasi-sliding-band-{lv.name}" for lv in report.levels}
    for c in checks.values():
        assert c.required and c.passed and c.value <= BAND_FACTOR, c


def test_band_check_fails_on_a_wrong_implicit_layer(monkeypatch):
    """Seeded fault: the implicit law's layer K T/2 instead of K T (s overshoots to −s and
    chatters at K T/2, where the map lands on the held drift)."""
    original = sliding_mode.implicit_layer
    monkeypatch.setattr(sliding_mode, "implicit_layer",
                        lambda gains, period: 0.5 * original(gains, period))
    report = verify(small("implicit"), backend="c", certificates=False)
    failed = [c for c in band_checks(report).values() if c.required and not c.passed]
    assert failed, [(c.name, c.value) for c in band_checks(report).values()]
    assert not report.passed
    assert max(c.value for c in failed) > 10


def restaged_period(controller, plant, dt, m, sensing, noisy):
    """A faulty zero-order hold: the controller re-evaluated at every RK4 stage on the true
    state (the continuous loop in the sampled one's clothes), no delay."""
    n, ns = len(plant.robots), plant.n_states
    xa, t, noise = ca.MX.sym("xa", ns), ca.MX.sym("t"), ca.MX.sym("noise", 6 * n)
    y = sampled.measurement(plant, sensing, noisy)(xa, noise)
    U = controller(t, y[:2 * n], y[2 * n:4 * n], y[4 * n:5 * n], y[5 * n:])

    def field(xs, ts):
        return plant.rhs(xs, controller(ts, *plant.output(xs)))

    x, starts = xa, []
    for k in range(m):
        starts.append(x)
        x = rk4_update(field, x, t + k * dt, dt, field(x, t + k * dt))
    outs = plant.output.map(m)(ca.horzcat(*starts))
    return ca.Function("period", [xa, t, noise], [x, *outs, U],
                       ["xa", "t", "noise"], ["xa_next", *sampled.FIELDS, "U"])


@pytest.mark.parametrize("law", ["sign", "implicit"])
def test_band_check_fails_on_a_hold_that_re_evaluates(monkeypatch, law):
    """Seeded fault: a zero-order hold that silently re-evaluates the controller at every RK4
    stage (the band collapses below what the held torque must leave)."""
    monkeypatch.setattr(sampled, "period_function", restaged_period)
    report = verify(small(law), backend="casadi", certificates=False)
    failed = [c.name for c in band_checks(report).values() if c.required and not c.passed]
    assert failed, [(c.name, c.value) for c in band_checks(report).values()]
    assert not report.passed


def test_sampled_closed_forms_fail_on_a_slower_law(monkeypatch):
    """Seeded fault: the law's switching value scaled by 0.7 (reaching 1/0.7 times slower).
    The former allowance, the run's own residual Σ|s_j+1 − s_j + K T σ_j|/K, grew with the
    fault and passed it; the model's predicted drift does not."""
    original = sliding_mode.switching_function

    def weaker(s, kind, layer, backend="casadi", **options):   # options: the exponents
        return 0.7 * original(s, kind, layer, backend, **options)

    monkeypatch.setattr(sliding_mode, "switching_function", weaker)
    report = verify(small("sign"), backend="c", certificates=False)
    by_name = {c.name: c for c in report.checks}
    for name in ("reaching-closed-form-centroid", "lyapunov-envelope-centroid"):
        assert by_name[name].required and not by_name[name].passed, by_name[name]


def test_sampled_closed_forms_pass_on_the_nominal_loop():
    report = verify(small("sign"), backend="c", certificates=False)
    for c in report.checks:
        if c.name.startswith(("reaching-closed-form-", "lyapunov-envelope-")):
            assert c.passed, c
