"""The onboard team in a test: the generated ``<prefix>_robot.c`` compiled with a C harness that
holds one ``<prefix>_robot`` per robot and runs a period of the team over a network of the
test's choosing (ideal: every robot receives every other robot's message of the same instant)."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path
from string import Template

import numpy as np

from petal.codegen import CodegenOptions
from petal.codegen.onboard_c import generate_onboard
from petal.native.compiler import HOST_FLAGS, WARNINGS

HARNESS = r"""
#include <stddef.h>
#include "${p}_robot.h"

size_t t_team_size(void) { return sizeof(${p}_robot) * ${P}_N_ROBOTS; }
size_t t_robot_size(void) { return sizeof(${p}_robot); }
size_t t_msg_size(void) { return sizeof(${p}_msg); }

int t_robot_init(${p}_robot *robot, int number) { return ${p}_robot_init(robot, number); }

int t_team_init(${p}_robot *team) {
  int i, rc = 0;
  for (i = 0; i < ${P}_N_ROBOTS; ++i) rc |= ${p}_robot_init(&team[i], i + 1);
  return rc;
}

/* One period: every robot's message of instant t delivered to every robot (through the
 * radio packet when `wire`, else as the struct) unless deliver[i * N + j] == 0 (robot i
 * misses robot j's message), then every robot steps. */
void t_team_period(${p}_robot *team, ${p}_real t, const ${p}_real *X, const ${p}_real *Xdot,
                   const ${p}_real *theta, const ${p}_real *thetadot, const unsigned char *deliver,
                   int wire, ${p}_real *U, int *codes) {
  ${p}_msg msgs[${P}_N_ROBOTS], got, out;
  unsigned char packet[${P}_MSG_WIRE_BYTES];
  int i, j;
  for (j = 0; j < ${P}_N_ROBOTS; ++j) {
#if ${P}_ROBOT_VELOCITY
    (void)Xdot;
    (void)thetadot;
    ${p}_robot_message(&team[j], t, X + 2 * j, &msgs[j]);
#else
    ${p}_robot_message(&team[j], t, X + 2 * j, Xdot + 2 * j, &msgs[j]);
#endif
  }
  for (i = 0; i < ${P}_N_ROBOTS; ++i) {
    for (j = 0; j < ${P}_N_ROBOTS; ++j) {
      if (deliver != NULL && !deliver[i * ${P}_N_ROBOTS + j]) continue;
      got = msgs[j];
      if (wire) {
        ${p}_msg_pack(&msgs[j], packet);
        ${p}_msg_unpack(packet, &got);
      }
      if (${p}_robot_receive(&team[i], &got) != ${P}_OK) codes[i] = -1;
    }
  }
  for (i = 0; i < ${P}_N_ROBOTS; ++i) {
#if ${P}_ROBOT_VELOCITY
    codes[i] = ${p}_robot_step(&team[i], t, X + 2 * i, theta[i], U + 2 * i, &out);
#else
    codes[i] = ${p}_robot_step(&team[i], t, X + 2 * i, Xdot + 2 * i, theta[i], thetadot[i],
                            U + 2 * i, &out);
#endif
  }
}

int t_receive(${p}_robot *robot, int sender, ${p}_real t, const ${p}_real *p, const ${p}_real *v) {
  ${p}_msg m;
  m.sender = (uint16_t)sender;
  m.flags = 0u;
  m.t = t;
  m.p[0] = p[0]; m.p[1] = p[1]; m.v[0] = v[0]; m.v[1] = v[1];
  return ${p}_robot_receive(robot, &m);
}

int t_step(${p}_robot *robot, ${p}_real t, const ${p}_real *X, const ${p}_real *Xdot,
           ${p}_real theta, ${p}_real thetadot, ${p}_real *U, int *flags) {
  ${p}_msg out;
#if ${P}_ROBOT_VELOCITY
  int rc = ${p}_robot_step(robot, t, X, theta, U, &out);
  (void)Xdot;
  (void)thetadot;
#else
  int rc = ${p}_robot_step(robot, t, X, Xdot, theta, thetadot, U, &out);
#endif
  *flags = out.flags;
  return rc;
}

void t_pack(${p}_real t, int sender, const ${p}_real *p, const ${p}_real *v, unsigned char *wire) {
  ${p}_msg m;
  m.sender = (uint16_t)sender; m.flags = 1u; m.t = t;
  m.p[0] = p[0]; m.p[1] = p[1]; m.v[0] = v[0]; m.v[1] = v[1];
  ${p}_msg_pack(&m, wire);
}
"""


def write_folder(design, folder: Path, precision: str = "double") -> str:
    """The ``petal generate --onboard`` folder of ``design`` in ``folder``; its prefix."""
    code = generate_onboard(design, CodegenOptions(precision=precision))
    code.write(folder)
    return code.prefix


class OnboardTeam:
    """The compiled onboard step of a design with the harness, as numpy-facing calls."""

    def __init__(self, design, folder: Path, precision: str = "double"):
        prefix = write_folder(design, folder, precision)
        src = folder / "t_harness.c"
        src.write_text(Template(HARNESS).substitute(p=prefix, P=prefix.upper()))
        lib = folder / f"libt_{prefix}.so"
        cc = shutil.which("cc") or shutil.which("gcc")
        done = subprocess.run([cc, *WARNINGS, *HOST_FLAGS, "-shared", str(src),
                               str(folder / f"{prefix}_robot.c"), "-o", str(lib), "-lm"],
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        self.lib = ctypes.CDLL(str(lib))
        self.n = design.n_robots
        self.dtype = np.float64 if precision == "double" else np.float32
        self.real = ctypes.c_double if precision == "double" else ctypes.c_float
        for name in ("t_team_size", "t_robot_size", "t_msg_size"):
            getattr(self.lib, name).restype = ctypes.c_size_t
        self.lib.t_team_period.argtypes = [ctypes.c_void_p, self.real, *[ctypes.c_void_p] * 5,
                                           ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
        self.lib.t_receive.argtypes = [ctypes.c_void_p, ctypes.c_int, self.real,
                                       ctypes.c_void_p, ctypes.c_void_p]
        self.lib.t_step.argtypes = [ctypes.c_void_p, self.real, ctypes.c_void_p,
                                    ctypes.c_void_p, self.real, self.real, ctypes.c_void_p,
                                    ctypes.c_void_p]
        self.lib.t_pack.argtypes = [self.real, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p,
                                    ctypes.c_void_p]
        self.team = ctypes.create_string_buffer(self.lib.t_team_size())
        assert self.lib.t_team_init(self.team) == 0

    def _arr(self, v) -> np.ndarray:
        return np.ascontiguousarray(v, dtype=self.dtype)

    def period(self, t, X, Xdot, theta, thetadot, deliver=None, wire=False):
        """(U (2n), codes (n)) of one period of the team."""
        n = self.n
        X, Xdot, theta, thetadot = (self._arr(v) for v in (X, Xdot, theta, thetadot))
        U, codes = np.zeros(2 * n, self.dtype), np.zeros(n, np.intc)
        mask = None if deliver is None else np.ascontiguousarray(deliver, np.uint8)
        self.lib.t_team_period(self.team, t, X.ctypes.data, Xdot.ctypes.data,
                               theta.ctypes.data, thetadot.ctypes.data,
                               None if mask is None else mask.ctypes.data, int(wire),
                               U.ctypes.data, codes.ctypes.data)
        return U, codes

    def robot(self, number: int):
        """(a fresh robot state for robot ``number``, 1-based; the init's return code)."""
        state = ctypes.create_string_buffer(self.lib.t_robot_size())
        return state, self.lib.t_robot_init(state, number)
