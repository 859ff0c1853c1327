"""What a sweep folder's files must be for a resume to keep them (:mod:`petal.sweeps.store`):
a ``sweep.json`` of the right shape, and table files that are regular files of the user's,
readable Parquet, with the sweep's columns and types, distinct runs inside 0..N−1 (the ones a
batch file's name says), and the digest of their content and of the sweep's identity that
Petal wrote into their metadata (:func:`table_digest`). Each ``…_problem`` function returns
what is wrong, or None.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .._escape import one_line, short_repr
from .._io import READ_FLAGS
from ..design.sweep import MAX_RUNS
from ..errors import DesignError

FORMAT = 2
"""Version of a sweep folder's layout (2: its tables carry their digest)."""
DIGEST_KEY = b"petal.sweep.sha256"
"""Parquet metadata key of a table file's :func:`table_digest`."""


def pyarrow_modules():
    """(pyarrow, pyarrow.parquet, pyarrow.compute), or a DesignError saying what to install."""
    try:
        import pyarrow as pa
        import pyarrow.compute as pc
        import pyarrow.parquet as pq
    except ImportError:
        raise DesignError("petal sweep needs pyarrow: pip install 'petal[sweep]'") from None
    return pa, pq, pc


def check_manifest(data: Any, path: Path) -> dict:
    """``data`` if it has the shape of a ``sweep.json``, else a DesignError naming ``path``."""
    if not isinstance(data, dict):
        raise DesignError(f"{path}: not a sweep manifest (expected a JSON object)")
    if data.get("format") != FORMAT:
        raise DesignError(f"{path}: not a sweep folder of this Petal "
                          f"(format {short_repr(data.get('format'))})")
    kinds = {str: "a string", int: "an integer", dict: "an object"}
    fields = {"petal": str, "design": str, "runs": int, "spec": dict, "source": dict,
              "spec.runs": int, "spec.seed": int, "spec.batch": int, "spec.vary": dict,
              "spec.require": dict}
    for key, kind in fields.items():
        section, _, name = key.rpartition(".")
        value = (data[section] if section else data).get(name)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise DesignError(f"{path}: not a sweep manifest ({key}: expected {kinds[kind]}, "
                              f"got {short_repr(value)})")
    if not 1 <= data["runs"] <= MAX_RUNS:
        raise DesignError(f"{path}: not a sweep manifest (runs: {data['runs']})")
    return data


def table_digest(table, identity: str) -> str:
    """sha256 of a sweep table's content (names, types, validity and values of its columns,
    in order) and of the sweep's ``identity`` (:func:`petal.sweeps.store.identity_digest`): an
    edited cell, a dropped, added or moved row or a table of another sweep gives another
    digest."""
    pa, _, pc = pyarrow_modules()
    import numpy as np

    h = hashlib.sha256(identity.encode("ascii") + b"\0" + str(table.num_rows).encode())
    for name in table.column_names:
        column = table[name].combine_chunks()
        kind = column.type
        h.update(b"\0" + name.encode("utf-8", "surrogateescape") + b"\0"
                 + str(kind).encode() + b"\0")
        h.update(np.packbits(column.is_null().to_numpy(zero_copy_only=False)).tobytes())
        if pa.types.is_boolean(kind) or pa.types.is_integer(kind) or pa.types.is_floating(kind):
            filled = pc.fill_null(column, False if pa.types.is_boolean(kind) else 0)
            h.update(filled.to_numpy(zero_copy_only=False).tobytes())
        else:
            h.update(json.dumps(column.to_pylist(), default=str).encode())
    return h.hexdigest()


def schema_problem(table, inputs: Sequence[tuple[str, Any]]) -> str | None:
    """What is wrong with a table's columns for a sweep with these input columns (None: they
    are right): the inputs in order with their types, ``passed`` (bool), then float figures
    and bool ``check:`` columns."""
    pa, _, _ = pyarrow_modules()
    names = table.column_names
    if not inputs:      # not known: the columns before "passed", a run column among them
        given = names[:names.index("passed")] if "passed" in names else names
        inputs = [(n, pa.int64() if n == "run" else table.schema.field(n).type) for n in given]
        inputs = inputs if "run" in given else [("run", pa.int64()), *inputs]
    expected = [*(name for name, _ in inputs), "passed"]
    if names[:len(expected)] != expected:
        missing = next((n for n in expected if n not in names), None)
        return (f"the column {missing!r} is missing" if missing else
                f"its columns are not the sweep's ({', '.join(names[:len(expected)])})")
    types = {**dict(inputs), "passed": pa.bool_()}
    for name in names:
        want = types.get(name, pa.bool_() if name.startswith("check:") else pa.float64())
        if not table.schema.field(name).type.equals(want) or (
                name in types and table[name].null_count):
            return (f"the column {name!r} is {table.schema.field(name).type}"
                    f"{' with nulls' if table[name].null_count else ''}, not {want}")
    return None


def runs_problem(runs, n: int, named: tuple[int, int, int] | None) -> str | None:
    """What is wrong with a table's ``run`` column (distinct runs in 0..n−1, and for a batch
    file ``named`` (first, last, count) as its name says)."""
    import numpy as np

    if len(runs) == 0:
        return "it holds no run"
    if runs.min() < 0 or runs.max() >= n:
        return f"it holds run {int(runs.max() if runs.max() >= n else runs.min())}, not one " \
               f"of this sweep's 0..{n - 1}"
    unique = np.unique(runs)
    if len(unique) != len(runs):
        return "it holds a run twice"
    if named is not None and named != (int(runs.min()), int(runs.max()), len(runs)):
        return "its runs are not the ones its file name says"
    return None


def damaged(path: Path, problem: str) -> str:
    return (f"{one_line(str(path))}: {problem}; remove it to compute its runs again (or use "
            "another --out folder)")


def open_own_file(path: Path, flags: int = READ_FLAGS, hint: str = "") -> int:
    """A descriptor of ``path`` opened with ``flags`` (never through a link, never waiting on
    a fifo) that is a regular file of this user's, else a DesignError naming it (``hint``
    appended)."""
    try:
        fd = os.open(path, flags | READ_FLAGS, 0o600)
    except OSError as exc:
        raise DesignError(f"{one_line(str(path))}: cannot open ({exc.strerror}; a symbolic "
                          f"link?){hint}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid():
        os.close(fd)
        raise DesignError(f"{one_line(str(path))}: not a regular file of yours{hint}")
    return fd


def read_regular(path: Path, limit: int = 1 << 34) -> bytes:
    """The bytes of a regular file of this user's (:func:`open_own_file`)."""
    with os.fdopen(open_own_file(path), "rb") as f:
        return f.read(limit)
