"""``petal falsify``: it finds a planted failure within a small budget, its counterexample
replays bit for bit under ``petal verify FILE``, and its exits and output folder follow
Petal's rules."""

from __future__ import annotations

import json

import numpy as np
import pytest

from petal.apps.cli import main
from petal.design import load
from petal.falsification import falsify
from petal.falsification.space import search_space

from ..sweeps.real import small_design


def _write(tmp_path, design, name="d.toml"):
    path = tmp_path / name
    design.save(path)
    return path


def _replay(tmp_path, counterexample) -> dict:
    out = tmp_path / "v.json"
    code = main(["verify", str(counterexample), "--quiet", "--json", str(out)])
    report = json.loads(out.read_text())
    assert code == (0 if report["passed"] else 1)
    return {r["name"]: r["robustness"] for r in report["requirements"]}


def test_a_planted_failure_is_found_and_replays_bit_for_bit(tmp_path, capsys):
    # a close pass: in a 12 m box the robots rarely start within 0.6 m of each other
    design = small_design(requirements={"separation": "always(min_pair_distance >= 0.6)",
                                        "loose": "always(max_speed <= 100)"},
                          sweep={"vary": {"plant.mass": {"uniform": [-0.1, 0.1]}}})
    path = _write(tmp_path, design)
    code = main(["falsify", str(path), "--requirement", "separation", "--budget", "48",
                 "--out", str(tmp_path / "cx"), "--json", str(tmp_path / "f.json"),
                 "--quiet"])
    result = json.loads((tmp_path / "f.json").read_text())
    assert code == 1 and result["verdict"] == "falsified"
    assert result["robustness"] < 0 and result["simulations"] <= 48
    assert 1 <= result["first_counterexample"] <= result["simulations"]
    counterexample = load(result["counterexample"])
    assert counterexample.simulation.initial.seed is None          # an explicit start
    assert dict(counterexample.plant_errors)["mass"]               # and its plant
    replayed = _replay(tmp_path, result["counterexample"])
    assert replayed["separation"] == result["robustness"]          # the same bits
    assert "replay: petal verify" in capsys.readouterr().out


def test_a_sampled_loop_counterexample_replays_through_the_recorded_road(tmp_path):
    design = small_design(simulation={"control_period": 0.01, "dt": 1e-3},
                          requirements={"tight": "always[0.5, 3](error(intra) <= 0.05)"},
                          sweep={"vary": {"simulation.sensing.position_noise":
                                          {"uniform": [0.0, 0.01]}}})
    result = falsify(design, budget=8, seed=3)
    assert result.falsified
    assert result.simulations == 8   # one random-start batch (its minimum is 8)
    path = tmp_path / "cx.toml"
    from petal.design import from_dict
    from petal.falsification.counterexample import counterexample_source

    from_dict(counterexample_source(design, result.best.inputs)).save(path)
    assert _replay(tmp_path, path)["tight"] == result.best.values["tight"]


def test_no_counterexample_within_the_budget_exits_0(tmp_path):
    design = small_design(requirements={"sane": "always(min_pair_distance >= 0)"})
    path = _write(tmp_path, design)
    code = main(["falsify", str(path), "--budget", "8", "--json", str(tmp_path / "f.json"),
                 "--out", str(tmp_path / "cx"), "--quiet"])
    result = json.loads((tmp_path / "f.json").read_text())
    assert code == 0 and result["verdict"] == "tested" and result["counterexample"] is None
    assert result["simulations"] == 8 and result["robustness"] >= 0
    assert not (tmp_path / "cx").exists()


def test_bad_input_is_exit_2_and_nothing_is_overwritten(tmp_path, capsys):
    design = small_design(requirements={"separation": "always(min_pair_distance >= 5)"})
    path = _write(tmp_path, design)
    plain = _write(tmp_path, small_design(), "plain.toml")
    for argv in (["--requirement", "nope", "--budget", "4"], ["--budget", "0"]):
        assert main(["falsify", str(path), *argv, "--quiet"]) == 2
    assert main(["falsify", str(plain), "--budget", "4", "--quiet"]) == 2
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    assert main(["falsify", str(path), "--budget", "8", "--out", str(mine), "--quiet"]) == 2
    assert (mine / "notes.txt").read_text() == "keep" and len(list(mine.iterdir())) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("petal: error:") for line in err) and len(err) == 4


def test_the_search_space_is_the_sweeps_own():
    design = small_design(sweep={"vary": {"gains.boundary_layer": {"uniform": [0.5, 2.0]},
                                          "gains.switching": {"choice": ["sign", "sat"]},
                                          "plant.inertia": {"normal": [0.0, 0.05]}}})
    space = search_space(design)
    n = design.n_robots
    assert space.dimension == 3 * n + 2 + n
    low, high = space.decode(np.zeros(space.dimension)), space.decode(np.ones(space.dimension))
    assert dict(low.values) == {"gains.boundary_layer": 0.5, "gains.switching": "sign"}
    assert dict(high.values) == {"gains.boundary_layer": 2.0, "gains.switching": "sat"}
    assert dict(high.plant_errors)["plant.inertia"] == pytest.approx((0.15,) * n)
    assert np.allclose(low.positions, space.centre - 6.0) and np.all(high.headings < np.pi)


def test_workers_give_the_serial_search():
    design = small_design(requirements={"separation": "always(min_pair_distance >= 0.6)"})
    serial = falsify(design, budget=16, seed=1)
    pooled = falsify(design, budget=16, seed=1, workers=2)
    assert pooled.history == serial.history and pooled.simulations == serial.simulations


def test_set_overrides_the_design_and_bad_values_are_one_line_exit_2(tmp_path, capsys):
    design = small_design(requirements={"separation": "always(min_pair_distance >= 0)"})
    path = _write(tmp_path, design)
    # the override makes the requirement one every run violates: falsified, and the
    # counterexample file keeps the overridden key
    code = main(["falsify", str(path), "--budget", "8", "--quiet", "--out", str(tmp_path / "cx"),
                 "--json", str(tmp_path / "f.json"),
                 "--set", 'requirements.separation="always(min_pair_distance >= 1000)"'])
    result = json.loads((tmp_path / "f.json").read_text())
    assert code == 1 and result["first_counterexample"] == 1
    assert "1000" in load(result["counterexample"]).source["requirements"]["separation"]
    capsys.readouterr()
    for bad in ("gains.lambda=-1", "nokey", "requirements.separation=\"always((\"",
                "requirements.separation=\"always(no_such_signal >= 0)\""):
        out = tmp_path / f"bad{len(bad)}"
        assert main(["falsify", str(path), "--budget", "8", "--quiet", "--out", str(out),
                     "--set", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("petal: error:"), (bad, err)
        assert not out.exists()
