"""Which backend runs a simulation: one default everywhere (``"auto"``), the compiled C runtime
where a C compiler is found, else CasADi's virtual machine with a one-line notice.

``petal.simulate``, ``petal.verify``, ``petal.verification.envelope.envelope`` and the CLI's
``simulate``, ``verify`` and ``envelope`` take ``backend="auto"`` by default; ``"c"`` and
``"casadi"`` name one. Both give the same states (tests/verification/test_claims.py compares
their reports); the C backend is several times faster (``petal verify sarkar-kar-3x3``: 14.5 s
on CasADi, 3.3 s compiled and recorded, 0.9 s compiled and measured, README's sweep table).
"""

from __future__ import annotations

import shutil
import sys

from .._escape import one_line
from ..errors import DesignError
from ..native.compiler import COMPILER

BACKENDS = ("auto", "c", "casadi")

_noticed = False


def resolve_backend(backend: str) -> str:
    """``"c"`` or ``"casadi"`` for ``backend`` (one of :data:`BACKENDS`): ``"auto"`` is the C
    backend when :data:`COMPILER` is on PATH, else CasADi, said once per process on stderr."""
    global _noticed
    if backend not in BACKENDS:
        raise DesignError(f"backend: {one_line(repr(backend))} is not one of "
                          f"{', '.join(BACKENDS)}")
    if backend != "auto":
        return backend
    if shutil.which(COMPILER):
        return "c"
    if not _noticed:
        print(f"petal: no C compiler ({COMPILER}) on PATH: the CasADi backend runs instead "
              "(slower; install a C compiler for the compiled one)", file=sys.stderr)
        _noticed = True
    return "casadi"
