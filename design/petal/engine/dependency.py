"""MuJoCo, the optional extra ``petal[mujoco]``: imported here, where the engine plant runs,
and nowhere else in Petal (a test holds ``import petal`` and a verify on Petal's own plant
free of it)."""

from __future__ import annotations

from types import ModuleType

from ..errors import ToolchainError

INSTALL = "pip install 'petal[mujoco]'"


def mujoco_module() -> ModuleType:
    """The ``mujoco`` package, or a one-line :class:`~petal.errors.ToolchainError` (exit 2)
    saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise ToolchainError(f"the MuJoCo plant needs MuJoCo, which is not installed: "
                             f"{INSTALL}") from None
    return mujoco
