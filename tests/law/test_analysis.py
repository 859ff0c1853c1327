"""python-control interoperability (petal.law.analysis) and the notebook-facing API."""

from __future__ import annotations

import tomllib

import control
import numpy as np
import pytest

import petal
from petal.design import from_dict, new_design
from petal.law import analysis
from petal.simulation import initial_state


def test_nonlinear_io_system_agrees_with_petal_simulator(paper):
    """Issue 7: control.input_output_response on the NonlinearIOSystem against Petal's RK4,
    1 s of the 3×3 preset with sat switching, to 1e-6."""
    sat = paper.with_gains(switching="sat")
    sys_ = analysis.closed_loop_system(sat)
    assert isinstance(sys_, control.NonlinearIOSystem)
    assert sys_.ninputs == 18 and sys_.noutputs == 36
    T = np.linspace(0, 1, 101)
    resp = control.input_output_response(sys_, T, 0, initial_state(sat),
                                         solve_ivp_method="RK45",
                                         solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-10})
    run = petal.simulate(sat, t_final=1.0, record_every=100)
    assert np.allclose(run.t, T)
    assert np.abs(resp.outputs[:18].T - run.X).max() <= 1e-6
    assert np.abs(resp.outputs[18:].T - run.U).max() <= 1e-4 * np.abs(run.U).max()
    assert np.abs(resp.states[:, -1] - run.x_final).max() <= 1e-6


def test_disturbance_input_moves_the_response(paper):
    sat = paper.with_gains(switching="sat")
    sys_ = analysis.closed_loop_system(sat)
    T = np.linspace(0, 0.2, 21)
    x0 = initial_state(sat)
    calm = control.input_output_response(sys_, T, 0, x0)
    pushed = control.input_output_response(sys_, T, np.ones((18, len(T))), x0)
    assert np.abs(calm.outputs[:18, -1] - pushed.outputs[:18, -1]).max() > 1e-4


@pytest.mark.parametrize("groups", [[3, 3, 3], [[2, 3], [3, 2]]])
def test_level_systems_have_the_designed_poles(groups):
    """Each component of level k: poles −λ_k and −K_k/φ (exact cancellation, no coupling)."""
    design = petal.new_design("t", groups, np.random.default_rng(0).normal(size=(
        sum(np.ravel(groups)), 2)) * 8, gains={"lambda": 2.0, "epsilon": 0.2,
                                            "switching": "sat", "boundary_layer": 0.1})
    n = design.n_robots
    rng = np.random.default_rng(1)
    lin = analysis.linearized_loop(design, 0.7, rng.uniform(-3, 3, n), rng.normal(size=n))
    assert analysis.level_coupling(design, lin) < 1e-9
    systems = analysis.level_systems(design, lin)
    assert list(systems) == [lv.name for lv in design.topology.levels]
    for g in design.level_gains():
        poles = np.sort(systems[g.name].poles().real)
        expected = sorted([-g.lam, -g.reaching_rate / 0.1])
        assert poles.min() == pytest.approx(expected[0], rel=1e-8)
        assert poles.max() == pytest.approx(expected[1], rel=1e-8)
        assert systems[g.name].nstates == 4 * next(
            lv.size for lv in design.topology.levels if lv.name == g.name)


def test_new_design_is_validated_like_a_file():
    with pytest.raises(petal.DesignError, match="formation.basis"):
        new_design("x", [3, 3], np.zeros((5, 2)))
    with pytest.raises(petal.DesignError, match="gains.epsilon"):
        new_design("x", [3, 3], np.arange(12.0).reshape(6, 2), gains={"epsilon": 2.0})


@pytest.mark.parametrize("preset", petal.preset_names())
def test_to_toml_round_trips(preset):
    design = petal.load(preset)
    again = from_dict(tomllib.loads(design.to_toml()))
    assert again.fingerprint() == design.fingerprint()


def test_save_and_load(tmp_path):
    design = new_design("three-level", [[3, 3], [4, 4]],
                        np.random.default_rng(2).normal(size=(14, 2)) * 10, ("t", 0),
                        gains={"epsilon": [0.2, 0.2, 0.2]}, robot={"overrides": {"3": {
                            "mass": 5.0}}}, potential={"b": 2.0, "c": 1.0, "cutoff": 3.0})
    path = design.save(tmp_path / "d.toml")
    loaded = petal.load(path)
    assert loaded.fingerprint() == design.fingerprint()
    assert loaded.robots[2].mass == 5.0 and loaded.potential.cutoff == 3.0


def test_rich_reprs(paper):
    html = paper._repr_html_()
    assert "<table>" in html and "intra" in html and "K = δ/ε" in html
    assert "9 robots" in repr(paper)
    report = petal.verify(paper.replace_source("simulation", t_final=0.5, dt=1e-3))
    assert "<table>" in report._repr_html_()
    assert "petal verify" in str(report)
    assert repr(report).startswith("<Report 'sarkar-kar-3x3': ") and len(repr(report)) < 400


def test_plots_return_figures(paper):
    import matplotlib.figure

    from petal.apps import plots

    run = petal.simulate(paper, t_final=0.2, dt=1e-3)
    for fn in (plots.trajectories, plots.shape_errors, plots.lyapunov, plots.torques):
        assert isinstance(fn(run), matplotlib.figure.Figure)
    assert isinstance(plots.compare_runs({"a": run, "b": run}, 1.0), matplotlib.figure.Figure)


# --- issue 25 G: the eigen view from the loop's sparse Jacobian, never the dense product ---

def _eigen_cases():
    from tests.conftest import make_design as design

    return {
        "paper": lambda: petal.load("sarkar-kar-3x3"),
        "avoid": lambda: petal.load("sarkar-kar-3x3-avoid"),
        "robust": lambda: design([3, 2], potential={"b": 3.0, "c": 2.0, "mode": "robust"}),
        "scaled-three-levels": lambda: design([[2, 2], [3]], gains={
            "time_scaled": True, "epsilon": [0.3, 0.3, 0.3]}),
        "tanh-cbf": lambda: petal.load("head-on").with_gains(switching="tanh"),
    }


@pytest.mark.parametrize("name", sorted(_eigen_cases()))
def test_level_eigen_view_equals_the_dense_loops_blocks(name):
    """Two roads: verify's per-block view (Z-frame law, sparse Jacobian) against the blocks of
    the dense linearised loop through the plant (python-control's view), at random headings."""
    from petal.law.analysis import eigen_view, level_eigen_view, loop_matrix

    design = _eigen_cases()[name]()
    rng = np.random.default_rng(1)
    n = design.n_robots
    dense = eigen_view(design, loop_matrix(design, 1.3, rng.uniform(-3, 3, n),
                                           rng.normal(size=n)))
    sparse = level_eigen_view(design, 1.3)
    assert sparse["note"] is None
    for level, figures in dense["levels"].items():
        mine = sparse["levels"][level]
        assert mine["slowest"] == pytest.approx(figures["slowest"], rel=1e-8)
        assert mine["fastest"] == pytest.approx(figures["fastest"], rel=1e-8)
        assert np.allclose(mine["eigenvalues"], figures["eigenvalues"], rtol=1e-7, atol=1e-7)
    assert sparse["coupling"] == pytest.approx(dense["coupling"], abs=1e-9)


def test_the_eigen_view_of_a_large_team_is_sparse_and_the_filter_unbuilt():
    """50 robots with the barrier filter (the issue's 857 s): the loop's Jacobian holds O(n)
    entries (each component its own 2-state loop), every level shows −λ and −K/φ, and neither
    the eigen view nor the compiled backend's needs build the CasADi reference filter."""
    from petal.design.summary import text_summary
    from petal.law.analysis import level_eigen_view, loop_jacobian

    groups = [10] * 5
    basis = [[30.0 * k + 5 * np.cos(a), 5 * np.sin(a)] for k in range(5)
             for a in 2 * np.pi * np.arange(10) / 10]
    design = new_design("cbf-50", groups, basis, safety={"method": "cbf"})
    A = loop_jacobian(design, 1.0)
    assert A.shape == (200, 200) and A.nnz <= 3 * 100
    view = level_eigen_view(design, 1.0)
    phi = design.gains.boundary_layer
    for g in design.level_gains():
        assert view["levels"][g.name]["slowest"] == pytest.approx(g.lam)
        assert view["levels"][g.name]["fastest"] == pytest.approx(g.reaching_rate / phi)
    assert view["coupling"] == 0.0
    assert "operation count not computed for a [safety] design" in text_summary(design)
    assert "_laws" not in design.symbolic.__dict__            # no CasADi filtered controller
    assert "filter" not in design.symbolic.safety.__dict__


def test_above_the_bound_a_coupled_eigen_view_is_skipped_and_said(monkeypatch):
    import petal.law.analysis as analysis

    design = petal.load("sarkar-kar-3x3-avoid")
    monkeypatch.setattr(analysis, "EIGEN_MAX_COUPLED_ROBOTS", 8)
    view = analysis.level_eigen_view(design, 1.0)
    assert "not computed: the potential couples all 9 robots" in view["note"]
    assert all(v["slowest"] is None for v in view["levels"].values())
