"""A design-file key's type: :class:`Key` (type, range, default, unit, wording) and the
constructors the schema (:mod:`petal.design.schema`) and the sections that carry their own
keys (:mod:`petal.design.network`) build entries with."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

MAX_SEED = 2**63 - 1
"""The largest seed (numpy's SeedSequence takes any; a TOML integer is int64)."""

REQUIRED = object()

#: Value types the loader checks from the entry alone; the others ("composite") are read by
#: their section's builder, which still takes ranges and choices from the entry.
SCALAR_TYPES = ("number", "int", "bool", "choice")


@dataclass(frozen=True)
class Key:
    """One design-file key.

    ``type`` is ``number``, ``int``, ``bool``, ``choice``, ``text`` or ``composite``; ``low``
    and ``high`` bound numbers and ints (``open_low``/``open_high`` exclude the bound),
    ``choices`` the strings a ``choice`` accepts; ``form`` is the reference's wording of a
    composite value (``{}`` stands for the scalar's own wording, e.g. "{} or list per level").
    """

    type: str
    default: Any       # REQUIRED, None (optional, no default) or the default value
    unit: str
    doc: str
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    choices: tuple[str, ...] = ()
    form: str = ""

    @property
    def is_scalar(self) -> bool:
        """Checked by the loader from this entry alone (a composite ``form`` is read by its
        section's builder, with this entry's range)."""
        return self.type in SCALAR_TYPES and not self.form

    @property
    def scalar_kind(self) -> str:
        """The value's type and range as the reference writes it, e.g. ``number in (0, 1e6]``."""
        if self.type == "choice":
            return " | ".join(f'"{c}"' for c in self.choices)
        if self.type not in ("number", "int"):
            return self.type
        low = None if self.low is None else bound_text(self.low)
        high = None if self.high is None or self.high >= MAX_SEED else bound_text(self.high)
        if low is not None and high is not None:
            return (f"{self.type} in {'(' if self.open_low else '['}{low}, {high}"
                    f"{')' if self.open_high else ']'}")
        if low is not None:
            return f"{self.type} {'>' if self.open_low else '≥'} {low}"
        if high is not None:
            return f"{self.type} {'<' if self.open_high else '≤'} {high}"
        return self.type

    @property
    def kind(self) -> str:
        """The reference's type column."""
        return self.form.format(self.scalar_kind) if self.form else self.scalar_kind


def bound_text(value: float) -> str:
    """A range bound as the reference writes it: 10000, 0.2, 1e6, 1e-6."""
    if float(value).is_integer() and abs(value) < 1e5:
        return str(int(value))
    return f"{value:g}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


def number(default: Any, unit: str, doc: str, *, low: float | None = None,
           high: float | None = None, open_low: bool = False, open_high: bool = False,
           form: str = "") -> Key:
    return Key("number", default, unit, doc, low, high, open_low, open_high, form=form)


def positive(default: Any, unit: str, doc: str, high: float | None = None, form: str = "") -> Key:
    """A number > 0 (at most ``high``)."""
    return number(default, unit, doc, low=0.0, high=high, open_low=True, form=form)


def integer(default: Any, unit: str, doc: str, low: int = 0, high: int = 2**63 - 1) -> Key:
    return Key("int", default, unit, doc, low, high)


def choice(default: Any, doc: str, *choices: str) -> Key:
    return Key("choice", default, "", doc, choices=choices)


def flag(default: bool, doc: str) -> Key:
    return Key("bool", default, "", doc)


def composite(form: str, default: Any, unit: str, doc: str, **bounds: Any) -> Key:
    return Key("composite", default, unit, doc, form=form, **bounds)
