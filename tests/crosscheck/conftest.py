"""The crosscheck tests need MuJoCo, as the engine's do: the same rule (tests/engine/conftest.py:
fail in CI without it, skip elsewhere)."""

from __future__ import annotations

from ..engine.conftest import mujoco  # noqa: F401
