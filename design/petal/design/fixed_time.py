"""The fixed-time reaching law's design facts (docs/concepts.md, "Fixed-time reaching"): its
``gains.switching`` value, the exponents' design-file keys and the reaching-time bound.

Per component of every level's surface s_k (the linear surface s = λe + ė of the other laws),
Polyakov's fixed-time reaching law replaces −K_k sgn(s) by::

    ṡ = −K_k (sig(s)^a + sig(s)^b),   sig(s)^p = |s|^p sgn(s),   0 < a < 1 < b,

whose reaching time from any s(0) is below (Polyakov 2012, Lemma 1, with k1 = k2 = K_k)::

    T_max,k = (1/K_k) (1/(1 − a) + 1/(b − 1)),

whatever |s(0)|: the sig^b term brings any |s| to 1 within 1/(K_k(b − 1)), the sig^a term any
|s| ≤ 1 to 0 within 1/(K_k(1 − a)). Both exponents are positive, so the law evaluates no
negative power: at s = 0 it is 0.
"""

from __future__ import annotations

from ..law.sliding_mode import FIXED_TIME

__all__ = ["FIXED_TIME", "FIXED_TIME_KEYS", "MAX_EXPONENT_B", "fixed_time_bound"]

#: (key, default, doc, low, high) of the exponents only the fixed-time law reads; both bounds
#: open (a = 1 or b = 1 would be the sign law's linear reaching, with no fixed-time bound).
FIXED_TIME_KEYS = (
    ("fixed_time_a", 0.5, "gains.switching \"fixed-time\" only (docs/concepts.md): exponent a "
     "of K_k sig(s)^a, the term that lands |s| ≤ 1 on 0 within 1/(K_k(1 − a)); one for the "
     "team", 0.0, 1.0),
    ("fixed_time_b", 1.5, "gains.switching \"fixed-time\" only: exponent b of K_k sig(s)^b, "
     "the term that brings any |s| to 1 within 1/(K_k(b − 1)); one for the team", 1.0, 3.0),
)
MAX_EXPONENT_B = FIXED_TIME_KEYS[1][4]
"""b ≤ 3: |s|^b stays finite in double for any |s| below 1e100 (the guard still refuses a
non-finite torque)."""


def fixed_time_bound(rate: float, a: float, b: float) -> float:
    """T_max = (1/K)(1/(1 − a) + 1/(b − 1)) of ṡ = −K (sig(s)^a + sig(s)^b) (module doc):
    an upper bound of the reaching time from every start."""
    if rate <= 0:
        return float("inf")
    return (1.0 / (1.0 - a) + 1.0 / (b - 1.0)) / rate
