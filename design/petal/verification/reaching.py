"""Closed forms of the reaching phase, per switching law (docs/verification.md).

With exact model knowledge each component of s_k obeys ṡ = −K sw(s) with K = δ_k/ε_k
(paper eqs. 14–16 for sgn). Verification measures when |s_i| enters the band b (= the
``verify.reaching_band`` multiple of K·dt) and stays, and compares with the closed form of
the law actually in the loop; the sgn closed form must not be applied to a boundary-layer law.
For |s_i(0)| = x > b:

* ``sign``: |s| falls at K until it crosses 0 (then RK4 chatters in ≈ K·dt/2):
  t_i = (x − b)/K; the crossing, ε x/δ = x/K, is reported as the closed form;
* ``sat`` (sat(s/φ)): at K down to the layer |s| = φ, then the linear decay ṡ = −(K/φ) s
  inside it: t_i = (x − φ)⁺/K + (φ/K) ln(min(x, φ)/b) (the layer is crossed at the sgn rate
  when b ≥ φ);
* ``tanh`` (tanh(s/φ)): ṡ = −K tanh(s/φ) integrates exactly to
  sinh(|s(t)|/φ) = sinh(x/φ) e^(−K t/φ), so t_i = (φ/K) ln(sinh(x/φ)/sinh(b/φ)).

Bounds in the form of the Lyapunov bound T* = ‖s(0)‖₂/K of sgn (docs/concepts.md), valid for every
component since x ≤ ‖s(0)‖₂: sat adds the layer time (φ/K) ln(φ/b)⁺; tanh adds (φ/K) ln(φ/(2b))
(from sinh y ≤ e^y/2 and sinh y ≥ y). The comparison envelope (√V(0) − K' t/√2)² of
V = ½‖s‖² holds for sat with K' = K and for tanh with K' = K tanh(1) only while every component
is outside the layer (|s_i| > φ, where V̇ ≤ −K'‖s‖₁): it is checked up to that time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LAWS = ("sign", "sat", "tanh")


def law_kind(switching: str) -> str:
    """The closed form that applies to a design's switching law: the implicit (backward-Euler)
    law reaches exactly as sgn outside its layer K_k·T, which lies inside the reaching band
    (``reaching_band``·K_k·T with the default 2), so its reaching is sgn's."""
    return "sign" if switching == "implicit" else switching


def _log_sinh(y: float) -> float:
    """ln sinh(y) for y > 0 without overflow."""
    return math.log(math.sinh(y)) if y < 20 else y - math.log(2) + math.log1p(-math.exp(-2 * y))


@dataclass(frozen=True)
class ReachingLaw:
    """ṡ = −K sw(s) of one level: ``kind`` in :data:`LAWS`, rate K, layer φ, band b."""

    kind: str
    rate: float
    layer: float
    band: float

    @property
    def boundary_layer(self) -> bool:
        return self.kind != "sign"

    def entry_time(self, x: float) -> float:
        """Time at which |s_i| = x at t = 0 enters the band (module docstring)."""
        K, phi, b = self.rate, self.layer, self.band
        if x <= b:
            return 0.0
        if K <= 0:
            return math.inf
        if self.kind == "sign":
            return (x - b) / K
        if self.kind == "sat":
            inside = min(x, phi)
            return (max(x - max(phi, b), 0.0) / K
                    + (phi / K * math.log(inside / b) if inside > b else 0.0))
        return phi / K * (_log_sinh(x / phi) - _log_sinh(b / phi))

    def closed_form(self, x: float) -> float:
        """The reported closed form for the largest |s_i(0)| = x: the crossing x/K for sgn,
        the band entry for the boundary-layer laws (they approach 0 only asymptotically)."""
        if self.rate <= 0:
            return math.inf
        return x / self.rate if self.kind == "sign" else self.entry_time(x)

    def bound(self, norm: float) -> float:
        """T* for ‖s(0)‖₂ = ``norm`` (module docstring)."""
        K, phi, b = self.rate, self.layer, self.band
        if K <= 0:
            return math.inf
        extra = {"sign": 0.0, "sat": max(math.log(phi / b), 0.0) * phi / K,
                 "tanh": math.log(phi / (2 * b)) * phi / K}[self.kind]
        return max(norm / K + extra, 0.0)

    @property
    def envelope_rate(self) -> float:
        """K' of the comparison envelope (module docstring)."""
        return max(self.rate, 0.0) * (math.tanh(1.0) if self.kind == "tanh" else 1.0)

    def envelope_end(self, t: np.ndarray, abs_s: np.ndarray) -> float:
        """End of the interval where the envelope applies: the first sample with some
        |s_i| ≤ φ for the boundary-layer laws (t_final and beyond for sgn)."""
        if not self.boundary_layer:
            return math.inf
        inside = np.nonzero(abs_s.min(axis=1) <= self.layer)[0]
        return float(t[inside[0]]) if inside.size else math.inf

    def describe(self) -> str:
        """The closed form compared with, for a check's detail."""
        return {"sign": "ε|s_i(0)|/δ",
                "sat": "sat: (|s_i(0)| − φ)⁺/K + (φ/K) ln(min(|s_i(0)|, φ)/band)",
                "tanh": "tanh: (φ/K) ln(sinh(|s_i(0)|/φ)/sinh(band/φ))"}[self.kind]
