"""Progress lines on stderr for runs and phases that take more than a moment."""

from __future__ import annotations

import sys
import time

from ._escape import one_line

QUIET_LIMIT = 2.5
"""s: in a log (not a terminal) a progress line comes every 10 % or after this long."""


class Progress:
    """A one-line progress report on stderr (a bar on a terminal; in logs every 10 %, and at
    least every :data:`QUIET_LIMIT` seconds of a slow run)."""

    def __init__(self, total: float, label: str, enabled: bool):
        self.total, self.label, self.enabled = total, one_line(label), enabled
        self.tty = sys.stderr.isatty()
        self.last = -1
        self.start = self.printed = time.perf_counter()

    def update(self, done: float) -> None:
        if not self.enabled:
            return
        frac = min(done / self.total, 1.0)
        step = int(frac * (50 if self.tty else 10))
        overdue = time.perf_counter() - self.printed > QUIET_LIMIT and frac < 1.0
        if step == self.last and not overdue:
            return
        self.last, self.printed = step, time.perf_counter()
        elapsed = time.perf_counter() - self.start
        if self.tty:
            bar = "#" * int(frac * 30)
            sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% "
                             f"t={done:.3g}/{self.total:.3g} s ({elapsed:.1f} s wall)")
            if frac >= 1.0:
                sys.stderr.write("\n")
        else:
            sys.stderr.write(f"{self.label}: {100 * frac:.0f}% (t = {done:.3g} s, "
                             f"{elapsed:.1f} s wall)\n")
        sys.stderr.flush()


class Phase:
    """One line on stderr for a step that takes a while outside the progress bar: ``text …``
    when it starts, `` 0.4 s`` when :meth:`done` (or the ``with`` block) ends it; nothing at
    all when not ``enabled``."""

    def __init__(self, text: str, enabled: bool):
        self.enabled, self.start = enabled, time.perf_counter()
        if enabled:
            sys.stderr.write(f"{one_line(text)} …")   # design names are data: one line
            sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            self.enabled = False
            sys.stderr.write(f" {time.perf_counter() - self.start:.1f} s\n")
            sys.stderr.flush()

    def __enter__(self) -> Phase:
        return self

    def __exit__(self, *exc) -> None:
        self.done()
