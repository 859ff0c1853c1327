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


def expected() -> dict[Path, bytes]:
    """Every file of generated/: one standalone folder (``petal generate``) per preset and
    precision, at generated/<prefix>/<precision>/."""
    out = {}
    for name in PRESETS:
        design = petal.load(name)
        for precision in ("double", "float"):
            code = generate(design, CodegenOptions(precision=precision))
            for fname, data in code.folder().items():
                out[ROOT / code.prefix / precision / fname] = data
    return out


def main(argv: list[str]) -> int:
    files = expected()
    if "--check" in argv:
        stale = [p for p, data in files.items() if not p.is_file() or p.read_bytes() != data]
        extra = [p for p in ROOT.rglob("*") if p.is_file() and p not in files]
        for p in stale:
            print(f"stale: {p.relative_to(ROOT.parent)}")
        for p in extra:
            print(f"not generated any more: {p.relative_to(ROOT.parent)}")
        return 1 if stale or extra else 0
    for path, data in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        print(path.relative_to(ROOT.parent))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
