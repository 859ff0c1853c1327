"""Requirements on real runs: the two roads (the record with numpy; the compiled signal
function the measuring loop evaluates per sample) give the same robustness; the report's
shape; built-in checks written as requirements give the checks' verdicts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from petal.apps.cli import main
from petal.errors import DesignError
from petal.requirements.signals import recorded_signals
from petal.requirements.spec import all_signals
from petal.simulation import simulate
from petal.simulation.measured import measure_run
from petal.verification import verify

from ..sweeps.real import perturbed, small_design

EVERY_SIGNAL = {
    "errors": "always[0.5, 3](error(intra) <= 10 and surface(inter) <= 50 and max_error <= 20)",
    "pairs": "always(min_pair_distance >= 0.1 and clearance(1, 3) >= -1 and distance(2, 4) "
             "<= 100)",
    "torques": "always(max_torque <= 0.6) and eventually[0, 1](max_command >= 0.2)",
    "motion": "eventually[0, 2](always[0, 1](speed(2) <= 3 or min_speed >= 0))",
    "tracking": "(formation_error >= 0) until[0, 2] (centroid_tracking_error <= 0.5)",
    "sums": "always[1, 2](2*error(centroid) - error(inter)/4 + 0.1 >= -1)",
}


@pytest.fixture(scope="module")
def design():
    return small_design(robot={"max_torque": 0.6}, requirements=EVERY_SIGNAL,
                        simulation={"record_every": 2})


def test_two_roads_give_the_same_signals_and_robustness(design):
    plant = perturbed(design)
    m = measure_run(design, plant, remembered=False)
    run = simulate(design, backend="c", plant_robots=plant)
    signals = all_signals(design.requirements)
    recorded = recorded_signals(design, run, signals)
    assert m.signals.shape == (len(run.t), len(signals))
    for k, r in enumerate(signals):
        np.testing.assert_allclose(m.signals[:, k], recorded[r.signal], rtol=1e-12,
                                   atol=1e-12, err_msg=str(r.signal))
    measured = verify(design, backend="c", record=False, plant_robots=plant,
                      certificates=False).requirements
    record = verify(design, backend="c", record=True, plant_robots=plant,
                    certificates=False).requirements
    assert [e["name"] for e in measured] == list(EVERY_SIGNAL)
    for a, b in zip(measured, record, strict=True):
        assert a["verdict"] == b["verdict"] and a["unit"] == b["unit"]
        assert a["robustness"] == pytest.approx(b["robustness"], rel=1e-10, abs=1e-12)
    assert {e["name"]: e["unit"] for e in measured}["torques"] == "N m"
    assert {e["name"]: e["unit"] for e in measured}["errors"] == "mixed"


def test_report_shape_and_a_falsified_requirement_fails_verify(tmp_path):
    design = small_design(requirements={"slow": "always(max_speed <= 0.05)",
                                        "never": "eventually[0, 9](error(intra) <= 0)"})
    report = verify(design, backend="c", record=False)
    assert not report.passed
    d = json.loads(json.dumps(report.to_dict()))
    slow, never = d["requirements"]
    assert set(slow) >= {"name", "formula", "verdict", "robustness"}
    assert slow["verdict"] == "falsified" and slow["robustness"] < 0
    assert "petal verify" in slow["replay"]
    assert never["verdict"] == "untested" and never["robustness"] is None
    assert [c["name"] for c in d["certificates"]] == [
        f"{kind}-{lv}" for kind in ("symbolic", "interval") for lv in ("intra", "inter",
                                                                        "centroid")]
    assert all(set(c) >= {"name", "verdict", "assumptions"} for c in d["certificates"])
    assert "Verdicts:" in str(report)


def test_builtin_checks_written_as_requirements_give_their_verdicts():
    """``collision`` is always(min_pair_clearance >= 0), ``min-distance`` always(
    min_pair_distance >= verify.min_distance), ``peak-torque`` always(max_torque <= limit);
    on a design that passes some and fails others, each pair has one verdict and the same
    value."""
    as_requirements = {"collision": "always(min_pair_clearance >= 0)",
                       "min-distance": "always(min_pair_distance >= 2.5)",
                       "peak-torque": "always(max_torque <= 1.5)"}
    verdicts = []
    for start in ({"seed": 1, "box": [12.0, 12.0]}, {"seed": 4, "box": [2.0, 2.0]}):
        design = small_design(simulation={"initial": start},
                              verify={"min_distance": 2.5, "max_torque": 1.5},
                              requirements=as_requirements)
        report = verify(design, backend="c", record=False, certificates=False)
        checks = {c.name: c for c in report.checks}
        for entry in report.requirements:
            check = checks[entry["name"]]
            assert (entry["verdict"] == "tested") == check.passed, entry["name"]
            sign = -1 if entry["name"] == "peak-torque" else 1
            assert entry["robustness"] == pytest.approx(sign * (check.value - check.limit),
                                                        abs=1e-12)
            verdicts.append(check.passed)
    assert True in verdicts and False in verdicts   # both verdicts were compared


def test_requirements_are_validated_against_the_design():
    for bad, message in [({"r": "always(speed(9) <= 1)"}, "robot number"),
                         ({"r": "always(error(outer) <= 1)"}, "level name"),
                         ({"r": "always(warp >= 1)"}, "unknown signal"),
                         ({"r": "always(speed(1) >= error(intra))"}, "different units"),
                         ({"r": "always(min_pair_barrier >= 0)"}, "safety"),
                         ({"r r": "always(max_speed >= 0)"}, "requirement name"),
                         ({"r": 3}, "formula string")]:
        with pytest.raises(DesignError, match=message) as info:
            small_design(requirements=bad)
        assert "requirements." in str(info.value) and "\n" not in str(info.value)


def test_a_bad_formula_is_one_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    design = small_design()
    path.write_text(design.to_toml() + '\n[requirements]\nseparation = '
                    '"always[0, 20](min_pair_distance >= )"\n')
    assert main(["verify", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "requirements.separation" in err[0]
    assert "Traceback" not in err[0] and not (tmp_path / "out").exists()
