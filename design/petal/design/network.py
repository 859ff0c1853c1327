"""The ``[network]`` section of a design file: how the onboard team's messages travel
(docs/c-abi.md, "The onboard team in closed loop"; :mod:`petal.simulation.onboard`).

Without the section nothing changes: the design's runs are the central controller's. With it,
``petal simulate`` runs the onboard team over this network and ``petal generate --onboard``
compiles its ``max_age`` into the steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..errors import DesignError
from .schema_keys import integer, number, positive

MAX_NETWORK_TIME = 1e6   # s

NETWORK_KEYS = {
    "rate": positive(None, "Hz", "messages each robot broadcasts per second (default: the "
                     "control rate; a [network] needs simulation.control_period > 0)", 1e6),
    "delay": number(0.0, "s", "from a message's stamp to its arrival", low=0.0,
                    high=MAX_NETWORK_TIME),
    "jitter": number(0.0, "s", "a uniform extra delay on [0, jitter] per message and receiver",
                     low=0.0, high=MAX_NETWORK_TIME),
    "loss": number(0.0, "", "probability that a given receiver misses a given message "
                   "(independent)", low=0.0, high=1.0),
    "max_age": positive(None, "s", "oldest information a step extrapolates; beyond it the "
                        "safe policy (default max(0.2 s, 2 control periods))", MAX_NETWORK_TIME),
    "seed": integer(0, "", "seed of the losses and the jitter"),
}


@dataclass(frozen=True)
class NetworkSettings:
    """The network of :mod:`petal.simulation.onboard` (SI units; None: the ideal value)."""

    rate: float | None = None      # Hz each robot broadcasts; None: the control rate
    delay: float = 0.0             # s
    jitter: float = 0.0            # s, uniform on [0, jitter] on top of the delay
    loss: float = 0.0              # probability a given receiver misses a given message
    max_age: float | None = None   # s; None: petal.codegen.onboard_c.max_age
    seed: int = 0

    def checked(self) -> NetworkSettings:
        """These values, or a one-line :class:`DesignError` naming the key."""
        for key, ok, what in (("rate", self.rate is None or self.rate > 0, "> 0"),
                              ("delay", self.delay >= 0, ">= 0"),
                              ("jitter", self.jitter >= 0, ">= 0"),
                              ("loss", 0 <= self.loss <= 1, "in [0, 1]"),
                              ("max_age", self.max_age is None or self.max_age > 0, "> 0")):
            value = getattr(self, key)
            if value is not None and not (isinstance(value, int | float)
                                          and math.isfinite(value) and ok):
                raise DesignError(f"network.{key}: expected a finite number {what}, "
                                  f"got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise DesignError(f"network.seed: expected an integer >= 0, got {self.seed!r}")
        return self


def parse_network(table: Any, values: dict[str, Any] | None = None) -> NetworkSettings | None:
    """The :class:`NetworkSettings` of a ``[network]`` table (None: no section), from its
    ``values`` checked against :data:`NETWORK_KEYS` (:func:`petal.design.values.section_values`,
    which the loader calls: the schema lists these keys, so this module cannot)."""
    if table is None:
        return None
    if not isinstance(table, dict) or values is None:
        raise DesignError(f"network: expected a table [network], got {str(table)[:40]!r}")
    return NetworkSettings(**values).checked()
