"""The sizes Petal accepts: stated maxima, each checked up front with a one-line error.

A design file is data from anyone, so every quantity that sets the cost of a command is bounded
before the work starts (so ``petal check`` and a short ``petal verify`` finish in bounded time
and memory on any file). The limits are far above the designs Petal is for: the team sizes and
step counts that large designs and sweeps need (10 000 robots, 10⁷ integration steps) are
inside them.
"""

from __future__ import annotations

MAX_DESIGN_BYTES = 16 * 1024 * 1024
"""Largest design file read, in bytes (a 10 000-robot basis is about 0.3 MB)."""
MAX_ROBOTS = 10_000
"""Most robots in a team."""
MAX_TREE_DEPTH = 10
"""Deepest topology tree (levels of groups above the robots)."""
MAX_STEPS = 100_000_000
"""Most integration steps of one run (t_final / dt)."""
MAX_RECORDED_VALUES = 300_000_000
"""Most recorded numbers of one run (rows × 8 n), about 2.4 GB as doubles."""
MAX_NAME_LENGTH = 200
"""Longest design name, in characters."""
MAX_DESCRIPTION_LENGTH = 4_000
"""Longest design description, in characters."""
DENSE_SUMMARY_MAX_ROBOTS = 300
"""Above this team size ``petal check`` skips the figures that need dense Φ_M or the full
symbolic derivation (cond(Φ_M), the operation count) and says so."""
SAFETY_SUMMARY_MAX_ROBOTS = 16
"""Above this team size ``petal check`` of a ``[safety]`` design skips the operation count and
says so: it counts the CasADi reference controller, whose filter takes O(n²) rows × sweeps to
build and O(n³) comparisons for its k-nearest masks above 33 robots (1 s at 10 robots, 14 s at
40, half a minute at 50); the compiled controller never builds it."""
POTENTIAL_SUMMARY_MAX_ROBOTS = 64
"""Above this team size ``petal check`` of a design with a potential skips the operation count
and says so: the CasADi controller carries all n(n−1)/2 pairs (5 s at 100 robots, 30 s at 300)."""
PAIRS_BUILD_WARN_ROBOTS = 32
"""From this team size on, ``petal check`` and ``petal verify`` warn before a design with a
potential is compiled for the host: its fused RK4 stage and verify's probe carry all
n(n−1)/2 pairs as straight-line C, which gcc -O2 optimises in more than linear time (2.3 MB
and 5 minutes for the stage alone at 50 robots)."""


def check_text(text: object, where: str, kind: str, limit: int, name: str = "MAX_LENGTH"
               ) -> str:
    """``text`` if it is a string of at most ``limit`` characters (the limit called
    ``name``), else a one-line :class:`DesignError` naming ``where`` and ``kind`` (what the
    string should be, e.g. "a string expression in t")."""
    from ._escape import short_repr
    from .errors import DesignError

    if not isinstance(text, str):
        raise DesignError(f"{where}: expected {kind}, got {short_repr(text)}")
    if len(text) > limit:
        raise DesignError(f"{where}: the text is {len(text)} characters long, more than "
                          f"{name} = {limit}")
    return text


def check_recording(n_robots: int, n_steps: int, record_every: int) -> None:
    """Refuse a run whose recording would exceed :data:`MAX_RECORDED_VALUES` (checked when a
    run starts, since ``--t-final`` may lengthen the design's run)."""
    from .errors import DesignError

    rows = n_steps // record_every + 1
    if rows * 8 * n_robots > MAX_RECORDED_VALUES:
        raise DesignError(f"simulation.record_every: {record_every} keeps {rows:.3g} rows of "
                          f"{8 * n_robots} numbers, more than MAX_RECORDED_VALUES = "
                          f"{MAX_RECORDED_VALUES:.3g} (raise record_every or shorten t_final)")
