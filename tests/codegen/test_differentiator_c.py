"""The generated <prefix>_differentiator (docs/c-abi.md): strict-flag clean in double and float,
emitted only for designs that estimate with it, its step the CasADi law's bits (double) and
within 1e-12 of verify's numpy form, refusing non-finite input without touching its state."""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from petal.apps.cli import load_with_overrides
from petal.codegen import CodegenOptions, generate
from petal.codegen.c_folder import STRICT_FLAGS
from petal.law.differentiator import initial_state, sensing_estimator
from petal.native import abi
from petal.verification.differentiator import numpy_differentiator, team_gains

SETS = ["simulation.control_period=0.001", 'gains.switching="implicit"',
        'simulation.sensing.velocities="differentiator"',
        "simulation.sensing.differentiator.lipschitz=40",
        "simulation.sensing.differentiator.heading_lipschitz=400"]
T = 1e-3


@pytest.fixture(scope="module")
def design():
    return load_with_overrides("sarkar-kar-3x3", SETS)


@pytest.fixture(scope="module")
def library(design, tmp_path_factory):
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc not found")
    folder = tmp_path_factory.mktemp("differentiator_c")
    code = generate(design)
    for name, text in code.files.items():
        (folder / name).write_text(text)
    src = folder / f"{code.prefix}_differentiator.c"
    lib = folder / "libdiff.so"
    done = subprocess.run([gcc, *STRICT_FLAGS.split(), "-ffp-contract=off", "-shared", "-fPIC",
                           str(src), "-o", str(lib), "-lm"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    c = ctypes.CDLL(str(lib))
    step, init = (getattr(c, f"{code.prefix}_differentiator_{k}") for k in ("step", "init"))
    step.restype = init.restype = ctypes.c_int
    step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p]
    init.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    return init, step


def test_emitted_only_for_differentiator_designs_and_strict_clean_in_float(design, tmp_path):
    plain = generate(load_with_overrides("sarkar-kar-3x3", SETS[:2]))
    assert not any("differentiator" in name for name in plain.files)
    code = generate(design, CodegenOptions(precision="float"))
    assert {f"{code.prefix}_differentiator.c", f"{code.prefix}_differentiator.h"} <= set(
        code.files)
    assert f"{code.prefix}_differentiator.c" in code.folder()["CMakeLists.txt"].decode()
    for name, text in code.files.items():
        (tmp_path / name).write_text(text)
    gcc = shutil.which("gcc") or pytest.skip("gcc not found")
    done = subprocess.run([gcc, *STRICT_FLAGS.split(), "-c",
                           str(tmp_path / f"{code.prefix}_differentiator.c"),
                           "-o", str(tmp_path / "d.o")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def noisy_poses(n: int, periods: int) -> np.ndarray:
    rng = np.random.default_rng(4)
    t = np.arange(periods)[:, None] * T
    phase = np.arange(3 * n)[None, :]
    return 3 * np.sin(2 * t + phase) + 0.5 * t * phase + rng.normal(0, 1e-3, (periods, 3 * n))


def test_c_step_is_the_casadi_law_and_the_numpy_form(design, library):
    init, step = library
    n, periods = design.n_robots, 400
    p = noisy_poses(n, periods)
    sensing = design.simulation.sensing
    fn = sensing_estimator(sensing, n, T)
    casadi = np.array(fn.mapaccum("m", periods)(initial_state("differentiator", p[0]),
                                                p.T)[1]).T
    k1, k2 = team_gains(sensing, n)
    c_out, one_step = np.zeros((periods, 3 * n)), np.zeros((periods, 3 * n))
    for i in range(n):
        state, out = np.zeros(6), np.zeros(3)
        cols = [2 * i, 2 * i + 1, 2 * n + i]
        pose = np.ascontiguousarray(p[:, cols])
        assert init(state.ctypes.data, pose[0].ctypes.data) == abi.OK
        for j in range(periods):
            # verify's numpy form, one step from the C state (over many periods the map under
            # noise amplifies rounding: the sequences are compared through the CasADi bits)
            one_step[j, cols] = numpy_differentiator(pose[j][None, :], k1[cols], k2[cols], T,
                                                     start=(state[:3], state[3:]))[0]
            assert step(state.ctypes.data, pose[j].ctypes.data, T, out.ctypes.data) == abi.OK
            c_out[j, cols] = out
    scale = 1 + np.abs(casadi).max()
    assert np.abs(c_out - casadi).max() <= 1e-12 * scale
    assert np.abs(one_step - c_out).max() <= 1e-12 * scale
    assert np.abs(casadi).max() > 0.5


def test_non_finite_input_is_refused_and_the_state_untouched(library):
    init, step = library
    state, out = np.zeros(6), np.full(3, 7.0)
    assert init(state.ctypes.data, np.array([1.0, 2.0, 0.5]).ctypes.data) == abi.OK
    before = state.copy()
    for p, dt in (([np.nan, 2.0, 0.5], T), ([1.0, np.inf, 0.5], T), ([1.0, 2.0, 0.5], 0.0),
                  ([1.0, 2.0, 0.5], np.nan)):
        rc = step(state.ctypes.data, np.array(p).ctypes.data, dt, out.ctypes.data)
        assert rc == abi.ERR_NONFINITE
        assert np.array_equal(state, before) and np.all(out == 7.0)
    assert init(state.ctypes.data, np.array([np.nan, 0, 0]).ctypes.data) == abi.ERR_NONFINITE
    assert np.array_equal(state, before)
