"""Statistics of a finished sweep: failure rates with their 95 % Wilson intervals, quantiles of
the figures, and the verdict against ``[sweep] require``.

A check that failed in k of N runs has the failure rate p̂ = k/N and the 95 % Wilson score
interval::

    (p̂ + z²/2N ± z √(p̂(1 − p̂)/N + z²/4N²)) / (1 + z²/N),    z = 1.96

With k = 0 the upper end is z²/(N + z²) ≈ 3.84/N: 1,000 clean runs bound the rate below 0.4 %.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import DesignError
from ..verification.verdicts import wilson_interval

QUANTILES = {"min": 0.0, "p05": 5.0, "p50": 50.0, "p95": 95.0, "max": 100.0}


def summarize(table, require: dict[str, float], *, design: str = "") -> dict[str, Any]:
    """``summary.json`` of a complete sweep table (see :mod:`petal.sweeps.store` for its
    columns).

    Raises
    ------
    DesignError
        When ``require`` names a check that no run reported.
    """
    runs = table.num_rows
    passed = table["passed"].to_numpy(zero_copy_only=False)
    checks: dict[str, dict[str, Any]] = {}
    for name in table.column_names:
        if not name.startswith("check:"):
            continue
        column = table[name]
        reported = runs - column.null_count
        ok = np.array([v for v in column.to_pylist() if v is not None], dtype=bool)
        failed = int((~ok).sum())
        lo, hi = wilson_interval(failed, reported)
        values = column.to_pylist()
        first = next((k for k, v in enumerate(values) if v is False), None)
        checks[name.removeprefix("check:")] = {
            "failed": failed, "runs": reported, "rate": failed / reported if reported else None,
            "wilson95": [lo, hi],
            # docs/verdicts.md: tested over the runs, or falsified by the first failing run
            "verdict": ("untested" if not reported else "falsified" if failed else "tested"),
            "first_failed_run": None if first is None else int(
                table["run"][first].as_py())}
    figures = {name: quantiles(table[name].to_numpy(zero_copy_only=False))
               for name in figure_columns(table)}
    verdicts: dict[str, dict[str, Any]] = {}
    for name, limit in require.items():
        if name not in checks:
            known = ", ".join(checks) or "none"
            raise DesignError(f"sweep.require.{name}: no run reported this check "
                              f"(checks reported: {known})")
        upper = checks[name]["wilson95"][1]
        verdicts[name] = {"limit": limit, "upper95": upper, "passed": upper <= limit}
    if not require:
        verdict = "no requirements"
    else:
        verdict = "passed" if all(v["passed"] for v in verdicts.values()) else "failed"
    return {"design": design, "runs": runs, "passed": int(passed.sum()), "checks": checks,
            "figures": figures, "require": verdicts, "verdict": verdict}


def exit_code(summary: dict[str, Any]) -> int:
    """1 when a required check's upper Wilson bound exceeds its limit, else 0."""
    return 1 if summary["verdict"] == "failed" else 0


def figure_columns(table) -> list[str]:
    """The figure columns of a sweep table (floats after ``passed``, before the checks)."""
    names = table.column_names
    start = names.index("passed") + 1
    return [n for n in names[start:] if not n.startswith("check:")]


def quantiles(values: np.ndarray) -> dict[str, Any]:
    """min, p05, p50, p95, max over the finite values (None when there are none), and how many
    runs had a finite value."""
    finite = values[np.isfinite(values.astype(float))].astype(float)
    out: dict[str, Any] = {"finite": int(finite.size)}
    for key, q in QUANTILES.items():
        out[key] = float(np.percentile(finite, q)) if finite.size else None
    return out


def rederive(summary: dict[str, Any], table, require: dict[str, float],
             z: float = 1.96) -> list[str]:
    """The contradictions between ``summary`` (what :func:`summarize` made) and its table,
    each re-derived by a road of its own: the failures counted from the check columns, the
    Wilson interval from its centre-and-half-width form (k + z²/2 ± z √(k(N − k)/N + z²/4)) /
    (N + z²), each requirement's verdict from that upper end, the sweep's verdict from those.
    Empty when the summary says what its table does; the runner fails the sweep otherwise."""
    wrong = []
    for name in table.column_names:
        if not name.startswith("check:"):
            continue
        values = [v for v in table[name].to_pylist() if v is not None]
        runs, failed = len(values), sum(1 for v in values if v is False)
        entry = summary["checks"].get(name.removeprefix("check:"))
        if entry is None or entry["failed"] != failed or entry["runs"] != runs:
            wrong.append(f"{name}: {failed} of {runs} runs failed, the summary says "
                         f"{None if entry is None else (entry['failed'], entry['runs'])}")
            continue
        if runs:
            centre, half = failed + z * z / 2, z * np.sqrt(failed * (runs - failed) / runs
                                                           + z * z / 4)
            upper = min(1.0, (centre + half) / (runs + z * z))
            if abs(upper - entry["wilson95"][1]) > 1e-12:
                wrong.append(f"{name}: the 95 % Wilson upper end is {upper:.6g}, the summary "
                             f"says {entry['wilson95'][1]:.6g}")
    verdicts = []
    for name, limit in require.items():
        entry = summary["checks"].get(name)
        given = summary["require"].get(name, {})
        if entry is None:
            continue
        values = [v for v in table[f"check:{name}"].to_pylist() if v is not None]
        runs, failed = len(values), sum(1 for v in values if v is False)
        upper = 1.0 if not runs else min(1.0, (failed + z * z / 2 + z * np.sqrt(
            failed * (runs - failed) / runs + z * z / 4)) / (runs + z * z))
        ok = upper <= limit + 1e-12
        verdicts.append(ok)
        if given.get("passed") != ok:
            wrong.append(f"require.{name}: upper end {upper:.6g} against {limit:g} "
                         f"{'passes' if ok else 'fails'}, the summary says "
                         f"{given.get('passed')}")
    expected = ("no requirements" if not require else
                "passed" if all(verdicts) else "failed")
    if summary["verdict"] != expected:
        wrong.append(f"verdict: {expected} from the table, the summary says "
                     f"{summary['verdict']}")
    return wrong
