"""An identity of the symbolic certificate: its residual expressions, simplified exactly
(zero when the identity holds), and the simplification on the unit circle that the robot's
identities need (sin θ, cos θ appear in both the law and the robot)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Outcome:
    """One part's result: ``residual`` the simplified expressions (all 0: proved)."""

    residual: tuple
    text: str = ""

    @property
    def zero(self) -> bool:
        return all(r == 0 for r in self.residual)


def on_the_circle(expr, theta):
    """``expr`` (rational in sin θ, cos θ and other symbols) simplified exactly: its numerator
    as a polynomial in S = sin θ, C = cos θ reduced modulo S² + C² − 1 (zero exactly when the
    expression is identically zero), over its denominator."""
    import sympy as sp

    S, C = sp.symbols("S C", real=True)
    back = {S: sp.sin(theta), C: sp.cos(theta)}
    numerator, denominator = sp.fraction(sp.together(expr))
    numerator = sp.expand(sp.expand(numerator).xreplace({sp.sin(theta): S,
                                                          sp.cos(theta): C}))
    reduced = sp.expand(sp.rem(numerator, S**2 + C**2 - 1, S))
    if reduced == 0:
        return sp.Integer(0)
    return sp.factor(reduced.xreplace(back)) / sp.factor(denominator)
