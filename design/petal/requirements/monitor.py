"""Quantitative (robustness) semantics of a requirement on a sampled run (docs/verdicts.md).

On samples t_0 = 0 < t_1 < … < t_{S−1} = t_final with signal values x(t_j), the robustness ρ
of a formula at sample j is (Donzé & Maler 2010, in discrete time):

* atom Σ c_s s + c_0 ≥ 0: its left side at t_j, in the signals' unit (≥ 0 holds, < 0 violated);
* not φ: −ρ(φ);  φ and ψ: min;  φ or ψ: max;  φ -> ψ: max(−ρ(φ), ρ(ψ));
* always[a, b] φ: min of ρ(φ, k) over the samples k with t_j + a ≤ t_k ≤ t_j + b;
  eventually[a, b] φ: their max (without a window: every sample from t_j on);
* φ until[a, b] ψ: max over those k of min(ρ(ψ, k), min_{j ≤ i < k} ρ(φ, i)) (ψ must hold at
  some t_k in the window and φ at every sample before it; the definition of rtamt's discrete
  time monitor, which the tests compare with).

A window is matched to samples with a tolerance of 1e-6 of the smallest sample spacing. Where
a window reaches past the run, the samples beyond it are missing (min over none is +∞, max over
none −∞); :func:`robustness` reports the value at t = 0, and a formula whose horizon
(:meth:`Formula.horizon`) exceeds the run is not monitored (the caller's ``untested``).

Cost: always/eventually are range minima over the levels of a sparse table, O(S log S) time
and O(S) memory per operator; until is O(S · w) for a window of w samples, refused above
:data:`MAX_UNTIL_WORK`; a run of more than :data:`MAX_MONITORED_SAMPLES` samples is refused.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import DesignError
from .formula import And, Atom, Formula, Not, Or, Signal, Temporal, Until

MAX_UNTIL_WORK = 50_000_000
"""Most (sample, window sample) pairs one ``until`` evaluates."""
MAX_MONITORED_SAMPLES = 2_000_000
"""Most samples a requirement is monitored on (the paper's 20 s at dt = 1e-4 has 200 001)."""


def robustness(formula: Formula, t: np.ndarray, signals: Mapping[Signal, np.ndarray],
               where: str = "requirement") -> float:
    """ρ(formula) at t = 0 on samples ``t`` of ``signals`` (signal -> values at ``t``)."""
    return float(trace(formula, t, signals, where)[0])


def trace(formula: Formula, t: np.ndarray, signals: Mapping[Signal, np.ndarray],
          where: str = "requirement") -> np.ndarray:
    """ρ(formula) at every sample of ``t``."""
    t = np.asarray(t, float)
    check_samples(len(t), where)
    spacing = float(np.min(np.diff(t))) if len(t) > 1 else 1.0
    return _Monitor(t, signals, 1e-6 * spacing, where).value(formula.tree)


def check_samples(samples: int, where: str) -> None:
    """Refuse monitoring more than :data:`MAX_MONITORED_SAMPLES` samples (one line)."""
    if samples > MAX_MONITORED_SAMPLES:
        raise DesignError(f"{where}: the run keeps {samples} samples, more than "
                          f"MAX_MONITORED_SAMPLES = {MAX_MONITORED_SAMPLES} (raise "
                          "simulation.record_every)")


class _Monitor:
    def __init__(self, t: np.ndarray, signals: Mapping[Signal, np.ndarray], tol: float,
                 where: str):
        self.t, self.signals, self.tol, self.where = t, signals, tol, where

    def value(self, node) -> np.ndarray:
        # the tree's height is bounded (formula.MAX_DEPTH): recursion is safe
        if isinstance(node, Atom):
            out = np.full(len(self.t), node.constant)
            for sig, c in node.terms:
                out = out + c * np.asarray(self.signals[sig], float)
            return out
        if isinstance(node, Not):
            return -self.value(node.child)
        if isinstance(node, And | Or):   # one child's values at a time
            combine = np.minimum if isinstance(node, And) else np.maximum
            out = self.value(node.children[0])
            for child in node.children[1:]:
                out = combine(out, self.value(child))
            return out
        if isinstance(node, Temporal):
            lo, hi = self.window(node.lo, node.hi)
            child = self.value(node.child)
            if node.op == "G":
                return range_min(child, lo, hi)
            return -range_min(-child, lo, hi)
        if isinstance(node, Until):
            return self.until(node)
        raise TypeError(f"not a formula node: {node!r}")

    def window(self, a: float, b: float | None) -> tuple[np.ndarray, np.ndarray]:
        """Per sample j the first and last sample (inclusive) with t_j + a ≤ t_k ≤ t_j + b."""
        t = self.t
        lo = np.searchsorted(t, t + a - self.tol, side="left")
        hi = (np.full(len(t), len(t) - 1) if b is None
              else np.searchsorted(t, t + b + self.tol, side="right") - 1)
        return lo, hi

    def until(self, node: Until) -> np.ndarray:
        left, right = self.value(node.left), self.value(node.right)
        lo, hi = self.window(node.lo, node.hi)
        S = len(self.t)
        reach = int(np.max(hi - np.arange(S))) if S else 0
        if S * (reach + 1) > MAX_UNTIL_WORK:
            raise DesignError(f"{self.where}: until over {reach + 1} samples at each of {S} "
                              f"samples is more than MAX_UNTIL_WORK = {MAX_UNTIL_WORK:.3g} "
                              "(shorten its window or raise simulation.record_every)")
        best = np.full(S, -np.inf)
        before = np.full(S, np.inf)        # min of left over [j, j + d)
        index = np.arange(S)
        padded_left = np.concatenate([left, [np.inf]])
        padded_right = np.concatenate([right, [-np.inf]])
        for d in range(reach + 1):
            k = np.minimum(index + d, S)     # S: past the end (missing sample)
            inside = (k >= lo) & (k <= hi)
            candidate = np.minimum(padded_right[k], before)
            best = np.where(inside, np.maximum(best, candidate), best)
            before = np.minimum(before, padded_left[k])
        return best


def range_min(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """min(values[lo_j .. hi_j]) per j (+∞ where lo_j > hi_j), by the levels of a sparse
    table: level k holds the minima of the runs of 2^k samples, and a window of length L is
    the min of two overlapping runs of the level with 2^k ≤ L < 2^(k+1). The levels are built
    one after the other and each answers its windows, so memory stays O(S)."""
    S = len(values)
    out = np.full(S, np.inf)
    valid = np.nonzero(lo <= hi)[0]
    if not valid.size:
        return out
    lo_v, hi_v = lo[valid], hi[valid]
    level = np.floor(np.log2(hi_v - lo_v + 1)).astype(int)
    runs, length = np.asarray(values, float), 1
    for k in range(int(level.max()) + 1):
        rows = level == k
        if rows.any():
            a, b = lo_v[rows], hi_v[rows] - length + 1
            out[valid[rows]] = np.minimum(runs[a], runs[b])
        runs = np.minimum(runs[:-length], runs[length:])
        length *= 2
    return out
