"""The envelope's reported limits re-derived from its trials and replayed through verify
(issue 32 item 3). Verify is replaced by a fast stand-in whose verdict is known (a torque
limit passes from 10 N m up, a control period up to 8 ms, position noise up to 4 mm); the
seeded fault is a bisection that returns its failing end. Monkeypatches of this test only."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

import petal.verification.bisection as bisection_module
import petal.verification.envelope as envelope_module
import petal.verification.verifier as verifier
from petal.verification.envelope import envelope

from ..simulation.test_sampled import small


def stand_in(design, **_):
    limit = design.torque_limits[0] if design.torque_limits else None
    period = design.simulation.control_period
    noise = design.simulation.sensing.position_noise
    ok = ((limit is None or limit >= 10.0) and period <= 8e-3 + 1e-12 and noise <= 4e-3)
    return SimpleNamespace(passed=ok, failed=lambda: [] if ok else [SimpleNamespace(
        name="saturation")], peak_commanded_torque=40.0)


@pytest.fixture
def fast_verify(monkeypatch):
    monkeypatch.setattr(verifier, "verify", stand_in)


def test_replayed_limits_agree_with_their_trials(fast_verify):
    env = envelope(small("sign"), progress=False, backend="casadi")
    assert env.contradictions == [] and env.passed
    assert 10.0 <= env.min_torque_limit <= 10.0 * 1.05
    assert env.max_control_period == pytest.approx(8e-3)
    assert 4e-3 / 1.05 <= env.max_position_noise <= 4e-3
    replays = [t for t in env.trials if t.quantity.startswith("replay ")]
    assert {t.quantity for t in replays} == {"replay control_period", "replay max_torque",
                                              "replay position_noise"}


def test_a_reported_limit_its_trials_failed_fails_the_envelope(fast_verify, monkeypatch):
    """Seeded fault: the geometric bisection returns the failing end."""
    real = envelope_module.geometric

    def failing_end(passes, lo_fail, hi_pass, rtol):
        real(passes, lo_fail, hi_pass, rtol)
        return lo_fail

    monkeypatch.setattr(envelope_module, "geometric", failing_end)
    monkeypatch.setattr(bisection_module, "geometric", failing_end)   # the shared searches
    env = envelope(small("sign"), progress=False, backend="casadi")
    assert not env.passed
    assert any("min_torque_limit" in c and "failed in its own trials" in c
               for c in env.contradictions), env.contradictions
    assert any("fails verify when replayed" in c for c in env.contradictions)
    assert "CONTRADICTION" in str(env)
