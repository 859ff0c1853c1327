"""Seeded faults in the firmware harness: a copy of runtime/ whose harness.c has a few lines
inserted before one of its lines, used by build_firmware (the target tests' shared tool)."""

from __future__ import annotations

import shutil

CARRIED_CALL = "  return CARRIED_CALL(t, X, Xdot, theta, thetadot, U);"
"""The closed loop's control call in carried_control (after the caller's state is in place)."""

ESTIMATOR_STEP = "  int rc = estimated_rates(X, theta, rates, heading_rates);"
"""carried_control's estimator step of the period (before the rates are replaced)."""


def harness_with(tmp_path, monkeypatch, anchor: str, body: str) -> None:
    """Insert ``body`` before the one line ``anchor`` of a copy of runtime/'s harness.c and
    point build_firmware at that copy."""
    import petal.target.firmware as firmware

    rt = tmp_path / "runtime"
    shutil.copytree(firmware.runtime_dir(), rt)
    harness = rt / "cortex-m4" / "harness.c"
    text = harness.read_text()
    assert text.count(anchor) == 1, anchor
    harness.write_text(text.replace(anchor, body + "\n" + anchor))
    monkeypatch.setattr(firmware, "runtime_dir", lambda: rt)
