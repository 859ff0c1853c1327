"""Compile generated code with the runtime into a host shared library, and bind it (ctypes).

:func:`build` returns a :class:`CompiledDesign` whose ``control`` and ``simulate`` take and
return numpy arrays. Builds are cached by the sha256 of everything that goes into them
(generated sources, runtime sources, compiler and flags) under ``$PETAL_CACHE`` (default
``~/.cache/petal``); a build is made in a temporary folder and renamed into place whole.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .codegen import CodegenOptions, GeneratedCode, generate
from .design import Design
from .errors import DesignError
from .plant import Plant, build_plant

RUNTIME = Path(__file__).resolve().parents[2] / "runtime"
RUNTIME_SOURCES = ("petal.h", "petal_stepper.c")
WARNINGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion"]
HOST_FLAGS = ["-O2", "-fPIC", "-ffp-contract=off", "-fno-fast-math"]


def runtime_dir() -> Path:
    if not (RUNTIME / "petal.h").exists():
        raise DesignError(f"runtime: {RUNTIME} not found (install Petal from its checkout with "
                          "`pip install -e .`)")
    return RUNTIME


def cache_dir() -> Path:
    return Path(os.environ.get("PETAL_CACHE", Path.home() / ".cache" / "petal"))


def compile_shared(code: GeneratedCode, precision: str, out_dir: Path,
                   extra_flags: list[str] | None = None, cc: str = "cc") -> Path:
    """Write ``code`` and compile it with the runtime into ``out_dir/lib<prefix>.so``."""
    code.write(out_dir)
    rt = runtime_dir()
    sources = [rt / "petal_stepper.c", out_dir / f"{code.prefix}.c",
               out_dir / f"{code.prefix}_model.c"]
    lib = out_dir / f"lib{code.prefix}.so"
    cmd = [cc, *WARNINGS, *HOST_FLAGS, *(extra_flags or []), f"-DPETAL_REAL={precision}",
           f"-I{rt}", f"-I{out_dir}", "-shared", "-o", str(lib), *map(str, sources), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"C build failed: {' '.join(cmd)}\n{proc.stderr}")
    return lib


def build(design: Design, *, precision: str = "double", plant_robots=None,
          state: str | None = None, out_dir: str | Path | None = None) -> CompiledDesign:
    """Generate, compile (cached) and load the controller and plant of ``design``."""
    plant = build_plant(tuple(plant_robots or design.robots), state or design.simulation.state)
    code = generate(design, CodegenOptions(precision=precision), plant=plant)
    if out_dir is not None:
        lib = compile_shared(code, precision, Path(out_dir))
        return CompiledDesign(design, plant, precision, lib, code.prefix)
    h = hashlib.sha256()
    for name in sorted(code.files):
        h.update(name.encode() + b"\0" + without_banner(code.files[name]).encode() + b"\0")
    for name in RUNTIME_SOURCES:
        h.update((runtime_dir() / name).read_bytes())
    h.update(" ".join(WARNINGS + HOST_FLAGS + [precision]).encode())
    key = h.hexdigest()[:24]
    final = cache_dir() / key
    lib = final / f"lib{code.prefix}.so"
    if not lib.exists():
        cache_dir().mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=key + ".", dir=cache_dir()))
        try:
            compile_shared(code, precision, tmp)
            try:
                tmp.rename(final)
            except OSError:  # another process won the race: use its build
                shutil.rmtree(tmp, ignore_errors=True)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
    return CompiledDesign(design, plant, precision, lib, code.prefix)


def without_banner(text: str) -> str:
    """Generated text without its leading comment (it names the design and its hash, and no
    compiled byte depends on it): the build-cache key is the code, so a design change that
    leaves the code alone (``--set simulation.record_every=10``) reuses the build."""
    return text.split("*/\n", 1)[1] if text.startswith("/*") and "*/\n" in text else text


class _Records(ctypes.Structure):
    _fields_ = [(name, ctypes.c_void_p) for name in ("X", "Xdot", "theta", "thetadot", "U")]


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
        self._model = ctypes.c_void_p.in_dll(self.lib, f"{self.prefix}_model")
        self._model_addr = ctypes.addressof(self._model)
        self.lib.petal_work_size.restype = ctypes.c_size_t
        self.lib.petal_work_size.argtypes = [ptr]
        self.lib.petal_simulate.restype = ctypes.c_int
        self.lib.petal_simulate.argtypes = [ptr, real, ctypes.c_long, ctypes.c_long,
                                            ctypes.c_long, ctypes.c_long, ptr, ptr, ptr,
                                            ctypes.POINTER(ctypes.c_long)]
        self.n = self.design.n_robots

    def _arr(self, v, size: int) -> np.ndarray:
        a = np.ascontiguousarray(np.asarray(v, dtype=self.dtype).ravel())
        if a.size != size:
            raise ValueError(f"expected {size} values, got {a.size}")
        return a

    def control_raw(self, t, X, Xdot, theta, thetadot, U=None) -> tuple[int, np.ndarray]:
        """(return code, U); U is left as given (zeros by default) on a non-zero code."""
        n = self.n
        args = [self._arr(X, 2 * n), self._arr(Xdot, 2 * n), self._arr(theta, n),
                self._arr(thetadot, n)]
        out = np.zeros(2 * n, self.dtype) if U is None else self._arr(U, 2 * n).copy()
        rc = self._control(self._real(t), *(a.ctypes.data for a in args), out.ctypes.data)
        return rc, out

    def control(self, t, X, Xdot, theta, thetadot) -> np.ndarray:
        """U = controller(t, X, Xdot, theta, thetadot); ValueError on non-finite input."""
        rc, U = self.control_raw(t, X, Xdot, theta, thetadot)
        if rc != 0:
            raise ValueError(f"{self.prefix}_control returned {rc} (non-finite input)")
        return U

    def run(self, x, dt: float, n_steps: int, record_every: int = 1, progress=None,
            chunk: int = 20000):
        """Integrate from state ``x``; returns (list of record dicts, final state)."""
        x = self._arr(x, self.plant.n_states).copy()
        work = np.zeros(self.lib.petal_work_size(self._model_addr), self.dtype)
        n, chunks, k = self.n, [], 0
        while k < n_steps:
            steps = min(chunk, n_steps - k)
            phase = (-k) % record_every
            rows = max(0, (steps - phase + record_every - 1) // record_every)
            rec = {"X": np.zeros((rows, 2 * n), self.dtype),
                   "Xdot": np.zeros((rows, 2 * n), self.dtype),
                   "theta": np.zeros((rows, n), self.dtype),
                   "thetadot": np.zeros((rows, n), self.dtype),
                   "U": np.zeros((rows, 2 * n), self.dtype)}
            records = _Records(*(rec[name].ctypes.data for name in
                                 ("X", "Xdot", "theta", "thetadot", "U")))
            done = ctypes.c_long(0)
            rc = self.lib.petal_simulate(self._model_addr, self._real(dt), k, steps,
                                         record_every, phase, x.ctypes.data, work.ctypes.data,
                                         ctypes.byref(records), ctypes.byref(done))
            if rc != 0:
                raise RuntimeError(f"petal_simulate failed with code {rc} at step "
                                   f"{k + done.value}")
            chunks.append({key: v.astype(np.float64) for key, v in rec.items()})
            k += steps
            if progress is not None:
                progress.update(k * dt)
        return chunks, x.astype(np.float64)

    def simulate(self, x0, dt: float, n_steps: int, record_every: int = 1) -> dict:
        """Records (X, Xdot, theta, thetadot, U at every record_every-th step) and x_final."""
        chunks, x = self.run(x0, dt, n_steps, record_every)
        out = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
        out["x_final"] = x
        return out
