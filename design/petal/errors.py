"""The one error hierarchy of Petal.

Every error Petal raises on purpose is a :class:`PetalError` with a one-line message naming the
problem (the key, the robot, the value, the tool). The CLI prints it and exits with code 2,
without a traceback.

* :class:`DesignError`: a design file, preset, override or argument that Petal refuses;
* :class:`ToolchainError`: a tool Petal needs (a C compiler, the ARM cross compiler, QEMU) is
  missing or failed;
* :class:`BuildError`: compiling generated code failed, or a build cache cannot be trusted;
* :class:`WorkerError`: a worker process of a sweep died again and again (killed, e.g. by the
  out-of-memory killer).
"""


class PetalError(Exception):
    """Base of every error Petal reports to its users (one line, exit code 2 at the CLI)."""


class DesignError(PetalError, ValueError):
    """A design file, preset, override or argument that Petal refuses, with a one-line reason."""


class ToolchainError(PetalError):
    """A tool Petal needs is missing or failed; the message names it."""


class BuildError(PetalError):
    """Compiling or loading generated code failed (compiler errors, a full disk, an untrusted
    cache entry); the message says what and where."""


class WorkerError(PetalError):
    """A sweep's worker processes died while running the same batch of runs, more often than a
    sweep retries it (:data:`petal.sweeps.executors.MAX_ATTEMPTS`); the message names the runs."""
