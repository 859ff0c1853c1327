"""run_sweep with a fake run function: the table, resuming, the verdict, the executors."""

import json
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pyarrow.parquet as pq
import pytest

from petal.errors import DesignError
from petal.sweeps import run_inputs, run_sweep
from petal.verification.verdicts import wilson_interval

from . import fakes
from .fakes import apply_overrides, fake_run, make_design, tables_equal
from .fakes import reference_spec as spec
from .fakes import sweep_with_fakes as sweep


def test_table_columns_and_files(reference):
    t = reference.table
    names = t.column_names
    assert names[:3] == ["run", "seed", "gains.delta"]
    for column in ("run", "seed", "passed", "min_distance", "peak_torque", "settling_time",
                   "check:heading", "check:min_distance", "check:torque", "gains.switching",
                   "plant.mass[0]", "plant.mass[3]", "initial.min_distance"):
        assert column in names
    assert t["run"].to_pylist() == list(range(100))
    assert str(t.schema.field("seed").type) == "int64"
    assert str(t.schema.field("passed").type) == "bool"
    assert t["gains.switching"].to_pylist()[:4] == ["sign", "sat", "tanh", "sign"]
    assert np.isnan(t["settling_time"].to_numpy()).any()      # None figures are NaN
    assert tables_equal(pq.read_table(reference.directory / "runs.parquet"), t)
    summary = json.loads((reference.directory / "summary.json").read_text())
    assert summary["runs"] == 100 and summary["verdict"] == "no requirements"
    assert set(summary) >= {"runs", "passed", "checks", "figures", "require", "verdict"}
    assert (reference.directory / "plots" / "cdf.png").stat().st_size > 1000
    assert (reference.directory / "plots" / "worst.png").stat().st_size > 1000
    assert not list((reference.directory / "batches").iterdir())
    assert reference.exit_code == 0 and reference.computed == 100


def test_rows_are_what_the_run_function_says(reference):
    design = make_design()
    row = {k: v[37] for k, v in reference.table.to_pydict().items()}
    inputs = run_inputs(design, reference.directory, 37)
    outcome = fake_run(apply_overrides(design, inputs.overrides(design)),
                       inputs.plant_robots(design), inputs.initial_state())
    assert row["seed"] == inputs.seed and row["gains.delta"] == dict(inputs.values)["gains.delta"]
    assert row["min_distance"] == outcome.figures["min_distance"]
    assert row["peak_torque"] == outcome.figures["peak_torque"]
    assert row["check:heading"] == outcome.checks["heading"] and row["passed"] == outcome.passed


def test_heading_check_fails_at_its_known_rate(tmp_path):
    r = sweep(tmp_path, spec=spec(runs=1000, vary={}, batch=200))
    c = r.summary["checks"]["heading"]
    lo, hi = c["wilson95"]
    assert (lo, hi) == wilson_interval(c["failed"], 1000)
    assert lo < 0.1 < hi and 0.07 < c["rate"] < 0.13
    assert r.summary["checks"]["torque"]["wilson95"][1] == pytest.approx(0.0038269, abs=1e-6)


def test_interrupted_sweep_resumes_to_the_same_table(tmp_path, reference):
    with pytest.raises(KeyboardInterrupt):
        sweep(tmp_path, run_function=fakes.InterruptAt(37))
    parts = sorted(p.name for p in (tmp_path / "batches").iterdir())
    assert parts == ["runs-0000000-0000024-00025.parquet"]     # the batch in flight is lost
    assert not (tmp_path / "runs.parquet").exists()
    resumed = sweep(tmp_path)
    assert resumed.computed == 75
    assert tables_equal(resumed.table, reference.table)
    assert resumed.summary == reference.summary


def test_a_complete_folder_computes_nothing(reference, capsys):
    def refuse(*args):
        raise AssertionError("ran a run in a complete folder")

    again = run_sweep(make_design(), out=reference.directory, workers=1, spec=spec(),
                      run_function=refuse, override_function=apply_overrides)
    assert again.computed == 0 and tables_equal(again.table, reference.table)
    assert "nothing to do" in capsys.readouterr().err


def test_requirements_set_the_exit_code(tmp_path, reference):
    # same sweep, new requirements: nothing is run again, the verdict is recomputed (in a copy:
    # the shared reference folder's summary must stay the one without requirements)
    k = reference.summary["checks"]["heading"]["failed"]
    _, hi = wilson_interval(k, 100)
    junit = tmp_path / "sweep.xml"
    folder = tmp_path / "reference"
    shutil.copytree(reference.directory, folder)
    loose = sweep(folder, spec=spec(require={"heading": hi + 0.01}), junit=junit)
    assert loose.computed == 0 and loose.exit_code == 0 and loose.summary["verdict"] == "passed"
    strict = sweep(folder, spec=spec(require={"heading": k / 100, "torque": 0.05}), junit=junit)
    assert strict.exit_code == 1 and strict.summary["verdict"] == "failed"
    assert strict.summary["require"]["torque"]["passed"] is True
    suite = ET.parse(junit).getroot()
    assert suite.tag == "testsuite" and suite.get("tests") == "2" and suite.get("failures") == "1"
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert cases["heading"].find("failure") is not None and cases["torque"].find("failure") is None
    assert f"failed in {k} of 100 runs" in cases["heading"].find("failure").text
    with pytest.raises(DesignError, match="sweep.require.collision: no run reported"):
        sweep(folder, spec=spec(require={"collision": 0.1}))


def test_two_workers_give_the_same_table(tmp_path, reference):
    parallel = sweep(tmp_path, workers=2)
    assert tables_equal(parallel.table, reference.table)


def test_bad_arguments(tmp_path):
    for kw, message in (({"runs": 0}, "--runs: expected an integer in 1..1_000_000"),
                        ({"workers": 0}, "--workers: expected an integer ≥ 1"),
                        ({"dask": "no address"}, "--dask: expected 'local' or a scheduler")):
        with pytest.raises(DesignError, match=message):
            sweep(tmp_path / "x", **kw)
    with pytest.raises(DesignError, match=r"sweep.vary.gains.delta: -1.0 is refused: gains.delta"):
        sweep(tmp_path / "y", spec=spec(vary={"gains.delta": {"uniform": [-1.0, 1.0]}}))
    with pytest.raises(DesignError, match="must be picklable"):
        sweep(tmp_path / "z", workers=2, run_function=lambda d, p, i: None)


def test_without_a_sweep_section_only_the_initial_state_varies(tmp_path):
    r = run_sweep(make_design(), runs=30, out=tmp_path, workers=1, quiet=True,
                  run_function=fake_run)
    t = r.table
    assert t.column_names[:4] == ["run", "seed", "initial.min_distance", "passed"]
    assert len(set(t["min_distance"].to_pylist())) == 30


def test_result_helpers(reference):
    failed = reference.failed_runs()
    passed = reference.table["passed"].to_pylist()
    assert failed == [i for i, ok in enumerate(passed) if not ok] and failed
    assert set(reference.failed_runs("heading")) <= set(failed)
    assert len(reference.plot().axes) >= 2 and reference.plot("worst").axes
    with pytest.raises(DesignError):
        reference.failed_runs("nope")


def test_tail_batches_shrink_so_workers_finish_together():
    from petal.sweeps.runner import tail_split

    runs = list(range(3, 1003))
    batches = tail_split(runs, 25, 2)
    assert [r for b in batches for r in b] == runs
    assert max(map(len, batches)) == 25 and len(batches[-1]) == 1
    sizes = [len(b) for b in batches]
    assert sizes == sorted(sizes, reverse=True)
    assert tail_split(runs, 25, 1) == [runs[k:k + 25] for k in range(0, 1000, 25)]


class RecordingBar:
    """A stand-in for tqdm that records its updates."""

    updates: list[int] = []

    def __init__(self, *args, **kwargs):
        RecordingBar.updates = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, count):
        RecordingBar.updates.append(count)

    @staticmethod
    def write(line, file=None):
        pass


@pytest.mark.parametrize("workers", [1, 2])
def test_the_progress_bar_moves_run_by_run_on_one_worker(tmp_path, monkeypatch, workers):
    """Issue 25 (15): one worker's bar moved once per 25-run batch."""
    from petal.sweeps import runner

    monkeypatch.setattr(runner, "_progress_bar_class", lambda: RecordingBar)
    result = sweep(tmp_path / "s", workers=workers)
    assert sum(RecordingBar.updates) == 100 == result.computed
    if workers == 1:
        assert RecordingBar.updates == [1] * 100
    else:
        assert max(RecordingBar.updates) > 1            # a batch at a time from the pool


def test_runs_measured_together_report_progress_every_few_runs(monkeypatch):
    from petal.sweeps.worker import PROGRESS_RUNS, SweepContext

    from .fakes import make_design

    groups = []

    def together(self, indices):
        groups.append(list(indices))
        return [f"record {i}" for i in indices]

    monkeypatch.setattr(SweepContext, "_run_together", together)
    context = SweepContext(make_design(), spec(), lanes=True)
    ticks = []
    records = context.run_many(list(range(20)), ticks.append)
    assert records == [f"record {i}" for i in range(20)]
    assert ticks == [PROGRESS_RUNS, PROGRESS_RUNS, 4] and groups[0] == list(range(8))
    groups.clear()
    context.run_many(list(range(20)))                 # in a pool worker: one group
    assert groups == [list(range(20))]


def test_a_summary_its_table_contradicts_fails_the_sweep(tmp_path, reference, monkeypatch):
    """Seeded fault: the summary's Wilson interval collapses to (0, 0), so every requirement
    passes; the runner re-derives the verdict from the table and fails the sweep."""
    from petal.sweeps import summary as summary_module

    k = reference.summary["checks"]["heading"]["failed"]
    assert k > 0
    folder = tmp_path / "reference"
    shutil.copytree(reference.directory, folder)
    monkeypatch.setattr(summary_module, "wilson_interval", lambda k, n: (0.0, 0.0))
    faulty = sweep(folder, spec=spec(require={"heading": k / 200}))
    assert faulty.summary["require"]["heading"]["passed"] is True   # what the fault says
    assert faulty.exit_code == 1 and faulty.summary["verdict"] == "failed"
    assert any("Wilson" in w for w in faulty.summary["contradictions"])
