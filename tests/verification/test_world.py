"""petal.verification.world: collision on by default, world-frame checks that do not trust Φ_M.

Each seeded fault moves the controller and the Z-frame figures together; only the world-frame
checks (plain means of positions, distances) see it, and `petal verify` exits 1 naming them.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import petal.law.derive
import petal.model.cbt as cbt
from petal.apps.cli import main
from petal.errors import DesignError
from petal.verification import verify

from ..conftest import make_design

# Groups of 2 and 5, far apart, started 1–3 m off their places: nothing comes near a collision.
_ANGLES = 2 * np.pi * np.arange(5) / 5
BASIS = np.array([[-6.0, -1.0], [-6.0, 1.0]]
                 + [[6 + 2 * np.cos(a), 2 * np.sin(a)] for a in _ANGLES])
OFFSETS = np.array([[1.0, -0.5], [-0.5, 1.0], [0.8, 0.6], [-0.7, 0.9], [0.5, -0.8],
                    [-0.9, -0.4], [0.6, 0.7]])
START = BASIS - BASIS.mean(axis=0) + [2.0, -1.5] + 1.5 * OFFSETS
SECTIONS = dict(gains={"epsilon": [0.3, 0.3], "lambda": 2.0, "delta": [4.0, 0.5, 4.0]},
                simulation={"t_final": 8.0, "dt": 1e-3,
                            "initial": {"positions": START.tolist(),
                                        "headings": [0.3 * i for i in range(7)]}})


def two_and_five(**changes):
    return make_design([2, 5], basis=BASIS.tolist(), **{**SECTIONS, **changes})


def failed(report) -> set[str]:
    return {c.name for c in report.failed()}


@pytest.fixture(scope="module")
def nominal():
    return verify(two_and_five())


def test_correct_design_passes_world_checks(nominal):
    assert nominal.passed, str(nominal)
    names = {c.name for c in nominal.checks}
    assert {"collision", "world-centroid-tracking", "world-group-centroids", "world-shape"} <= names
    assert nominal.centroid_tracking_error < 0.05          # issue 15's acceptance figure
    d = nominal.to_dict()
    assert d["centroid_tracking_error"] == nominal.centroid_tracking_error
    assert d["min_distance"] > 0.4 and d["world"]["shape_error"] < 0.05


def unweighted_node_transform(monkeypatch):
    """Seeded fault: a node's centroid is the unweighted mean of its children's centroids."""
    original = cbt.node_transform

    def faulty(node, kind, custom_rows=None):
        t = original(node, kind, custom_rows)
        k = len(t.weights)
        return cbt.NodeTransform(t.kind, np.full(k, 1.0 / k), t.custom_rows)

    monkeypatch.setattr(cbt, "node_transform", faulty)


def test_unweighted_centroid_fails_only_in_the_world_frame(monkeypatch, nominal, tmp_path,
                                                           capsys):
    path = two_and_five().save(tmp_path / "d.toml")
    unweighted_node_transform(monkeypatch)
    report = verify(two_and_five())
    # every Z-frame check still passes: the transform is wrong consistently
    assert failed(report) == {"world-centroid-tracking", "world-group-centroids"}, str(report)
    # ξ̄ weighted by group sizes is 18/7 m right of the unweighted mean of group centroids
    assert report.centroid_tracking_error == pytest.approx(18 / 7, abs=0.01)
    assert main(["verify", str(path), "--quiet"]) == 1
    assert "[FAIL] world-centroid-tracking" in capsys.readouterr().out


def test_time_scaled_ignored_fails(monkeypatch, tmp_path, capsys):
    """Seeded fault: the derivation drops gains.time_scaled (λ_k, δ_k not divided by ε_k)."""
    design = two_and_five(gains={**SECTIONS["gains"], "time_scaled": True})
    path = design.save(tmp_path / "d.toml")
    args = ["verify", str(path), "--quiet"]
    assert main(args) == 0, capsys.readouterr().out        # the correct design passes
    original = petal.law.derive.derive
    monkeypatch.setattr(petal.law.derive, "derive",
                        lambda d: original(d.with_gains(time_scaled=False)))
    assert main(args) == 1
    assert "[FAIL] reaching-closed-form" in capsys.readouterr().out


def test_collision_check_on_by_default(tmp_path):
    """Two robots swapping places through each other: min-distance (default 0) passes,
    collision (radius 0.2 m each) fails; radius per robot through overrides."""
    source = dict(gains={"epsilon": 0.3, "lambda": 2.0, "delta": 2.0},
                  simulation={"t_final": 3.0, "dt": 1e-3,
                              "initial": {"positions": [[1.0, 0.0], [-1.0, 0.0]],
                                          "headings": [0.0, 0.0]}})
    design = make_design([2], basis=[[2.0, 0.0], [-2.0, 0.0]], **source)
    report = verify(design, t_final=1.0)
    checks = {c.name: c for c in report.checks}
    assert checks["collision"].passed and checks["collision"].limit == pytest.approx(0.4)
    crossing = make_design([2], basis=[[-2.0, 0.0], [2.0, 0.0]], **source)
    report = verify(crossing)
    checks = {c.name: c for c in report.checks}
    assert checks["min-distance"].passed and not checks["collision"].passed
    assert not report.passed and checks["collision"].value == pytest.approx(report.min_distance)
    small = make_design([2], basis=[[-2.0, 0.0], [2.0, 0.0]],
                        robot={"radius": 0.2, "overrides": {"2": {"radius": 0.5}}}, **source)
    assert small.robots[1].radius == 0.5 and small.robots[0].radius == 0.2
    limit = {c.name: c for c in verify(small, t_final=0.1).checks}["collision"].limit
    assert limit == pytest.approx(0.7)


@pytest.mark.parametrize("value", [0, -0.1, "big"])
def test_bad_radius_is_a_design_error(value):
    with pytest.raises(DesignError, match="radius"):
        make_design([2], basis=[[1.0, 0.0], [-1.0, 0.0]], robot={"radius": value})


def test_json_keeps_the_pinned_fields(nominal, tmp_path):
    nominal.write_json(tmp_path / "r.json")
    data = json.loads((tmp_path / "r.json").read_text())
    assert {"min_distance", "centroid_tracking_error"} <= set(data)
    assert "collision" in {c["name"] for c in data["checks"]}


def test_the_world_limits_hold_the_sign_laws_band_and_no_more():
    """The allowance is the sign law's quasi-sliding band b_k = K_k dt/2 through Φ_M⁻¹ (linear
    in dt), rounding level for a continuous law, and far below the seeded faults' metres."""
    from petal.verification.world import band_allowance

    design = two_and_five()
    coarse, fine = band_allowance(design, 2e-3), band_allowance(design, 1e-3)
    assert coarse == pytest.approx(2 * fine, rel=1e-12)
    gains = design.level_gains()
    assert fine >= max(g.reaching_rate * 1e-3 / 2 / g.lam for g in gains)
    assert band_allowance(two_and_five(gains={**SECTIONS["gains"], "switching": "sat"}),
                          1e-3) < 1e-9
    assert fine < 0.05


def square_with_potential(**verify_keys):
    """Four robots to a 2 m square whose repulsion (b = 2, c = 4 m²) reaches across it."""
    return make_design([4], basis=[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]],
                       gains={"lambda": 1.0, "delta": 2.0, "epsilon": 0.3},
                       simulation={"t_final": 15.0, "dt": 1e-3,
                                   "initial": {"seed": 1, "box": [8.0, 8.0]}},
                       potential={"b": 2.0, "c": 4.0}, verify=verify_keys)


def test_a_potential_that_holds_the_formation_out_of_shape_fails():
    """Issue 25 item 11: the repulsion holds the square's corners well off their slots; the
    world-shape limit grows with the potential and passes (the team reached the equilibrium
    it defines), potential-shape fails it against 5 % of the 2 m side. A tolerance the
    user sets above the distortion passes it."""
    from petal.verification.world import SQRT2, band_allowance, shape_tolerance

    design = square_with_potential()
    assert shape_tolerance(design) == pytest.approx(0.1)
    report = verify(design)
    checks = {c.name: c for c in report.checks}
    assert checks["world-shape"].passed and checks["world-shape"].value > 1.0
    shape = checks["potential-shape"]
    assert failed(report) == {"potential-shape"}, str(report)
    assert shape.value == pytest.approx(report.world["slot_error"]) and shape.value > 0.5
    assert shape.limit == pytest.approx(0.1 + SQRT2 * band_allowance(design, 1e-3))
    loose = verify(square_with_potential(shape_tolerance=2.0))
    assert loose.passed, str(loose)
    assert {c.name: c for c in loose.checks}["potential-shape"].limit > 2.0


def test_slot_error_is_the_offset_from_the_slots_without_the_centroid():
    from petal.verification.world import slot_error, smallest_slot_distance

    xi = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    assert slot_error(xi + [5.0, -3.0], xi) == pytest.approx(0.0, abs=1e-12)   # translated
    spread = (xi - xi.mean(axis=0)) * 1.1 + xi.mean(axis=0)
    assert slot_error(spread, xi) == pytest.approx(0.1 * np.sqrt(2))           # 10 % larger
    assert smallest_slot_distance(xi) == pytest.approx(2.0)
    assert smallest_slot_distance(xi[:1]) == np.inf
