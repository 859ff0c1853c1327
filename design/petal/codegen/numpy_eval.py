"""Evaluate a CasADi SX function over many samples at once, with numpy.

A recorded run has up to hundreds of thousands of samples. ``Function.map(N)`` over all of
them costs seconds to build and more to call; this module runs the function's instruction list
(read by :mod:`.instructions`, the list :mod:`.c_printer` prints as C) once per chunk of
samples (:class:`.options.NumpyOptions`), each instruction one numpy operation on a column of
samples. Arithmetic (+ − × ÷, squares, comparisons, sign)
is the same IEEE operation as in CasADi's virtual machine, and so are ``sin``, ``cos`` and
``exp``: numpy calls the C library for them, except ``exp`` on a CPU with AVX-512, where numpy
has its own vector ``exp`` that differs from the C library's in the last bit for about 5 % of
arguments. There ``exp`` is the C library's, called value by value (:func:`_exp`). Functions
with an operation this evaluator does not know are evaluated by CasADi, in chunks of one cached
``map``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from .instructions import Program
from .options import NumpyOptions


def _libm_exp(a: np.ndarray) -> np.ndarray:
    """exp by the C library (Python's ``math.exp``), value by value: about 0.1 µs a value."""
    a = np.asarray(a, float)
    return np.fromiter(map(math.exp, a.ravel().tolist()), float, a.size).reshape(a.shape)


def _numpy_exp_is_libm() -> bool:
    """Whether numpy's ``exp`` has the C library's bits on this CPU (a fixed probe)."""
    probe = np.random.default_rng(0).normal(size=4096) * 5
    return bool(np.array_equal(np.exp(probe), _libm_exp(probe)))


_exp = np.exp if _numpy_exp_is_libm() else _libm_exp
#: Each operation as numpy (the same IEEE operation as CasADi's virtual machine).
OPERATIONS = {"OP_SIN": np.sin, "OP_COS": np.cos, "OP_TAN": np.tan, "OP_EXP": _exp,
              "OP_LOG": np.log, "OP_SQRT": np.sqrt, "OP_FABS": np.abs, "OP_TANH": np.tanh,
              "OP_NEG": np.negative, "OP_SQ": np.square, "OP_SIGN": np.sign,
              "OP_TWICE": lambda a: a + a, "OP_INV": lambda a: 1.0 / a,
              "OP_ASSIGN": lambda a: a, "OP_NOT": lambda a: (a == 0).astype(float),
              "OP_ADD": np.add, "OP_SUB": np.subtract, "OP_MUL": np.multiply,
              "OP_DIV": np.divide, "OP_FMIN": np.fmin, "OP_FMAX": np.fmax, "OP_POW": np.power,
              "OP_CONSTPOW": np.power,
              "OP_LT": lambda a, b: (a < b).astype(float), "OP_LE": lambda a, b: (a <= b) * 1.0,
              "OP_EQ": lambda a, b: (a == b) * 1.0, "OP_NE": lambda a, b: (a != b) * 1.0,
              "OP_AND": lambda a, b: ((a != 0) & (b != 0)) * 1.0,
              "OP_OR": lambda a, b: ((a != 0) | (b != 0)) * 1.0,
              "OP_IF_ELSE_ZERO": lambda c, v: np.where(c != 0, v, 0.0)}


def evaluate(f: ca.Function, *inputs: np.ndarray, outputs: Sequence[int] | None = None,
             options: NumpyOptions | None = None) -> list[np.ndarray]:
    """The outputs of ``f`` (those numbered in ``outputs``, default all) at every sample.

    Input ``i`` is an array (T,) or (T, numel_i); each output comes back dense as (T, numel),
    samples along axis 0 (a transposed view of a (numel, T) array)."""
    chunk = (options or NumpyOptions()).chunk
    cols = [np.asarray(v, float).reshape(len(v), -1) for v in inputs]
    T = len(cols[0])
    wanted = list(range(f.n_out())) if outputs is None else list(outputs)
    result = [np.zeros((f.numel_out(i), T)) for i in wanted]
    program = Program(f) if f.is_a("SXFunction") else None
    run = (_numpy_chunk(program) if program is not None and _supported(program)
           else _casadi_chunk(f, min(chunk, T)))
    for k in range(0, T, chunk):
        rows = [np.ascontiguousarray(c[k:k + chunk].T) for c in cols]   # a row per entry
        run(rows, wanted, [r[:, k:k + chunk] for r in result])
    return [r.T for r in result]


def _supported(program: Program) -> bool:
    """Whether numpy evaluates every operation of ``program`` (else CasADi's ``map`` does)."""
    return program.dense_inputs() and program.operations() <= OPERATIONS.keys()


def _numpy_chunk(program: Program):
    """A chunk runner of the instruction list, writing output ``wanted[j]`` into
    ``targets[j]`` (numel × chunk): one numpy operation per instruction on a row of samples."""

    def run(rows: list[np.ndarray], wanted: list[int], targets: list[np.ndarray]) -> None:
        values = program.evaluate(rows, OPERATIONS, float, outputs=wanted)
        for i, target in zip(wanted, targets, strict=True):
            for entry, value in enumerate(values[i]):
                target[entry] = value

    return run


def _casadi_chunk(f: ca.Function, size: int):
    """A chunk runner calling one cached ``f.map(size)`` (the last chunk zero-padded)."""
    mapped = f.map(size)

    def run(rows: list[np.ndarray], wanted: list[int], targets: list[np.ndarray]) -> None:
        n = rows[0].shape[1]
        out = mapped(*[np.hstack([r, np.zeros((len(r), size - n))]) for r in rows])
        out = out if isinstance(out, tuple | list) else [out]
        for i, target in zip(wanted, targets, strict=True):
            target[:] = np.array(ca.densify(out[i]))[:, :n]

    return run
