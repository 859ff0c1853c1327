"""Compile generated code with the runtime into a host shared library, and bind it (ctypes).

:func:`build` returns a :class:`CompiledDesign` whose ``control`` and ``simulate`` take and
return numpy arrays. Builds are cached by the sha256 of everything that goes into them
(generated sources, runtime sources, compiler and flags) under ``$PETAL_CACHE`` (default
``~/.cache/petal``) by :mod:`petal.cache`, which checks the cache's owner and mode and the
library's recorded sha256 before anything is loaded.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from ._escape import one_line
from ._io import prepare_output_folder, publish_files
from ._version import __version__
from .cache import cached_build
from .codegen import ERR_NONFINITE as NONFINITE_INPUT
from .codegen import ERR_NONFINITE_OUTPUT as NONFINITE_OUTPUT
from .codegen import CodegenOptions, GeneratedCode, generate
from .design import Design
from .errors import BuildError, ToolchainError
from .lifted_plant import lifted_for
from .model.plant import Plant, build_plant
from .runtime_files import RUNTIME_SOURCES, runtime_dir
from .stage import stage_source

WARNINGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion"]
HOST_FLAGS = ["-O2", "-fPIC", "-ffp-contract=off", "-fno-fast-math"]


@cache
def native_flags(cc: str = "cc") -> tuple[tuple[str, ...], str]:
    """(flags, identity) that tune a build to this machine's CPU: ``-O3 -march=native`` and
    the compiler's account of what native means here (``cc -march=native -Q --help=target``),
    which goes into the build-cache key so that a cache shared by different machines (a
    cluster's home folder) never hands one CPU's library to another. ``((), "")`` when the
    compiler cannot report it (no ``-march=native``, or not GCC's ``--help=target``).
    Contraction stays off (``-ffp-contract=off``), so the results are the same bits as the
    ``-O2`` build's (tests/sweeps/test_tuned_build.py)."""
    try:
        proc = subprocess.run([cc, "-march=native", "-Q", "--help=target"],
                              capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return (), ""
    if proc.returncode != 0 or not proc.stdout:
        return (), ""
    return ("-O3", "-march=native"), hashlib.sha256(proc.stdout.encode()).hexdigest()


HOST_BUILD_KIND = "host-build"
"""The kind recorded in the marker of a ``petal build -o DIR`` folder (see :mod:`petal._io`)."""


def compile_shared(code: GeneratedCode, precision: str, out_dir: Path,
                   extra_flags: list[str] | None = None, cc: str = "cc",
                   extra_sources: dict[str, str] | None = None,
                   runtime_sources: tuple[str, ...] = ("petal_stepper.c",)) -> Path:
    """Write ``code`` and compile it with the runtime into ``out_dir/lib<prefix>.so``;
    ``extra_sources`` (file name -> C text) are written next to it and compiled in, with the
    runtime's ``runtime_sources`` (their objects from the build cache: :func:`runtime_object`)."""
    code.write(out_dir)
    rt = runtime_dir()
    for name, text in (extra_sources or {}).items():
        (out_dir / name).write_text(text)
    extra = [out_dir / name for name in extra_sources or {}]
    flags = [*WARNINGS, *HOST_FLAGS, *(extra_flags or []), f"-DPETAL_REAL={precision}"]
    objects = [runtime_object(name, flags, cc) for name in runtime_sources]
    sources = [out_dir / f"{code.prefix}.c", out_dir / f"{code.prefix}_model.c", *extra]
    lib = out_dir / f"lib{code.prefix}.so"
    _run_compiler([cc, *flags, f"-I{rt}", f"-I{out_dir}", "-shared", "-o", str(lib),
                   *map(str, sources), *map(str, objects), "-lm"], cc)
    return lib


def runtime_object(name: str, flags: list[str], cc: str = "cc") -> Path:
    """The object of runtime source ``name`` compiled with ``flags`` (which define
    ``PETAL_REAL``), from the build cache: it reads only the runtime's own headers, so every
    design's library links the same object, compiled once."""
    rt = runtime_dir()
    h = hashlib.sha256(b"petal-runtime-object\0" + name.encode() + b"\0")
    for path in [rt / name, *sorted(rt.glob("*.h"))]:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(" ".join([cc, *flags]).encode())
    obj = Path(name).with_suffix(".o").name

    def compile_object(folder: Path) -> Path:
        _run_compiler([cc, *flags, f"-I{rt}", "-c", str(rt / name), "-o", str(folder / obj)],
                      cc)
        return folder / obj

    return cached_build(h.hexdigest()[:32], {}, compile_object)


def _run_compiler(cmd: list[str], cc: str) -> None:
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except FileNotFoundError:
        raise ToolchainError(f"{cc}: C compiler not found (install gcc or clang)") from None
    except OSError as exc:   # a full disk, a compiler that cannot be run
        raise BuildError(f"C build: cannot run {cc!r}: {exc.strerror or exc}") from None
    if proc.returncode != 0:
        lines = proc.stderr.strip().splitlines() or [""]
        first = next((ln for ln in lines if "error" in ln), lines[-1])
        raise BuildError(f"C build failed ({cc} exit {proc.returncode}): {one_line(first)}")


def build(design: Design, *, precision: str = "double", plant_robots=None,
          state: str | None = None, out_dir: str | Path | None = None,
          force: bool = False) -> CompiledDesign:
    """Generate, compile (cached) and load the controller and plant of ``design``.

    With ``out_dir`` the sources and the library are built in a private temporary folder and
    published into ``out_dir`` only when the build succeeded (a failed build leaves nothing);
    a non-empty ``out_dir`` that is not a previous host build is refused unless ``force``.

    A cached double build of a plant other than the design's model compiles the model's
    lifted plant (:mod:`petal.lifted_plant`: the plant's constants are runtime inputs carried
    in the state, the same bits as that plant compiled on its own), so that every such plant
    (uncertainty seeds, a ``plant.*`` sweep of sampled-data runs) shares one library.
    """
    robots = tuple(plant_robots or design.robots)
    state = state or design.simulation.state
    plant = None
    if out_dir is None and precision == "double" and robots != tuple(design.robots):
        plant = lifted_for(design.robots, state, design.torque_limits, robots)
    plant = plant or build_plant(robots, state, design.torque_limits)
    code = generate(design, CodegenOptions(precision=precision), plant=plant)
    extra = host_sources(design, plant, code.prefix, precision)
    if out_dir is not None:
        def owned() -> Path:
            return prepare_output_folder(out_dir, HOST_BUILD_KIND, force=force,
                                         label=f"-o {out_dir}")

        if Path(out_dir).exists():
            owned()   # refuse a folder Petal does not own before compiling
        tmp = Path(tempfile.mkdtemp(prefix="petal-build-"))
        try:
            lib = compile_shared(code, precision, tmp, extra_sources=extra)
            folder = owned()   # created only now: a failed build leaves no folder behind
            publish_files(folder, HOST_BUILD_KIND,
                          {p.name: p for p in sorted(tmp.iterdir()) if p.is_file()},
                          __version__)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)   # our own temporary folder
        return CompiledDesign(design, plant, precision, folder / lib.name, code.prefix)
    lib = cached_library(code, precision, extra)
    return CompiledDesign(design, plant, precision, lib, code.prefix)


def cached_library(code: GeneratedCode, precision: str, extra: dict[str, str],
                   runtime_files: tuple[str, ...] = RUNTIME_SOURCES, salt: bytes = b"",
                   tuned: bool = False, flags: tuple[str, ...] = ()) -> Path:
    """The library of ``code``, the ``extra`` sources and the ``runtime_files`` (headers and
    the ``.c`` files compiled in) from the build cache, compiled on a miss with ``flags``
    added. The key is the sha256 of everything that goes in: the code without its banners,
    the extra sources, the runtime files, the compiler flags (``tuned``: :func:`native_flags`
    and the CPU they describe) and ``salt``."""
    native, cpu = native_flags() if tuned else ((), "")
    flags = (*native, *flags)
    h = hashlib.sha256(salt)
    for name in sorted(code.files):
        h.update(name.encode() + b"\0" + without_banner(code.files[name]).encode() + b"\0")
    for name, text in extra.items():
        h.update(name.encode() + b"\0" + text.encode() + b"\0")
    for name in runtime_files:
        h.update((runtime_dir() / name).read_bytes())
    h.update(" ".join([*WARNINGS, *HOST_FLAGS, *flags, *([cpu] if cpu else []),
                       precision]).encode())
    return cached_build(h.hexdigest()[:32], {}, lambda folder: compile_shared(
        code, precision, folder, extra_flags=list(flags), extra_sources=extra,
        runtime_sources=tuple(name for name in runtime_files if name.endswith(".c"))))


def host_sources(design: Design, plant: Plant, prefix: str, precision: str) -> dict[str, str]:
    """The sources a host build adds to the generated code: the fused stage and the host model
    ``<prefix>_host_model`` that the bindings step (:mod:`petal.stage`)."""
    return {f"{prefix}_stage.c": stage_source(design, plant, prefix, precision)}


def without_banner(text: str) -> str:
    """Generated text without its leading comment (it names the design and its hash, and no
    compiled byte depends on it): the build-cache key is the code, so a design change that
    leaves the code alone (``--set simulation.record_every=10``) reuses the build."""
    return text.split("*/\n", 1)[1] if text.startswith("/*") and "*/\n" in text else text


class _Records(ctypes.Structure):
    _fields_ = [(name, ctypes.c_void_p) for name in ("X", "Xdot", "theta", "thetadot", "U")]


RECORD_FIELDS = ("X", "Xdot", "theta", "thetadot", "U")


def record_rows(steps: int, phase: int, every: int) -> int:
    """Rows recorded over ``steps`` steps: those with k ≥ phase and (k − phase) % every == 0."""
    return max(0, (steps - phase + every - 1) // every)


def record_buffers(rows: int, n: int, dtype=np.float64) -> tuple[dict, _Records]:
    """Zeroed record arrays (rows × 2n, or n for theta/thetadot) and the ``petal_records``
    pointing at them."""
    rec = {name: np.zeros((rows, n if name.startswith("theta") else 2 * n), dtype)
           for name in RECORD_FIELDS}
    return rec, _Records(*(rec[name].ctypes.data for name in RECORD_FIELDS))


@dataclass(eq=False)
class CompiledDesign:
    """A loaded host build: ``control`` and ``simulate`` on numpy arrays."""

    design: Design
    plant: Plant
    precision: str
    path: Path
    prefix: str

    def __post_init__(self):
        self.lib = ctypes.CDLL(str(self.path))
        self.dtype = np.float64 if self.precision == "double" else np.float32
        real = ctypes.c_double if self.precision == "double" else ctypes.c_float
        self._real = real
        ptr = ctypes.c_void_p
        self._control = getattr(self.lib, f"{self.prefix}_control")
        self._control.restype = ctypes.c_int
        self._control.argtypes = [real, ptr, ptr, ptr, ptr, ptr]
        self._model = ctypes.c_void_p.in_dll(self.lib, f"{self.prefix}_host_model")
        self._model_addr = ctypes.addressof(self._model)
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

    def control_raw(self, t, X, Xdot, theta, thetadot, U=None) -> tuple[int, np.ndarray]:
        """(return code, U); U is left as given (zeros by default) on a non-zero code."""
        n = self.n
        args = [self._arr(X, 2 * n, "X"), self._arr(Xdot, 2 * n, "Xdot"),
                self._arr(theta, n, "theta"), self._arr(thetadot, n, "thetadot")]
        out = np.zeros(2 * n, self.dtype) if U is None else self._arr(U, 2 * n, "U").copy()
        rc = self._control(self._real(t), *(a.ctypes.data for a in args), out.ctypes.data)
        return rc, out

    def control(self, t, X, Xdot, theta, thetadot) -> np.ndarray:
        """U = controller(t, X, Xdot, theta, thetadot); ValueError on non-finite input."""
        rc, U = self.control_raw(t, X, Xdot, theta, thetadot)
        if rc != 0:
            what = {NONFINITE_INPUT: "non-finite input",
                    NONFINITE_OUTPUT: "non-finite output"}.get(rc, "error")
            raise ValueError(f"{self.prefix}_control returned {rc} ({what})")
        return U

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
        work = np.zeros(self.lib.petal_work_size(self._model_addr), self.dtype)
        n, chunks, k = self.n, [], 0
        size = chunk if progress is None else min(chunk, 500)
        while k < n_steps:
            steps = min(size, n_steps - k)
            started = time.perf_counter()
            phase = (-k) % record_every
            rows = record_rows(steps, phase, record_every)
            rec, records = record_buffers(rows, n, self.dtype)
            done = ctypes.c_long(0)
            rc = self.lib.petal_simulate(self._model_addr, self._real(dt), k, steps,
                                         record_every, phase, x.ctypes.data, work.ctypes.data,
                                         ctypes.byref(records), ctypes.byref(done))
            if rc in (NONFINITE_INPUT, NONFINITE_OUTPUT) and stop_on_nonfinite:
                kept = record_rows(done.value, phase, record_every)
                chunks.append({key: v[:kept].astype(np.float64) for key, v in rec.items()})
                return chunks, self.plant_state(x)
            if rc != 0:
                raise RuntimeError(f"petal_simulate failed with code {rc} at step "
                                   f"{k + done.value}")
            chunks.append({key: v.astype(np.float64) for key, v in rec.items()})
            k += steps
            if progress is not None:
                progress.update(k * dt)
                per_step = (time.perf_counter() - started) / steps
                size = int(min(chunk, max(100, 1.0 / max(per_step, 1e-9))))
        return chunks, self.plant_state(x)

    def full_state(self, x) -> np.ndarray:
        """The state the library integrates from the plant state ``x``: a lifted plant's
        constants appended (:mod:`petal.lifted_plant`), a contiguous copy."""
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
