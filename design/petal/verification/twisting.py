"""A super-twisting design's own figures in verify (docs/verification.md, "Super-twisting"):
the reaching terms of its law along a run, the size of its discrete band, the band its
sampled map predicts from the run's state with the held torque's drift, and each
component's reaching time by the same map from the start.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from ..design import Design, LevelGains
from ..law.sliding_mode import super_twisting_update


def twisting_band_scale(gains: LevelGains, period: float) -> float:
    """(k2 + k1 √k2) T²: the size of a super-twisting level's discrete band (v moves by k2 T
    a period and s by T times it, k1 |s|^½ by k1 √(k2 T²)); what its reaching band
    (``verify.reaching_band`` times this) and the world-frame allowance use in place of K_k T.
    The run's band check uses the law's own map instead (:func:`twisting_map_band`)."""
    return (gains.k2 + gains.k1 * math.sqrt(gains.k2)) * period * period


def reaching_terms(design: Design, s: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
    """(u_j, v_{j+1}) of a super-twisting design's law for surfaces ``s`` and integral states
    ``v`` (rows of 2n, Z order), by :func:`petal.law.sliding_mode.super_twisting_update`."""
    T = design.simulation.control_period
    implicit = design.gains.switching == "implicit-super-twisting"
    u, v_next = np.zeros_like(s), np.zeros_like(s)
    for lv, g in zip(design.topology.levels, design.level_gains(), strict=True):
        sl = lv.slice()
        u[:, sl], v_next[:, sl] = super_twisting_update(s[:, sl], v[:, sl], g, implicit, T,
                                                        backend="numpy")
    return u, v_next


def twisting_map_band(design: Design, gains: LevelGains, s0: np.ndarray, v0: np.ndarray,
                      drift: np.ndarray, skip: int) -> float:
    """The largest |s| of a super-twisting level's sampled map in the band's window::

        s_{j+1} = s_j + T u_j + D_j,   (u_j, v_{j+1}) = super-twisting(s_j, v_j)

    iterated from the run's own (s, v) at the band's entry (``s0``, ``v0``: the state the law
    starts from, which its first-order counterpart does not have) with the model's predicted
    drifts D̂_j (``drift``, periods × components), the window opening ``skip`` periods on."""
    worst = 0.0
    for j, s in enumerate(_mapped_surfaces(design, gains, s0, v0, drift)):
        if j + 1 >= skip:
            worst = max(worst, float(np.abs(s).max()))
    return worst


def _mapped_surfaces(design: Design, gains: LevelGains, s0: np.ndarray, v0: np.ndarray,
                     drift: np.ndarray) -> Iterator[np.ndarray]:
    """s_{j+1} of the level's sampled map s_{j+1} = s_j + T u_j + D_j from (``s0``, ``v0``),
    one per row of ``drift``."""
    T = design.simulation.control_period
    implicit = design.gains.switching == "implicit-super-twisting"
    s, v = np.array(s0, float), np.array(v0, float)
    for step_drift in drift:
        u, v = super_twisting_update(s, v, gains, implicit, T, backend="numpy")
        s = s + T * u + step_drift
        yield s


def entry_map_band(design: Design, gains: LevelGains, held, start: float, entry: float,
                   sl: slice, floor: float) -> float:
    """The predicted band of the level's components ``sl``: :func:`twisting_map_band` from
    the period of ``held`` (:class:`petal.verification.bands.HeldDrift`) the band's ``entry``
    falls in, the window opening at ``start``; at least ``floor`` (the rounding level, also
    all there is without a held period)."""
    T = design.simulation.control_period
    rows = np.zeros(0, bool) if held is None else held.t_end > entry + 1e-9 * T
    if not rows.any():
        return floor
    j0 = int(np.argmax(rows))
    surface, integral = held.state
    return max(twisting_map_band(design, gains, surface[j0, sl], integral[j0, sl],
                                 held.drift[j0:, sl], int(round((start - entry) / T))), floor)


def twisting_entry_times(design: Design, gains: LevelGains, s0: np.ndarray, v0: np.ndarray,
                         drift: np.ndarray, band: float) -> np.ndarray:
    """Per component, when a super-twisting level's sampled map enters |s| ≤ ``band`` for good,
    the closed form its ``reaching-closed-form-<level>`` compares each measured entry with::

        s_{j+1} = s_j + T u_j + D_j,   (u_j, v_{j+1}) = super-twisting(s_j, v_j)

    iterated from the run's start (``s0``; ``v0`` the law's first integral state, 0 in a
    loop that zeroes it) over the model's predicted drifts D̂_j (``drift``, periods ×
    components, :func:`petal.verification.bands.held_drift`). The time is t_{j+1} after the
    last sample j outside the band (0 for a component that never leaves it): the continuous
    entry lies in the period before, so it reads at most one period late."""
    T = design.simulation.control_period
    entry = np.where(np.abs(np.asarray(s0, float)) > band, T, 0.0)
    for j, s in enumerate(_mapped_surfaces(design, gains, s0, v0, drift)):
        entry = np.where(np.abs(s) > band, (j + 2) * T, entry)
    return entry
