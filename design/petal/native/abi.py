"""The C runtime's ABI mirrored in Python, once: every return code, structure, layout and size
formula of ``runtime/petal.h`` and ``runtime/petal_measure.h`` that Python reads or writes.

``tests/native/test_abi.py`` compiles a C program that prints each macro, each structure's
``sizeof`` and each field's ``offsetof``, and the runtime's own size functions for a few team
sizes, and compares them with what this module says; a generated header states the same return
codes (the test reads those too). Nothing else in Petal names a return code by its number or
defines a ``ctypes.Structure``.

Every structure here is the double build's (``PETAL_REAL=double``): the host libraries Petal
loads are double builds (a float host build is called through ``control`` alone).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

# -- return codes (runtime/petal.h, runtime/petal_measure.h) --------------------------------

OK = 0
"""``PETAL_OK`` (and every generated ``<PREFIX>_OK``)."""
ERR_NONFINITE = 1
"""``PETAL_ERR_NONFINITE``: the controller saw a NaN or infinite input; stepping stopped."""
ERR_ARGUMENT = 2
"""``PETAL_ERR_ARGUMENT``: a NULL buffer, a count or a step out of range."""
ERR_NONFINITE_OUTPUT = 3
"""``PETAL_ERR_NONFINITE_OUTPUT``: finite inputs gave a non-finite torque; stepping stopped."""
MEASURE_DIVERGED = 4
"""``PETAL_MEASURE_DIVERGED``: a measured sample's state is non-finite or beyond the limit."""
PAIRS_FULL = 6
"""``PETAL_MEASURE_PAIRS_FULL``: more pairs came within the measured run's radius than its pair
table holds (``pair_slots`` / 2); measure again with more slots."""
SAFE_POLICY = 5
"""``<PREFIX>_SAFE_POLICY`` of an onboard step (``<prefix>_robot.h``): a teammate's information
was older than the max age, and the command written is the safe policy's."""
RETURN_CODES = {"PETAL_OK": OK, "PETAL_ERR_NONFINITE": ERR_NONFINITE,
                "PETAL_ERR_ARGUMENT": ERR_ARGUMENT,
                "PETAL_ERR_NONFINITE_OUTPUT": ERR_NONFINITE_OUTPUT,
                "PETAL_MEASURE_DIVERGED": MEASURE_DIVERGED,
                "PETAL_MEASURE_PAIRS_FULL": PAIRS_FULL}
#: The codes of a run that met a non-finite value and stopped there (it diverged).
NONFINITE = (ERR_NONFINITE, ERR_NONFINITE_OUTPUT)


def describe(code: int) -> str:
    """The meaning of a return code, for an error message."""
    return {OK: "OK", ERR_NONFINITE: "non-finite input", ERR_ARGUMENT: "bad argument",
            ERR_NONFINITE_OUTPUT: "non-finite output",
            MEASURE_DIVERGED: "diverged", PAIRS_FULL: "pair table full",
            SAFE_POLICY: "safe policy"}.get(code, "error")


#: The functions petal_stepper.c defines with external linkage (petal.h declares them). A
#: generated folder's petal_config.h renames each to ``<prefix>_<name>``, so that the runtimes
#: of two folders (of either precision) link into one program (tests/codegen/test_c_folder.py
#: checks this list against the compiled object's symbols).
RUNTIME_FUNCTIONS = ("petal_work_size", "petal_simulate", "petal_rk4_step", "petal_rk4_held",
                     "petal_sampled_work_size", "petal_simulate_sampled")


# -- sizes ---------------------------------------------------------------------------------

def work_size(n_robots: int, n_states: int) -> int:
    """``petal_work_size``: X, Ẋ (2n each), θ, θ̇ (n each), U (2n), the four RK4 stages and a
    trial state (ns each)."""
    return 8 * n_robots + 5 * n_states


def sampled_work_size(n_robots: int, n_states: int, delay: int) -> int:
    """``petal_sampled_work_size``: the stepper's work, a ring of delay + 1 measurements (6n
    each) and the held torque (2n)."""
    return work_size(n_robots, n_states) + 6 * n_robots * (max(delay, 0) + 1) + 2 * n_robots


# -- records and the sampled loop (runtime/petal.h) ---------------------------------------

RECORD_FIELDS = ("X", "Xdot", "theta", "thetadot", "U")
"""The arrays of ``petal_records``, in its order: X, Xdot, U (2n per row), theta, thetadot
(n per row)."""


class Records(ctypes.Structure):
    """``petal_records``: one pointer per recorded array (NULL: not recorded)."""

    _fields_ = [(name, ctypes.c_void_p) for name in RECORD_FIELDS]


class Sampling(ctypes.Structure):
    """``petal_sampling``: steps per control period, measurement delay in periods, position
    quantum (0: none) and the rows of 6n measurement errors (NULL: none)."""

    _fields_ = [("steps_per_period", ctypes.c_long), ("delay", ctypes.c_long),
                ("position_quantum", ctypes.c_double), ("noise", ctypes.c_void_p)]


# -- the measuring loop (runtime/petal_measure.h) ------------------------------------------

LANES = 4
"""``PETAL_LANES``: runs per lane vector of the lane functions (the emitted lane code checks
the same number at compile time, :class:`petal.codegen.options.LaneOptions`)."""
TRACE_FIELDS = ("s_max", "s_min", "V", "r_max", "r_norm", "flips", "e_pair_max")
"""Per level, the trace's columns (``PETAL_TRACE_PER_LEVEL`` of them, in order)."""
TRACE_GLOBAL = ("torque_change", "saturated", "traction")
"""Then once per sample (``PETAL_TRACE_WIDTH(L)`` = 7 L + 3 columns in all)."""


def trace_width(levels: int) -> int:
    """``PETAL_TRACE_WIDTH(levels)``."""
    return len(TRACE_FIELDS) * levels + len(TRACE_GLOBAL)


@dataclass(frozen=True)
class ProbeLayout:
    """The probe's column (``petal_probe_fn``'s ``out``) of a team of ``n_robots`` with
    ``levels`` levels, with or without the potential's two parts: U (2n), s, e (2n each, Z
    order), F_pot and dF_pot/dt (2n each, with a potential), the torques of each level's law
    (2n per level), the constraint residual (n), Z, Ż (2n each), the torques cancelling the
    robots' own dynamics (2n) and each wheel's traction ratio (2n)."""

    n_robots: int
    levels: int
    potential: bool

    def parts(self) -> tuple[tuple[str, int], ...]:
        n2 = 2 * self.n_robots
        middle = (("F_pot", n2), ("F_pot_rate", n2)) if self.potential else ()
        return (("U", n2), ("s", n2), ("e", n2), *middle, ("tau", n2 * self.levels),
                ("drift", self.n_robots), ("Z", n2), ("Zdot", n2), ("tau_drift", n2),
                ("rho", n2))

    def slice(self, name: str) -> slice:
        """Where part ``name`` lies in the column."""
        start = 0
        for part, length in self.parts():
            if part == name:
                return slice(start, start + length)
            start += length
        raise KeyError(name)

    @property
    def size(self) -> int:
        """``petal_probe_size``."""
        return sum(length for _, length in self.parts())


class Probe(ctypes.Structure):
    """``petal_probe``: the compiled probe, the levels' component offsets, reaching bands and
    λ_k, whether there is a potential, the torque limits (2n, or NULL), the divergence limit,
    and the requirements' compiled signal function (or NULL) with its count."""

    _fields_ = [("probe", ctypes.c_void_p), ("n_levels", ctypes.c_int),
                ("first", ctypes.c_void_p), ("band", ctypes.c_void_p), ("lam", ctypes.c_void_p),
                ("potential", ctypes.c_int), ("torque_limit", ctypes.c_void_p),
                ("divergence_limit", ctypes.c_double), ("signals", ctypes.c_void_p),
                ("n_signals", ctypes.c_int)]


MEASURES_ARRAYS = ("probe_first", "probe_last", "outputs_first", "outputs_last", "outputs_mid")
MEASURES_PEAKS = ("level_peaks", "peaks", "scale_peaks")
MEASURES_PAIRS = ("pair_robots", "pair_min", "pair_at", "last_above")
"""The pair table (``pair_slots`` slots: (i, j) pairs, least squares, first samples) and the
exits."""


def pair_slots(pairs: int) -> int:
    """The slots of a pair table that holds ``pairs`` pairs (it keeps half its slots empty)."""
    return 2 * max(int(pairs), 1)


class Measures(ctypes.Structure):
    """``petal_measures``: the outputs of one measured run (every pointer the caller's), with
    the radius R of its close pairs and its pair table's slots."""

    _fields_ = [("trace", ctypes.c_void_p), ("trace_rows", ctypes.c_long),
                *((name, ctypes.c_void_p) for name in MEASURES_ARRAYS),
                ("mid_sample", ctypes.c_long),
                *((name, ctypes.c_void_p) for name in MEASURES_PEAKS),
                ("pair_radius", ctypes.c_double), ("pair_slots", ctypes.c_long),
                *((name, ctypes.c_void_p) for name in MEASURES_PAIRS),
                ("samples", ctypes.c_long), ("pairs", ctypes.c_long),
                ("signals", ctypes.c_void_p)]


class Lanes(ctypes.Structure):
    """``petal_lanes``: the lane count and the lane-parallel stage and probe."""

    _fields_ = [("lanes", ctypes.c_int), ("stage", ctypes.c_void_p),
                ("probe", ctypes.c_void_p)]


STRUCTURES = {"petal_records": Records, "petal_sampling": Sampling, "petal_probe": Probe,
              "petal_measures": Measures, "petal_lanes": Lanes}
"""Each mirrored structure by its C name (what the ABI test compares)."""
