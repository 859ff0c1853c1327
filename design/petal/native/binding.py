"""A loaded host library of a design, bound with ctypes: the compiled controller and the
runtime's closed loops (continuous and sampled) on numpy arrays.

:class:`CompiledDesign` knows the library's symbols (``<prefix>_control``,
``<prefix>_host_model``, the runtime's ``petal_*``) and the structures of ``runtime/petal.h``
(:mod:`.abi`); it knows nothing of CasADi. :func:`petal.codegen.host.build` builds the library
and returns one.
"""

from __future__ import annotations

import ctypes
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import abi

if TYPE_CHECKING:
    from ..design import Design
    from ..model.plant import Plant


def record_rows(steps: int, phase: int, every: int) -> int:
    """Rows recorded over ``steps`` steps: those with k ≥ phase and (k − phase) % every == 0."""
    return max(0, (steps - phase + every - 1) // every)


def record_buffers(rows: int, n: int, dtype=np.float64) -> tuple[dict, abi.Records]:
    """Zeroed record arrays (rows × 2n, or n for theta/thetadot) and the ``petal_records``
    pointing at them."""
    rec = {name: np.zeros((rows, n if name.startswith("theta") else 2 * n), dtype)
           for name in abi.RECORD_FIELDS}
    return rec, abi.Records(*(rec[name].ctypes.data for name in abi.RECORD_FIELDS))


@dataclass(eq=False)
class CompiledDesign:
    """A loaded host build: ``control`` and ``simulate`` on numpy arrays; ``form``: the form
    of its controller and plant C (``"straight"`` with the fused stage, or ``"structured"``:
    :func:`petal.codegen.host.host_form`)."""

    design: Design
    plant: Plant
    precision: str
    path: Path
    prefix: str
    form: str = "straight"

    def __post_init__(self):
        self.lib = ctypes.CDLL(str(self.path))
        self.dtype = np.float64 if self.precision == "double" else np.float32
        real = ctypes.c_double if self.precision == "double" else ctypes.c_float
        self._real = real
        ptr = ctypes.c_void_p
        self._control = getattr(self.lib, f"{self.prefix}_control")
        self._control.restype = ctypes.c_int
        self.velocity = self.design.actuation.velocity
        self.stateful = self.design.gains.super_twisting   # control(…, v) -> (U, v_next)
        self._control.argtypes = ([real, ptr, ptr, ptr] if self.velocity else
                                  [real, ptr, ptr, ptr, ptr, ptr] + [ptr] * self.stateful)
        self._model = ctypes.c_void_p.in_dll(self.lib, f"{self.prefix}_host_model")
        self.model = ctypes.addressof(self._model)   # a const petal_model * of the runtime
        self.lib.petal_work_size.restype = ctypes.c_size_t
        self.lib.petal_work_size.argtypes = [ptr]
        self.lib.petal_simulate.restype = ctypes.c_int
        self.lib.petal_simulate.argtypes = [ptr, real, ctypes.c_long, ctypes.c_long,
                                            ctypes.c_long, ctypes.c_long, ptr, ptr, ptr,
                                            ctypes.POINTER(ctypes.c_long)]
        self.n = self.design.n_robots

    def _arr(self, v, size: int, what: str = "input") -> np.ndarray:
        """``v`` as a contiguous 1-D array of ``size`` reals, converted explicitly; anything
        else (another shape, e.g. a (2, n) array that would be read in the wrong layout;
        complex, object or text values) is a ValueError naming ``what``."""
        a = np.asarray(v)
        if a.dtype.kind not in "biuf":
            raise ValueError(f"{what}: expected real numbers, got dtype {a.dtype}")
        if a.shape != (size,):
            raise ValueError(f"{what}: expected shape ({size},), got {a.shape}")
        return np.ascontiguousarray(a, dtype=self.dtype)

    def _inputs(self, inputs: tuple) -> list[np.ndarray]:
        """The controller's array inputs checked: (X, Xdot, theta, thetadot) of a torque design,
        (X, theta) of a velocity design (``robot.interface`` twist or wheel_speed)."""
        n = self.n
        names = ("X", "theta") if self.velocity else ("X", "Xdot", "theta", "thetadot")
        names += ("v",) * self.stateful
        if len(inputs) != len(names):
            raise TypeError(f"{self.prefix}_control takes t, {', '.join(names)} "
                            f"({len(inputs)} arrays given)")
        return [self._arr(v, n if name.startswith("theta") else 2 * n, name)
                for v, name in zip(inputs, names, strict=True)]

    def control_raw(self, t, *inputs, U=None) -> tuple[int, np.ndarray]:
        """(return code, U) of ``control(t, X, Xdot, theta, thetadot)`` (a velocity design:
        ``control(t, X, theta)``); U is left as given (zeros by default) unless the code is
        OK."""
        n = self.n
        if len(inputs) == (3 if self.velocity else 5 + self.stateful) and U is None:
            *inputs, U = inputs   # U given positionally
        args = self._inputs(tuple(inputs))
        out = np.zeros(2 * n, self.dtype) if U is None else self._arr(U, 2 * n, "U").copy()
        if self.stateful:   # v is read and replaced in place: the copy _inputs made
            args[-1] = args[-1].copy()
        rc = self._control(self._real(t), *(a.ctypes.data for a in args), out.ctypes.data)
        if self.stateful:
            return rc, (out, args[-1])
        return rc, out

    def control(self, t, *inputs) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """U = controller(t, X, Xdot, theta, thetadot), or (t, X, theta) for a velocity design;
        a super-twisting design's (t, X, Xdot, theta, thetadot, v) -> (U, v_next). ValueError
        on non-finite input."""
        rc, U = self.control_raw(t, *inputs)
        if rc != abi.OK:
            raise ValueError(f"{self.prefix}_control returned {rc} ({abi.describe(rc)})")
        return U

    def control_measured(self, t: float, y: np.ndarray, U: np.ndarray) -> bool:
        """The controller on a measurement ``y`` = [X, Xdot, theta, thetadot] (6n contiguous
        reals of the library's type), writing ``U`` (2n) in place: True when it returned OK
        (U untouched otherwise). No copy: the loop of a physics engine calls it every period."""
        n, size = self.n, np.dtype(self.dtype).itemsize
        at = y.ctypes.data
        parts = ((at, at + 4 * n * size) if self.velocity else
                 (at, at + 2 * n * size, at + 4 * n * size, at + 5 * n * size))
        rc = self._control(self._real(t), *parts, U.ctypes.data)
        return rc == abi.OK

    def stateful_runner(self, dt: float, steps_per_period: int, delay: int, quantum: float,
                        noise: np.ndarray | None, velocities: str = "measured"
                        ) -> StatefulSampledRun:
        """The sampled-data loop of a super-twisting design, or of one whose velocities are
        estimated (``velocities``), whose state the runtime's stateless stepper cannot carry:
        :class:`StatefulSampledRun`."""
        return StatefulSampledRun(self, dt, steps_per_period, delay, quantum, noise,
                                  velocities)

    def safety_filter(self, X, Xdot, a_nom) -> tuple[np.ndarray, np.ndarray]:
        """(a, diag) of the compiled ``<prefix>_safety_filter`` (a design with ``[safety]``):
        the filter the controller applies, the CasADi reference's bits in double."""
        n = self.n
        args = [self._arr(X, 2 * n, "X"), self._arr(Xdot, 2 * n, "Xdot"),
                self._arr(a_nom, 2 * n, "a_nom")]
        a, diag = np.zeros(2 * n, self.dtype), np.zeros(4, self.dtype)
        getattr(self.lib, f"{self.prefix}_safety_filter")(
            *(ctypes.c_void_p(v.ctypes.data) for v in (*args, a, diag)))
        return a, diag

    def run(self, x, dt: float, n_steps: int, record_every: int = 1, progress=None,
            chunk: int = 20000, stop_on_nonfinite: bool = False):
        """Integrate from state ``x``; returns (list of record dicts, final state). With
        ``stop_on_nonfinite`` a controller that refuses a non-finite state ends the run with
        the records made so far (a diverged run) instead of raising. With ``progress`` the
        chunks (at most ``chunk`` steps) are sized to about a second each, so that a slow
        design's bar still moves (t_k = k·dt: the chunking changes no bit)."""
        _check_run_args(dt, n_steps, record_every, chunk)
        x = self.full_state(x)
        work = np.zeros(self.lib.petal_work_size(self.model), self.dtype)
        n, chunks, k = self.n, [], 0
        size = chunk if progress is None else min(chunk, 500)
        while k < n_steps:
            steps = min(size, n_steps - k)
            started = time.perf_counter()
            phase = (-k) % record_every
            rows = record_rows(steps, phase, record_every)
            rec, records = record_buffers(rows, n, self.dtype)
            done = ctypes.c_long(0)
            rc = self.lib.petal_simulate(self.model, self._real(dt), k, steps,
                                         record_every, phase, x.ctypes.data, work.ctypes.data,
                                         ctypes.byref(records), ctypes.byref(done))
            if rc in abi.NONFINITE and stop_on_nonfinite:
                kept = record_rows(done.value, phase, record_every)
                chunks.append({key: v[:kept].astype(np.float64) for key, v in rec.items()})
                return chunks, self.plant_state(x)
            if rc != abi.OK:
                raise RuntimeError(f"petal_simulate failed with code {rc} at step "
                                   f"{k + done.value}")
            chunks.append({key: v.astype(np.float64) for key, v in rec.items()})
            k += steps
            if progress is not None:
                progress.update(k * dt)
                per_step = (time.perf_counter() - started) / steps
                size = int(min(chunk, max(100, 1.0 / max(per_step, 1e-9))))
        return chunks, self.plant_state(x)

    def sampled_runner(self, dt: float, steps_per_period: int, delay: int, quantum: float,
                       noise: np.ndarray | None) -> SampledRun:
        """The runtime's sampled-data loop (``petal_simulate_sampled``) of this library, with
        its work (the measurement delay line) kept from one call to the next."""
        return SampledRun(self, dt, steps_per_period, delay, quantum, noise)

    def full_state(self, x) -> np.ndarray:
        """The state the library integrates from the plant state ``x``: a lifted plant's
        constants appended (:mod:`petal.codegen.lifted_plant`), a contiguous copy."""
        a = np.asarray(x)
        if self.plant.constants and a.shape == (self.plant.core_states,):
            a = np.concatenate([a, self.plant.constants])
        return self._arr(a, self.plant.n_states, "x").copy()

    def plant_state(self, x: np.ndarray) -> np.ndarray:
        """The plant state of an integrated state (a lifted plant's constants dropped)."""
        return x[:self.plant.core_states].astype(np.float64)

    def simulate(self, x0, dt: float, n_steps: int, record_every: int = 1) -> dict:
        """Records (X, Xdot, theta, thetadot, U at every record_every-th step) and x_final."""
        chunks, x = self.run(x0, dt, n_steps, record_every)
        out = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
        out["x_final"] = x
        return out


class SampledRun:
    """Whole control periods of one sampled-data run on a library (docs/c-abi.md): one
    controller call per period on the delayed, noisy, quantised measurement, the torque held
    over the period's RK4 steps. Calls continue the run (the delay line lives in the work)."""

    def __init__(self, lib: CompiledDesign, dt: float, steps_per_period: int, delay: int,
                 quantum: float, noise: np.ndarray | None):
        self.lib, self.dt, self.m = lib, dt, steps_per_period
        ptr = ctypes.c_void_p
        self._fn = lib.lib.petal_simulate_sampled
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ptr, ctypes.c_double, ptr, ctypes.c_long, ctypes.c_long,
                             ctypes.c_long, ctypes.c_long, ptr, ptr, ptr, ptr,
                             ctypes.POINTER(ctypes.c_long)]
        size = lib.lib.petal_sampled_work_size
        size.restype, size.argtypes = ctypes.c_size_t, [ptr, ctypes.c_long]
        self.work = np.zeros(size(lib.model, delay))
        self.noise = None if noise is None else np.ascontiguousarray(noise)
        self.delay, self.quantum = delay, quantum

    def periods(self, x: np.ndarray, j: int, count: int, every: int, phase: int
                ) -> tuple[dict, np.ndarray, bool]:
        """Periods j … j + count − 1 from the integrated state ``x`` (advanced in place):
        (records of every ``every``-th step from ``phase``, the torque of each period, whether
        the run stopped at a non-finite measurement or torque: then what came before it)."""
        n = self.lib.n
        rows = record_rows(count * self.m, phase, every)
        rec, records = record_buffers(rows, n)
        U = np.zeros((count, 2 * n))
        spec = abi.Sampling(self.m, self.delay, self.quantum,
                            None if self.noise is None else self.noise[j:].ctypes.data)
        done = ctypes.c_long(0)
        rc = self._fn(self.lib.model, self.dt, ctypes.byref(spec), j, count, every, phase,
                      x.ctypes.data, self.work.ctypes.data, ctypes.byref(records),
                      U.ctypes.data, ctypes.byref(done))
        stopped = rc in abi.NONFINITE
        if rc != abi.OK and not stopped:
            raise RuntimeError(f"petal_simulate_sampled failed with code {rc}")
        if stopped:   # a non-finite measurement or torque: keep what was recorded
            rows_done = record_rows(done.value * self.m, phase, every)
            rec = {k: v[:rows_done] for k, v in rec.items()}
            U = U[:done.value]
        return rec, U, stopped


def _check_run_args(dt: float, n_steps: int, record_every: int, chunk: int) -> None:
    """Refuse run arguments the C stepper cannot honour (ValueError naming the argument)."""
    if isinstance(dt, bool) or not isinstance(dt, int | float) or not (
            math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: expected a finite number > 0, got {dt!r}")
    for name, value in (("n_steps", n_steps), ("record_every", record_every),
                        ("chunk", chunk)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
        if value > 2**62:
            raise ValueError(f"{name}: {value} is too large")


class StatefulSampledRun:
    """:class:`SampledRun`'s loop for a controller with a state (super-twisting's integral v,
    docs/c-abi.md): driven from Python, period by period, with the library's own pieces, as a
    firmware would: ``<prefix>_plant_output`` for the measurement, ``<prefix>_control`` with
    the caller's v (zero at the start), ``petal_rk4_held`` for the m RK4 steps of the plant
    with the torque held. The arithmetic is the runtime's sampled loop's (measurement, delay
    line, quantum ⌊v/δq + ½⌋ δq), so a stateless design run this way gives its bits.

    With estimated ``velocities`` the controller reads, in place of the measured Ẋ, θ̇, the
    estimate of the positions and headings it sees (:mod:`.estimator`: the library's
    ``<prefix>_differentiator_step`` per robot, or the difference quotient), each period's
    kept in ``estimates``."""

    def __init__(self, lib: CompiledDesign, dt: float, steps_per_period: int, delay: int,
                 quantum: float, noise: np.ndarray | None, velocities: str = "measured"):
        from .estimator import CompiledDifferentiator, DifferenceQuotient

        self.lib, self.dt, self.m, self.delay, self.quantum = (lib, dt, steps_per_period,
                                                               delay, quantum)
        self.noise = noise
        T = steps_per_period * dt
        self.estimator = {"differentiator": lambda: CompiledDifferentiator(
                              lib.lib, lib.prefix, lib.n, T),
                          "difference": lambda: DifferenceQuotient(T)}.get(
                              velocities, lambda: None)()
        self.estimates: list[np.ndarray] = []
        ptr = ctypes.c_void_p
        self._held = lib.lib.petal_rk4_held
        self._held.restype, self._held.argtypes = None, [ptr, ctypes.c_double, ptr, ptr, ptr]
        self._output = getattr(lib.lib, f"{lib.prefix}_plant_output")
        self._output.restype, self._output.argtypes = None, [ptr] * 5
        self.work = np.zeros(lib.lib.petal_work_size(lib.model))
        n = lib.n
        self.v = np.zeros(2 * n)
        self.integrals: list[np.ndarray] = []   # the v each period read, in order
        self.line: list[np.ndarray] = []
        self._y = np.zeros(6 * n)
        self._at = [self._y.ctypes.data + k * 8 * n for k in (0, 2, 4, 5)]

    def _outputs(self, x: np.ndarray) -> np.ndarray:
        self._output(x.ctypes.data, *self._at)
        return self._y.copy()

    def _measure(self, x: np.ndarray, j: int) -> np.ndarray:
        n = self.lib.n
        y = self._outputs(x)
        if self.noise is not None:
            y = y + self.noise[j]
        if self.quantum:
            y[:2 * n] = np.floor(y[:2 * n] / self.quantum + 0.5) * self.quantum
        return y

    def periods(self, x: np.ndarray, j: int, count: int, every: int, phase: int
                ) -> tuple[dict, np.ndarray, bool]:
        """As :meth:`SampledRun.periods` (records of the true outputs at every ``every``-th
        step start from ``phase``, the held torque, each period's torque, whether it stopped)."""
        n, m = self.lib.n, self.m
        rows, U_rows = [], np.zeros((count, 2 * n))
        for p in range(count):
            y = self._measure(x, j + p)
            if self.delay:
                if not self.line:   # the delay line starts full of the first measurement
                    self.line = [y] * self.delay
                seen, self.line = self.line[0], self.line[1:] + [y]
            else:
                seen = y
            if self.estimator is not None:
                rc, velocity = self.estimator.step(np.concatenate([seen[:2 * n],
                                                                   seen[4 * n:5 * n]]))
                if rc != abi.OK:
                    return self._records(rows, every, phase), U_rows[:p], True
                seen = np.concatenate([seen[:2 * n], velocity[:2 * n], seen[4 * n:5 * n],
                                       velocity[2 * n:]])
                self.estimates.append(velocity)
            rc, out = self.lib.control_raw(
                (j + p) * m * self.dt, seen[:2 * n], seen[2 * n:4 * n],
                seen[4 * n:5 * n], seen[5 * n:], *((self.v,) if self.lib.stateful else ()))
            if rc != abi.OK:
                if rc in abi.NONFINITE:
                    return self._records(rows, every, phase), U_rows[:p], True
                raise RuntimeError(f"{self.lib.prefix}_control failed with code {rc}")
            U, v_next = out if self.lib.stateful else (out, self.v)
            self.integrals.append(self.v)
            self.v = v_next
            U_rows[p] = U
            for _ in range(m):
                rows.append(np.concatenate([self._outputs(x), U]))
                self._held(self.lib.model, self.dt, U.ctypes.data, x.ctypes.data,
                           self.work.ctypes.data)
        return self._records(rows, every, phase), U_rows, False

    def _records(self, rows: list, every: int, phase: int) -> dict:
        n = self.lib.n
        a = np.array(rows[phase::every]).reshape(-1, 8 * n)
        return {"X": a[:, :2 * n], "Xdot": a[:, 2 * n:4 * n], "theta": a[:, 4 * n:5 * n],
                "thetadot": a[:, 5 * n:6 * n], "U": a[:, 6 * n:]}
