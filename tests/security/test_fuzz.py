"""Acceptance: a seeded mutator over the presets; `petal check` and a short `petal verify` end
with exit 0, 1 or 2 on every mutated file, never with an exception (a traceback at the CLI).

The mutations are the kinds of damage found by hand in round 1: numbers replaced by extreme,
wrong-typed or non-finite values, lines deleted, duplicated or truncated, keys renamed, tables
emptied, characters flipped. The run is bounded by a time budget (and a case count), so the
default test suite spends well under a minute here; `PETAL_FUZZ_CASES` raises the count.
"""

from __future__ import annotations

import os
import random
import re
import time
from importlib import resources

import pytest

from petal.apps.cli import main

PRESETS = sorted(p.name for p in (resources.files("petal") / "presets").iterdir()
                 if p.name.endswith(".toml"))
VALUES = ["0", "-1", "1e308", "-1e308", "1e-308", "nan", "inf", '"x"', "[]", "[1, 2]", "{}",
          "true", "10000000000", "0.5", "1" + "0" * 30, '"t"', '"1/t"', '"sin(t)*1e300"',
          "[[1, 2], [3]]", "-0.0", '"9**9**9"', "[0]", "2"]
_NUMBER = re.compile(r"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?")
CASES = int(os.environ.get("PETAL_FUZZ_CASES", "400"))
BUDGET_S = float(os.environ.get("PETAL_FUZZ_SECONDS", "8"))


def mutate(text: str, rng: random.Random) -> str:
    lines = text.splitlines()
    for _ in range(rng.randint(1, 3)):
        lines = lines or ["x"]
        kind = rng.randrange(7)
        i = rng.randrange(len(lines))
        if kind == 0:                         # a number becomes something else
            matches = list(_NUMBER.finditer(lines[i]))
            if matches:
                m = rng.choice(matches)
                lines[i] = lines[i][:m.start()] + rng.choice(VALUES) + lines[i][m.end():]
        elif kind == 1:
            del lines[i]
        elif kind == 2:
            lines.insert(i, lines[i])
        elif kind == 3 and "=" in lines[i]:   # a value replaced whole
            lines[i] = lines[i].split("=")[0] + "= " + rng.choice(VALUES)
        elif kind == 4 and lines[i]:          # a character flipped
            j = rng.randrange(len(lines[i]))
            lines[i] = lines[i][:j] + rng.choice("[]{}=\"'#.,x0\u0000é") + lines[i][j + 1:]
        elif kind == 5:
            lines = lines[:i]                 # truncated
        else:                                 # an unknown or misspelt key
            lines.insert(i, rng.choice(["sped = 1", "[simulaton]", "seed = -3", "box = [0, 1]",
                                        "cutoff = 0", "checks = [\"nope\"]", "b = 1e300"]))
    return "\n".join(lines) + "\n"


def test_mutated_presets_never_raise(tmp_path, capsys):
    rng = random.Random(20261220)
    started = time.perf_counter()
    seen = {0: 0, 1: 0, 2: 0}
    for case in range(CASES):
        if case >= 20 and time.perf_counter() - started > BUDGET_S:
            break
        preset = rng.choice(PRESETS)
        text = mutate((resources.files("petal") / "presets" / preset).read_text(), rng)
        path = tmp_path / f"case{case}.toml"
        path.write_text(text, encoding="utf-8")
        for args in (["check", str(path)],
                     ["verify", str(path), "--t-final", "0.05", "--quiet"]):
            try:
                code = main(args)
            except BaseException as exc:   # noqa: BLE001  (what the user would see as a traceback)
                pytest.fail(f"{' '.join(args)} raised {type(exc).__name__}: {exc}\n--- {preset} "
                            f"mutated:\n{text}")
            err = capsys.readouterr().err
            assert code in (0, 1, 2), (args, code)
            if code == 2:
                assert len(err.strip().splitlines()) == 1, err
            seen[code] += 1
            if code == 2:
                break                       # verify would refuse it the same way
    assert seen[2] > 0 and seen[0] + seen[1] > 0, seen   # both kinds of file were exercised
