"""Issue 15, items 4, 6, 7, 8: the δ margin along the sliding phase, reaching with a hold margin
under uncertainty, time-scale separation as a check, several seeded starts, and both backends
giving the same report.

Each check is shown failing on a seeded fault, and each correct design passing.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import petal.law.derive
from petal.apps.cli import main
from petal.errors import DesignError
from petal.simulation import simulate
from petal.simulation.initial import default_initial, start_states
from petal.verification import verify
from petal.verification.uncertainty import HOLD_FRACTION, model_mismatch, perturbed_robots

from ..conftest import make_design
from .test_verifier import FAST
from .test_world import SECTIONS, two_and_five


def small(**verify_keys):
    return make_design([3, 3], **{**FAST, "verify": verify_keys})


def checks(report) -> dict:
    return {c.name: c for c in report.checks}


# --- item 4: uncertainty, honestly -------------------------------------------------------------

def test_mismatch_is_the_disturbance_the_surface_feels():
    """Δ of the reaching phase equals ṡ + K sgn(s) measured on the run (components that have
    not reached yet), so the δ margin reads the disturbance in the law ṡ = −K sgn(s) + Δ."""
    design = small(uncertainty={"mass": 0.3, "inertia": 0.3})
    run = simulate(design, plant_robots=perturbed_robots(design), t_final=0.5)
    delta = model_mismatch(run)
    level, gains = design.topology.levels[-1], design.level_gains()[-1]
    s = run.s[:, level.slice()]
    sdot = np.diff(s, axis=0) / np.diff(run.t)[:, None]
    k = np.arange(50, 60)                          # 50 ms in: the centroid is still reaching
    assert np.all(np.abs(s[k]) > 0.1)
    measured = sdot[k] + gains.reaching_rate * np.sign(s[k])
    # to O(dt): Δ takes the interval's headings at its start, where the fast levels chatter
    assert np.allclose(measured, delta[k, level.slice()], atol=0.1)
    assert np.abs(measured).max() > 0.5           # and Δ is not negligible there


def test_nominally_behaving_loop_is_not_failed():
    """±10 % mass and inertia: the transient needs more δ than the design has (K > |Δ| fails
    there), yet the loop reaches as nominal and holds: the sliding-phase margin passes."""
    report = verify(small(uncertainty={"mass": 0.1, "inertia": 0.1}))
    assert report.passed, str(report)
    centroid = report.uncertainty["levels"][-1]
    assert centroid["delta_needed_reaching"] > centroid["delta"]        # transient: K < |Δ|
    assert centroid["delta_needed_sliding"] < 0.5 * centroid["delta"]
    nominal = report.levels[-1].reaching_time                            # the nominal run's
    assert centroid["reaching_time"] == pytest.approx(nominal, rel=0.05)
    margin = checks(report)["uncertain-delta-margin-centroid"]
    assert "sliding phase" in margin.detail and "sufficient" in margin.detail


def test_too_little_delta_for_the_uncertainty_fails_the_margin(tmp_path, capsys):
    """Seeded fault: ±50 % mass and inertia on gains made for the nominal robot."""
    path = small(uncertainty={"mass": 0.5, "inertia": 0.5}).save(tmp_path / "d.toml")
    assert main(["verify", str(path), "--quiet", "--json", str(tmp_path / "r.json")]) == 1
    out = capsys.readouterr().out
    assert "[FAIL] uncertain-delta-margin-centroid" in out
    data = json.loads((tmp_path / "r.json").read_text())
    entry = data["uncertainty"]["levels"][-1]
    assert entry["delta_needed_sliding"] > entry["delta"]
    assert {c["name"] for c in data["checks"] if c["required"] and not c["passed"]} <= {
        "uncertain-delta-margin-centroid", "uncertain-reaching-centroid"}


def test_late_reaching_under_uncertainty_fails(tmp_path, capsys):
    """Seeded fault: a centroid gain that, under ±30 % errors, enters the band at 5.3 s of
    6 s. It reached before t_final (the old check passed) but did not hold the last quarter."""
    design = make_design([3, 3], **{**FAST, "gains": {**FAST["gains"], "delta": [2.0, 1.0, 0.6]},
                                    "verify": {"uncertainty": {"mass": 0.3, "inertia": 0.3}}})
    path = design.save(tmp_path / "d.toml")
    assert main(["verify", str(path), "--quiet", "--json", str(tmp_path / "r.json")]) == 1
    assert "[FAIL] uncertain-reaching-centroid" in capsys.readouterr().out
    report = json.loads((tmp_path / "r.json").read_text())
    late = next(c for c in report["checks"] if c["name"] == "uncertain-reaching-centroid")
    t_final = report["simulation"]["t_final"]
    assert not late["passed"] and late["value"] < t_final      # reached before t_final …
    assert late["limit"] == pytest.approx((1 - HOLD_FRACTION) * t_final)   # … but too late
    # no sliding phase held over the last quarter: the margin is taken over the whole run
    margin = report["uncertainty"]["levels"][-1]
    assert margin["sliding_from"] == 0.0 and "not reached and held" in margin["sliding_window"]
    assert {c["name"] for c in report["checks"] if c["required"] and not c["passed"]} <= {
        "uncertain-reaching-centroid", "uncertain-delta-margin-centroid"}


# --- item 6: time-scale separation -------------------------------------------------------------

def scaled(**verify_keys):
    return two_and_five(gains={**SECTIONS["gains"], "time_scaled": True}, verify=verify_keys)


def test_time_scaled_design_separates_its_decay_rates():
    report = verify(scaled(separation=3.0))
    assert report.passed, str(report)
    sep = report.separation
    assert sep["pairs"] == ["inter/intra", "centroid/inter"]
    assert all(r == pytest.approx(1 / 0.3, rel=0.05) for r in sep["decay"])
    assert sep["min_reaching"] is not None and len(sep["reaching"]) == 2
    check = checks(report)["separation"]
    assert check.value == sep["min_decay"] >= 3.0
    assert "decay-rate ratios" in check.detail and "reaching-time ratios" in check.detail
    assert any("verify.separation = 3" in line for line in report.summary)
    assert report.to_dict()["separation"]["decay"] == sep["decay"]


def test_lambda_not_scaled_fails_separation(monkeypatch, tmp_path, capsys):
    """Seeded fault: the derivation scales δ by 1/ε but not λ (K_k right, every λ_k the same)."""
    path = scaled(separation=3.0).save(tmp_path / "d.toml")
    original = petal.law.derive.derive
    monkeypatch.setattr(petal.law.derive, "derive", lambda d: original(d.with_gains(
        time_scaled=False, delta=[g.delta for g in d.level_gains()])))
    assert main(["verify", str(path), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "[FAIL] separation" in out


def test_equal_lambda_design_claiming_separation_fails_only_that():
    report = verify(two_and_five(verify={"separation": 3.0}))
    assert {c.name for c in report.failed()} == {"separation"}
    assert all(r == pytest.approx(1.0, rel=0.05) for r in report.separation["decay"])


def test_without_the_key_there_is_no_separation_check():
    report = verify(small())
    assert "separation" not in checks(report) and "separation" not in report.to_dict()


# --- item 7: several seeded starts -------------------------------------------------------------

def test_one_start_is_todays_report():
    one, default = verify(small(initial_states=1), t_final=2.0), verify(small(), t_final=2.0)
    a, b = one.to_dict(), default.to_dict()
    a["simulation"].pop("wall_time"), b["simulation"].pop("wall_time")
    # the two sources differ by the key written out, so their hashes do
    assert a.pop("design_sha256") != b.pop("design_sha256")
    assert a == b and "starts" not in a


def test_starts_follow_the_designs_initial_policy():
    design = small(initial_states=3)
    seeds, states = start_states(design, 3)
    assert seeds == [9, 10, 11]
    assert np.array_equal(states[0].positions, design.simulation.initial.positions)
    for seed, state in zip(seeds, states, strict=True):
        again = make_design([3, 3], **{**FAST, "simulation": {
            **FAST["simulation"], "initial": {"seed": seed, "box": [12.0, 12.0]}}})
        assert np.array_equal(state.positions, again.simulation.initial.positions)
        assert np.array_equal(state.headings, again.simulation.initial.headings)
    bare = make_design([3, 3], gains=FAST["gains"])     # no [simulation.initial]
    _, (first, second) = start_states(bare, 2)
    assert np.array_equal(first.positions, default_initial(bare).positions)
    assert not np.array_equal(first.positions, second.positions)


def test_a_start_out_of_order_fails_reaching_order(tmp_path, capsys):
    """Seeds 9, 10, 11 of the same design: 9 and 10 reach in order, 11 does not (its inter
    level starts near its surface and reaches before intra). One start passes; three fail."""
    path = small(initial_states=3).save(tmp_path / "d.toml")
    assert main(["verify", str(path), "--json", str(tmp_path / "r.json")]) == 1
    captured = capsys.readouterr()
    assert "[FAIL] reaching-order" in captured.out
    assert "start 3 of 3 (seed 11)" in captured.err          # a progress line per start
    report = json.loads((tmp_path / "r.json").read_text())
    found = {c["name"]: c for c in report["checks"]}
    order = found["reaching-order"]
    assert not order["passed"] and order["value"] == pytest.approx(2 / 3)
    assert order["limit"] == 1.0 and "seeds 11" in order["detail"]
    assert report["starts"]["in_order"] == pytest.approx(2 / 3)
    per_start = report["starts"]["per_start"]
    assert [e["seed"] for e in per_start] == [9, 10, 11]
    assert [e["reaching_order"] for e in per_start] == [True, True, False]
    assert per_start[0]["passed"]                      # seed 9 alone passes (test_verifier)
    # the worst case of each figure
    assert report["min_distance"] == min(e["min_distance"] for e in per_start)
    assert report["peak_torque"] == max(e["peak_torque"] for e in per_start)
    assert report["centroid_tracking_error"] == max(e["centroid_tracking_error"]
                                                    for e in per_start)
    for lv in report["levels"]:
        assert lv["reaching_time"] == max(e["reaching_times"][lv["name"]] for e in per_start)
    assert found["collision"]["value"] == pytest.approx(report["min_distance"])


@pytest.mark.parametrize("value", [0, 65, 2.5, True, "3"])
def test_bad_initial_states_is_a_design_error(value):
    with pytest.raises(DesignError, match="verify.initial_states"):
        small(initial_states=value)


@pytest.mark.parametrize("value", [0.5, -1, "big", math.inf])
def test_bad_separation_is_a_design_error(value):
    with pytest.raises(DesignError, match="verify.separation"):
        small(separation=value)


def test_explicit_start_has_one_start_only():
    design = two_and_five(verify={"initial_states": 2})
    with pytest.raises(DesignError, match="verify.initial_states"):
        verify(design)


# --- item 8: both backends, the same figures ---------------------------------------------------

def numbers(tree, path=""):
    """Every number of a JSON tree, by its path."""
    if isinstance(tree, dict):
        out = {}
        for k, v in tree.items():
            out.update(numbers(v, f"{path}.{k}"))
        return out
    if isinstance(tree, list):
        out = {}
        for i, v in enumerate(tree):
            out.update(numbers(v, f"{path}[{i}]"))
        return out
    return {path: tree} if isinstance(tree, int | float) and not isinstance(tree, bool) else {}


@pytest.mark.parametrize("period", [0.0, 2e-3])
def test_backends_give_the_same_report_figures(period):
    design = make_design([3, 3], **{
        **FAST, "simulation": {**FAST["simulation"], "t_final": 2.0, "control_period": period},
        "robot": {"max_torque": 30.0},
        "verify": {"uncertainty": {"mass": 0.1}, "separation": 1.0}})
    a, b = (verify(design, backend=backend).to_dict() for backend in ("casadi", "c"))
    figures_a, figures_b = numbers(a), numbers(b)
    assert figures_a.keys() == figures_b.keys() and len(figures_a) > 200
    for key, value in figures_a.items():
        if key == ".simulation.wall_time":
            continue
        assert figures_b[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert [c["passed"] for c in a["checks"]] == [c["passed"] for c in b["checks"]]


# --- the torque each level's law asks for, apart from cancelling the robots' own dynamics ----


def test_a_spinning_robots_torque_is_drift_not_the_centroid_law():
    """Robots started at 300 rad/s: the torque that cancels A Ẋ + C is reported as ``drift``,
    and the level shares plus that share make up the applied torque (U is linear in F)."""
    from petal.design import InitialState
    from petal.verification.metrics import level_torques

    design = small()
    start = default_initial(design)
    spun = InitialState(start.positions, start.headings, np.zeros(6), np.full(6, 300.0))
    run = simulate(design, t_final=0.002, backend="c", initial=spun)
    shares = level_torques(run)
    assert shares["drift"] > 100 * shares["centroid"]
    # U = Σ_k τ_k + τ_drift at every sample, so the peaks bound it; the levels alone do not
    assert float(np.abs(run.U).max()) <= sum(shares.values()) * (1 + 1e-9)
    assert float(np.abs(run.U).max()) > 10 * sum(v for k, v in shares.items() if k != "drift")
    rest = level_torques(simulate(design, t_final=0.002, backend="c", initial=start))
    assert rest["drift"] < shares["drift"] / 100
