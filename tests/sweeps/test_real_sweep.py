"""Sweeps of a real design verified on the compiled backend: the pinned interface, replay, a
killed sweep, Dask."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from petal.apps.cli import main
from petal.design import from_dict, load
from petal.sweeps import replay_design, run_sweep
from petal.sweeps.measure import outcome_from_report
from petal.verification import verifier, verify

from .fakes import tables_equal
from .real import rows_equal, small_design

ROOT = Path(__file__).resolve().parents[2]
VARY = {"plant.mass": {"uniform": [-0.2, 0.2]}, "plant.inertia": {"uniform": [-0.2, 0.2]},
        "verify.settle_tol": [0.01, 0.02]}


def swept(path: Path, runs=8, batch=4, vary=None, require=None, simulation=None) -> Path:
    """A design file of the small team with a [sweep] section."""
    design = small_design(simulation=simulation)
    source = dict(design.source)
    source["sweep"] = {"runs": runs, "seed": 11, "batch": batch,
                       "vary": VARY if vary is None else vary, "require": require or {}}
    path.write_text(from_dict(source).to_toml())
    return path


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("real")
    design_file = swept(folder / "team.toml")
    result = run_sweep(load(design_file), out=folder / "out", workers=2, quiet=True)
    return design_file, folder / "out", result


def test_pinned_columns_and_summary(sweep_dir):
    _, out, result = sweep_dir
    table = pq.read_table(out / "runs.parquet")
    names = table.column_names
    assert {"run", "seed", "passed", "min_distance", "peak_torque"} <= set(names)
    assert table["run"].to_pylist() == list(range(8))
    seeds = table["seed"].to_pylist()
    assert len(set(seeds)) == 8 and all(isinstance(s, int) for s in seeds)
    assert {"check:reaching-order", "check:min-distance", "check:constraint-drift"} <= set(names)
    assert {"plant.mass[0]", "plant.inertia[3]", "verify.settle_tol"} <= set(names)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 8 and summary["passed"] == sum(table["passed"].to_pylist())
    order = summary["checks"]["reaching-order"]
    failed = table["check:reaching-order"].to_pylist().count(False)
    assert order["failed"] == failed and order["rate"] == failed / 8
    lo, hi = order["wilson95"]
    assert 0 <= lo <= order["rate"] <= hi <= 1
    assert (out / "plots" / "cdf.png").stat().st_size > 0
    assert result.computed == 8


def test_each_row_is_verify_replaying_that_run(sweep_dir, monkeypatch):
    design_file, out, result = sweep_dir
    rows = result.table.to_pylist()
    # what both compute: the rows are measured, and a measured run keeps no records to replay
    monkeypatch.setattr(verifier, "consistency_checks", lambda run: [])
    for i in (0, 5):
        design, robots, initial = replay_design(out, i, load(design_file))
        outcome = outcome_from_report(verify(design, plant_robots=robots, initial=initial))
        assert rows_equal(rows[i], outcome) == [], i


def test_cli_replay_prints_the_row(sweep_dir, tmp_path, capsys):
    design_file, out, result = sweep_dir
    row = result.table.to_pylist()[3]
    code = main(["verify", str(design_file), "--sweep-run", str(out), "3", "--quiet",
                 "--json", str(tmp_path / "r.json")])
    report = json.loads((tmp_path / "r.json").read_text())
    assert code == (0 if row["passed"] else 1)
    assert report["min_distance"] == pytest.approx(row["min_distance"], rel=1e-12)
    assert report["peak_torque"] == pytest.approx(row["peak_torque"], rel=1e-12)
    capsys.readouterr()
    assert main(["verify", str(design_file), "--sweep-run", str(out), "8", "--quiet"]) == 2
    assert "sweep run 8: " in capsys.readouterr().err


def test_rerunning_a_complete_sweep_computes_nothing(sweep_dir, capsys):
    design_file, out, result = sweep_dir
    before = (out / "runs.parquet").stat().st_mtime_ns
    assert main(["sweep", str(design_file), "--out", str(out), "--workers", "1"]) == 0
    captured = capsys.readouterr()
    assert "all 8 runs are done, nothing to do" in captured.err
    assert "(0 computed now)" in captured.out
    assert (out / "runs.parquet").stat().st_mtime_ns == before


def test_require_sets_the_exit_code(tmp_path, capsys):
    strict = swept(tmp_path / "strict.toml", runs=6, vary={}, require={"reaching-order": 0.0},
                   simulation={"t_final": 0.6})      # too short to reach: every run fails
    assert main(["sweep", str(strict), "--out", str(tmp_path / "a"), "--workers", "1",
                 "--quiet", "--junit", str(tmp_path / "j.xml")]) == 1
    assert "EXCEEDED" in capsys.readouterr().out
    assert 'failures="1"' in (tmp_path / "j.xml").read_text()
    lax = swept(tmp_path / "lax.toml", runs=6, vary={}, simulation={"t_final": 0.6})
    assert main(["sweep", str(lax), "--out", str(tmp_path / "b"), "--workers", "1",
                 "--quiet"]) == 0                    # failures are data without require


@pytest.mark.parametrize("args, message", [
    (["--runs", "0"], "--runs: expected an integer in 1..1_000_000"),
    (["--workers", "0"], "--workers: expected an integer ≥ 1"),
    (["--dask", "not an address"], "--dask: expected 'local' or a scheduler address"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, args, message):
    design_file = swept(tmp_path / "t.toml")
    assert main(["sweep", str(design_file), "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_without_a_sweep_section_only_the_start_varies(tmp_path):
    design = small_design()
    result = run_sweep(design, runs=4, out=tmp_path / "o", workers=1, quiet=True)
    inputs = result.table.column_names[:result.table.column_names.index("passed")]
    assert inputs == ["run", "seed", "initial.min_distance"]
    assert len(set(result.table["initial.min_distance"].to_pylist())) == 4


KILLED = """
import sys
from petal.apps.cli import main
sys.exit(main(["sweep", sys.argv[1], "--out", sys.argv[2], "--workers", "1", "--quiet"]))
"""


def test_a_killed_sweep_resumes_to_the_uninterrupted_table(tmp_path):
    design_file = swept(tmp_path / "k.toml", runs=12, batch=2,
                        simulation={"dt": 1e-4, "t_final": 1.0})
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "design"),
                                                        os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", KILLED, str(design_file), str(out)],
                            cwd=ROOT, env=env)
    try:
        deadline = time.monotonic() + 120
        while not any((out / "batches").glob("runs-*.parquet")):
            assert proc.poll() is None, f"the sweep ended early (exit {proc.returncode})"
            assert time.monotonic() < deadline, "no batch was written in 120 s"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    written = len(list((out / "batches").glob("runs-*.parquet")))
    assert 1 <= written < 6 and not (out / "runs.parquet").exists()
    resumed = run_sweep(load(design_file), out=out, workers=1, quiet=True)
    assert resumed.computed == 12 - 2 * written
    whole = run_sweep(load(design_file), out=tmp_path / "whole", workers=1, quiet=True)
    assert tables_equal(resumed.table, whole.table)


def test_a_dask_local_cluster_gives_the_local_table(sweep_dir, tmp_path):
    pytest.importorskip("dask.distributed")
    design_file, _, local = sweep_dir
    on_dask = run_sweep(load(design_file), out=tmp_path / "dask", workers=2, dask="local",
                        quiet=True)
    assert on_dask.computed == 8
    assert tables_equal(on_dask.table, local.table)


def test_runs_on_lanes_give_the_table_of_runs_one_by_one(sweep_dir, tmp_path, monkeypatch):
    """The reference sweep (8 runs, batches of 4: lanes) against the same sweep with lanes
    off: the same table, row for row, and the lanes did run."""
    from petal.simulation import measured
    from petal.sweeps import runner

    design_file, _, on_lanes = sweep_dir
    lane_calls = []
    real = measured._measure_lanes
    monkeypatch.setattr(measured, "_measure_lanes",
                        lambda loop, chunk: lane_calls.append(len(chunk)) or real(loop, chunk))
    again = run_sweep(load(design_file), out=tmp_path / "lanes", workers=1, quiet=True)
    assert lane_calls and max(lane_calls) == 4
    monkeypatch.setattr(runner, "LANES_RUNS", 10 ** 9)
    lane_calls.clear()
    one_by_one = run_sweep(load(design_file), out=tmp_path / "alone", workers=1, quiet=True)
    assert not lane_calls
    assert tables_equal(again.table, on_lanes.table)
    assert tables_equal(one_by_one.table, on_lanes.table)


def test_a_safety_design_sweeps_on_two_workers_to_its_one_worker_table(tmp_path, capsys):
    """Issue 25 (1): a [safety] design's derivation holds CasADi SX symbols, which do not
    pickle; a sweep on several workers crashed before any run (exit 1)."""
    cbf = small_design(safety={"method": "cbf"})
    source = dict(cbf.source)
    source["sweep"] = {"runs": 3, "seed": 4, "batch": 2,
                       "vary": {"plant.mass": {"uniform": [-0.1, 0.1]}}}
    (tmp_path / "cbf.toml").write_text(from_dict(source).to_toml())
    for design in ("head-on", str(tmp_path / "cbf.toml")):
        tables = []
        for workers in ("1", "2"):
            out = tmp_path / f"{Path(design).stem}-{workers}"
            code = main(["sweep", design, "--runs", "2" if design == "head-on" else "3",
                         "--out", str(out), "--workers", workers, "--quiet"])
            assert code == 0, capsys.readouterr().err
            tables.append(pq.read_table(out / "runs.parquet"))
        assert tables[0].num_rows in (2, 3) and "check:barrier" in tables[0].column_names
        assert tables_equal(*tables)


def test_every_preset_pickles_after_its_derivation():
    import pickle

    from petal.design import preset_names

    for name in preset_names():
        design = load(name)
        design.summary()
        assert design.symbolic.P.size_out(0)   # caches the dense SX of P and R
        again = pickle.loads(pickle.dumps(design))
        assert again.controller.size_out(0) == design.controller.size_out(0)


@pytest.mark.parametrize("damage", ["garbage runs.parquet", "sweep.json a list"])
def test_a_damaged_sweep_folder_is_exit_2_with_one_line(sweep_dir, tmp_path, capsys, damage):
    """Issue 25 D at the command line: one line naming the file, exit 2, no traceback."""
    import shutil

    design_file, out, _ = sweep_dir
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    damaged = copy / ("runs.parquet" if damage.startswith("garbage") else "sweep.json")
    damaged.write_bytes(os.urandom(300) if damage.startswith("garbage") else b"[]")
    assert main(["sweep", str(design_file), "--out", str(copy), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"petal: error: {damaged}: ") and err.count("\n") == 1
    assert "Traceback" not in err


def test_set_overrides_are_part_of_the_sweep(tmp_path, capsys):
    """Issue 25 (15): `petal sweep --set`, checked before any run, part of the sweep's
    identity (a resume with other values is refused), replayed with the same --set."""
    design_file = swept(tmp_path / "t.toml", runs=2, vary={})
    out = tmp_path / "o"
    args = ["sweep", str(design_file), "--out", str(out), "--workers", "1", "--quiet"]
    assert main([*args, "--set", "gains.delta=2.0"]) == 0
    assert json.loads((out / "sweep.json").read_text())["source"]["gains"]["delta"] == 2.0
    capsys.readouterr()
    for other in (["--set", "gains.delta=3.0"], []):
        assert main([*args, *other]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "holds a different sweep (design.gains.delta: 2.0 " in err
    assert main([*args, "--set", "gains.delta=2.0"]) == 0
    assert "(0 computed now)" in capsys.readouterr().out
    replay = ["verify", str(design_file), "--sweep-run", str(out), "1", "--quiet"]
    assert main([*replay, "--set", "gains.delta=2.0"]) in (0, 1)
    assert main(replay) == 2 and "holds a different sweep" in capsys.readouterr().err
    fresh = tmp_path / "fresh"
    assert main(["sweep", str(design_file), "--out", str(fresh), "--set", "gains.delat=2",
                 "--quiet"]) == 2
    assert "gains.delat: unknown key" in capsys.readouterr().err and not fresh.exists()


def test_a_requirement_no_run_can_report_is_refused_before_any_run(tmp_path, capsys):
    """Issue 25 H: require names were checked only after the whole sweep ran, and a name
    ending in a newline was accepted."""
    design_file = swept(tmp_path / "t.toml", runs=2, vary={}, require={"colision": 0.1})
    out = tmp_path / "o"
    assert main(["sweep", str(design_file), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == ("petal: error: sweep.require.colision: no run of this design can report "
                   "this check (did you mean 'collision'? the checks are listed in "
                   "docs/verification.md)\n")
    assert not out.exists()
    text = small_design().to_toml()
    for table in ('require = { "collision\\n" = 0.1 }',
                  'vary = { "gains.delta\\n" = [1.0, 2.0] }'):
        (tmp_path / "n.toml").write_text(f"{text}\n[sweep]\n{table}\n")
        assert main(["check", str(tmp_path / "n.toml")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "<U+000A>: not a" in err


def test_a_twist_design_sweeps_inside_its_arena(tmp_path, capsys):
    """A sweep of robotarium-9 (twist commands, walls) varying the surface gain: every run
    starts inside the arena (the sweep's box alone is 40 m) and no run fails `boundary`,
    `collision` or `barrier`."""
    out = tmp_path / "twist"
    code = main(["sweep", "robotarium-9", "--runs", "2", "--out", str(out), "--workers", "1",
                 "--quiet", "--set", 'sweep.vary={"gains.lambda" = [0.4, 0.6]}',
                 "--set", "simulation.t_final=15"])
    assert code == 0, capsys.readouterr().err
    table = pq.read_table(out / "runs.parquet").to_pydict()
    assert len(table["run"]) == 2 and sorted(table["gains.lambda"]) == [0.4, 0.6]
    for name in ("check:boundary", "check:collision", "check:barrier"):
        assert all(table[name]), (name, table[name])
