"""A sweep's folder: what it is (``sweep.json``), what is done (``batches/``), the table
(``runs.parquet``).

Every finished batch is written to ``batches/runs-<first>-<last>-<count>.parquet`` at once and
atomically (unique temp file, then ``os.replace``), so a killed sweep loses at most the batches
in flight. When every run is done the batches are merged into ``runs.parquet`` (sorted by run,
one row per run) and removed. ``sweep.json`` holds the design's source, the sweep spec, N and
the Petal version; a sweep resumes in a folder only when they match.

What a resume keeps is checked, not believed: every table file carries the sha256 of its
content and of the sweep's identity (:func:`table_digest`, in its Parquet metadata), its
columns must be the sweep's (types included), its runs distinct, inside 0..N−1 and the ones
its file name says, and the merged table exactly runs 0..N−1. A damaged, edited or foreign file
is one :class:`DesignError` naming it (exit 2), never a traceback, never a row taken as done.

Columns, in order: ``run``, ``seed``, the varied design keys (sorted), the plant errors
``plant.<parameter>[j]`` (robot j, 0-based), ``initial.min_distance``, ``passed``, the figures
(sorted by name, float, NaN for None) and ``check:<name>`` (sorted, bool; null where a run did
not report the check).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import stat
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from .._escape import one_line
from .._io import atomic_write_bytes, atomic_write_text
from .._version import __version__
from ..design.sweep import SweepSpec
from ..errors import DesignError
from .integrity import (
    DIGEST_KEY,
    FORMAT,
    check_manifest,
    damaged,
    open_own_file,
    pyarrow_modules,
    read_regular,
    runs_problem,
    schema_problem,
    table_digest,
)
from .worker import RunRecord

MANIFEST = "sweep.json"
LOCK = ".lock"
TABLE = "runs.parquet"
BATCHES = "batches"
COMPACT_EVERY = 400       # batch files merged into one while sweeping (fewer, larger files)
_PART = re.compile(r"^runs-(\d+)-(\d+)-(\d+)\.parquet$")


def manifest_for(design, spec: SweepSpec, runs: int) -> dict:
    """The ``sweep.json`` content of a sweep of ``design`` over ``runs`` runs."""
    return _json_data({"format": FORMAT, "petal": __version__, "design": str(design.name),
                       "runs": runs, "spec": spec.to_source(), "source": design.source})


def identity(manifest: dict) -> dict:
    """What must match for two sweeps to share a folder: Petal's version, N, the seed, what
    varies and the design (its ``[sweep]`` section aside: ``require`` and ``batch`` change no
    row, and N is compared as given)."""
    source = {k: v for k, v in manifest["source"].items() if k != "sweep"}
    spec = manifest["spec"]
    return {"petal": manifest["petal"], "runs": manifest["runs"], "seed": spec["seed"],
            "vary": spec["vary"], "design": source}


def identity_digest(manifest: dict) -> str:
    """sha256 of :func:`identity`: what every table file of the sweep is tied to."""
    return hashlib.sha256(json.dumps(identity(manifest), sort_keys=True).encode()).hexdigest()


def check_same_sweep(stored: dict, wanted: dict, directory: Path) -> None:
    """Refuse (DesignError) to mix two different sweeps in one folder."""
    check_manifest(stored, directory / MANIFEST)
    difference = _first_difference(identity(stored), identity(wanted))
    if difference is not None:
        key, there, here = difference
        raise DesignError(f"{directory}: holds a different sweep ({key}: {there} there, {here} "
                          "here); use another --out folder")


class SweepStore:
    """The files of one sweep folder (created on first use)."""

    def __init__(self, directory: str | Path):
        self.directory = Path(directory)
        self.batches = self.directory / BATCHES
        self.table_path = self.directory / TABLE
        self.manifest_path = self.directory / MANIFEST
        self._lock = None
        self._written: list[Path] = []
        self._identity = ""
        self._runs = 0
        self._inputs: tuple[tuple[str, Any], ...] = ()

    def read_manifest(self) -> dict | None:
        """The folder's ``sweep.json`` (None without one), checked for shape."""
        if not os.path.lexists(self.manifest_path):
            return None
        try:
            data = json.loads(read_regular(self.manifest_path, 1 << 26).decode("utf-8"))
        except (ValueError, RecursionError) as exc:
            raise DesignError(f"{self.manifest_path}: unreadable ({one_line(str(exc))})") from None
        return check_manifest(data, self.manifest_path)

    def open(self, manifest: dict, *, resume: bool,
             inputs: Sequence[tuple[str, Any]] = ()) -> None:
        """Take the folder for this sweep: create it and its manifest (a new folder or an empty
        one: Petal never writes over files it did not write), or check that the manifest there
        is this sweep's (``resume``); lock it against a second sweep meanwhile. ``inputs`` are
        the (name, pyarrow type) of the table's input columns (:func:`input_columns`), which
        every table file read back must have."""
        if self.directory.exists() and not self.directory.is_dir():
            raise DesignError(f"{self.directory}: exists and is not a folder")
        fresh = not os.path.lexists(self.manifest_path)
        if fresh and self.directory.is_dir() and any(p.name != LOCK
                                                       for p in self.directory.iterdir()):
            raise DesignError(f"{self.directory}: folder is not empty and is not a sweep folder "
                              f"(no {MANIFEST}); use another --out folder")
        self.directory.mkdir(parents=True, exist_ok=True)
        self._take_lock()
        try:
            self._check_or_create(manifest, resume)
        except BaseException:
            self.close()
            raise
        self._identity, self._runs = identity_digest(manifest), manifest["runs"]
        self._inputs = tuple(inputs)

    def _check_or_create(self, manifest: dict, resume: bool) -> None:
        stored = self.read_manifest()
        if stored is None:
            self._batches_folder()
            atomic_write_text(self.manifest_path, json.dumps(manifest, indent=2) + "\n")
            return
        if not resume:
            raise DesignError(f"{self.directory}: already holds a sweep; resume it or use "
                              "another --out folder")
        check_same_sweep(stored, manifest, self.directory)
        self._batches_folder()
        if stored != manifest:   # same sweep, new [sweep] require/batch: keep the latest
            atomic_write_text(self.manifest_path, json.dumps(manifest, indent=2) + "\n")

    def _batches_folder(self) -> None:
        """``batches/``, a real folder of this user (not a link to one elsewhere)."""
        try:
            os.mkdir(self.batches)
        except FileExistsError:
            st = os.lstat(self.batches)
            if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
                raise DesignError(f"{self.batches}: not a folder of yours (a symbolic link?); "
                                  "use another --out folder") from None

    def lock_identity(self) -> tuple[int, int, int] | None:
        """(fd, st_dev, st_ino) of the held lock, for forked workers to close their copy (so
        the lock dies with this process, not with its last worker)."""
        if self._lock is None:
            return None
        st = os.fstat(self._lock.fileno())
        return self._lock.fileno(), st.st_dev, st.st_ino

    def close(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def _take_lock(self) -> None:
        try:
            import fcntl
        except ImportError:       # no advisory locks on this platform
            return
        # a link planted as DIR/.lock is not followed, its target not created
        fd = open_own_file(self.directory / LOCK, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC,
                           " (the sweep's lock); remove it or use another --out folder")
        handle = os.fdopen(fd, "r+")  # held while sweeping
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            raise DesignError(f"{self.directory}: another sweep is writing to this "
                              "folder") from None
        self._lock = handle

    def parts(self) -> list[Path]:
        if not self.batches.is_dir():
            return []
        return sorted(p for p in self.batches.iterdir() if _PART.match(p.name))

    def done_runs(self) -> set[int]:
        """Run indices already on disk (the merged table and the batch files), each file
        checked (:meth:`read`)."""
        done: set[int] = set()
        for table in self._tables():
            done.update(table["run"].to_pylist())
        return done

    def _tables(self) -> list:
        """The checked tables of the folder: ``runs.parquet`` (if there) and every batch."""
        tables = [self.read(self.table_path)] if os.path.lexists(self.table_path) else []
        return tables + [self.read(p) for p in self.parts()]

    def read(self, path: Path):
        """The table in ``path`` after checking it is this sweep's, whole and unedited (module
        docstring); a DesignError naming the file otherwise."""
        pa, pq, _ = pyarrow_modules()
        try:
            table = pq.read_table(pa.BufferReader(read_regular(path)))
        except DesignError:
            raise
        except (OSError, ValueError, pa.lib.ArrowException) as exc:
            raise DesignError(damaged(path, f"not a readable Parquet table: "
                                             f"{one_line(str(exc))[:200]}")) from None
        metadata = table.schema.metadata or {}
        recorded = metadata.get(DIGEST_KEY, b"").decode("ascii", "replace")
        problem = schema_problem(table, self._inputs)
        if problem is None and recorded != table_digest(table, self._identity):
            problem = ("its content is not what this sweep wrote (edited, or from another "
                       "sweep: its digest does not match)")
        if problem is None:
            match = _PART.match(path.name)
            problem = runs_problem(table["run"].to_numpy(), self._runs,
                                   tuple(int(g) for g in match.groups()) if match else None)
        if problem is not None:
            raise DesignError(damaged(path, problem))
        return table.replace_schema_metadata(None)

    def write_batch(self, records: Sequence[RunRecord]) -> Path:
        """One finished batch, atomically; every :data:`COMPACT_EVERY` batches the ones this
        session wrote are merged into one file (a crash in between leaves duplicate rows,
        which :func:`canonical` drops)."""
        path = self._write_part(records_to_table(records))
        self._written.append(path)
        if len(self._written) >= COMPACT_EVERY:
            _, pq, _ = pyarrow_modules()
            parts, self._written = self._written, []
            merged = self._write_part(canonical(self.read(p) for p in parts))
            for part in parts:
                if part != merged:
                    part.unlink(missing_ok=True)
        return path

    def _write_part(self, table) -> Path:
        runs = table["run"].to_numpy()
        path = self.batches / (f"runs-{runs.min():07d}-{runs.max():07d}-{len(runs):05d}"
                               ".parquet")
        self.write_table(path, table)
        return path

    def write_table(self, path: Path, table) -> None:
        """``table`` into ``path`` atomically, with its digest in the Parquet metadata."""
        pa, pq, _ = pyarrow_modules()
        digest = table_digest(table, self._identity).encode("ascii")
        sink = pa.BufferOutputStream()
        pq.write_table(table.replace_schema_metadata({DIGEST_KEY: digest}), sink)
        atomic_write_bytes(path, sink.getvalue().to_pybytes())

    def merge(self):
        """Merge the batch files into ``runs.parquet`` (sorted by run, one row per run), remove
        them, and return the table; a DesignError when the runs on disk are not exactly
        0..N−1."""
        parts = self.parts()
        tables = self._tables()
        table = canonical(tables) if tables else None
        runs = table["run"].to_numpy() if table is not None else []
        if len(runs) != self._runs:
            where = self.table_path if not parts else self.batches
            held = set(runs.tolist()) if len(runs) else set()
            missing = next(i for i in range(self._runs) if i not in held)
            raise DesignError(damaged(where, f"run {missing} is missing from the "
                                              f"{len(runs)} of {self._runs} runs there"))
        if not parts and len(tables) == 1:
            return table
        self.write_table(self.table_path, table)
        for path in parts:
            path.unlink(missing_ok=True)
        return table


def input_columns(columns: dict[str, Any]) -> list[tuple[str, Any]]:
    """(name, pyarrow type) of the input columns of a run's ``columns``
    (:meth:`petal.sweeps.sampling.RunInputs.columns`): every run of a sweep has these."""
    pa, _, _ = pyarrow_modules()
    return [(key, pa.int64() if key in ("run", "seed") else
             pa.float64() if key.startswith(("plant.", "initial.")) else pa.array([value]).type)
            for key, value in columns.items()]


def records_to_table(records: Sequence[RunRecord]):
    """A pyarrow Table from run records, columns in the module docstring's order."""
    pa, _, _ = pyarrow_modules()
    records = sorted(records, key=lambda r: r.columns["run"])
    figures = sorted({k for r in records for k in r.figures})
    checks = sorted({k for r in records for k in r.checks})
    arrays: dict[str, Any] = {}
    for key, kind in input_columns(records[0].columns):
        values = [r.columns[key] for r in records]
        arrays[key] = pa.array(values, type=kind)
    arrays["passed"] = pa.array([r.passed for r in records], type=pa.bool_())
    for key in figures:
        arrays[key] = pa.array([r.figures.get(key, math.nan) for r in records], pa.float64())
    for key in checks:
        arrays[f"check:{key}"] = pa.array([r.checks.get(key) for r in records], pa.bool_())
    return pa.table(arrays)


def canonical(tables: Iterable):
    """Concatenate batch tables into the sweep table: rows sorted by run (first copy of a run
    kept), columns in the canonical order, absent figures NaN."""
    pa, _, pc = pyarrow_modules()
    import numpy as np

    table = pa.concat_tables(list(tables), promote_options="default")
    runs = table["run"].to_numpy()
    order = np.argsort(runs, kind="stable")
    _, first = np.unique(runs[order], return_index=True)
    table = table.take(pa.array(order[first]))
    names = table.column_names
    fixed = names[:names.index("passed") + 1] if "passed" in names else names
    figures = sorted(n for n in names if n not in fixed and not n.startswith("check:"))
    checks = sorted(n for n in names if n.startswith("check:"))
    table = table.select(fixed + figures + checks)
    for name in figures:
        column = table[name]
        if column.null_count:
            index = table.column_names.index(name)
            table = table.set_column(index, name, pc.fill_null(column, math.nan))
    return table.combine_chunks()


def _json_data(value: Any) -> Any:
    """Design data as plain JSON (TOML dates as text), as stored in ``sweep.json``."""
    return json.loads(json.dumps(value, sort_keys=True, default=str))


def _first_difference(a: Any, b: Any, prefix: str = "") -> tuple[str, str, str] | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            where = f"{prefix}.{key}" if prefix else key
            if key not in a or key not in b:
                return where, ("unset" if key not in a else json.dumps(a[key])), (
                    "unset" if key not in b else json.dumps(b[key]))
            found = _first_difference(a[key], b[key], where)
            if found:
                return found
        return None
    if a != b:
        return prefix, json.dumps(a), json.dumps(b)
    return None
