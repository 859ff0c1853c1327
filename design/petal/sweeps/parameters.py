"""Plant parameters as run-time inputs, with the numeric plant's rounding.

The numeric plant (:func:`petal.plant.build_plant`) does Python arithmetic on robot
parameters before they meet CasADi (``1.0 / (p.mass * p.wheel_radius)``, ``p.J``), and CasADi
folds the results into constants. Plain SX symbols for the parameters would let CasADi rewrite
that arithmetic (``(1/(m r)) c`` becomes ``c/(m r)``) and round differently. A :class:`Param`
instead records arithmetic among parameters and numbers; only when it meets a CasADi
expression does it become an SX symbol, whose value :meth:`ParameterTracer.values` computes
per run with the very same Python operations. The compiled plant then rounds exactly as the
numeric one (the sweep tests check the trajectories bit for bit).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from dataclasses import fields
from typing import Any

import casadi as ca
import numpy as np

from ..robot import RobotParams

_Number = int | float


class ParameterTracer:
    """The parameters of one symbolic plant: :meth:`robots` to build it, :meth:`vector` (the SX
    input P) and :meth:`values` (P for given numeric robots)."""

    def __init__(self):
        self.used: list[Param] = []

    def robots(self, n: int) -> list[RobotParams]:
        """``n`` robots whose fields are :class:`Param` leaves."""
        return [RobotParams(**{f.name: Param(self, None, (i, f.name), f"{f.name}_{i}")
                               for f in fields(RobotParams)}) for i in range(n)]

    def vector(self) -> ca.SX:
        """The SX symbols of the parameters the expressions used, in order of first use."""
        return ca.vertcat(*(p.symbol for p in self.used))

    def values(self, robots: Sequence[RobotParams]) -> np.ndarray:
        """The value of every used parameter for the numeric ``robots``."""
        memo: dict[int, float] = {}
        return np.array([p.value(robots, memo) for p in self.used], dtype=np.float64)


class Param:
    """A robot parameter or Python arithmetic on parameters (see the module docstring)."""

    def __init__(self, tracer: ParameterTracer, fn: Callable | None, args: tuple, name: str):
        self.tracer, self.fn, self.args, self.name = tracer, fn, args, name
        self._symbol: ca.SX | None = None

    @property
    def symbol(self) -> ca.SX:
        if self._symbol is None:
            self._symbol = ca.SX.sym(f"p{len(self.tracer.used)}_{self.name}")
            self.tracer.used.append(self)
        return self._symbol

    def value(self, robots: Sequence[RobotParams], memo: dict[int, float]) -> float:
        key = id(self)
        if key not in memo:
            if self.fn is None:
                index, name = self.args
                memo[key] = float(getattr(robots[index], name))
            else:
                memo[key] = float(self.fn(*(a.value(robots, memo) if isinstance(a, Param) else a
                                            for a in self.args)))
        return memo[key]

    def _op(self, fn: Callable, *args: Any) -> Any:
        if all(isinstance(a, Param) or (isinstance(a, _Number) and not isinstance(a, bool))
               for a in args):
            return Param(self.tracer, fn, args, fn.__name__)
        return fn(*(a.symbol if isinstance(a, Param) else a for a in args))

    def __add__(self, o):
        return self._op(operator.add, self, o)

    def __radd__(self, o):
        return self._op(operator.add, o, self)

    def __sub__(self, o):
        return self._op(operator.sub, self, o)

    def __rsub__(self, o):
        return self._op(operator.sub, o, self)

    def __mul__(self, o):
        return self._op(operator.mul, self, o)

    def __rmul__(self, o):
        return self._op(operator.mul, o, self)

    def __truediv__(self, o):
        return self._op(operator.truediv, self, o)

    def __rtruediv__(self, o):
        return self._op(operator.truediv, o, self)

    def __pow__(self, o):
        return self._op(operator.pow, self, o)

    def __rpow__(self, o):
        return self._op(operator.pow, o, self)

    def __neg__(self):
        return self._op(operator.neg, self)

    def __pos__(self):
        return self

    def __abs__(self):
        return self._op(operator.abs, self)
