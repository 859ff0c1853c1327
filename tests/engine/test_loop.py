"""The closed loop on the engine (petal.engine.loop): the controller sees the sampled loop's
measurements ([simulation.sensing]: the same noise rows, quantum and delay line as Petal's
plant), an unstable run ends as diverged with MuJoCo's words kept (nothing written into the
working folder), and verify, the sweep and the friction envelope run on the engine."""

from __future__ import annotations

import numpy as np

import petal
from petal.codegen.host import build
from petal.engine.loop import simulate_engine
from petal.simulation.sampled import noise_table
from petal.verification import verify
from petal.verification.envelope import envelope

from ..conftest import make_design
from ..sweeps.real import small_design

SENSING = {"position_noise": 0.01, "heading_noise": 0.02, "rate_noise": 0.05, "delay": 2,
           "position_quantum": 0.005, "seed": 4}


def test_the_controller_sees_the_sampled_loops_measurement():
    """Each period's torque is the compiled controller's at the measurement the sampled loop
    would take of the engine's true state: noise row j, positions quantised, d periods late."""
    design = small_design(simulation={"t_final": 0.2, "control_period": 0.004,
                                      "sensing": SENSING})
    run = simulate_engine(design)
    n, m, d, q = design.n_robots, 2, SENSING["delay"], SENSING["position_quantum"]
    assert len(run.U_samples) == 50 and np.array_equal(run.t_samples, 0.004 * np.arange(50))
    noise = noise_table(design.simulation.sensing, n, 50)
    true = np.hstack([run.X, run.Xdot, run.theta, run.thetadot])[:-1:m]   # at every t_j
    measured = true + noise
    measured[:, :2 * n] = np.floor(measured[:, :2 * n] / q + 0.5) * q
    lib = build(design)
    for j, t in enumerate(run.t_samples):
        y = measured[max(j - d, 0)]
        expected = lib.control(t, y[:2 * n], y[2 * n:4 * n], y[4 * n:5 * n], y[5 * n:])
        assert np.array_equal(run.U_samples[j], expected), j
        assert np.array_equal(run.U[j * m], expected) and np.array_equal(run.U[j * m + 1],
                                                                         expected)


def test_an_unstable_engine_run_ends_as_diverged(tmp_path, monkeypatch):
    """The paper's case asks 130× what the floor gives: the wheels spin up without bound and
    MuJoCo finds the state unstable; the run ends there, says so, and writes no log file."""
    monkeypatch.chdir(tmp_path)
    report = verify(petal.load("sarkar-kar-3x3").replace_source("verify", plant="mujoco"),
                    t_final=1.0)
    assert report.diverged_at is not None and 0.1 < report.diverged_at < 1.0
    assert "diverged" in [c.name for c in report.failed()]
    assert any("unstable" in w for w in report.run.meta["engine"]["warnings"])
    assert report.simulation["wheel_slip"]["peak"] > 1.0
    assert list(tmp_path.iterdir()) == []


def gentle_design(**verify):
    """Two pairs near their slots, moving off at 0.3 m/s: verify passes in 4 s on both plants
    at μ = 0.8 (largest traction ratio 0.56); dt = T = 2 ms."""
    basis = [[-1.0, 0.0], [1.0, 0.0], [-1.0, 3.0], [1.0, 3.0]]
    start = np.array(basis) - [0, 1.5] + np.random.default_rng(1).uniform(-0.4, 0.4, (4, 2))
    return make_design([2, 2], basis=basis, trajectory={"centroid": ["0.3*t", "0"]},
                       gains={"epsilon": [0.3, 0.3], "lambda": 2.0, "delta": [0.08, 0.08, 0.15],
                              "switching": "implicit"},
                       simulation={"t_final": 4.0, "dt": 2e-3, "control_period": 2e-3,
                                   "initial": {"positions": start.tolist(), "speeds": [0.3] * 4,
                                               "headings": [0.2, -0.3, 0.1, 0.4]}},
                       verify=verify)


def test_the_friction_envelope_bisects_on_the_engine():
    """Verify on the engine passes at the design's μ = 0.8; the search halves μ until it fails
    and bisects between: the least passing μ, the next one tried below it failing."""
    result = envelope(gentle_design(), rtol=0.25, quantities=("friction",), progress=False)
    assert result.baseline_passed and result.min_friction is not None
    tried = {t.value: t.passed for t in result.trials if t.quantity == "friction"}
    assert tried[result.min_friction]
    below = [mu for mu, ok in tried.items() if mu < result.min_friction]
    assert below and not any(tried[mu] for mu in below)
    assert max(below) * 1.25 >= result.min_friction
    assert result.passed and "min friction μ" in str(result)


def test_a_sweep_runs_on_the_engine(tmp_path):
    import pyarrow.parquet as pq

    from petal.sweeps import run_sweep

    design = gentle_design(plant="mujoco")
    run_sweep(design, runs=2, out=tmp_path / "sweep", workers=1, quiet=True, plots=False)
    rows = pq.read_table(tmp_path / "sweep" / "runs.parquet").to_pylist()
    assert len(rows) == 2 and all(row["check:wheel-slip"] is not None for row in rows)
