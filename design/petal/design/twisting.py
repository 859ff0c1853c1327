"""The super-twisting laws' design facts (docs/concepts.md, "Super-twisting"): the
``gains.switching`` values, the default gains from Levant's sufficient condition and the
design-file keys that set them (:mod:`petal.design.schema` lists them with the other gains).
"""

from __future__ import annotations

import math

from .fixed_time import FIXED_TIME

SUPER_TWISTING = ("super-twisting", "implicit-super-twisting")
"""The ``gains.switching`` values of the second-order law (docs/concepts.md, "Super-twisting")."""

#: k2 = K2_OVER_L · L and k1 = sqrt(K1_SQUARED_OVER_L · L): Levant's sufficient condition
#: k2 > L, k1² ≥ 4 L (k2 + L)/(k2 − L) met with equality at k2 = 2 L (k1² = 12 L).
K2_OVER_L = 2.0
K1_SQUARED_OVER_L = 4.0 * (K2_OVER_L + 1.0) / (K2_OVER_L - 1.0)


def super_twisting_gains(lipschitz: float) -> tuple[float, float]:
    """(k1, k2) for the super-twisting law ṡ = −k1 |s|^½ sgn(s) + v + ρ, v̇ = −k2 sgn(s)
    against a perturbation with |ρ̇| ≤ L (``lipschitz``): Levant's sufficient condition for
    finite-time convergence to s = ṡ = 0 (Levant 1993, with Γ_m = Γ_M = 1),

        k2 > L,   k1² ≥ 4 L (k2 + L)/(k2 − L),

    taken at k2 = 2 L, where it asks k1² ≥ 12 L: k1 = √(12 L), k2 = 2 L."""
    return math.sqrt(K1_SQUARED_OVER_L * lipschitz), K2_OVER_L * lipschitz


def meets_levant_condition(k1: float, k2: float, lipschitz: float) -> bool:
    """Whether (k1, k2) satisfy the sufficient condition of :func:`super_twisting_gains` for L."""
    return k2 > lipschitz and k1 * k1 >= 4 * lipschitz * (k2 + lipschitz) / (k2 - lipschitz) * (
        1 - 1e-12)


SWITCHING_DOC = ("switching function in the reaching term; \"implicit\" is the backward-Euler "
                 "law proj_[−1,1](s/(K_k T)), needs simulation.control_period > 0; "
                 "\"super-twisting\" (explicit Euler at T) and \"implicit-super-twisting\" are "
                 "the second-order law −k1|s|^½ sgn(s) + v, v̇ = −k2 sgn(s) "
                 "(docs/concepts.md), need T > 0 and torque robots; \"fixed-time\" is "
                 "Polyakov's −K_k(sig(s)^a + sig(s)^b), reaching within "
                 "T_max = (1/(1 − a) + 1/(b − 1))/K_k from any start")
"""``gains.switching``'s reference text."""
SWITCHING_LAWS = ("sign", "sat", "tanh", "implicit", *SUPER_TWISTING, FIXED_TIME)
"""Every ``gains.switching`` value, in the reference's order."""

#: (key, default, unit, doc) of the gains only super-twisting reads; ``lipschitz`` defaults
#: to 1.0, k1 and k2 to the condition's values for it (docs/design-file.md).
PER_LEVEL = "{} or list per level"   # their reference form, as lambda's
TWISTING_KEYS = (
    ("lipschitz", 1.0, "m/s³", "super-twisting: the bound L on |dρ/dt| of the perturbation ρ "
     "of ṡ the default gains are for; level k's is L/ε_k (L/ε_k² with time_scaled), and "
     "k1 = √(12 L_k), k2 = 2 L_k (Levant's sufficient condition)"),
    ("k1", None, "m^½/s^(3/2)", "super-twisting gain on |s|^½ sgn(s), per level as written "
     "(overrides the default from lipschitz); optional"),
    ("k2", None, "m/s³", "super-twisting integral gain, per level as written (overrides the "
     "default from lipschitz); optional"),
)
