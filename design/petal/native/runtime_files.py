"""Where the C runtime's sources are: inside the installed package, or in the checkout.

The runtime lives at the top of the repository (``runtime/``). A wheel carries a copy as the
package data ``petal/runtime/`` (``pyproject.toml`` maps the folder in at build time); an
editable install, or ``PYTHONPATH=design``, reads the checkout's ``runtime/`` directly.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from ..errors import ToolchainError

#: What a host build and a generated folder use (the header and the stepper).
RUNTIME_SOURCES = ("petal.h", "petal_stepper.c")
#: The measuring loop of a measured run's host build (petal.simulation.measured); not copied
#: into a generated folder.
MEASURE_SOURCES = ("petal_measure.h", "petal_measure.c")
#: The checkout's runtime/, three levels above this module (design/petal/native/ → the repo).
CHECKOUT_RUNTIME = Path(__file__).resolve().parents[3] / "runtime"


def _candidates() -> list[Path]:
    packaged = files("petal").joinpath("runtime")
    out = [Path(str(packaged))] if isinstance(packaged, Path) else []
    return [*out, CHECKOUT_RUNTIME]


def runtime_dir() -> Path:
    """The folder holding ``petal.h``, ``petal_stepper.c`` and ``cortex-m4/``."""
    for folder in _candidates():
        if (folder / "petal.h").is_file():
            return folder
    raise ToolchainError("runtime: the C runtime (petal.h) is neither in the installed package "
                         f"(petal/runtime) nor in a checkout ({CHECKOUT_RUNTIME}); "
                         "reinstall Petal")


def runtime_source(name: str) -> bytes:
    """The bytes of one runtime file, e.g. ``runtime_source("petal.h")``."""
    return (runtime_dir() / name).read_bytes()
