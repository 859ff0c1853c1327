"""The host build of the onboard step (:mod:`petal.codegen.onboard_c`): one robot state per
robot, its message, inbox and step called through ctypes (:mod:`.onboard` closes the loop)."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from ..codegen import CodegenOptions
from ..codegen.build_key import design_key
from ..codegen.onboard_c import generate_onboard, host_source
from ..design import Design
from ..native import abi
from ..native.compiler import cached_library, keyed_library


class OnboardTeam:
    """The host build of the onboard step: one robot state per robot, stepped by ctypes."""

    def __init__(self, design: Design, age: float | None = None):
        p = CodegenOptions().resolved_prefix(design)

        def compiled() -> Path:
            code = generate_onboard(design, age=age)
            extra = {f"{p}_robot_host.c": host_source(p, "double")}
            return cached_library(code.files, extra, [f"{p}_robot.c", f"{p}_robot_host.c"],
                                  f"lib{p}_robot.so", "double", runtime_files=())

        # found by its design key first: a warm run derives and generates nothing
        path = keyed_library(design_key("onboard", design, age=age), compiled)
        self.lib = ctypes.CDLL(str(path))
        self.n = design.n_robots
        real, ptr = ctypes.c_double, ctypes.c_void_p
        getattr(self.lib, f"{p}_host_robot_size").restype = ctypes.c_size_t
        size = getattr(self.lib, f"{p}_host_robot_size")()
        self._receive = getattr(self.lib, f"{p}_host_receive")
        self._receive.argtypes = [ptr, ctypes.c_int, ptr]
        self._message = getattr(self.lib, f"{p}_host_message")
        self._message.argtypes = [ptr, real, ptr, ptr, ptr]
        self._step = getattr(self.lib, f"{p}_host_step")
        self._step.argtypes = [ptr, real, ptr, ptr, real, real, ptr]
        init = getattr(self.lib, f"{p}_robot_init")
        self.robots = [ctypes.create_string_buffer(size) for _ in range(self.n)]
        for i, robot in enumerate(self.robots):
            if init(robot, i + 1) != abi.OK:
                raise RuntimeError(f"{p}_robot_init({i + 1}) failed")

    def message(self, i: int, t: float, X: np.ndarray, Xdot: np.ndarray) -> np.ndarray:
        """[t, p, v] of robot i's (0-based) message at t."""
        m = np.zeros(5)
        Xi, Vi = (np.ascontiguousarray(v[2 * i:2 * i + 2]) for v in (X, Xdot))
        self._message(self.robots[i], t, Xi.ctypes.data, Vi.ctypes.data, m.ctypes.data)
        return m

    def receive(self, i: int, sender: int, m: np.ndarray) -> int:
        return self._receive(self.robots[i], sender + 1, m.ctypes.data)

    def step(self, i: int, t: float, X, Xdot, theta, thetadot, U: np.ndarray) -> int:
        Xi, Vi = (np.ascontiguousarray(v[2 * i:2 * i + 2]) for v in (X, Xdot))
        out = np.zeros(2)
        rc = self._step(self.robots[i], t, Xi.ctypes.data, Vi.ctypes.data, float(theta[i]),
                        float(thetadot[i]), out.ctypes.data)
        U[2 * i:2 * i + 2] = out
        return rc
