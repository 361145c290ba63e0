"""Where a sweep's batches run: this process, a local process pool, or a Dask cluster.

Each runner is a context manager with ``run(batches, on_rows)``, calling ``on_rows`` in
the parent as each batch finishes (in completion order).  Leaving the context after
Ctrl-C stops the work at once: the pool is terminated, queued Dask futures cancelled.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from typing import Callable

from .batch import Batch, init_worker, run_batch, warm
from .loader import ConfigError
from .table import Row


class SweepError(ConfigError):
    """A sweep that cannot start (bad output folder, unreachable scheduler): exit 2."""


OnRows = Callable[[list[Row]], None]
CONNECT_TIMEOUT_S = 10.0  # how long to try reaching a Dask scheduler


class InProcess:
    """Batches one after the other in this process (one worker)."""

    def __enter__(self) -> "InProcess":
        return self

    def __exit__(self, *exc) -> None:
        pass

    def run(self, batches: list[Batch], on_rows: OnRows) -> None:
        for batch in batches:
            on_rows(run_batch(batch))


class LocalPool:
    """A process pool; forked after warming up where fork exists, so workers start compiled."""

    def __init__(self, workers: int):
        self.workers = workers
        self.pool = None

    def __enter__(self) -> "LocalPool":
        warm()  # compiled kernels are inherited by forked workers (spawned ones load numba's disk cache)
        method = "fork" if sys.platform == "linux" else "spawn"
        self.pool = multiprocessing.get_context(method).Pool(self.workers, initializer=init_worker)
        return self

    def __exit__(self, *exc) -> None:
        self.pool.terminate()  # stops running batches at once (Ctrl-C); a no-op cost after success
        self.pool.join()

    def run(self, batches: list[Batch], on_rows: OnRows) -> None:
        for rows in self.pool.imap_unordered(run_batch, batches):
            on_rows(rows)


class DaskCluster:
    """An existing Dask distributed cluster (``tcp://host:port``)."""

    def __init__(self, scheduler: str):
        self.scheduler = scheduler
        self.client = None

    def __enter__(self) -> "DaskCluster":
        try:
            from distributed import Client
        except ImportError:
            raise SweepError(["--scheduler needs dask.distributed: pip install 'poledrone[dask]'"]) from None
        try:
            self.client = Client(self.scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError([f"--scheduler {self.scheduler}: cannot connect "
                              f"({' '.join(str(exc).split())})"]) from None
        return self

    def __exit__(self, *exc) -> None:
        self.client.close()

    def slots(self) -> int:
        """Worker threads in the cluster (at least 1)."""
        workers = self.client.scheduler_info().get("workers", {})
        return max(1, sum(int(w.get("nthreads", 1)) for w in workers.values()))

    def run(self, batches: list[Batch], on_rows: OnRows) -> None:
        from distributed import as_completed

        if not batches:
            return
        self.client.run(warm)
        futures = [self.client.submit(run_batch, batch, pure=False) for batch in batches]
        try:
            for future in as_completed(futures):
                on_rows(future.result())
        except BaseException:
            self.client.cancel(futures)  # Ctrl-C or a failed batch: drop what is still queued
            raise


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1
