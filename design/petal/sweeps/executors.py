"""Where a sweep's batches run: in this process, in a local process pool, or on Dask.

Every executor takes the same batches (lists of run indices) and runs the same
:func:`petal.sweeps.worker.run_batch` on them, so they produce the same records; only the order
in which batches finish differs, and the table is sorted by run. ``start()`` launches the
workers (before any progress bar starts a thread: forked workers must not inherit one);
``results()`` yields each finished batch's records as it completes, after calling
``progress(count)`` with the runs it finished (the serial executor calls it run by run, or
every few runs measured together, so one worker's progress bar moves within a batch);
``close(abort)`` stops the workers and drops the batches not yet started.

A worker process that dies (SIGKILL, as the out-of-memory killer sends) breaks a process pool:
the batches it and the others were running are run again on a new pool, each at most
:data:`MAX_ATTEMPTS` times in all, with one line on stderr each time; then the sweep stops with a
:class:`~petal.errors.WorkerError` naming the runs (the batches finished are kept, so the sweep
resumes). Dask retries a lost task on its own and reports ``KilledWorker`` when it gives up.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterator, Sequence
from typing import Any

from ..errors import DesignError, WorkerError
from .worker import RunRecord, SweepContext, install_context, run_batch, run_installed_batch

Batch = Sequence[int]
DASK_CONNECT_TIMEOUT = "10s"
MAX_ATTEMPTS = 3
"""How many times a batch is started before a sweep gives up on it (its worker killed each
time)."""
_ADDRESS = re.compile(r"^([a-z][a-z0-9+.-]*://\S+|[A-Za-z0-9_.\-\[\]:]+:\d+)$")


def check_workers(workers: int | None) -> int:
    """The number of worker processes (default ``os.cpu_count()``)."""
    if workers is None:
        return max(os.cpu_count() or 1, 1)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise DesignError(f"--workers: expected an integer ≥ 1, got {workers!r}")
    return workers


def check_dask_address(address: str | None) -> str | None:
    """``local``, a scheduler address such as ``tcp://host:8786``, or None."""
    if address is None or address == "local" or _ADDRESS.match(str(address)):
        return address
    raise DesignError(f"--dask: expected 'local' or a scheduler address such as "
                      f"tcp://host:8786, got {address!r}")


class SerialExecutor:
    """Runs batches one after the other in this process (one worker)."""

    def __init__(self, context: SweepContext, batches: Sequence[Batch]):
        self.context, self.batches = context, list(batches)
        self.progress = _no_progress

    def start(self) -> None:
        pass

    def results(self) -> Iterator[list[RunRecord]]:
        for batch in self.batches:
            yield run_batch(self.context, batch, self.progress)

    def close(self, abort: bool = False) -> None:
        pass


class ProcessExecutor:
    """A ``concurrent.futures.ProcessPoolExecutor`` of ``workers`` processes; the context is
    sent once per process, each task carries its run indices, at most two tasks per worker are
    queued at a time."""

    def __init__(self, context: SweepContext, batches: Sequence[Batch], workers: int,
                 inherited_lock: tuple[int, int, int] | None = None, warn=None):
        self.blob = context.pickled()
        self.inherited_lock = inherited_lock
        self.pending = list(reversed(batches))
        self.workers = workers
        self.pool = None
        self.running: dict = {}
        self.attempts: dict[tuple[int, ...], int] = {}
        self.warn = warn or _stderr
        self.progress = _no_progress

    def start(self) -> None:
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(max_workers=self.workers, initializer=install_context,
                                        initargs=(self.blob, self.inherited_lock))
        self._fill()

    def _fill(self) -> None:
        from concurrent.futures.process import BrokenProcessPool

        while self.pending and len(self.running) < 2 * self.workers:
            batch = self.pending[-1]
            key = tuple(batch)
            attempt = self.attempts.get(key, 0) + 1
            if attempt > MAX_ATTEMPTS:
                raise _given_up(batch)
            self.attempts[key] = attempt
            try:
                future = self.pool.submit(run_installed_batch, batch)
            except BrokenProcessPool:
                return                 # the pool broke meanwhile: results() starts another
            self.running[future] = self.pending.pop()

    def results(self) -> Iterator[list[RunRecord]]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        while self.running or self.pending:
            if not self.running:
                self._restart([])
                continue
            done, _ = wait(self.running, return_when=FIRST_COMPLETED)
            if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                self.pool.shutdown(wait=True, cancel_futures=True)   # every future is done
                running, self.running = self.running, {}
                lost = [b for f, b in running.items()
                        if isinstance(f.exception(), BrokenProcessPool)]
                for future, batch in running.items():
                    if not isinstance(future.exception(), BrokenProcessPool):
                        records = _batch_result(future, batch)   # finished before the break
                        self.progress(len(records))
                        yield records
                self._restart(lost)
                continue
            for future in done:
                records = _batch_result(future, self.running.pop(future))
                self._fill()
                self.progress(len(records))
                yield records

    def _restart(self, lost: list[Batch]) -> None:
        """A new pool for the batches a dead worker took with it (run first), then the rest."""
        from concurrent.futures import ProcessPoolExecutor

        exhausted = [b for b in lost if self.attempts.get(tuple(b), 0) >= MAX_ATTEMPTS]
        if exhausted:
            raise _given_up(exhausted[0])
        if lost:
            self.warn(f"petal sweep: a worker process died (killed, e.g. by the out-of-memory "
                      f"killer?); running runs {', '.join(_runs(b) for b in lost)} again")
        self.pending.extend(reversed(lost))
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.pool = ProcessPoolExecutor(max_workers=self.workers, initializer=install_context,
                                        initargs=(self.blob, self.inherited_lock))
        self._fill()

    def close(self, abort: bool = False) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=not abort, cancel_futures=True)
            self.pool = None


class DaskExecutor:
    """Batches on a Dask cluster: a new ``LocalCluster`` (``address="local"``: ``workers``
    processes, one thread each, no dashboard) or an existing scheduler at ``address``. The
    context is scattered once to every worker."""

    def __init__(self, context: SweepContext, batches: Sequence[Batch], workers: int,
                 address: str):
        context.pickled()    # the same early, one-line refusal as the process pool
        self.context, self.pending = context, list(reversed(batches))
        self.workers, self.address = workers, address
        self.client = self.cluster = None
        self.running: dict = {}
        self.progress = _no_progress

    def start(self) -> None:
        Client, LocalCluster = dask_distributed().Client, dask_distributed().LocalCluster
        if self.address == "local":
            self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                        processes=True, dashboard_address=None,
                                        silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
            slots = self.workers
        else:
            try:
                self.client = Client(self.address, timeout=DASK_CONNECT_TIMEOUT)
            except OSError as exc:
                raise DesignError(f"--dask {self.address}: cannot reach the scheduler "
                                  f"({exc})") from None
            slots = max(sum(w.get("nthreads", 1) for w in
                            self.client.scheduler_info()["workers"].values()), 1)
        self.slots = slots
        self.shared = self.client.scatter(self.context, broadcast=True, hash=False)

    def _submit(self) -> list:
        futures = []
        while self.pending and len(self.running) < 2 * self.slots:
            batch = self.pending.pop()
            future = self.client.submit(run_batch, self.shared, batch, pure=False)
            self.running[future] = batch
            futures.append(future)
        return futures

    def results(self) -> Iterator[list[RunRecord]]:
        from dask.distributed import KilledWorker, as_completed

        finished = as_completed(self._submit())
        for future in finished:
            batch = self.running.pop(future)
            try:
                records = _batch_result(future, batch)
            except KilledWorker:
                raise WorkerError(f"sweep: Dask workers died each time they ran runs "
                                  f"{_runs(batch)} (killed, e.g. by the out-of-memory killer?); "
                                  "the batches finished are kept: run the sweep again to "
                                  "resume") from None
            for new in self._submit():
                finished.add(new)
            self.progress(len(records))
            yield records

    def close(self, abort: bool = False) -> None:
        if self.client is not None:
            for future in self.running:
                future.cancel()
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None


def dask_distributed():
    """The ``dask.distributed`` module, or a DesignError saying what to install."""
    try:
        import dask.distributed
    except ImportError:
        raise DesignError("--dask needs dask.distributed: pip install 'petal[dask]'") from None
    return dask.distributed


def make_executor(context: SweepContext, batches: Sequence[Batch], *, workers: int,
                  dask: str | None, inherited_lock: tuple[int, int, int] | None = None,
                  warn=None):
    """The executor for ``workers`` and ``dask`` (see :func:`petal.sweeps.run_sweep`);
    ``inherited_lock`` is what forked pool workers close (``SweepStore.lock_identity``);
    ``warn(line)`` says that a lost batch runs again (default: stderr)."""
    if dask is not None:
        return DaskExecutor(context, batches, workers, dask)
    if workers == 1:
        return SerialExecutor(context, batches)
    return ProcessExecutor(context, batches, workers, inherited_lock, warn)


def _given_up(batch: Batch) -> WorkerError:
    return WorkerError(f"sweep: a worker process died each of the {MAX_ATTEMPTS} times runs "
                       f"{_runs(batch)} were started (killed, e.g. by the out-of-memory "
                       "killer?); the batches finished are kept: run the sweep again, with "
                       "fewer --workers, to resume")


def _runs(batch: Batch) -> str:
    return f"{batch[0]}..{batch[-1]}" if len(batch) > 1 else f"{batch[0]}"


def _no_progress(count: int) -> None:
    pass


def _stderr(line: str) -> None:
    import sys

    print(line, file=sys.stderr, flush=True)


def _batch_result(future: Any, batch: list[int]) -> list[RunRecord]:
    """The records of a finished batch; its error, if any, says which runs it held."""
    try:
        return future.result()
    except Exception as exc:
        exc.add_note(f"in the sweep batch of runs {batch[0]}..{batch[-1]}")
        raise
