"""Where a falsifier's batches of runs are simulated: in this process, on a local process
pool of K workers, or on Dask (``local`` or a scheduler address), each worker measuring its
share on the lanes of the compiled loop (:func:`.evaluate.robustness_of_runs`)."""

from __future__ import annotations

import contextlib
import multiprocessing
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor

from ..errors import DesignError
from ..native.abi import LANES
from ..sweeps.executors import DASK_CONNECT_TIMEOUT, check_dask_address, check_workers
from .evaluate import robustness_of_runs

_INSTALLED: dict = {}


def _install(design, names) -> None:
    _INSTALLED["job"] = (design, names)


def _evaluate_installed(runs) -> list:
    design, names = _INSTALLED["job"]
    return robustness_of_runs(design, names, runs)


def _evaluate(design, names, runs) -> list:
    return robustness_of_runs(design, names, runs)


def split(runs: Sequence, workers: int) -> list[list]:
    """``runs`` in at most ``workers`` chunks, each a whole number of lanes where it can."""
    lanes = -(-len(runs) // LANES)
    per = -(-lanes // workers) * LANES
    return [list(runs[k:k + per]) for k in range(0, len(runs), per)]


class _ProcessPool:
    def __init__(self, design, names, workers: int):
        self.workers = workers
        self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                                        initializer=_install, initargs=(design, names))

    def evaluate(self, runs) -> list:
        out = []
        for part in self.pool.map(_evaluate_installed, split(runs, self.workers)):
            out += part
        return out

    def close(self) -> None:
        self.pool.shutdown(cancel_futures=True)


class _DaskPool:
    def __init__(self, design, names, workers: int, address: str):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise DesignError("--dask: needs petal[dask] (pip install 'petal[dask]')") from None
        self.cluster = (LocalCluster(n_workers=workers, threads_per_worker=1,
                                     processes=True) if address == "local" else None)
        try:
            self.client = Client(self.cluster or address, timeout=DASK_CONNECT_TIMEOUT)
        except OSError as exc:
            raise DesignError(f"--dask {address}: cannot reach the scheduler ({exc})") from None
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})) or workers)
        self.design, self.names = self.client.scatter([design, names], broadcast=True)

    def evaluate(self, runs) -> list:
        futures = self.client.map(_evaluate, [self.design] * self.workers,
                                  [self.names] * self.workers, split(runs, self.workers),
                                  pure=False)
        out = []
        for part in self.client.gather(futures):
            out += part
        return out

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


@contextlib.contextmanager
def make_pool(design, names, workers: int | None, dask: str | None) -> Iterator:
    """None (this process) for one worker without Dask, else a pool with ``evaluate(runs)``."""
    address = check_dask_address(dask)
    workers = check_workers(workers)
    if address is None and workers == 1:
        yield None
        return
    # the compiled libraries are built once here, before the workers fork or load them
    from ..sweeps.measure import prepare

    prepare(design, lifted=bool(design.sweep and design.sweep.plant_keys), lanes=True)
    pool = (_DaskPool(design, names, workers, address) if address is not None
            else _ProcessPool(design, names, workers))
    try:
        yield pool
    finally:
        pool.close()
