"""README's resource figures are measured, not typed: docs/resources.json holds what `python
scripts/figures.py --resources` measured, `scripts/docs.py --check` holds README to it
(tests/test_docs.py), and this test re-measures the cheap designs and compares (instruction
counts under QEMU -icount and ELF sizes are deterministic for one toolchain)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from petal.apps.cli import load_with_overrides
from petal.target import resources

pytestmark = pytest.mark.embedded

FIGURES = json.loads((Path(__file__).resolve().parents[2] / "docs" / "resources.json")
                     .read_text())
COMPARED = ("flash_bytes", "ram_bytes", "stack_bytes_measured", "instructions_per_call",
            "instructions_max", "heap_symbols")


@pytest.mark.parametrize("label", ["sarkar-kar-3x3", "head-on", "sarkar-kar-3x3-implicit-1ms",
                                   "sarkar-kar-3x3-super-twisting-1ms",
                                   "sarkar-kar-3x3-implicit-super-twisting-1ms"])
def test_quoted_resources_are_what_the_firmware_measures(toolchain, label):
    entry = next(e for e in FIGURES["designs"] if e["label"] == label)
    again = resources(load_with_overrides(entry["preset"], entry["set"]))
    stale = {key: (entry["resources"][key], again[key]) for key in COMPARED
             if entry["resources"][key] != again[key]}
    assert not stale, (f"{label}: docs/resources.json (quoted by README) says / measured now: "
                       f"{stale}; measured with {FIGURES['toolchain']}. Re-measure: python "
                       "scripts/figures.py --resources && python scripts/docs.py")
