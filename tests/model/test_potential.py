"""Collision avoidance (paper §III, docs/errata.md item 3): the repulsion, its sign on the
surface, its exact rate, the verification figures and the crossing preset."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import petal
from petal.apps.cli import main
from petal.errors import DesignError
from petal.model.potential import PotentialSpec, pair_potential, repulsion, repulsion_numpy

from ..conftest import make_design

SPECS = [PotentialSpec(b=10.0, c=2.0, cutoff=None, levels=()),
         PotentialSpec(b=3.0, c=5.0, cutoff=4.0, levels=())]


@pytest.fixture(scope="module")
def crossing():
    return petal.load("crossing-groups")


@pytest.mark.parametrize("spec", SPECS)
def test_repulsion_matches_numpy(spec):
    n = 7
    X = ca.SX.sym("X", 2 * n)
    f = ca.Function("f", [X], [repulsion(X, spec)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = rng.normal(size=(n, 2)) * 2.0
        np.testing.assert_allclose(np.array(f(p.ravel())).ravel(),
                                   repulsion_numpy(p, spec).ravel(), rtol=1e-12, atol=1e-14)


def test_repulsion_is_minus_gradient_of_the_scalar_potential():
    """f_i = −∇_{p_i} Σ_{i<j} U_ij, U_ij = (b c/2) exp(−r²/c) (errata item 3), central FD."""
    spec = SPECS[0]
    rng = np.random.default_rng(4)
    p = rng.normal(size=(5, 2))

    def energy(q):
        d = q[:, None, :] - q[None, :, :]
        return 0.5 * np.sum(pair_potential(np.sum(d * d, axis=-1), spec)
                            * (1 - np.eye(len(q))))

    h, grad = 1e-6, np.zeros_like(p)
    for i in range(5):
        for k in range(2):
            e = np.zeros_like(p)
            e[i, k] = h
            grad[i, k] = (energy(p + e) - energy(p - e)) / (2 * h)
    np.testing.assert_allclose(repulsion_numpy(p, spec), -grad, rtol=1e-7, atol=1e-8)


def test_peak_push():
    spec = SPECS[0]
    push, r = spec.peak_push()
    assert push == pytest.approx(spec.b * math.sqrt(spec.c / 2) * math.exp(-0.5), rel=1e-15)
    grid = np.linspace(0, 10, 200001)
    assert np.max(grid * spec.pair_gain(grid**2, "numpy")) == pytest.approx(push, rel=1e-9)
    cut = SPECS[1]
    push_c, r_c = cut.peak_push()
    grid = np.linspace(0, cut.cutoff, 200001)
    values = grid * cut.pair_gain(grid**2, "numpy")
    assert np.max(values) <= push_c * (1 + 1e-12)
    assert np.max(values) == pytest.approx(push_c, rel=1e-9)
    assert 0 < r_c < cut.cutoff


def test_cutoff_is_smooth_and_vanishes():
    """ψ = (1 − r²/r_c²)³: g, g' and g'' are continuous at r_c, and g = 0 beyond."""
    spec = SPECS[1]
    r2 = ca.SX.sym("r2")
    g = spec.pair_gain(r2)
    dg, ddg = ca.jacobian(g, r2), ca.jacobian(ca.jacobian(g, r2), r2)
    fn = ca.Function("g", [r2], [g, dg, ddg])
    at = spec.cutoff**2
    inside, outside = fn(at * (1 - 1e-7)), fn(at * (1 + 1e-7))
    for a, b in zip(inside, outside, strict=True):
        assert abs(float(a) - float(b)) < 1e-6
    assert all(float(v) == 0.0 for v in fn(at * 1.5))


def _close_pair_configuration(n, rng, spec, far=30.0):
    """Robots spread far apart except robots 0 and 1, placed within √(c/2)·[0.2, 2]."""
    p = np.array([[far * i, far * ((i * 7) % n)] for i in range(n)], dtype=float)
    p += rng.normal(size=p.shape)
    direction = rng.normal(size=2)
    direction /= np.linalg.norm(direction)
    p[1] = p[0] + direction * math.sqrt(spec.c / 2) * rng.uniform(0.2, 2.0)
    return p


@pytest.mark.parametrize("groups", [[3, 3, 3], [[2, 3], [3, 2]]])
def test_sign_on_the_surface_pushes_close_pairs_apart(groups):
    """On s = 0, ė_k = −λ_k e_k + F_pot,k, so Ẋ gains Φ_M⁻¹ F_pot. Its contribution to
    d‖p_i − p_j‖/dt is > 0 for a close pair, and it always lowers the total potential energy
    (Σ f·ṗ ≥ 0). The paper's +F_pot in s would give the opposite sign."""
    design = make_design(groups, potential={"b": 5.0, "c": 2.0})
    n = design.n_robots
    phi_inv = np.kron(design.cbt.inverse_coefficients(), np.eye(2))
    rng = np.random.default_rng(5)
    for _ in range(25):
        p = _close_pair_configuration(n, rng, design.potential)
        Xdot = rng.normal(size=2 * n)
        F_pot = np.array(design.symbolic.surfaces(0.3, p.ravel(), Xdot)[6]).ravel()
        v = (phi_inv @ F_pot).reshape(n, 2)
        d = p[0] - p[1]
        rate = d @ (v[0] - v[1]) / np.linalg.norm(d)
        assert rate > 0
        f = repulsion_numpy(p, design.potential)
        assert np.sum(f * v) >= 0
        np.testing.assert_allclose(v, f, atol=1e-12)   # all levels: Φ_M⁻¹ Φ_M f = f


def test_surface_and_control_carry_the_potential():
    """s_k = λe + ė − F_pot,k exactly, and U with the potential differs from U without."""
    with_pot = make_design([3, 3], potential={"b": 5.0, "c": 2.0})
    without = make_design([3, 3])
    rng = np.random.default_rng(6)
    X, Xdot = rng.normal(size=12) * 2, rng.normal(size=12)
    out = [np.array(v).ravel() for v in with_pot.symbolic.surfaces(0.5, X, Xdot)]
    e, edot, s, F = out[0], out[1], out[2], out[6]
    lam = np.concatenate([[g.lam] * (2 * lv.size) for g, lv in
                          zip(with_pot.level_gains(), with_pot.topology.levels, strict=True)])
    np.testing.assert_allclose(s, lam * e + edot - F, atol=1e-12)
    assert np.abs(F).max() > 1e-3
    args = (0.5, X, Xdot, rng.uniform(-3, 3, 6), rng.normal(size=6))
    assert np.abs(np.array(with_pot.controller(*args))
                  - np.array(without.controller(*args))).max() > 1e-3


def test_levels_selection_masks_the_term():
    design = make_design([3, 3], potential={"b": 5.0, "c": 2.0, "levels": ["intra"]})
    rng = np.random.default_rng(7)
    X = rng.normal(size=12)
    F = np.array(design.symbolic.surfaces(0.0, X, X)[6]).ravel()
    intra, inter = (lv.slice() for lv in design.topology.levels[:2])
    assert np.abs(F[intra]).max() > 0 and np.abs(F[inter]).max() == 0


def test_exact_rate_matches_central_difference_along_a_trajectory(crossing):
    """dF_pot/dt = (∂F_pot/∂X) Ẋ (AD) against a central difference of F_pot along the simulated
    motion, (F(X + hẊ) − F(X − hẊ))/2h, through the crossing; and against the recorded samples."""
    run = petal.simulate(crossing, t_final=3.0, record_every=10)
    f = crossing.symbolic.surfaces
    h, worst, active = 1e-5, 0.0, 0
    for k in range(0, len(run.t), 5):
        X, Xdot = run.X[k], run.Xdot[k]
        exact = run.potential_rate[k]
        plus = np.array(f(run.t[k], X + h * Xdot, Xdot)[6]).ravel()
        minus = np.array(f(run.t[k], X - h * Xdot, Xdot)[6]).ravel()
        fd = (plus - minus) / (2 * h)
        worst = max(worst, float(np.abs(exact - fd).max() / max(1.0, np.abs(exact).max())))
        active += np.abs(exact).max() > 1e-2
    assert active > 10    # the crossing makes the term matter
    assert worst < 1e-6
    # the recorded samples (every 10 dt = 1 ms) agree to O(Δt²)
    step = run.t[1] - run.t[0]
    fd_time = (run.potential[2:] - run.potential[:-2]) / (2 * step)
    scale = max(1.0, np.abs(run.potential_rate).max())
    assert np.abs(fd_time - run.potential_rate[1:-1]).max() / scale < 1e-2


def test_exact_mode_keeps_the_closed_form_reaching():
    """With dF_pot/dt cancelled, ṡ_k = −(δ_k/ε_k) sgn(s_k) as without the potential."""
    design = petal.load("crossing-groups")
    run = petal.simulate(design, t_final=0.05)
    from petal.verification.levels import measure_levels

    intra = measure_levels(run, 2.0, 0.01, 3.0)[0]
    assert intra.reaching_time is not None
    assert intra.reaching_error_dt <= 3.0


def test_robust_mode_drops_the_rate_and_checks_the_margin():
    design = make_design([3, 3], potential={"b": 2.0, "c": 2.0, "mode": "robust",
                                            "margin": 0.5})
    rng = np.random.default_rng(8)
    X, Xdot = rng.normal(size=12), rng.normal(size=12)
    exact = design.replace_source("potential", mode="exact")
    args = (0.2, X, Xdot, rng.uniform(-3, 3, 6), rng.normal(size=6))
    F_r = np.array(design.symbolic.virtual_input(*args)).ravel()
    F_e = np.array(exact.symbolic.virtual_input(*args)).ravel()
    rate = np.array(exact.symbolic.surfaces(0.2, X, Xdot)[7]).ravel()
    np.testing.assert_allclose(F_e - F_r, rate, atol=1e-12)


@pytest.mark.slow
def test_robust_mode_verify_reports_rate_margin():
    design = petal.load("crossing-groups").replace_source("potential", mode="robust")
    design = design.replace_source("simulation", t_final=7.0)
    report = petal.verify(design)
    names = {c.name: c for c in report.checks}
    for lv in ("intra", "inter", "centroid"):
        c = names[f"potential-rate-margin-{lv}"]
        assert c.passed == (c.value >= 0.0)
        assert f"reaching-robust-bound-{lv}" in names


@pytest.mark.parametrize("bad, message", [
    ({"b": -1.0, "c": 2.0}, "potential.b"),
    ({"b": 1.0}, "potential.c: missing"),
    ({"b": 1.0, "c": 2.0, "levels": ["nope"]}, "potential.levels: 'nope'"),
    ({"b": 1.0, "c": 2.0, "mode": "fast"}, "potential.mode"),
    ({"b": 1.0, "c": 2.0, "cutoff": 0}, "potential.cutoff"),
    ({"b": 1.0, "c": 2.0, "radius": 3}, "potential.radius: unknown key"),
])
def test_bad_potential_sections(bad, message):
    with pytest.raises(DesignError, match=message):
        make_design([3, 3], potential=bad)


def test_disabled_potential_is_the_plain_design():
    off = make_design([3, 3], potential={"b": 5.0, "c": 2.0, "enabled": False})
    assert off.potential is None


@pytest.mark.parametrize("preset", ["crossing-groups", "swap-pairs"])
def test_crossing_preset_verify_off_and_on(tmp_path, capsys, preset):
    """The acceptance of issue 6: off, two robots pass within 0.5 m and verify exits 1 on the
    distance; on, the minimum distance is ≥ verify.min_distance and verify passes, stating
    the residual formation error."""
    import json

    off = tmp_path / "off.json"
    assert main(["verify", preset, "--quiet", "--backend", "c", "--set", "potential.enabled=false",
                 "--json", str(off)]) == 1
    report = json.loads(off.read_text())
    failed = [c["name"] for c in report["checks"] if c["required"] and not c["passed"]]
    assert report["min_distance"] < 0.5
    # below 0.4 m the default discs (robot.radius 0.2 m) touch: collision fails as well
    assert failed == ["min-distance"] + (["collision"] if report["min_distance"] < 0.4 else [])
    on = tmp_path / "on.json"
    assert main(["verify", preset, "--quiet", "--backend", "c", "--json", str(on)]) == 0
    report = json.loads(on.read_text())
    design = petal.load(preset)
    assert report["min_distance"] >= design.verify.min_distance >= 1.0
    assert "Residual formation error" in capsys.readouterr().out
    residual = {lv["name"]: lv for lv in report["potential"]["per_level"]}
    # on the surface λ e = F_pot: the residual equals F_pot/λ up to the settling tolerance
    for lv in residual.values():
        assert abs(lv["residual_error"] - lv["potential_over_lambda"]) < 0.01


def test_set_override_errors(capsys):
    assert main(["verify", "crossing-groups", "--set", "potential.bogus=1"]) == 2
    assert "potential.bogus: unknown key" in capsys.readouterr().err
    assert main(["simulate", "crossing-groups", "--set", "noequals"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err


def test_paper_case_with_and_without_the_potential(paper):
    """The paper's Fig. 4 case: the potential raises the closest approach of the 3×3 run
    above verify.min_distance (1 m), which the plain design misses."""
    from petal.verification import min_pair_distance

    avoid = petal.load("sarkar-kar-3x3-avoid")
    assert avoid.verify.min_distance >= 1.0
    plain = petal.simulate(paper, t_final=4.0, record_every=5, backend="c")
    pushed = petal.simulate(avoid, t_final=4.0, record_every=5, backend="c")
    assert min_pair_distance(plain.X)[0] < avoid.verify.min_distance
    assert min_pair_distance(pushed.X)[0] >= avoid.verify.min_distance


@pytest.mark.parametrize("cutoff", [None, 1.5])
def test_a_large_team_is_summed_without_an_n_by_n_array(cutoff):
    """Above BROADCAST_ROBOTS one team's repulsion is summed in blocks of rows, or over the
    pairs within the cut-off; the same f as every pair broadcast at once."""
    from petal.model import potential

    rng = np.random.default_rng(7)
    n = potential.BROADCAST_ROBOTS + 45
    p = rng.uniform(-6, 6, (n, 2))
    spec = PotentialSpec(b=2.0, c=0.8, cutoff=cutoff, levels=())
    every = repulsion_numpy(p[None], spec)[0]     # batched: the all-pairs broadcast
    assert np.abs(every).max() > 0.1
    np.testing.assert_allclose(repulsion_numpy(p, spec), every, rtol=1e-12, atol=1e-14)
