"""``[certificate]`` of a design file: the boxes the interval certificate of reaching covers
(:mod:`.interval`, docs/verdicts.md)."""

from __future__ import annotations

from dataclasses import dataclass

from .._escape import short_repr
from ..errors import DesignError
from . import values

PARAMETERS = ("mass", "inertia", "offset", "axle", "wheel_radius")


@dataclass(frozen=True)
class CertificateSpec:
    """Relative ± errors of each robot parameter (``errors``: name -> fraction), the state
    ranges (turn rate θ̇, forward speed v; (lo, hi)), the bound on each component of the
    commanded acceleration, the margin η and the box budget."""

    errors: tuple[tuple[str, float], ...]
    turn_rate: tuple[float, float]
    speed: tuple[float, float]
    acceleration: float
    margin: float
    boxes: int

    def assumptions(self) -> list[str]:
        """The box, in words (what a proof over it assumes)."""
        out = [f"plant {k} within ±{100 * e:g} % of the model" for k, e in self.errors if e]
        out += ["any heading", f"turn rate in [{self.turn_rate[0]:g}, {self.turn_rate[1]:g}] rad/s",
                f"forward speed in [{self.speed[0]:g}, {self.speed[1]:g}] m/s",
                f"each commanded acceleration component within ±{self.acceleration:g} m/s²"]
        return out


def parse_certificate(table) -> CertificateSpec | None:
    """The ``[certificate]`` section (None without one)."""
    if table is None:
        return None
    v = values.section_values({"certificate": table}, "certificate")
    ranges = {}
    for key in ("turn_rate", "speed"):
        raw = v[key]
        spec = values.entry(f"certificate.{key}")
        if not isinstance(raw, list) or len(raw) != 2:
            raise DesignError(f"certificate.{key}: expected [lo, hi], got {short_repr(raw)}")
        lo, hi = (values.checked_number(x, f"certificate.{key}", spec) for x in raw)
        if not lo <= hi:
            raise DesignError(f"certificate.{key}: expected lo ≤ hi, got [{lo:g}, {hi:g}]")
        ranges[key] = (lo, hi)
    return CertificateSpec(tuple((k, float(v[k])) for k in PARAMETERS), ranges["turn_rate"],
                           ranges["speed"], float(v["acceleration"]), float(v["margin"]),
                           int(v["boxes"]))
