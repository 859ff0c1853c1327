"""The measuring loop of a library, bound with ctypes: ``petal_measure`` (one run) and
``petal_measure_lanes`` (:data:`~.abi.LANES` runs at once) of ``runtime/petal_measure.h``.

:class:`MeasuringLoop` holds the probe's parameters (the levels' component offsets, reaching
bands, λ_k, torque limits, the requirements' signal function) and makes a run's output buffers;
a run returns those buffers, the raw reductions the C loop wrote, and
:mod:`petal.simulation.measured` reads them as a :class:`~petal.simulation.measured.Measures`.

Each run has its radius R of close pairs and a pair table of :func:`~.abi.pair_slots` slots
for ``pairs`` pairs: a run whose table fills is refused (``PETAL_MEASURE_PAIRS_FULL``:
:class:`PairTableFull`, or that code for a lane), never cut short silently.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

import numpy as np

from . import abi


def has_lanes(lib: ctypes.CDLL, prefix: str) -> bool:
    """Whether ``lib`` holds the lane-parallel stage and probe of ``prefix``."""
    return hasattr(lib, f"{prefix}_stage_lanes") and hasattr(lib, f"{prefix}_probe_lanes")


def default_pairs(n_robots: int) -> int:
    """The pairs a run's table holds at first: 8 n + 64 (a formation keeps a few neighbours
    within R; a run that meets more is measured again with a larger table). O(n)."""
    return 8 * n_robots + 64


class PairTableFull(RuntimeError):
    """A measured run met more pairs within its radius than its pair table holds."""


class MeasuringLoop:
    """The measuring loop of the library ``lib`` (symbols of ``prefix``) for a team of
    ``n_robots``: ``first`` the L + 1 component offsets of the levels, ``band`` and ``lam``
    their reaching bands and λ_k, ``limits`` the 2n torque limits (None: none), ``potential``
    whether the probe carries F_pot; ``n_signals`` the requirements' signals per sample; runs of
    ``n_steps`` RK4 steps of ``dt`` measured every ``every`` steps and at the end."""

    def __init__(self, lib: ctypes.CDLL, prefix: str, n_robots: int, *, first: Sequence[int],
                 band: Sequence[float], lam: Sequence[float], limits: Sequence[float] | None,
                 potential: bool, n_signals: int, dt: float, n_steps: int, every: int,
                 divergence_limit: float):
        self.lib, self.prefix, self.n = lib, prefix, n_robots
        self.dt, self.n_steps, self.every = dt, n_steps, every
        self.levels, self.n_signals = len(lam), n_signals
        self.samples = len(range(0, n_steps, every)) + 1
        # the arrays the probe points into live as long as the loop
        self._first = np.array(first, np.intc)
        self._band, self._lam = np.array(band, float), np.array(lam, float)
        self._limits = None if limits is None else np.array(limits, float)
        probe_fn = ctypes.cast(getattr(lib, f"{prefix}_probe"), ctypes.c_void_p)
        signals_fn = (ctypes.cast(getattr(lib, f"{prefix}_signals"), ctypes.c_void_p).value
                      if n_signals else None)
        self.probe = abi.Probe(probe_fn.value, self.levels, self._first.ctypes.data,
                               self._band.ctypes.data, self._lam.ctypes.data, int(potential),
                               None if self._limits is None else self._limits.ctypes.data,
                               divergence_limit, signals_fn, n_signals)
        self.model = ctypes.addressof(ctypes.c_void_p.in_dll(lib, f"{prefix}_host_model"))
        ptr = ctypes.c_void_p
        for name, res in (("petal_measure_work_size", ctypes.c_size_t),
                          ("petal_probe_size", ctypes.c_size_t), ("petal_measure", ctypes.c_int)):
            getattr(lib, name).restype = res
        lib.petal_measure_work_size.argtypes = [ptr, ptr]
        lib.petal_probe_size.argtypes = [ptr, ptr]
        lib.petal_measure.argtypes = [ptr, ptr, ctypes.c_double, ctypes.c_long, ctypes.c_long,
                                      ptr, ptr, ptr]
        self.lanes = has_lanes(lib, prefix)
        if self.lanes:
            lib.petal_measure_lanes_work_size.restype = ctypes.c_size_t
            lib.petal_measure_lanes_work_size.argtypes = [ptr] * 3
            lib.petal_measure_lanes.restype = ctypes.c_int
            lib.petal_measure_lanes.argtypes = [ptr, ptr, ptr, ctypes.c_double, ctypes.c_long,
                                                ctypes.c_long, *[ptr] * 4]
        self.size = lib.petal_probe_size(self.model, ctypes.byref(self.probe))

    def buffers(self, radius: float, pairs: int) -> tuple[dict, abi.Measures]:
        """A run's output arrays (``petal_measures``' fields: ``trace`` (7 L + 3) × S column by
        column, the pair table of ``pairs`` pairs within ``radius`` (O(pairs), not n × n), …)
        and the structure pointing at them."""
        n, L, samples = self.n, self.levels, self.samples
        slots = abi.pair_slots(pairs)
        buf = {"trace": np.zeros((abi.trace_width(L), samples)),
               "probe_first": np.zeros(self.size), "probe_last": np.zeros(self.size),
               "outputs_first": np.zeros(6 * n), "outputs_last": np.zeros(6 * n),
               "outputs_mid": np.zeros(6 * n), "level_peaks": np.zeros(2 * L),
               "peaks": np.zeros(4), "scale_peaks": np.zeros(2 * L + 1),
               "pair_robots": np.zeros((slots, 2), np.int_), "pair_min": np.zeros(slots),
               "pair_at": np.zeros(slots, np.int_), "last_above": np.zeros(2 * n, np.int_),
               "signals": np.zeros((self.n_signals, samples))}
        out = abi.Measures(buf["trace"].ctypes.data, samples,
                           *(buf[k].ctypes.data for k in abi.MEASURES_ARRAYS), samples // 2,
                           *(buf[k].ctypes.data for k in abi.MEASURES_PEAKS), radius, slots,
                           *(buf[k].ctypes.data for k in abi.MEASURES_PAIRS), 0, 0,
                           buf["signals"].ctypes.data if self.n_signals else None)
        buf["structure"] = out   # the pair count is the structure's (read by pair_rows)
        return buf, out

    @staticmethod
    def pair_rows(buf: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The filled slots of a run's pair table: (i, j, least square, first sample)."""
        filled = buf["pair_robots"][:, 0] >= 0
        if int(filled.sum()) != buf["structure"].pairs:
            raise RuntimeError("the pair table's count differs from its filled slots")
        robots = buf["pair_robots"][filled]
        return robots[:, 0], robots[:, 1], buf["pair_min"][filled], buf["pair_at"][filled]

    def measure(self, x: np.ndarray, radius: float, pairs: int) -> dict | None:
        """Measure one run from the integrated state ``x`` (a contiguous double array, advanced
        to the final state in place) with its pairs within ``radius`` in a table of ``pairs``:
        its buffers, or None when it diverged or its controller refused a non-finite value;
        :class:`PairTableFull` when more pairs came within R."""
        buf, out = self.buffers(radius, pairs)
        work = np.zeros(self.lib.petal_measure_work_size(self.model, ctypes.byref(self.probe)))
        rc = self.lib.petal_measure(self.model, ctypes.byref(self.probe), self.dt, self.n_steps,
                                    self.every, x.ctypes.data, work.ctypes.data,
                                    ctypes.byref(out))
        if rc == abi.PAIRS_FULL:
            raise PairTableFull(f"more than {pairs} pairs came within R = {radius:.6g} m")
        return buf if rc == abi.OK else None

    def measure_lanes(self, x: np.ndarray, radii, pairs: int) -> list[tuple[dict | None, int]]:
        """Measure :data:`~.abi.LANES` runs at once: ``x`` holds lane l's state in row l
        (advanced in place), ``radii`` its radius R; each lane's buffers (None for a lane that
        diverged, was refused or filled its table of ``pairs``) and return code (each lane's
        results are the bits of its run measured alone)."""
        lanes = abi.Lanes(abi.LANES, *(ctypes.cast(getattr(self.lib, f"{self.prefix}_{name}"
                                                           "_lanes"), ctypes.c_void_p).value
                                       for name in ("stage", "probe")))
        bufs = [self.buffers(float(radius), pairs) for radius in radii]
        outs = (abi.Measures * abi.LANES)(*(out for _, out in bufs))
        rc = np.zeros(abi.LANES, np.intc)
        work = np.zeros(self.lib.petal_measure_lanes_work_size(
            self.model, ctypes.byref(self.probe), ctypes.byref(lanes)))
        status = self.lib.petal_measure_lanes(self.model, ctypes.byref(self.probe),
                                              ctypes.byref(lanes), self.dt, self.n_steps,
                                              self.every, x.ctypes.data, work.ctypes.data, outs,
                                              rc.ctypes.data)
        if status != abi.OK:
            raise RuntimeError(f"petal_measure_lanes refused its arguments ({status})")
        for (buf, _), written in zip(bufs, outs, strict=True):
            buf["structure"] = written   # the array holds copies: their counts are the C's
        return [(buf if code == abi.OK else None, int(code))
                for (buf, _), code in zip(bufs, rc, strict=True)]
