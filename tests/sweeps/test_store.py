"""The sweep folder: refusing other folders and sweeps, one writer, compaction."""

import pytest

from petal.errors import DesignError
from petal.sweeps import run_sweep
from petal.sweeps.store import SweepStore, manifest_for

from . import fakes
from .fakes import apply_overrides, fake_run, make_design, tables_equal
from .fakes import reference_spec as spec
from .fakes import sweep_with_fakes as sweep


def test_a_folder_of_other_files_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(DesignError, match="folder is not empty and is not a sweep folder"):
        sweep(tmp_path)
    (tmp_path / "file").write_text("x")
    with pytest.raises(DesignError, match="exists and is not a folder"):
        sweep(tmp_path / "file")
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_a_different_sweep_in_the_folder_is_refused(reference):
    with pytest.raises(DesignError, match=r"holds a different sweep \(runs: 100 there, 50 here"):
        sweep(reference.directory, runs=50)
    reseeded = spec()
    reseeded = type(reseeded)(runs=100, seed=1, vary=reseeded.vary)
    with pytest.raises(DesignError, match=r"holds a different sweep \(seed: 9 there, 1 here"):
        sweep(reference.directory, spec=reseeded)
    with pytest.raises(DesignError, match=r"holds a different sweep \(vary.gains.delta"):
        sweep(reference.directory, spec=spec(vary={"gains.delta": [1.0]}))
    other = make_design(source_extra={"gains": {"delta": 2.0}})
    with pytest.raises(DesignError, match=r"\(design.gains.delta: 1.0 there, 2.0 here\)"):
        run_sweep(other, out=reference.directory, workers=1, spec=spec(), run_function=fake_run,
                  override_function=apply_overrides)
    with pytest.raises(DesignError, match="already holds a sweep"):
        sweep(reference.directory, resume=False)


def test_one_sweep_at_a_time_in_a_folder(tmp_path):
    manifest = manifest_for(make_design(), spec(), 100)
    first = SweepStore(tmp_path)
    first.open(manifest, resume=True)
    try:
        with pytest.raises(DesignError, match="another sweep is writing to this folder"):
            SweepStore(tmp_path).open(manifest, resume=True)
    finally:
        first.close()
    second = SweepStore(tmp_path)
    second.open(manifest, resume=True)
    second.close()


def test_compaction_and_another_batch_size_give_the_same_table(tmp_path, monkeypatch,
                                                                reference):
    from petal.sweeps import store

    monkeypatch.setattr(store, "COMPACT_EVERY", 3)
    with pytest.raises(KeyboardInterrupt):
        sweep(tmp_path, spec=spec(batch=10), run_function=fakes.InterruptAt(75))
    parts = sorted(p.name for p in (tmp_path / "batches").iterdir())
    assert parts == ["runs-0000000-0000029-00030.parquet", "runs-0000030-0000059-00030.parquet",
                     "runs-0000060-0000069-00010.parquet"]
    resumed = sweep(tmp_path, spec=spec(batch=10))
    assert resumed.computed == 30 and tables_equal(resumed.table, reference.table)


def test_duplicate_rows_from_a_crash_mid_compaction_are_dropped(tmp_path, reference):
    import shutil

    shutil.copytree(reference.directory, tmp_path / "s")
    table = reference.table
    store = SweepStore(tmp_path / "s")
    (tmp_path / "s" / "runs.parquet").unlink()
    store.open(manifest_for(make_design(), spec(), 100), resume=True)
    store.write_table(store.batches / "runs-0000000-0000059-00060.parquet", table.slice(0, 60))
    store.write_table(store.batches / "runs-0000040-0000099-00060.parquet", table.slice(40, 60))
    store.close()
    again = sweep(tmp_path / "s")
    assert again.computed == 0 and tables_equal(again.table, table)
