"""The version of Petal (one place; pyproject.toml reads it, every module imports it here)."""

__version__ = "0.1.0"
