"""The symbolic certificate (ṡ_k = −K_k sw(s_k) under the nominal model, simplified to zero)
and the interval certificate of reaching (K_k − sup|Δ_k| ≥ η over declared boxes)."""

from __future__ import annotations

import dataclasses

import pytest

import petal
from petal.certificates.interval import body_mismatch, interval_certificates
from petal.certificates.symbolic import robot_residual, symbolic_certificates
from petal.errors import DesignError

BOX = {"turn_rate": [-2.0, 2.0], "speed": [-3.0, 3.0], "acceleration": 10.0, "margin": 0.05}


@pytest.mark.parametrize("name", petal.preset_names())
def test_symbolic_certificate_is_proved_for_every_preset(name):
    design = petal.load(name)
    entries = symbolic_certificates(design)
    assert [e["name"] for e in entries] == [f"symbolic-{lv.name}"
                                            for lv in design.topology.levels if lv.size]
    for e in entries:
        assert e["verdict"] == "proved", e
        assert any("controller's model" in a for a in e["assumptions"])


def test_a_seeded_model_mismatch_falsifies_it_with_the_residual(paper):
    plant = tuple(dataclasses.replace(r, mass=r.mass * 1.02) for r in paper.robots)
    entries = symbolic_certificates(paper, plant)
    assert all(e["verdict"] == "falsified" for e in entries)
    residual = entries[0]["residual"]
    assert "p̈_x − a_x" in residual and "= 0;" not in residual.split("p̈_y")[0]
    assert "m" in residual and "51" in residual          # the 2 % as 51/50
    value = float(entries[0]["witness"].split(" at ")[0])
    assert value != 0.0
    assert robot_residual().zero   # the nominal model's residual is zero


def test_the_robust_potential_mode_proves_its_own_identity():
    """Robust mode leaves dF_pot/dt out of the law: the certificate proves ṡ = −K sw(s) −
    dF_pot/dt there, and the exact mode's identity would be falsified with that residual."""
    from petal.certificates.symbolic import _level_residual

    design = petal.load("crossing-groups").replace_source("potential", mode="robust")
    entries = symbolic_certificates(design)
    assert all(e["verdict"] == "proved" for e in entries)
    assert all("dF_pot/dt" in e["claim"] for e in entries)
    gains = design.level_gains()[0]
    exact_claim = _level_residual(2, gains, "sign", 0.05, True, True, 0.0)
    assert exact_claim.zero
    # the law without the rate, judged by the exact identity: the residual is −dF_pot/dt
    import casadi as ca
    import sympy as sp

    from petal.certificates.arithmetic import evaluate, sympy_ops
    from petal.law.sliding_mode import sliding_mode_level

    e, edot, zdd, F, sigma = (ca.SX.sym(n) for n in ("e", "edot", "zdd", "F", "sigma"))
    s_k, g_k = sliding_mode_level(e, edot, zdd, gains, "sign", 0.05, F, 0.0,
                                  switching_value=sigma)
    law = ca.Function("law", [e, edot, zdd, F, sigma], [s_k, g_k])
    t = sp.Symbol("t")
    ef, Ff, zd, sg = sp.Function("e")(t), sp.Function("F")(t), sp.Symbol("zdd"), sp.Symbol("s")
    ops, constant = sympy_ops()
    (s_sym,), (g_sym,) = evaluate(law, [[ef], [ef.diff(t)], [zd], [Ff], [sg]], ops, constant)
    rate = s_sym.diff(t).subs(ef.diff(t, 2), g_sym - zd)
    residual = sp.simplify(rate + sp.Rational(gains.reaching_rate) * sg)
    assert residual == -Ff.diff(t)


def _with_box(design, **box):
    source = dict(design.source)
    source["certificate"] = {**BOX, **box}
    return design.rebuild(source)


def test_interval_certificate_proves_two_percent_and_fails_thirty(paper):
    proved = interval_certificates(_with_box(paper, mass=0.02, inertia=0.02))
    assert [e["verdict"] for e in proved] == ["proved"] * 3
    centroid = proved[-1]
    assert centroid["margin"] >= BOX["margin"] and centroid["margin"] < centroid["reaching_rate"]
    assert centroid["delta_bound"] > 0 and centroid["boxes"] >= 1
    assert any("±2 %" in a for a in centroid["assumptions"])
    failed = interval_certificates(_with_box(paper, mass=0.3, inertia=0.3))
    worst = failed[-1]
    assert worst["verdict"] == "untested" and "counterexample candidate" in worst["note"]
    box = worst["failing_box"]
    assert 2.8 <= box["mass"][0] < box["mass"][1] <= 5.2
    assert 0.35 <= box["inertia"][0] < box["inertia"][1] <= 0.65


def test_the_mismatch_turns_with_the_robot(paper):
    assert body_mismatch(paper.robots[0]).equivariant


def test_a_zero_margin_does_not_close_and_the_box_is_checked(paper):
    with pytest.raises(DesignError, match="certificate.margin"):
        _with_box(paper, margin=0.0)
    with pytest.raises(DesignError, match="certificate.speed"):
        _with_box(paper, speed=[3.0, -3.0])
    source = dict(paper.source)
    source["certificate"] = {"speed": [0.0, 1.0], "acceleration": 1.0}
    with pytest.raises(DesignError, match="certificate.turn_rate: missing"):
        paper.rebuild(source)
    assert [e["verdict"] for e in interval_certificates(paper)] == ["untested"] * 3
