"""The envelope's searches of one quantity (:mod:`.envelope`): from a value that passes,
multiply until one fails (:func:`bracket`), then bisect geometrically between the two until
they are within a relative tolerance (:func:`geometric`); :func:`smallest_passing` searches
down from a passing value, :func:`largest_passing` brackets from either side."""

from __future__ import annotations

import math

from ..errors import DesignError

MAX_EXPANSIONS = 12


MIN_RTOL = 1e-6
"""The smallest bisection tolerance: about 20 halvings of the ratio per quantity (below double
precision, 2.2e-16, the geometric bisection could never end)."""


def check_rtol(rtol: float, where: str = "rtol") -> float:
    """``rtol`` if it is a tolerance the bisection can reach, else a DesignError naming
    ``where``."""
    if not (isinstance(rtol, int | float) and not isinstance(rtol, bool)
            and math.isfinite(rtol) and rtol >= MIN_RTOL):
        raise DesignError(f"{where}: the bisection tolerance must be a finite number ≥ "
                          f"{MIN_RTOL:g}, got {rtol!r}")
    return float(rtol)


def geometric(passes, lo_fail: float, hi_pass: float, rtol: float) -> float:
    """Bisect geometrically between a failing and a passing value; returns the passing end
    (also when the two are adjacent doubles: nothing lies between them)."""
    fail, ok = lo_fail, hi_pass
    while max(fail, ok) / min(fail, ok) > 1 + rtol:
        mid = math.sqrt(fail * ok)
        if mid in (fail, ok):
            break
        if passes(mid):
            ok = mid
        else:
            fail = mid
    return ok


def bracket(passes, start: float, factor: float, limit: float):
    """From a passing ``start``, multiply by ``factor`` until a value fails (or ``limit``):
    (last passing, first failing or None)."""
    ok = start
    for _ in range(MAX_EXPANSIONS):
        nxt = ok * factor
        if (factor > 1 and nxt > limit) or (factor < 1 and nxt < limit):
            return ok, None
        if not passes(nxt):
            return ok, nxt
        ok = nxt
    return ok, None


def smallest_passing(passes, start: float, limit: float, rtol: float) -> float:
    """The smallest passing value below a passing ``start``: halved until it fails (or
    ``limit``: then the last passing), then bisected geometrically."""
    good, bad = bracket(passes, start, 0.5, limit)
    return good if bad is None else geometric(passes, bad, good, rtol)


def largest_passing(ok, start: float, low: float, high: float, rtol: float,
                     try_high: bool = False) -> float | None:
    """The largest passing value: from ``start``, doubled while it passes (up to ``high``,
    which ``try_high`` tries too) or halved until it does (down to ``low``: None), then
    bisected geometrically."""
    if ok(start):
        good, bad = bracket(ok, start, 2.0, high)
        if bad is None and try_high and good < high:
            if ok(high):
                return high
            bad = high
        return good if bad is None else geometric(ok, bad, good, rtol)
    bad = start
    good = bad / 2
    while not ok(good):
        bad, good = good, good / 2
        if good < low:
            return None
    return geometric(ok, bad, good, rtol)
