"""The options of each backend of the code generator, one small dataclass per output kind,
every option documented here (what SymForce's ``*_config`` dataclasses are to its backends).

* :class:`CodegenOptions` — the scalar C of a design (``petal generate``, every build):
  ``precision``, ``prefix`` and ``form``;
* :class:`LaneOptions` — the vector C of several runs at once (:mod:`.lanes`): ``lanes``;
* :class:`NumpyOptions` — the numpy evaluation over many samples (:mod:`.numpy_eval`):
  ``chunk``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from .._escape import check_c_prefix, default_c_prefix
from ..errors import DesignError
from ..native.abi import LANES

if TYPE_CHECKING:
    from ..design import Design

PRECISIONS = ("double", "float")
FORMS = ("straight", "structured", "auto")


@dataclass(frozen=True)
class CodegenOptions:
    """Options of one C output.

    precision: ``"double"`` or ``"float"`` (the type of every real, constant and math call);
    prefix: the C identifier prefix of every symbol (default: the design name with
    non-identifier characters turned into ``_``, see :func:`petal._escape.default_c_prefix`). An
    explicit prefix must be a valid, non-reserved C identifier that does not collide with the
    runtime's ``petal_*`` symbols (:func:`petal._escape.check_c_prefix`);
    form: how ``<prefix>_control`` and the plant model are written: ``"straight"`` (the
    default: the CasADi law unrolled, size ∝ n), ``"structured"`` (loops over constant tables
    around the per-robot step's kernels, size independent of n: :mod:`.structured_c`) or
    ``"auto"`` (structured from :data:`.structured_c.CROSSOVER` robots on, where it is the
    faster call, and for a design it carries).
    """

    precision: str = "double"
    prefix: str | None = None
    form: str = "straight"

    def resolved_prefix(self, design: Design) -> str:
        if self.prefix is None:
            return default_c_prefix(design.name)
        return check_c_prefix(self.prefix, "--prefix")

    def checked(self) -> CodegenOptions:
        """These options, or a :class:`DesignError` naming a precision that is not one."""
        if self.precision not in PRECISIONS:
            raise DesignError(f"precision: {self.precision!r} is not double or float")
        if self.form not in FORMS:
            raise DesignError(f"form: {self.form!r} is not straight, structured or auto")
        return self


@dataclass(frozen=True)
class LaneOptions:
    """Options of the vector C (always double).

    lanes: runs per vector, the lane count of the measuring loop the code is linked into
    (``PETAL_LANES`` of ``runtime/petal_measure.h``, :data:`petal.native.abi.LANES`: four
    doubles, one AVX register or two SSE2 registers). The emitted code checks it against the
    header at compile time.
    """

    lanes: int = LANES


@dataclass(frozen=True)
class NumpyOptions:
    """Options of the numpy evaluator.

    chunk: samples evaluated per pass of the instruction list (bounds the memory of one
    pass: chunk × the work vector's size doubles).
    """

    chunk: int = 16384
