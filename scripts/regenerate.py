"""Refresh generated/: the emitted C of the reference presets, double and float.

    python scripts/regenerate.py          # rewrite generated/
    python scripts/regenerate.py --check  # exit 1 if generated/ differs (what the test does)
"""

from __future__ import annotations

import sys
from pathlib import Path

import petal
from petal.codegen import CodegenOptions, generate

ROOT = Path(__file__).resolve().parents[1] / "generated"
PRESETS = ("sarkar-kar-3x3", "petal-flower", "sarkar-kar-3x3-avoid")


def expected() -> dict[Path, str]:
    out = {}
    for name in PRESETS:
        design = petal.load(name)
        for precision in ("double", "float"):
            code = generate(design, CodegenOptions(precision=precision))
            for fname, text in code.files.items():
                out[ROOT / code.prefix / precision / fname] = text
    return out


def main(argv: list[str]) -> int:
    files = expected()
    if "--check" in argv:
        stale = [p for p, text in files.items() if not p.exists() or p.read_text() != text]
        for p in stale:
            print(f"stale: {p.relative_to(ROOT.parent)}")
        return 1 if stale else 0
    for path, text in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(path.relative_to(ROOT.parent))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
