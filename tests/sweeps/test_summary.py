"""Failure rates, their 95 % Wilson intervals, figure quantiles and the verdict."""

import math

import numpy as np
import pyarrow as pa
import pytest

from petal.errors import DesignError
from petal.sweeps.summary import exit_code, summarize
from petal.verification.verdicts import wilson_interval


def direct(k, n, z=1.96):
    p = k / n
    c = p + z * z / (2 * n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (c - h) / (1 + z * z / n), (c + h) / (1 + z * z / n)


def test_no_failures_in_1000_runs_bound_the_rate_below_0_4_percent():
    lo, hi = wilson_interval(0, 1000)
    assert lo == 0.0
    assert hi == pytest.approx(0.0038269, abs=1e-7)
    assert hi == pytest.approx(3.8416 / (1000 + 3.8416), rel=1e-12)


@pytest.mark.parametrize("k, n", [(1, 10), (5, 100), (37, 1000), (999, 1000), (500, 1000),
                                  (3, 7)])
def test_matches_the_formula(k, n):
    assert wilson_interval(k, n) == pytest.approx(direct(k, n), rel=1e-12)


def test_edges():
    assert wilson_interval(10, 10)[1] == 1.0
    assert wilson_interval(10, 10)[0] == pytest.approx(direct(10, 10)[0])
    lo, hi = wilson_interval(1, 1000)
    assert 0 < lo < 0.001 < hi
    assert wilson_interval(0, 0) == (0.0, 1.0)


def table(n=200):
    rng = np.random.default_rng(0)
    heading = rng.random(n) > 0.1
    fig = rng.normal(size=n)
    fig[::7] = np.nan
    return pa.table({"run": np.arange(n), "seed": np.arange(n) * 3, "passed": heading,
                     "min_distance": fig, "never": np.full(n, np.nan),
                     "check:heading": heading,
                     "check:sometimes": pa.array([True if i % 2 else None for i in range(n)])})


def test_summary_counts_rates_and_quantiles():
    t = table()
    s = summarize(t, {"heading": 0.5}, design="x")
    k = int((~t["check:heading"].to_numpy(zero_copy_only=False)).sum())
    assert s["runs"] == 200 and s["passed"] == 200 - k
    first = int(np.argmin(t["check:heading"].to_numpy(zero_copy_only=False)))
    assert s["checks"]["heading"] == {"failed": k, "runs": 200, "rate": k / 200,
                                      "wilson95": list(wilson_interval(k, 200)),
                                      "verdict": "falsified", "first_failed_run": first}
    assert s["checks"]["sometimes"]["runs"] == 100 and s["checks"]["sometimes"]["failed"] == 0
    assert s["checks"]["sometimes"]["verdict"] == "tested"   # docs/verdicts.md
    values = t["min_distance"].to_numpy()
    finite = values[np.isfinite(values)]
    q = s["figures"]["min_distance"]
    assert q["finite"] == finite.size and q["min"] == finite.min() and q["max"] == finite.max()
    assert q["p50"] == pytest.approx(np.median(finite))
    assert s["figures"]["never"]["p50"] is None
    assert s["verdict"] == "passed" and exit_code(s) == 0


def test_requirement_verdicts_use_the_upper_bound():
    t = table()
    k = int((~t["check:heading"].to_numpy(zero_copy_only=False)).sum())
    rate, (_, hi) = k / 200, wilson_interval(k, 200)
    s = summarize(t, {"heading": (rate + hi) / 2})    # above the rate, below the bound
    assert s["verdict"] == "failed" and exit_code(s) == 1
    assert s["require"]["heading"] == {"limit": (rate + hi) / 2, "upper95": hi, "passed": False}
    s = summarize(t, {})
    assert s["verdict"] == "no requirements" and exit_code(s) == 0


def test_requiring_an_unreported_check_is_a_design_error():
    with pytest.raises(DesignError, match=r"^sweep.require.collision: no run reported this "
                                          r"check \(checks reported: heading, sometimes\)$"):
        summarize(table(), {"collision": 0.1})


def test_rederive_finds_no_contradiction_in_a_true_summary():
    from petal.sweeps.summary import rederive

    t = table()
    for require in ({"heading": 0.5}, {"heading": 0.01}, {}):
        assert rederive(summarize(t, require), t, require) == []


def test_rederive_fails_a_summary_with_a_wrong_interval(monkeypatch):
    """Seeded fault: the summary's Wilson interval collapses to (0, 0), so a requirement
    the table fails is reported passed."""
    import petal.sweeps.summary as summary_module
    from petal.sweeps.summary import rederive

    monkeypatch.setattr(summary_module, "wilson_interval", lambda k, n: (0.0, 0.0))
    t = table()
    s = summarize(t, {"heading": 0.01})
    assert s["verdict"] == "passed"                     # what the fault makes it say
    wrong = rederive(s, t, {"heading": 0.01})
    assert any("Wilson" in w for w in wrong) and any(w.startswith("verdict") for w in wrong)


def test_rederive_fails_a_summary_with_a_wrong_count():
    from petal.sweeps.summary import rederive

    t = table()
    s = summarize(t, {})
    s["checks"]["heading"] = {**s["checks"]["heading"], "failed": 0}
    assert any(w.startswith("check:heading") for w in rederive(s, t, {}))
