"""The built-in presets: design files shipped inside the package (``petal/presets/*.toml``)."""

from __future__ import annotations

from importlib import resources


def preset_names() -> list[str]:
    """Names of the built-in presets."""
    folder = resources.files("petal") / "presets"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def is_preset_argument(name: str) -> bool:
    """Whether a command-line argument names a preset: a preset's name, written without a
    folder or a ``.toml`` suffix. A file of that name is loaded only when written as a path
    (``./sarkar-kar-3x3``), so a file in the current folder never silently replaces a preset."""
    return name in preset_names()


def preset_text(name: str) -> str:
    """The TOML text of the preset ``name`` (one of :func:`preset_names`)."""
    return (resources.files("petal") / "presets" / f"{name}.toml").read_text()
