"""Where a sweep's batches run: this process, a local process pool, or a Dask cluster.

Each runner is a context manager with ``run(batches, on_rows)``, calling ``on_rows`` in
the parent as each batch finishes (in completion order).  Batches are taken from their
iterable as work is submitted, at most :data:`IN_FLIGHT` per worker at a time, so a sweep's
memory does not grow with its number of points.  Leaving the context after
Ctrl-C (or any error) stops the work at once: the pool's workers are terminated (each
removes its partial trace file first) and queued Dask futures cancelled.  A local worker
that dies (``kill -9``, the OOM killer) raises :class:`WorkerDied` instead of hanging.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from contextlib import ExitStack
from functools import partial
from typing import Callable, Iterable, Sized

from .batch import Batch, init_worker, run_batch, run_batch_in_worker, warm
from .options import SweepError
from ..sim.simulate import SimulationError
from ..results.table import Row

__all__ = ["DaskCluster", "InProcess", "LocalPool", "SweepError", "WorkerDied", "default_workers", "start_runner"]


class WorkerDied(SimulationError):
    """A local worker process died mid-sweep (killed, out of memory): the sweep stops, its table stays.

    A :class:`~poledrone.simulate.SimulationError`, so ``poledrone sweep`` prints one line
    (``error: cannot simulate: a sweep worker process died ...``) and exits 1.
    """


OnRows = Callable[[list[Row]], None]
CONNECT_TIMEOUT_S = 10.0  # how long to try reaching a Dask scheduler
TERMINATE_GRACE_S = 3.0  # how long a terminated worker may take to unwind (compiled code sees no signal)
PARTIAL_TRACES = ".*.h5.*.tmp"  # results.runfile.write_run's temporary files
IN_FLIGHT = 2  # batches submitted per worker at a time: one running, one queued behind it


class InProcess:
    """Batches one after the other in this process (one worker)."""

    def __enter__(self) -> "InProcess":
        return self

    def __exit__(self, *exc) -> None:
        pass

    def run(self, batches: Iterable[Batch], on_rows: OnRows) -> None:
        for batch in batches:
            on_rows(run_batch(batch))


class LocalPool:
    """A process pool; forked after warming up where fork exists, so workers start compiled.

    A ``concurrent.futures`` pool: a worker that dies breaks it (:class:`WorkerDied`)
    where ``multiprocessing.Pool`` would wait forever for the lost batch.
    """

    def __init__(self, workers: int, *, save_traces: str | None = None):
        self.workers = workers
        self.save_traces = save_traces  # which integrator to warm up (batch.warm)
        self.executor: ProcessPoolExecutor | None = None
        self.traces_dirs: set[str] = set()

    def __enter__(self) -> "LocalPool":
        warm(save_traces=self.save_traces)  # inherited by forked workers (spawned ones load numba's disk cache)
        method = "fork" if sys.platform == "linux" else "spawn"
        # a forked worker starts with the kernels warmed here; a spawned one loads them from numba's cache
        self.executor = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context(method),
                                            initializer=partial(init_worker, warm_up=method != "fork"),
                                            initargs=(os.getpid(), self.save_traces))
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.executor.shutdown(wait=True)  # every batch is done: the workers exit on their own
            return
        self.terminate()

    def terminate(self) -> None:
        """Stop the workers now (Ctrl-C, a dead worker, an error), then remove partial trace files."""
        processes = list((self.executor._processes or {}).values())  # no public handle before Python 3.14
        for p in processes:
            if p.is_alive():
                p.terminate()  # SIGTERM: batch.init_worker's handler unwinds a write_run, then the worker exits
        deadline = time.monotonic() + TERMINATE_GRACE_S
        for p in processes:
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():  # still inside a compiled integration, which does not see the signal
                p.kill()
                p.join()
        self.executor.shutdown(wait=True, cancel_futures=True)
        for folder in self.traces_dirs:  # a killed worker cannot clean up after itself
            for tmp in Path(folder).glob(PARTIAL_TRACES):
                tmp.unlink(missing_ok=True)

    def run(self, batches: Iterable[Batch], on_rows: OnRows) -> None:
        todo = iter(batches)
        numbers = itertools.count()
        pending: dict = {}  # future -> submission number: batches finishing together are reported in that order

        def submit() -> None:
            while len(pending) < IN_FLIGHT * self.workers:
                batch = next(todo, None)
                if batch is None:
                    return
                self.traces_dirs.add(batch.traces_dir)
                pending[self.executor.submit(run_batch_in_worker, batch)] = next(numbers)

        try:
            submit()
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=pending.__getitem__):
                    del pending[future]
                    on_rows(future.result())
                submit()
        except BrokenProcessPool:
            raise WorkerDied("a sweep worker process died (killed by a signal, or out of memory?)") from None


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

    def run(self, batches: Iterable[Batch], on_rows: OnRows) -> None:
        from distributed import as_completed

        todo = iter(batches)
        first = next(todo, None)
        if first is None:
            return
        self.client.run(warm)
        pending = {self.client.submit(run_batch, first, pure=False)}
        pending.update(self.client.submit(run_batch, batch, pure=False)
                       for batch in itertools.islice(todo, IN_FLIGHT * self.slots() - 1))
        queue = as_completed(pending)
        try:
            for future in queue:
                pending.discard(future)
                on_rows(future.result())
                batch = next(todo, None)
                if batch is not None:
                    future = self.client.submit(run_batch, batch, pure=False)
                    pending.add(future)
                    queue.add(future)
        except BaseException:
            self.client.cancel(list(pending))  # Ctrl-C or a failed batch: drop what is still queued
            raise


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def start_runner(stack: ExitStack, *, scheduler: str | None, workers: int | None,
                 batches_for: Callable[[int], Sized]) -> tuple[object, Sized]:
    """Choose and enter (on ``stack``) where the batches run; returns the runner and the batches.

    With ``scheduler``, the Dask cluster (batches sized for ``workers``, default its threads);
    otherwise ``min(workers, batches)`` local processes (default all cores), or this process
    when that is one.  ``batches_for(slots)`` cuts the points into batches for ``slots`` workers
    (an iterable with a length: :class:`~poledrone.sweep.batch.Batches` builds them as they are taken).

    Raises
    ------
    SweepError : the scheduler is unreachable or dask is not installed
    """
    cluster = stack.enter_context(DaskCluster(scheduler)) if scheduler else None
    slots = workers or (cluster.slots() if cluster is not None else default_workers())
    batches = batches_for(slots)
    if cluster is not None:
        return cluster, batches
    n_proc = min(slots, len(batches))
    save_traces = getattr(batches, "save_traces", None)  # the integrator to warm up: the one the points fly first
    return stack.enter_context(LocalPool(n_proc, save_traces=save_traces) if n_proc > 1 else InProcess()), batches
