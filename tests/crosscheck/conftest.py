"""The crosscheck tests need MuJoCo (the ``petal[mujoco]`` extra, part of ``petal[test]``); without
it they fail rather than skip in CI (``CI=true``), and skip elsewhere."""

from __future__ import annotations

import os

import pytest

try:
    import mujoco  # noqa: F401
except ImportError:   # pragma: no cover - the extra is part of the test install
    if os.environ.get("CI"):
        raise
    pytest.skip("MuJoCo is not installed (pip install 'petal[mujoco]')",
                allow_module_level=True)
