"""Issue 25 C and D: a damaged, edited or planted sweep folder is one line naming the file (a
DesignError: exit 2 at the CLI), never a traceback and never a run taken as done; a planted
DIR/.lock link is not followed."""

import json
import os
import shutil

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from petal.errors import DesignError
from petal.sweeps.store import MANIFEST, SweepStore, manifest_for

from .fakes import make_design, reference_spec, tables_equal
from .fakes import sweep_with_fakes as sweep


@pytest.fixture
def complete(tmp_path, reference):
    """A copy of the complete reference sweep (100 runs)."""
    shutil.copytree(reference.directory, tmp_path / "s")
    return tmp_path / "s"


@pytest.fixture
def interrupted(tmp_path):
    """A sweep of 100 runs stopped after its first 50 (two batch files of 25)."""
    from . import fakes

    with pytest.raises(KeyboardInterrupt):
        sweep(tmp_path / "i", run_function=fakes.InterruptAt(50))
    parts = sorted((tmp_path / "i" / "batches").iterdir())
    assert [p.name for p in parts] == ["runs-0000000-0000024-00025.parquet",
                                       "runs-0000025-0000049-00025.parquet"]
    return tmp_path / "i"


def refused(folder, damaged, fragment):
    """The resume is refused naming ``damaged``, which is left where it is."""
    before = damaged.read_bytes() if damaged.is_file() else None
    with pytest.raises(DesignError) as info:
        sweep(folder)
    message = str(info.value)
    assert message.startswith(f"{damaged}: ") and fragment in message, message
    assert "\n" not in message
    if before is not None:
        assert damaged.read_bytes() == before        # never removed or rewritten
    return message


def _rewrite(path, edit):
    """Rewrite a table file as a user's tool would: ``edit(table)``, the metadata kept."""
    table = pq.read_table(path)
    pq.write_table(edit(table).replace_schema_metadata(table.schema.metadata), path)


def _store(folder):
    store = SweepStore(folder)
    store.open(manifest_for(make_design(), reference_spec(), 100), resume=True)
    return store


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "folder", "link", "fifo"])
@pytest.mark.parametrize("which", ["table", "batch"])
def test_an_unreadable_table_file_is_one_line(complete, interrupted, tmp_path, damage, which):
    folder = complete if which == "table" else interrupted
    path = (folder / "runs.parquet" if which == "table" else
            sorted((folder / "batches").iterdir())[1])
    data = path.read_bytes()
    path.unlink()
    if damage == "truncated":
        path.write_bytes(data[:len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(os.urandom(len(data)))
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "folder":
        path.mkdir()
    elif damage == "fifo":
        os.mkfifo(path)
    else:
        (tmp_path / "elsewhere.parquet").write_bytes(data)
        path.symlink_to(tmp_path / "elsewhere.parquet")
    fragment = {"folder": "not a regular file of yours", "fifo": "not a regular file of yours",
                "link": "cannot open (Too many levels of symbolic links"}.get(
        damage, "not a readable Parquet table")
    refused(folder, path, fragment)


@pytest.mark.parametrize("edit, fragment", [
    (lambda t: t.drop_columns(["passed"]), "the column 'passed' is missing"),
    (lambda t: t.set_column(0, "run", pa.array([str(r) for r in t["run"].to_pylist()])),
     "the column 'run' is string, not int64"),
    (lambda t: t.set_column(t.column_names.index("passed"), "passed",
                            pa.array([1] * t.num_rows)), "the column 'passed' is int64"),
    (lambda t: t.set_column(t.column_names.index("min_distance"), "min_distance",
                            pa.array([0.0] * t.num_rows)), "its digest does not match"),
    (lambda t: t.slice(1), "its digest does not match"),                         # a run gone
    (lambda t: pa.concat_tables([t, t.slice(3, 1)]), "its digest does not match"),  # twice
    (lambda t: t.take(pa.array(list(range(t.num_rows))[::-1])), "digest does not match"),
])
def test_an_edited_table_is_refused(complete, interrupted, edit, fragment):
    _rewrite(complete / "runs.parquet", edit)
    refused(complete, complete / "runs.parquet", fragment)
    part = sorted((interrupted / "batches").iterdir())[0]
    _rewrite(part, edit)
    refused(interrupted, part, fragment)


def test_runs_the_digest_holds_are_still_checked(complete, interrupted, reference):
    """Tables written with a valid digest (a bug, or a crash between two files) must still
    hold exactly this sweep's runs, each once."""
    table = reference.table
    store = _store(complete)
    store.write_table(complete / "runs.parquet", table.slice(0, 99))
    store.close()
    again = sweep(complete)                     # the missing run is computed, not assumed
    assert again.computed == 1 and tables_equal(again.table, table)
    batches = interrupted / "batches"
    for name, rows, fragment in [
            ("runs-0000050-0000051-00002.parquet", [50, 50], "holds a run twice"),
            ("runs-0000050-0000052-00003.parquet", [50, 51], "not the ones its file name says"),
            ("runs-0000090-0000100-00002.parquet", [90, 100], "holds run 100, not one of this "
                                                            "sweep's 0..99")]:
        store = _store(interrupted)
        extra = table.take(pa.array([min(r, 99) for r in rows]))
        extra = extra.set_column(0, "run", pa.array(rows, pa.int64()))
        store.write_table(batches / name, extra)
        store.close()
        refused(interrupted, batches / name, fragment)
        (batches / name).unlink()
    assert sweep(interrupted).computed == 50       # what is left is whole: the sweep finishes


def test_a_table_of_another_sweep_is_refused(complete, tmp_path):
    other = sweep(tmp_path / "other", spec=reference_spec(vary={"gains.delta": [1.0, 2.0]}))
    shutil.copy(other.directory / "runs.parquet", complete / "runs.parquet")
    refused(complete, complete / "runs.parquet", "the column 'gains.switching' is missing")
    seeded = sweep(tmp_path / "seeded", spec=type(reference_spec())(
        runs=100, seed=3, vary=reference_spec().vary))
    shutil.copy(seeded.directory / "runs.parquet", complete / "runs.parquet")
    refused(complete, complete / "runs.parquet", "its digest does not match")


@pytest.mark.parametrize("content, fragment", [
    ("[]", "not a sweep manifest (expected a JSON object)"),
    ('{"format": 2}', "not a sweep manifest (petal: expected a string, got None)"),
    ("{not json", "unreadable"),
    ('{"format": 1}', "not a sweep folder of this Petal (format 1)"),
    ("\x00\xff", "unreadable"),
])
def test_a_manifest_of_the_wrong_shape_is_one_line(complete, content, fragment):
    (complete / MANIFEST).write_text(content, encoding="utf-8", errors="surrogateescape")
    refused(complete, complete / MANIFEST, fragment)


@pytest.mark.parametrize("key, value, fragment", [
    ("spec", [], "(spec: expected an object, got []"),
    ("runs", "100", "(runs: expected an integer, got '100'"),
    ("source", None, "(source: expected an object"), ("runs", True, "(runs: expected an int"),
])
def test_a_manifest_with_a_field_of_the_wrong_type_is_one_line(complete, key, value, fragment):
    manifest = json.loads((complete / MANIFEST).read_text())
    manifest[key] = value
    (complete / MANIFEST).write_text(json.dumps(manifest))
    refused(complete, complete / MANIFEST, fragment)


def test_a_manifest_spec_field_of_the_wrong_type_is_one_line(complete):
    manifest = json.loads((complete / MANIFEST).read_text())
    manifest["spec"]["vary"] = []
    (complete / MANIFEST).write_text(json.dumps(manifest))
    refused(complete, complete / MANIFEST, "(spec.vary: expected an object, got [])")


def test_a_complete_folder_still_resumes_to_its_table(complete, reference):
    again = sweep(complete)
    assert again.computed == 0 and tables_equal(again.table, reference.table)


@pytest.mark.parametrize("planted", ["dangling", "existing", "folder", "fifo"])
def test_a_planted_lock_link_is_not_followed(tmp_path, planted):
    victim = tmp_path / "victim"
    out = tmp_path / "out"
    out.mkdir()
    if planted == "existing":
        victim.write_text("precious")
    if planted == "folder":
        (out / ".lock").mkdir()
    elif planted == "fifo":
        os.mkfifo(out / ".lock")
    else:
        (out / ".lock").symlink_to(victim)
    with pytest.raises(DesignError, match=r"/\.lock: (cannot open|not a regular file of yours)"
                                          r".* \(the sweep's lock\); remove it"):
        sweep(out)
    assert victim.read_text() == "precious" if planted == "existing" else not victim.exists()
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_a_planted_batches_link_is_refused(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "runs-0000000-0000024-00025.parquet").write_bytes(b"a file of mine")
    out = tmp_path / "out"
    out.mkdir()
    sweep(out, runs=100)
    shutil.rmtree(out / "batches", ignore_errors=True)
    (out / "batches").symlink_to(elsewhere)
    (out / "runs.parquet").unlink()
    with pytest.raises(DesignError, match="batches: not a folder of yours"):
        sweep(out, runs=100)
    assert (elsewhere / "runs-0000000-0000024-00025.parquet").read_bytes() == b"a file of mine"


def test_a_batch_lost_while_sweeping_is_not_taken_as_done(tmp_path):
    from . import fakes

    def run_and_lose_the_first_batch(design, plant_robots, initial):
        for part in (tmp_path / "s" / "batches").glob("runs-0000000-*.parquet"):
            part.unlink()
        return fakes.fake_run(design, plant_robots, initial)

    with pytest.raises(DesignError, match=r"/batches: run 0 is missing from the 75 of 100 "):
        sweep(tmp_path / "s", run_function=run_and_lose_the_first_batch)
