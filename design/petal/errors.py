"""Errors Petal reports to its users.

A :class:`DesignError` is bad input: the message is one line that names the problem (the key,
the robot, the value). The CLI prints it and exits with code 2, without a traceback.
"""


class DesignError(ValueError):
    """A design file, preset or argument that Petal refuses, with a one-line reason."""


class ToolchainError(DesignError):
    """A tool Petal needs (the ARM cross compiler, QEMU) is missing or failed; one line."""
