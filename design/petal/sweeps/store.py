"""A sweep's folder: what it is (``sweep.json``), what is done (``batches/``), the table
(``runs.parquet``).

Every finished batch is written to ``batches/runs-<first>-<last>-<count>.parquet`` at once and
atomically (unique temp file, then ``os.replace``), so a killed sweep loses at most the batches
in flight. When every run is done the batches are merged into ``runs.parquet`` (sorted by run,
one row per run) and removed. ``sweep.json`` holds the design's source, the sweep spec, N and
the Petal version; a sweep resumes in a folder only when they match.

Columns, in order: ``run``, ``seed``, the varied design keys (sorted), the plant errors
``plant.<parameter>[j]`` (robot j, 0-based), ``initial.min_distance``, ``passed``, the figures
(sorted by name, float, NaN for None) and ``check:<name>`` (sorted, bool; null where a run did
not report the check).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from .._io import atomic_write_bytes, atomic_write_text
from .._version import __version__
from ..errors import DesignError
from .config import SweepSpec
from .worker import RunRecord

FORMAT = 1
MANIFEST = "sweep.json"
TABLE = "runs.parquet"
BATCHES = "batches"
COMPACT_EVERY = 400       # batch files merged into one while sweeping (fewer, larger files)
_PART = re.compile(r"^runs-(\d+)-(\d+)-(\d+)\.parquet$")


def pyarrow_modules():
    """(pyarrow, pyarrow.parquet, pyarrow.compute), or a DesignError saying what to install."""
    try:
        import pyarrow as pa
        import pyarrow.compute as pc
        import pyarrow.parquet as pq
    except ImportError:
        raise DesignError("petal sweep needs pyarrow: pip install 'petal[sweep]'") from None
    return pa, pq, pc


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


def check_same_sweep(stored: dict, wanted: dict, directory: Path) -> None:
    """Refuse (DesignError) to mix two different sweeps in one folder."""
    if stored.get("format") != FORMAT:
        raise DesignError(f"{directory / MANIFEST}: not a sweep folder of this Petal "
                          f"(format {stored.get('format')!r})")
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

    def read_manifest(self) -> dict | None:
        if not self.manifest_path.exists():
            return None
        try:
            return json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DesignError(f"{self.manifest_path}: unreadable ({exc})") from None

    def open(self, manifest: dict, *, resume: bool) -> None:
        """Take the folder for this sweep: create it and its manifest (a new folder or an empty
        one: Petal never writes over files it did not write), or check that the manifest there
        is this sweep's (``resume``); lock it against a second sweep meanwhile."""
        if self.directory.exists() and not self.directory.is_dir():
            raise DesignError(f"{self.directory}: exists and is not a folder")
        fresh = not self.manifest_path.exists()
        if fresh and self.directory.is_dir() and any(p.name != ".lock"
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

    def _check_or_create(self, manifest: dict, resume: bool) -> None:
        stored = self.read_manifest()
        if stored is None:
            self.batches.mkdir(exist_ok=True)
            atomic_write_text(self.manifest_path, json.dumps(manifest, indent=2) + "\n")
            return
        if not resume:
            raise DesignError(f"{self.directory}: already holds a sweep; resume it or use "
                              "another --out folder")
        check_same_sweep(stored, manifest, self.directory)
        self.batches.mkdir(exist_ok=True)
        if stored != manifest:   # same sweep, new [sweep] require/batch: keep the latest
            atomic_write_text(self.manifest_path, json.dumps(manifest, indent=2) + "\n")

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
        handle = open(self.directory / ".lock", "a")  # held while sweeping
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
        """Run indices already on disk (the merged table and the batch files)."""
        _, pq, _ = pyarrow_modules()
        done: set[int] = set()
        if self.table_path.exists():
            done.update(pq.read_table(self.table_path, columns=["run"])["run"].to_pylist())
        for path in self.parts():
            first, last, count = (int(g) for g in _PART.match(path.name).groups())
            if count == last - first + 1:
                done.update(range(first, last + 1))
            else:
                done.update(pq.read_table(path, columns=["run"])["run"].to_pylist())
        return done

    def write_batch(self, records: Sequence[RunRecord]) -> Path:
        """One finished batch, atomically; every :data:`COMPACT_EVERY` batches the ones this
        session wrote are merged into one file (a crash in between leaves duplicate rows,
        which :func:`canonical` drops)."""
        path = self._write_part(records_to_table(records))
        self._written.append(path)
        if len(self._written) >= COMPACT_EVERY:
            _, pq, _ = pyarrow_modules()
            parts, self._written = self._written, []
            merged = self._write_part(canonical(pq.read_table(p) for p in parts))
            for part in parts:
                if part != merged:
                    part.unlink(missing_ok=True)
        return path

    def _write_part(self, table) -> Path:
        pa, pq, _ = pyarrow_modules()
        runs = table["run"].to_numpy()
        path = self.batches / (f"runs-{runs.min():07d}-{runs.max():07d}-{len(runs):05d}"
                               ".parquet")
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        atomic_write_bytes(path, sink.getvalue().to_pybytes())
        return path

    def merge(self):
        """Merge the batch files into ``runs.parquet`` (sorted by run, one row per run), remove
        them, and return the table."""
        pa, pq, _ = pyarrow_modules()
        parts = self.parts()
        tables = ([pq.read_table(self.table_path)] if self.table_path.exists() else [])
        if not parts and tables:
            return tables[0]
        tables += [pq.read_table(p) for p in parts]
        table = canonical(tables)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        atomic_write_bytes(self.table_path, sink.getvalue().to_pybytes())
        for path in parts:
            path.unlink(missing_ok=True)
        return table


def records_to_table(records: Sequence[RunRecord]):
    """A pyarrow Table from run records, columns in the module docstring's order."""
    pa, _, _ = pyarrow_modules()
    records = sorted(records, key=lambda r: r.columns["run"])
    inputs = list(records[0].columns)
    figures = sorted({k for r in records for k in r.figures})
    checks = sorted({k for r in records for k in r.checks})
    arrays: dict[str, Any] = {}
    for key in inputs:
        values = [r.columns[key] for r in records]
        kind = (pa.int64() if key in ("run", "seed") else
                pa.float64() if key.startswith(("plant.", "initial.")) else None)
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
