"""Dask and a killed process pool give the same table as the local executor."""

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from petal.design.sweep import parse_sweep
from petal.errors import DesignError
from petal.sweeps import executors, run_sweep

from .fakes import apply_overrides, fake_run, is_design_key, make_design, tables_equal

ROOT = Path(__file__).resolve().parents[2]
VARY = {"gains.delta": {"uniform": [0.5, 1.5]}, "plant.inertia": {"uniform": [-0.1, 0.1]}}


def spec(runs=60):
    return parse_sweep({"runs": runs, "seed": 5, "batch": 10, "vary": VARY},
                       make_design().source, is_design_key)


def sweep(out, **kw):
    return run_sweep(make_design(), out=out, quiet=True, spec=kw.pop("spec", spec()),
                     run_function=kw.pop("run_function", fake_run),
                     override_function=apply_overrides, **kw)


# A LocalCluster against the local executor: tests/sweeps/test_real_sweep.py (real runs).


def test_missing_dask_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(DesignError, match=r"^--dask needs dask.distributed: pip install "
                                          r"'petal\[dask\]'$"):
        sweep(tmp_path, workers=1, dask="local")


def test_missing_pyarrow_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    with pytest.raises(DesignError, match=r"pip install 'petal\[sweep\]'"):
        sweep(tmp_path, workers=1)


SCRIPT = textwrap.dedent("""
    import sys, time
    from petal.design.sweep import parse_sweep
    from petal.sweeps import run_sweep
    from tests.sweeps import fakes
    from tests.sweeps.test_executors import spec

    run_sweep(fakes.make_design(), out=sys.argv[1], workers=2, quiet=True, spec=spec(),
              run_function=fakes.slow_run, override_function=fakes.apply_overrides)
""")


def test_a_killed_process_pool_sweep_resumes_to_the_same_table(tmp_path):
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, str(out)], cwd=ROOT, env=env,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if (out / "batches").is_dir() and any((out / "batches").glob("runs-*.parquet")):
                break
            if proc.poll() is not None:
                pytest.fail(f"the sweep ended early (exit {proc.returncode})")
            time.sleep(0.02)
        else:
            pytest.fail("no batch was written in 30 s")
        os.kill(proc.pid, signal.SIGKILL)        # the sweep, mid-batch: its workers may live on
        proc.wait()
        written = len(list((out / "batches").glob("runs-*.parquet")))
        assert 1 <= written < 6 and not (out / "runs.parquet").exists()
        resumed = sweep(out, workers=2)          # the lock died with the sweep
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # orphaned workers, if any
    assert resumed.computed == 60 - 10 * written
    assert tables_equal(resumed.table, sweep(tmp_path / "whole", workers=1).table)


def test_an_existing_dask_scheduler_gives_the_same_table(tmp_path, monkeypatch):
    distributed = pytest.importorskip("dask.distributed")
    import logging

    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                                  dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        remote = sweep(tmp_path / "remote", dask=cluster.scheduler_address)
    assert tables_equal(remote.table, sweep(tmp_path / "local", workers=1).table)
    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT", "1s")
    with pytest.raises(DesignError, match="--dask tcp://127.0.0.1:9: cannot reach"):
        sweep(tmp_path / "nowhere", dask="tcp://127.0.0.1:9")


@pytest.mark.parametrize("how", ["once", "always"])
def test_a_killed_worker_is_one_line_and_its_batch_runs_again(tmp_path, monkeypatch, capsys,
                                                              how):
    """Issue 25 E: SIGKILL of one pool worker was a BrokenProcessPool traceback, exit 1."""
    from .fakes import KILL_FLAG, killing_run

    flag = tmp_path / "kill"
    flag.write_text(how)
    monkeypatch.setenv(KILL_FLAG, str(flag))
    if how == "once":
        result = sweep(tmp_path / "s", workers=2, run_function=killing_run)
        assert not flag.exists() and result.computed == 60
        assert tables_equal(result.table, sweep(tmp_path / "whole", workers=1).table)
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("petal sweep: a worker process died")
        assert "running runs" in lines[0] and "again" in lines[0]
        return
    from petal.errors import WorkerError

    with pytest.raises(WorkerError, match=r"^sweep: a worker process died each of the 3 times "
                                          r"runs \d+\.\.\d+ were started"):
        sweep(tmp_path / "s", workers=2, run_function=killing_run)
    assert capsys.readouterr().err.count("a worker process died") == 2     # two retries
    flag.unlink()
    resumed = sweep(tmp_path / "s", workers=2, run_function=killing_run)
    assert tables_equal(resumed.table, sweep(tmp_path / "whole", workers=1).table)


@pytest.mark.parametrize("hidden, named", [("tqdm", "tqdm"), ("pyarrow.compute", "pyarrow"),
                                           ("pyarrow.parquet", "pyarrow")])
def test_a_partial_sweep_extra_is_one_line_before_any_work(tmp_path, monkeypatch, capsys,
                                                           hidden, named):
    """Issue 25 (2): pyarrow without tqdm was a traceback mid-run."""
    from petal.apps.cli import main

    calls = []

    def counting_run(design, plant_robots, initial):
        calls.append(1)
        return fake_run(design, plant_robots, initial)

    monkeypatch.setitem(sys.modules, hidden, None)
    with pytest.raises(DesignError, match=rf"^petal sweep needs {named}.*: pip install "
                                          r"'petal\[sweep\]'$"):
        sweep(tmp_path / "s", workers=1, run_function=counting_run)
    assert calls == [] and not (tmp_path / "s").exists()
    assert main(["sweep", "sarkar-kar-3x3", "--runs", "2", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'petal[sweep]'" in err
    assert not (tmp_path / "c").exists()
