"""The falsifier benchmark's small version (``python scripts/falsify_benchmark.py --check``)
on designs neither the tuning (design seeds 0–5) nor the documented figures used: every
failure class is found within 300 simulations by each optimiser seed, as docs/verdicts.md
states for the benchmark's designs; and the table there is of the designs the script
generates now."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _benchmark():
    spec = importlib.util.spec_from_file_location("falsify_benchmark",
                                                  ROOT / "scripts" / "falsify_benchmark.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("failure", ["out-of-order", "close-pass", "divergence"])
def test_the_check_finds_every_failure_on_held_out_designs(failure, capsys):
    bench = _benchmark()
    assert not set(bench.CHECK_DESIGNS) & (set(bench.BENCHMARK_DESIGNS) | set(range(6)))
    assert bench.check(bench.BUDGET, [failure]) == 0, capsys.readouterr().out


def test_the_documented_table_is_of_the_benchmark_designs():
    bench = _benchmark()
    text = (ROOT / "docs" / "verdicts.md").read_text()
    rows = re.findall(r"^\| (out-of-order|close-pass|divergence) \| (\d+) \| (\d+)/(\d+) \|"
                      r" [\d.]+ \| (\d+)/(\d+) \|", text, flags=re.M)
    assert {(name, int(seed)) for name, seed, *_ in rows} == {
        (name, seed) for name in bench.CASES for seed in bench.BENCHMARK_DESIGNS}
    for name, seed, hits, of, random_hits, random_of in rows:
        # what the acceptance asks, as measured: 10 of 10, and random search less often
        assert (int(hits), int(of)) == (10, 10), (name, seed)
        assert int(random_hits) < int(hits) and int(random_of) == 10, (name, seed)
