"""The ``[network]`` section of a design file: how the onboard team's messages travel
(docs/c-abi.md, "The onboard team in closed loop"; :mod:`petal.simulation.onboard`).

Without the section nothing changes: the design's runs are the central controller's. With it,
``petal simulate``, ``verify``, ``sweep`` and ``envelope`` run the onboard team over this
network and ``petal generate --onboard`` compiles its ``max_age`` into the steps.

The robots' clocks: robot i samples (steps and broadcasts) at

    t_ij = o_i + j T (1 + ρ_i · 1e-6),   j = 0, 1, …

with o_i its ``clock_offset`` in [0, T) (``"random"``: a seeded U(0, T) draw per robot) and
ρ_i its ``clock_drift`` in ppm; o = ρ = 0 (the default) is the synchronous team.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DesignError
from .schema_keys import integer, number, positive

MAX_NETWORK_TIME = 1e6   # s
MAX_DRIFT = 1e5          # ppm: a clock 10 % off (a crystal is off by tens of ppm)
RANDOM_OFFSET = "random"

NETWORK_KEYS = {
    "rate": positive(None, "Hz", "messages each robot broadcasts per second (default: the "
                     "control rate; a [network] needs simulation.control_period > 0)", 1e6),
    "delay": number(0.0, "s", "from a message's stamp to its arrival", low=0.0,
                    high=MAX_NETWORK_TIME),
    "jitter": number(0.0, "s", "a uniform extra delay on [0, jitter] per message and receiver",
                     low=0.0, high=MAX_NETWORK_TIME),
    "loss": number(0.0, "", "probability that a given receiver misses a given message "
                   "(independent); a list: per receiving robot", low=0.0, high=1.0,
                   form="{} or list per robot"),
    "max_age": positive(None, "s", "oldest information a step extrapolates; beyond it the "
                        "safe policy (default max(0.2 s, 2 control periods))", MAX_NETWORK_TIME),
    "seed": integer(0, "", "seed of the losses, the jitter and the random clock offsets"),
    "clock_offset": number(0.0, "s", "when robot i's first period starts, o_i in [0, T): "
                           "one number for all, a list per robot, or \"random\" (seeded "
                           "U(0, T) per robot)", low=0.0, high=MAX_NETWORK_TIME,
                           form='{} (< T), list per robot or "random"'),
    "clock_drift": number(0.0, "ppm", "robot i's period is T (1 + drift_i 1e-6): one number "
                          "for all or a list per robot", low=-MAX_DRIFT, high=MAX_DRIFT,
                          form="{} or list per robot"),
}


@dataclass(frozen=True)
class NetworkSettings:
    """The network of :mod:`petal.simulation.onboard` (SI units; None: the ideal value)."""

    rate: float | None = None      # Hz each robot broadcasts; None: the control rate
    delay: float = 0.0             # s
    jitter: float = 0.0            # s, uniform on [0, jitter] on top of the delay
    loss: float | tuple[float, ...] = 0.0   # probability a receiver misses a message (per robot)
    max_age: float | None = None   # s; None: petal.codegen.onboard_c.max_age
    seed: int = 0
    clock_offset: float | str | tuple[float, ...] = 0.0   # s, o_i ("random": seeded U(0, T))
    clock_drift: float | tuple[float, ...] = 0.0          # ppm, ρ_i

    def checked(self, n: int | None = None, period: float | None = None) -> NetworkSettings:
        """These values, or a one-line :class:`DesignError` naming the key; with the team's
        size ``n`` and control period ``period`` the per-robot lists are checked against them
        too (a list's length n, each offset < T)."""
        for key, ok, what in (("rate", self.rate is None or self.rate > 0, "> 0"),
                              ("delay", self.delay >= 0, ">= 0"),
                              ("jitter", self.jitter >= 0, ">= 0"),
                              ("max_age", self.max_age is None or self.max_age > 0, "> 0")):
            value = getattr(self, key)
            if value is not None and not (_is_number(value) and math.isfinite(value) and ok):
                raise DesignError(f"network.{key}: expected a finite number {what}, "
                                  f"got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise DesignError(f"network.seed: expected an integer >= 0, got {self.seed!r}")
        _per_robot("loss", self.loss, n, 0.0, 1.0, "in [0, 1]")
        _per_robot("clock_drift", self.clock_drift, n, -MAX_DRIFT, MAX_DRIFT,
                   f"in [-{MAX_DRIFT:g}, {MAX_DRIFT:g}] ppm")
        if self.clock_offset != RANDOM_OFFSET:
            high = MAX_NETWORK_TIME if period is None or period <= 0 else period
            _per_robot("clock_offset", self.clock_offset, n, 0.0, high,
                       f"in [0, T) (T = simulation.control_period = {period:g} s)"
                       if high == period else ">= 0", open_high=high == period)
        return self

    @property
    def ideal(self) -> bool:
        """Rate = the control rate, no delay, jitter or loss, synchronous clocks: the central
        controller's information (``max_age`` then never binds)."""
        return (self.rate is None and self.delay == 0 and self.jitter == 0
                and not np.any(self.losses(1)) and self.synchronous)

    @property
    def synchronous(self) -> bool:
        """Every robot samples at j T (no offset, no drift)."""
        return (self.clock_offset != RANDOM_OFFSET and not np.any(self.clock_offset)
                and not np.any(self.clock_drift))

    def losses(self, n: int) -> np.ndarray:
        """The loss probability of each receiving robot (n,)."""
        return np.broadcast_to(np.asarray(self.loss, float), (n,)) if np.ndim(self.loss) \
            == 0 else np.asarray(self.loss, float)

    def offsets(self, n: int, period: float) -> np.ndarray:
        """o_i (s) of the module doc: ``"random"`` draws U(0, T) per robot from its own stream
        of ``seed`` (the losses' and the jitter's draws do not move)."""
        if self.clock_offset == RANDOM_OFFSET:
            return np.random.default_rng([self.seed, OFFSET_STREAM]).random(n) * period
        return np.broadcast_to(np.asarray(self.clock_offset, float), (n,)).copy()

    def drifts(self, n: int) -> np.ndarray:
        """ρ_i (ppm) of the module doc."""
        return np.broadcast_to(np.asarray(self.clock_drift, float), (n,)).copy()

    def ideal_counterpart(self) -> NetworkSettings:
        """The ideal network with this one's ``max_age`` and ``seed``: what the network's added
        formation error is measured against."""
        return NetworkSettings(max_age=self.max_age, seed=self.seed)


OFFSET_STREAM = 1
"""The second word of the random clock offsets' seed: [seed, 1] (the losses draw from seed)."""


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _per_robot(key: str, value: Any, n: int | None, low: float, high: float, what: str,
               open_high: bool = False) -> None:
    """One number or a list of ``n`` (any length when n is None) in [low, high] (high
    excluded with ``open_high``), else a one-line DesignError naming ``network.key``."""
    items = list(value) if isinstance(value, list | tuple) else None
    if items is not None and (not items or (n is not None and len(items) != n)):
        raise DesignError(f"network.{key}: expected one number or a list of "
                          f"{n if n is not None else 'one per robot'} (one per robot), got "
                          f"{len(items)} values")
    for i, v in enumerate(items if items is not None else [value]):
        where = f"network.{key}" + (f"[{i}]" if items is not None else "")
        if not (_is_number(v) and math.isfinite(v) and low <= v <= high
                and not (open_high and v >= high)):
            raise DesignError(f"{where}: expected a finite number {what}, got {v!r}")


def parse_network(table: Any, values: dict[str, Any] | None = None, n: int | None = None,
                  period: float | None = None) -> NetworkSettings | None:
    """The :class:`NetworkSettings` of a ``[network]`` table (None: no section), from its
    ``values`` checked against :data:`NETWORK_KEYS` (:func:`petal.design.values.section_values`,
    which the loader calls: the schema lists these keys, so this module cannot), for a team
    of ``n`` robots at control period ``period``."""
    if table is None:
        return None
    if not isinstance(table, dict) or values is None:
        raise DesignError(f"network: expected a table [network], got {str(table)[:40]!r}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    if isinstance(values["clock_offset"], str) and values["clock_offset"] != RANDOM_OFFSET:
        raise DesignError(f"network.clock_offset: expected a number, a list per robot or "
                          f"\"{RANDOM_OFFSET}\", got {values['clock_offset']!r}")
    return NetworkSettings(**values).checked(n, period)
