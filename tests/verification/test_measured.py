"""verify(..., backend="c", record=False) measures the run while it integrates
(petal.verification.facts.MeasuredFacts); its whole report equals the recorded report of the same
run: every figure to rounding, every check, detail and summary line as text."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import petal.verification.verifier as verifier
from petal.simulation.measured import measure_run
from petal.verification import verify
from petal.verification.facts import MeasuredFacts
from petal.verification.verifier import report_of

from ..sweeps.real import FAST, random_start, small_design

UNCERTAIN = {"mass": 0.05, "inertia": 0.05, "offset": 0.02, "seed": 3}


def _cases():
    gains = FAST["gains"]
    return {
        "sign-separation": small_design(verify={"separation": 1.5}),
        "sat-potential-every-3-uncertain": small_design(
            gains={**gains, "switching": "sat", "boundary_layer": 0.05},
            potential={"b": 4.0, "c": 2.0, "cutoff": 3.0}, simulation={"record_every": 3},
            verify={"uncertainty": UNCERTAIN}),
        "tanh-limits-required": small_design(
            gains={**gains, "switching": "tanh", "boundary_layer": 0.05},
            robot={"max_torque": 0.6}, verify={"max_torque": 0.5, "min_distance": 2.0,
                                               "checks": ["collision", "saturation"]}),
    }


CASES = _cases()


def differences(a, b, path="") -> list[str]:
    """Where two report dictionaries differ: numbers beyond rounding, anything else at all."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}/{k}: only in one" for k in set(a) ^ set(b)]
        return out + [d for k in sorted(set(a) & set(b)) for d in differences(a[k], b[k],
                                                                            f"{path}/{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} != {len(b)} entries"]
        return [d for i, (u, v) in enumerate(zip(a, b, strict=True))
                for d in differences(u, v, f"{path}[{i}]")]
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool):
        return [] if np.isclose(a, b, rtol=1e-9, atol=1e-12) else [f"{path}: {a} != {b}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def comparable(report) -> dict:
    out = report.to_dict()
    for key in ("wall_time", "measured"):
        out["simulation"].pop(key, None)
    if out.get("uncertainty"):
        out["uncertainty"].pop("wall_time", None)
    return out


@pytest.fixture(scope="module")
def reports():
    out = {}
    for name, design in CASES.items():
        start = random_start(design, seed=11)
        with pytest.MonkeyPatch.context() as mp:   # what both compute: a measured run keeps
            mp.setattr(verifier, "consistency_checks", lambda run: [])   # no records to replay
            recorded = verify(design, backend="c", initial=start)
        out[name] = (verify(design, backend="c", record=False, initial=start), recorded)
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_the_measured_report_is_the_recorded_one(reports, name):
    measured, recorded = reports[name]
    assert measured.simulation["measured"] and "measured" not in recorded.simulation
    assert measured.run is None and recorded.run is not None
    assert differences(comparable(measured), comparable(recorded)) == []
    # the constraint residual is rounding either way (0 or a few 1e-16, computed in the fused
    # probe or by numpy from the records): compared as a number above, not as text
    def text(report):
        return [ln for ln in str(report).splitlines()[1:] if "constraint-drift" not in ln]

    assert text(measured) == text(recorded)


def test_the_cases_cover_both_verdicts_and_the_optional_sections(reports):
    verdicts = {c.passed for m, _ in reports.values() for c in m.checks}
    assert verdicts == {True, False}
    measured = reports["sat-potential-every-3-uncertain"][0]
    assert measured.potential is not None and measured.uncertainty is not None
    assert any(c.name.startswith("uncertain-") for c in measured.checks)
    assert reports["sign-separation"][0].separation is not None
    # informational checks (the push margin) and checks verify.checks made required
    assert any(not c.required for c in measured.checks)
    listed = {c.name: c.required for c in reports["tanh-limits-required"][0].checks}
    assert listed["collision"] and listed["saturation"]
    informational = {name for name, required in listed.items() if not required}
    # continuous evaluation: the band is RK4's, no sampled map's (informational)
    assert informational <= {"traction"} | {n for n in listed
                                            if n.startswith("quasi-sliding-band-")}


def test_a_wrong_drift_peak_or_band_scale_shows():
    """Seeded faults in the reductions the report adds to the sweep's: the drift share's peak
    torque and the scale λ‖Z_k‖∞ + ‖Ż_k‖∞ of the predicted band (tanh: the rounding floor)."""
    design = CASES["sign-separation"]
    m = measure_run(design)
    good = comparable(report_of(design, MeasuredFacts(design, m)))
    drift = comparable(report_of(design, MeasuredFacts(
        design, dataclasses.replace(m, drift_torque_peak=2 * m.drift_torque_peak + 1))))
    assert any("drift_torque_peak" in line for line in differences(drift, good))
    design = CASES["tanh-limits-required"]
    m = measure_run(design)
    good = comparable(report_of(design, MeasuredFacts(design, m)))
    scale = comparable(report_of(design, MeasuredFacts(
        design, dataclasses.replace(m, z_peak=m.z_peak * 1e9))))
    assert any("predicted_band" in line for line in differences(scale, good))


def test_a_sampled_run_is_recorded():
    sampled = small_design(simulation={"control_period": 0.01})
    report = verify(sampled, backend="c", record=False, t_final=0.5)
    assert report.run is not None and "measured" not in report.simulation


def test_sparse_records_widen_only_the_time_comparisons(monkeypatch):
    """With simulation.record_every = k a reaching time is seen up to k − 1 steps late: the
    closed-form and bound checks allow that much more, on both roads, and a controller that
    reaches 25 % slower than its gains promise still fails."""
    import petal.law.derive

    design = small_design(simulation={"record_every": 7})
    for report in (verify(design, backend="c", record=False), verify(design, backend="c")):
        closed = [c for c in report.checks if c.name.startswith("reaching-closed-form-")]
        assert closed and all(c.passed and c.limit == design.verify.reaching_slack + 6
                              for c in closed), str(report)
    original = petal.law.derive.derive
    monkeypatch.setattr(petal.law.derive, "derive", lambda d: original(
        d.with_gains(delta=[0.8 * x for x in d.gains.delta])))
    slow = verify(small_design(simulation={"record_every": 7}), backend="c", record=False)
    assert any(c.name.startswith("reaching-closed-form-") for c in slow.failed()), str(slow)
