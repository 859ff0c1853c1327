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

A velocity-commanded design's level (relative degree one, docs/concepts.md) obeys
ṡ = −λ s − K sw(s) instead (``lam`` > 0), for |s_i(0)| = x > b:

* ``sign``: |s(t)| = (x + K/λ) e^(−λt) − K/λ: t_i = ln((λx + K)/(λb + K))/λ, the crossing
  ln(1 + λx/K)/λ reported as the closed form;
* ``sat``: the same down to φ, then ṡ = −(λ + K/φ) s: t_i = ln((λx + K)/(λφ + K))/λ +
  ln(min(x, φ)/b)/(λ + K/φ);
* ``tanh``: the quadrature t_i = ∫_b^x ds/(λ s + K tanh(s/φ));
* sampled at T (``period`` > 0), every law including ``implicit``: the law's own map over one
  period, s_{j+1} = s_j − T(λ s_j + K sw(s_j)) (held command), or for the implicit law
  s_{j+1} = s_j − T(λ s_j + K proj(s_j/(K T)))/(1 + λT) (|s_{j+1}| = (|s_j| − K T)/(1 + λT)
  outside the layer K T, then 0), iterated, with s linear within a period.

The fixed-time law (``fixed-time``, exponents 0 < a < 1 < b, :mod:`petal.design.fixed_time`)
ṡ = −K(sig(s)^a + sig(s)^b) has the exact reaching time of its own quadrature,
t_i = ∫_b^x ds/(K(s^a + s^b)) (with λ > 0: ∫_b^x ds/(λs + K(s^a + s^b))), and the bound
T_max = (1/(1 − a) + 1/(b − 1))/K whatever x (the sig^b term alone takes any |s| to 1 within
1/(K(b − 1)), the sig^a term alone any |s| ≤ 1 to 0 within 1/(K(1 − a))); its Lyapunov rate
K|s|^a vanishes at 0, so it has no uniform envelope rate (0: V only falls).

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
from scipy.integrate import quad

from ..design.fixed_time import FIXED_TIME, fixed_time_bound

LAWS = ("sign", "sat", "tanh", FIXED_TIME)


def law_kind(switching: str) -> str:
    """The closed form that applies to a design's switching law: the implicit (backward-Euler)
    law reaches exactly as sgn outside its layer K_k·T, which lies inside the reaching band
    (``reaching_band``·K_k·T with the default 2), so its reaching is sgn's. A super-twisting
    design gets sgn's too, at K_k = δ_k/ε_k: reported, never required (its checks are
    informational, :func:`petal.verification.levels.twisting_level_checks`)."""
    return "sign" if switching in ("implicit", "super-twisting",
                                   "implicit-super-twisting") else switching


def _log_sinh(y: float) -> float:
    """ln sinh(y) for y > 0 without overflow."""
    return math.log(math.sinh(y)) if y < 20 else y - math.log(2) + math.log1p(-math.exp(-2 * y))


@dataclass(frozen=True)
class ReachingLaw:
    """ṡ = −K sw(s) of one level: ``kind`` in :data:`LAWS`, rate K, layer φ, band b; with
    ``lam`` = λ > 0 the relative-degree-one ṡ = −λ s − K sw(s) of a velocity design, sampled
    at ``period`` T when T > 0 (``kind`` may then be ``implicit``, layer K T)."""

    kind: str
    rate: float
    layer: float
    band: float
    lam: float = 0.0
    period: float = 0.0
    exponents: tuple = ()   # (a, b) of the fixed-time law

    @property
    def boundary_layer(self) -> bool:
        return self.kind not in ("sign", FIXED_TIME)

    def _fixed_time_entry(self, x: float, band: float) -> float:
        """∫_band^x ds/|ṡ(s)| of the fixed-time law, in u = ln s (ds/|ṡ| =
        du/(λ + K(e^{(a−1)u} + e^{(b−1)u})), which decays exponentially both ways, so band = 0
        and x = 10⁹ are as well-posed as 1), split at s = 1 where the two terms trade places."""
        a, b = self.exponents

        def per_log(u: float) -> float:
            with np.errstate(over="ignore"):
                return 1.0 / (self.lam + self.rate * (np.exp((a - 1) * u)
                                                      + np.exp((b - 1) * u)))

        lo, hi = (math.log(band) if band > 0 else -math.inf), math.log(x)
        return sum(quad(per_log, u0, u1, limit=200)[0]
                   for u0, u1 in ((lo, min(hi, 0.0)), (max(lo, 0.0), hi)) if u1 > u0)

    def entry_time(self, x: float) -> float:
        """Time at which |s_i| = x at t = 0 enters the band (module docstring)."""
        K, phi, b = self.rate, self.layer, self.band
        if x <= b:
            return 0.0
        if K <= 0:
            return math.inf
        if self.kind == FIXED_TIME and self.period <= 0:
            return self._fixed_time_entry(x, b)
        if self.lam > 0:
            return self._first_order_entry(x)
        if self.kind == "sign":
            return (x - b) / K
        if self.kind == "sat":
            inside = min(x, phi)
            return (max(x - max(phi, b), 0.0) / K
                    + (phi / K * math.log(inside / b) if inside > b else 0.0))
        return phi / K * (_log_sinh(x / phi) - _log_sinh(b / phi))

    def _first_order_entry(self, x: float) -> float:
        """Band entry of ṡ = −λ s − K sw(s) (module docstring), continuous or sampled."""
        K, lam, phi, b, T = self.rate, self.lam, self.layer, self.band, self.period
        if T > 0:
            return self._sampled_entry(x)
        if self.kind == "sign":
            return math.log((lam * x + K) / (lam * b + K)) / lam
        if self.kind == "sat":
            edge = max(phi, b)
            outside = math.log((lam * x + K) / (lam * edge + K)) / lam if x > edge else 0.0
            inside = min(x, phi)
            return outside + (math.log(inside / b) / (lam + K / phi) if inside > b else 0.0)
        return quad(lambda v: 1.0 / (lam * v + K * math.tanh(v / phi)), b, x, limit=200)[0]

    def _sampled_entry(self, x: float, max_periods: int = 10_000_000) -> float:
        """The law's map over periods T from |s| = x until |s| ≤ b, s linear within a period;
        far from the layer the map's geometric form jumps ahead (|s_j| + K/λ shrinks by the
        same factor each period while sw(s) = ±1)."""
        K, lam, phi, b, T = self.rate, self.lam, self.layer, self.band, self.period
        implicit = self.kind == "implicit"
        ratio = 1 / (1 + lam * T) if implicit else 1 - lam * T
        offset = K / lam if lam > 0 else math.inf
        edge = max(phi, b) if self.kind in ("sat", "implicit") else b
        t, s = 0.0, x
        if s > edge and 0 < ratio < 1 and self.kind in ("sign", "sat", "implicit"):
            # whole periods, sw = ±1
            periods = max(0, math.floor(math.log((edge + offset) / (s + offset))
                                        / math.log(ratio)) - 1)
            s = (s + offset) * ratio ** periods - offset
            t = periods * T
        for _ in range(max_periods):
            if s <= b:
                return t
            if implicit:
                nxt = (s - K * T * min(s / (K * T), 1.0)) / (1 + lam * T)
            else:
                sw = (sum(s ** p for p in self.exponents) if self.kind == FIXED_TIME
                      else {"sign": 1.0, "sat": min(s / phi, 1.0),
                            "tanh": math.tanh(s / phi)}[self.kind])
                nxt = s - T * (lam * s + K * sw)
            if abs(nxt) <= b:
                return t + T * (s - b) / (s - nxt)
            s, t = abs(nxt), t + T
        return math.inf

    def closed_form(self, x: float) -> float:
        """The reported closed form for the largest |s_i(0)| = x: the crossing x/K for sgn,
        the band entry for the boundary-layer laws (they approach 0 only asymptotically)."""
        if self.rate <= 0:
            return math.inf
        if self.kind == FIXED_TIME:   # it lands on 0 in finite time: the time to 0
            return self._fixed_time_entry(x, 0.0) if self.period <= 0 else self.entry_time(x)
        if self.lam > 0 and self.kind == "sign" and self.period == 0:
            return math.log1p(self.lam * x / self.rate) / self.lam
        return x / self.rate if self.kind == "sign" and self.lam == 0 else self.entry_time(x)

    def bound(self, norm: float) -> float:
        """T* for ‖s(0)‖₂ = ``norm`` (module docstring)."""
        K, phi, b = self.rate, self.layer, self.band
        if self.kind == FIXED_TIME:   # whatever the start (λ s only adds to the rate)
            return fixed_time_bound(K, *self.exponents)
        if K <= 0:
            return math.inf
        extra = {"sign": 0.0, "implicit": 0.0, "sat": max(math.log(phi / b), 0.0) * phi / K,
                 "tanh": math.log(phi / (2 * b)) * phi / K}[self.kind]
        return max(norm / K + extra, 0.0)

    @property
    def envelope_rate(self) -> float:
        """K' of the comparison envelope (module docstring)."""
        if self.kind == FIXED_TIME:
            return 0.0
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
        if self.kind == FIXED_TIME:
            a, b = self.exponents
            rate = f"λs + K(s^{a:g} + s^{b:g})" if self.lam > 0 else f"K(s^{a:g} + s^{b:g})"
            how = (f"the law's map at T = {self.period:g} s" if self.period > 0
                   else f"∫ ds/({rate}) from band to |s_i(0)|")
            return f"fixed-time: {how}"
        if self.lam > 0:
            how = (f"the law's map at T = {self.period:g} s" if self.period > 0 else
                   {"sign": "ln((λ|s_i(0)| + K)/(λ band + K))/λ",
                    "sat": "ln((λ|s_i(0)| + K)/(λφ + K))/λ + ln(min(|s_i(0)|, φ)/band)/(λ + K/φ)",
                    "tanh": "∫ ds/(λs + K tanh(s/φ)) from band to |s_i(0)|"}[self.kind])
            return f"{self.kind} of ṡ = −λs − K sw(s): {how}"
        return {"sign": "ε|s_i(0)|/δ",
                "sat": "sat: (|s_i(0)| − φ)⁺/K + (φ/K) ln(min(|s_i(0)|, φ)/band)",
                "tanh": "tanh: (φ/K) ln(sinh(|s_i(0)|/φ)/sinh(band/φ))"}[self.kind]


def level_law(design, gains, rate: float, band: float, period: float) -> ReachingLaw:
    """The :class:`ReachingLaw` of one level of ``design`` at reaching rate ``rate`` (K, or
    the robust mode's effective rate) with ``band``: a velocity design's is of relative degree
    one (λ = ``gains.lam``, its sampled map at ``period`` T when T > 0; the implicit layer is
    K T), a torque design's ṡ = −K sw(s)."""
    switching, layer = design.gains.switching, design.gains.boundary_layer
    exponents = design.gains.exponents if design.gains.fixed_time else ()
    if not design.actuation.velocity:
        return ReachingLaw(law_kind(switching), rate, layer, band, exponents=exponents)
    if switching == "implicit":
        layer = gains.reaching_rate * period
    return ReachingLaw(switching, rate, layer, band, lam=gains.lam, period=period,
                       exponents=exponents)
