"""Design values checked against their schema entry (:mod:`petal.design.schema`): type, range and
choices come from the table, so the loader states each rule once.

Every refusal is a one-line :class:`~petal.errors.DesignError` naming the dotted key and the
value, e.g. ``gains.delta: must be > 0, got -1``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._escape import short_repr
from ..errors import DesignError
from .schema import SCHEMA
from .schema_keys import Key, bound_text


def entry(dotted: str) -> Key:
    """The schema entry of a dotted key (``"gains.delta"``, ``"name"``)."""
    section, _, key = dotted.rpartition(".")
    return SCHEMA[section][key]


def finite(v: int | float) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:   # an integer beyond the double range
        return False


def checked_number(v: Any, where: str, spec: Key) -> float:
    """``v`` as a float inside the range of ``spec``, else a :class:`DesignError`."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not finite(v):
        raise DesignError(f"{where}: expected a finite number, got {short_repr(v)}")
    low, high = spec.low, spec.high
    if low is not None and (v <= low if spec.open_low else v < low):
        raise DesignError(f"{where}: must be {'>' if spec.open_low else '≥'} "
                          f"{bound_text(low)}, got {v:g}")
    if high is not None and (v >= high if spec.open_high else v > high):
        raise DesignError(f"{where}: must be {'<' if spec.open_high else '≤'} "
                          f"{bound_text(high)}, got {v:g}")
    return float(v)


def checked_int(v: Any, where: str, spec: Key) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise DesignError(f"{where}: expected an integer, got {short_repr(v)}")
    if (spec.low is not None and v < spec.low) or (spec.high is not None and v > spec.high):
        raise DesignError(f"{where}: expected an {spec.scalar_kind}, got {short_repr(v)}")
    return v


def checked(v: Any, where: str, spec: Key) -> Any:
    """A scalar design value checked by its entry's type (None stays None for an optional
    key without a default)."""
    if v is None and spec.default is None:
        return None
    if spec.type == "number":
        return checked_number(v, where, spec)
    if spec.type == "int":
        return checked_int(v, where, spec)
    if spec.type == "bool":
        if not isinstance(v, bool):
            raise DesignError(f"{where}: expected true or false, got {short_repr(v)}")
        return v
    if spec.type == "choice":
        if not isinstance(v, str) or v not in spec.choices:
            raise DesignError(f"{where}: {short_repr(v)} is not one of {', '.join(spec.choices)}")
        return v
    raise TypeError(f"{where}: {spec.type} values are read by their section")


def section_values(data: dict, section: str, prefix: str | None = None) -> dict[str, Any]:
    """Every key of ``section`` (dotted, "" the top level) in design data ``data``, defaults
    filled in and scalars checked against the schema; composite values are returned as
    written. ``prefix`` names the keys in errors (default: the section)."""
    table = data
    for part in section.split(".") if section else []:
        table = table.get(part, {})
    shown = section if prefix is None else prefix
    out = {}
    for key, spec in SCHEMA[section].items():
        v = table.get(key, spec.default)
        where = f"{shown}.{key}" if shown else key
        out[key] = checked(v, where, spec) if spec.is_scalar else v
    return out


def points(v: Any, n: int, where: str, spec: Key) -> np.ndarray:
    """``n`` points [x, y], coordinates inside the range of ``spec``."""
    if not isinstance(v, list) or len(v) != n:
        got = len(v) if isinstance(v, list) else repr(v)
        raise DesignError(f"{where}: expected {n} points [x, y] (one per robot), got {got}")
    out = np.zeros((n, 2))
    for i, p in enumerate(v):
        if not isinstance(p, list) or len(p) != 2:
            raise DesignError(f"{where}[{i}]: expected a point [x, y], got {short_repr(p)}")
        out[i] = [checked_number(x, f"{where}[{i}]", spec) for x in p]
    return out


def numbers(v: Any, count: int, where: str, spec: Key, *, scalar_repeats: bool) -> tuple:
    """``count`` numbers in the range of ``spec``: a list of that length, or (with
    ``scalar_repeats``) one number standing for all of them."""
    if isinstance(v, list):
        if len(v) != count:
            raise DesignError(f"{where}: expected {count} values, got {len(v)}")
        return tuple(checked_number(x, f"{where}[{i}]", spec) for i, x in enumerate(v))
    if not scalar_repeats:
        raise DesignError(f"{where}: expected a list of {count} numbers, got {short_repr(v)}")
    return (checked_number(v, where, spec),) * count


def text(value: Any, where: str, spec: Key, *, allow_newlines: bool) -> str:
    """A design text field: a string of at most ``spec.high`` printable characters (tab and
    newline allowed where ``allow_newlines``), so that no sink ever meets a control character."""
    if not isinstance(value, str):
        raise DesignError(f"{where}: expected a string, got {type(value).__name__}")
    if len(value) > spec.high:
        raise DesignError(f"{where}: {len(value)} characters, more than {spec.high:g}")
    allowed = "\t\n" if allow_newlines else ""
    bad = next((c for c in value if not c.isprintable() and c not in allowed), None)
    if bad is not None:
        raise DesignError(f"{where}: contains the control character U+{ord(bad):04X}")
    return value
