"""Simulation against closed forms, and the verification report, exit codes, JUnit."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import petal
from petal.apps.cli import main
from petal.simulation import simulate
from petal.verification import verify
from petal.verification.levels import measure_levels

from ..conftest import make_design

# seed 9: a start that passes every check; seed 3 drove robots 2 and 4 within 7.5 cm of each
# other, which the collision check (robot.radius 0.2 m) now fails
FAST = dict(gains={"epsilon": [0.3, 0.3], "lambda": 2.0, "delta": [2.0, 1.0, 1.0]},
            simulation={"t_final": 6.0, "dt": 1e-3, "initial": {"seed": 9, "box": [12.0, 12.0]}})


@pytest.fixture(scope="module")
def paper_run(paper):
    return simulate(paper, t_final=8.0)


def test_reaching_times_match_closed_form(paper_run):
    run, dt = paper_run, paper_run.dt
    for lv, g in zip(run.design.topology.levels, run.design.level_gains(), strict=True):
        s = run.level(lv.name)["s"]
        K = g.reaching_rate
        for i in range(s.shape[1]):
            closed = abs(s[0, i]) / K                      # ε|s_i(0)|/δ
            # crossing: the sign flips, or RK4 freezes s inside its K·dt band
            crossed = np.nonzero((np.sign(s[:, i]) != np.sign(s[0, i]))
                                 | (np.abs(s[:, i]) <= K * dt))[0]
            assert crossed.size, f"{lv.name}[{i}] never reached"
            assert abs(run.t[crossed[0]] - closed) <= 2 * dt, (lv.name, i)
            # and s_i decreases at exactly K before that
            before = run.t < closed - 2 * dt
            slope = np.polyfit(run.t[before], np.abs(s[before, i]), 1)[0]
            assert slope == pytest.approx(-K, rel=1e-6)


def test_lyapunov_envelope_holds(paper_run):
    import math

    for lv, g in zip(paper_run.design.topology.levels, paper_run.design.level_gains(),
                     strict=True):
        V = paper_run.level(lv.name)["V"]
        t = paper_run.t
        T_star = math.sqrt(2 * V[0]) / g.reaching_rate
        env = np.clip(math.sqrt(V[0]) - g.reaching_rate * t / math.sqrt(2), 0, None) ** 2
        reached = np.nonzero(np.abs(paper_run.level(lv.name)["s"]).max(axis=1)
                             <= g.reaching_rate * paper_run.dt)[0][0]
        assert t[reached] <= T_star
        mask = t < t[reached]
        assert np.all(V[mask] <= env[mask] * (1 + 1e-9) + 1e-12)


def test_constraint_exact_versus_six_state(paper):
    exact = simulate(paper, t_final=1.0)
    six = simulate(paper.replace_source("simulation", state="six-state"), t_final=1.0)
    axle = simulate(paper.replace_source("simulation", state="wheel-axis"), t_final=1.0)
    assert exact.constraint_drift().max() < 1e-12
    assert axle.constraint_drift().max() < 1e-12
    assert six.constraint_drift().max() > 1e-5       # the six-state form drifts where it chatters
    assert np.abs(exact.X[-1] - axle.X[-1]).max() < 1e-3   # same robot, another state


def test_npz_roundtrip(tmp_path, paper):
    run = simulate(paper, t_final=0.05)
    run.save(tmp_path / "r.npz")
    data = np.load(tmp_path / "r.npz")
    assert np.array_equal(data["X"], run.X) and "V_intra" in data


def test_scaled_preset_separates_decay_rates():
    report = verify(petal.load("sarkar-kar-3x3-scaled"), t_final=12.0, backend="c", record=False)
    for r in report.ratios:
        assert r["decay"] == pytest.approx(r["designed"], rel=0.1)
    # and, truthfully, its fast inner level drives robots 2 and 4 within 3.4 mm of each other
    collision = next(c for c in report.checks if c.name == "collision")
    assert not collision.passed and collision.value < 0.01 and not report.passed


def test_fast_design_passes_and_reports(tmp_path):
    design = make_design([3, 3], **FAST)
    report = verify(design)
    assert report.passed, str(report)
    d = report.to_dict()
    assert [lv["name"] for lv in d["levels"]] == ["intra", "inter", "centroid"]
    for lv in d["levels"]:
        assert lv["reaching_time"] <= lv["reaching_bound"]
        assert lv["reaching_error_dt"] <= 3
    report.write_junit(tmp_path / "r.xml")
    suite = ET.parse(tmp_path / "r.xml").getroot()
    cases = suite.findall("testcase")
    assert len(cases) == int(suite.get("tests"))
    # one case per check, then one per requirement and certificate (docs/verdicts.md)
    checks = [c for c in cases if c.get("classname") == f"petal.verify.{report.design}"]
    assert len(checks) == len(report.checks)
    assert len(cases) == len(report.checks) + len(report.requirements) + len(report.certificates)


def test_equal_lambda_levels_settle_together():
    design = make_design([3, 3], **FAST)
    report = verify(design)
    rates = [lv.decay_rate for lv in report.levels]
    assert max(rates) / min(rates) < 1.1          # λ = 2 everywhere: same decay, whatever ε
    assert any("same time scale" in line for line in report.summary)


def _write(tmp_path, design_dict):
    # a minimal TOML writer for the design dicts of these tests
    def value(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = []

    def table(prefix, d):
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
        if prefix:
            lines.append(f"[{prefix}]")
        lines.extend(f"{k} = {value(v)}" for k, v in scalars.items())
        for k, v in d.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}" if prefix else k, v)

    table("", design_dict)
    path = tmp_path / "design.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_exit_codes(tmp_path, capsys):
    design = make_design([3, 3], **FAST)
    ok = _write(tmp_path, design.source)
    assert main(["verify", str(ok), "--quiet", "--json", str(tmp_path / "r.json"),
                 "--junit", str(tmp_path / "r.xml")]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["passed"] is True and report["design"] == "test-design"
    # δ too small for a 30 % mass / 20 % inertia error: the margin check fails, exit 1
    weak = dict(design.source)
    weak["verify"] = {"uncertainty": {"mass": 0.3, "inertia": 0.2}}
    weak["gains"] = {**weak["gains"], "delta": 0.05}
    bad = _write(tmp_path, weak)
    capsys.readouterr()
    assert main(["verify", str(bad), "--quiet", "--json", str(tmp_path / "w.json")]) == 1
    err = capsys.readouterr().err
    assert "uncertain-delta-margin" in err
    failed = [c for c in json.loads((tmp_path / "w.json").read_text())["checks"]
              if not c["passed"]]
    assert any(c["name"].startswith("uncertain-delta-margin") for c in failed)
    # bad input: exit 2, nothing written
    assert main(["verify", str(tmp_path / "missing.toml"), "--json",
                 str(tmp_path / "none.json")]) == 2
    assert main(["verify", str(ok), "--t-final", "-1", "--json", str(tmp_path / "none.json")]) == 2
    assert not (tmp_path / "none.json").exists()


def test_uncertainty_margin_passes_with_enough_delta():
    design = make_design([3, 3], **{**FAST, "verify": {"uncertainty": {"mass": 0.02}}})
    report = verify(design)
    margin = [c for c in report.checks if c.name.startswith("uncertain-delta-margin")]
    assert margin and all(c.passed for c in margin), str(report)


def test_measure_levels_reports_decay(paper_run):
    levels = measure_levels(paper_run, 2.0, 0.01, 3.0)
    assert [lv.name for lv in levels] == ["intra", "inter", "centroid"]
    assert all(lv.decay_rate == pytest.approx(1.0, rel=0.02) for lv in levels if lv.decay_rate)


def test_plots_written(tmp_path, paper):
    from petal.apps.plots import write_all

    run = simulate(paper, t_final=0.5)
    paths = write_all(run, tmp_path)
    assert len(paths) == 4 and all(p.stat().st_size > 10_000 for p in paths)


def test_linearized_loop_eigenvalues(paper):
    from petal.law.analysis import eigen_view, linearized_loop

    rng = np.random.default_rng(0)
    sys_ = linearized_loop(paper, 1.0, rng.uniform(-3, 3, 9), rng.normal(size=9))
    view = eigen_view(paper, sys_)
    phi = paper.gains.boundary_layer
    for lv, g in zip(paper.topology.levels, paper.level_gains(), strict=True):
        assert view["levels"][lv.name]["slowest"] == pytest.approx(g.lam, rel=1e-9)
        assert view["levels"][lv.name]["fastest"] == pytest.approx(g.reaching_rate / phi,
                                                                   rel=1e-9)
    # per-level blocks: every level's slowest mode is −λ = −1, so no spurious gap (the
    # dominant-eigenvector grouping reported 0.005 and 200 here)
    assert [gap["slowest_mode_ratio"] for gap in view["gaps"]] == pytest.approx([1.0, 1.0])


@pytest.mark.slow
@pytest.mark.parametrize("preset", [
    # sarkar-kar-3x3 and its -avoid variant are verified (and asserted) by notebook 01;
    # without its potential two robots pass 13.6 mm apart (0.4 m needed): the preset has one
    "petal-flower"])
def test_presets_pass_nominal(preset):
    # measured while it integrates: the recorded report's figures (test_measured.py), which
    # are casadi's (test_claims.py::test_backends_give_the_same_report_figures)
    report = verify(petal.load(preset), backend="c", record=False)
    assert report.passed, str(report)
    for lv in report.levels:
        assert lv.reaching_time <= lv.reaching_bound          # T*
        assert lv.reaching_error_dt <= 3                        # closed form, a few dt
    if report.potential is None:   # a potential moves the sliding-phase equilibrium
        assert any("only reaching is separated" in line for line in report.summary)


def test_reports_name_the_petal_version_and_the_design_hash(tmp_path, capsys):
    """Issue 25 item 15: the JSON, the JUnit file and the text name the Petal that verified and
    the sha256 of the design's canonical source, the hash the generated C carries."""
    from petal.codegen import CodegenOptions, generate

    design = make_design([3, 3], **FAST)
    path = _write(tmp_path, design.source)
    assert main(["verify", str(path), "--quiet", "--t-final", "0.5", "--json",
                 str(tmp_path / "r.json"), "--junit", str(tmp_path / "r.xml")]) in (0, 1)
    digest = petal.load(str(path)).fingerprint()
    assert len(digest) == 64 and digest == design.fingerprint()
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["petal_version"] == petal.__version__ and report["design_sha256"] == digest
    props = {p.get("name"): p.get("value")
             for p in ET.parse(tmp_path / "r.xml").getroot().iter("property")}
    assert props == {"petal.version": petal.__version__, "petal.design_sha256": digest}
    assert f"petal {petal.__version__}, design sha256 {digest}" in capsys.readouterr().out
    readme = generate(design, CodegenOptions()).folder()["README.md"].decode()
    assert digest in readme
