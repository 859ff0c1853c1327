"""The templates every generated file is filled from, all in this package's ``templates/``
folder: one template per output file or function (the controller's header and source, the
model descriptor, the folder's ``petal_config.h``, ``CMakeLists.txt`` and ``README.md``, the
Cortex-M4F library's, the grid, the CBF filter, the potential's pair loop), filled with
:class:`string.Template` (``$name``; ``$$`` is a literal ``$``, as in CMake's ``$${VAR}``)."""

from __future__ import annotations

from functools import cache
from importlib import resources
from string import Template


@cache
def template(name: str) -> Template:
    """The template ``templates/<name>``."""
    return Template(resources.files(__package__).joinpath("templates", name)
                    .read_text("utf-8"))


def render(name: str, values: dict[str, object]) -> str:
    """Template ``name`` with every ``$key`` replaced by ``values[key]`` (a key the template
    names and ``values`` lacks is a KeyError)."""
    return template(name).substitute({k: str(v) for k, v in values.items()})
