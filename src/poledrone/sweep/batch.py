"""The worker side of a sweep: a batch of points, and the function that runs one.

The sweep's side (which points go together, the designs they share) is
:mod:`poledrone.sweep.batching`.  :func:`run_batch` runs in a worker: it designs every point,
or takes the design the batch carries for points that share one (a
:class:`~poledrone.design.DesignError`, or any other exception of the design, becomes a
``design_failed`` row; a loop the simulator refuses to integrate, or any other exception
while preparing, simulating or measuring it, a ``simulation_failed`` row: one point never
stops the sweep), regroups the
designed points exactly by ``simulate.PreparedRun.batch_key`` (loop structure **and** RK4 substep count), and
integrates each group in one compiled call, so batching never changes a point's
integration.  Tasks carry plain data (config mappings) and a batch at most the designs its
points share (about 25 kB each), so it pickles cheaply to a process pool or a Dask worker.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import json
import math
import os
import signal
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config.schema import ExperimentConfig
from ..config.simulation import SimulationConfig
from ..config.loader import resolved_dict, validate
from ..results.table import DESIGN_FAILED, SIMULATION_FAILED, Row


@dataclass(frozen=True)
class Task:
    """One point as shipped to a worker (plain data)."""

    id: str
    values: tuple[tuple[str, Any], ...]
    config: dict[str, Any]
    design: str | None = None  # the plan's design_id of the point (None: the worker computes it)


@dataclass(frozen=True)
class Batch:
    """Points run by one worker call; traces go to ``traces_dir`` per ``save_traces``."""

    tasks: tuple[Task, ...]
    traces_dir: str
    save_traces: str
    margins: bool = False  # add the design's delay and motor-lag margins to each row
    designs: tuple[tuple[str, Any], ...] = ()  # (design_id, Design) shared with other batches (sweep.batching)


def warm(*, save_traces: str | None = None) -> None:
    """Compile (or load from numba's disk cache) the simulation kernels in this process: the
    integrator a sweep's points first fly, with traces for ``save_traces="all"``, without for
    ``"none"`` and ``"failed"`` (which flies a point that fails again with traces: that integrator
    compiles, or loads, when a point first needs it); both for None."""
    from ..control.design import design
    from ..sim.simulate import prepare_many, simulate_prepared

    config = ExperimentConfig(simulation=SimulationConfig(duration=0.1, dt=0.001))
    d = design(config)
    for traces in (True, False) if save_traces is None else (save_traces == "all",):
        run, = prepare_many([(config, d)], traces=traces)
        simulate_prepared([run], traces=traces)


def _openblas() -> list[tuple[ctypes.CDLL, str]]:
    """(library, symbol prefix) of every OpenBLAS loaded in this process (numpy's and scipy's)."""
    try:
        with open("/proc/self/maps", encoding="utf-8") as f:
            paths = sorted({line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line})
    except OSError:  # not Linux: leave the BLAS alone
        return []
    found = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in ("openblas", "scipy_openblas"):
            for suffix in ("", "64_"):
                if hasattr(lib, f"{prefix}_set_num_threads{suffix}") and hasattr(lib, f"{prefix}_get_num_threads{suffix}"):
                    found.append((lib, f"{prefix}_%s_num_threads{suffix}"))
                    break
            else:
                continue
            break
    return found


@contextmanager
def blas_threads(n: int):
    """Limit OpenBLAS to ``n`` threads inside the block (restored after; best effort).

    The matrices of a design are tiny: extra BLAS threads only spin and, with one
    process per core, steal the cores from the other workers (a 2-core sweep ran 1.7x
    slower with them).  Forked workers inherit the limit.
    """
    libs = _openblas()
    before = [getattr(lib, name % "get")() for lib, name in libs]
    _set_threads(libs, [n] * len(libs))
    try:
        yield
    finally:
        _set_threads(libs, before)


def set_blas_threads(n: int) -> int:
    """Limit every OpenBLAS loaded in this process to ``n`` threads for good (best effort);
    returns how many libraries took the limit.  A pool worker's setting (:func:`init_worker`):
    entering :func:`blas_threads` without its ``with`` would be undone as soon as the context
    manager is garbage-collected."""
    libs = _openblas()
    _set_threads(libs, [n] * len(libs))
    return len(libs)


def _set_threads(libs: list[tuple[ctypes.CDLL, str]], counts: list[int]) -> None:
    for (lib, name), count in zip(libs, counts):
        getattr(lib, name % "set")(count)


def keep_freed_memory() -> bool:
    """Let glibc's malloc keep large freed blocks for reuse in this process (best effort; Linux).

    A batch's traces (about 6 MB per 15-s run) are allocated and freed once per batch; above
    glibc's mmap threshold (at most 32 MB) every allocation maps fresh pages, which the kernel
    zeroes on first touch: 15 % of a worker's integration time.  Raising the mmap and trim
    thresholds makes the next batch reuse the freed memory; the peak stays that of one batch.
    Returns whether both settings were accepted.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc: nothing to tune
        return False
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
    return bool(mallopt(M_MMAP_THRESHOLD, 1 << 30)) and bool(mallopt(M_TRIM_THRESHOLD, 1 << 30))


_in_batch = False  # a pool worker inside run_batch (see _on_sigterm)


def _on_sigterm(signum, frame) -> None:
    """SIGTERM in a pool worker (the parent stops the pool): unwind a running batch, then exit.

    Raising :class:`SystemExit` lets ``results.runfile.write_run`` delete its partial ``.<id>.h5.*.tmp``
    file; :func:`run_batch_in_worker` then ends the process.  An idle worker exits at once.
    """
    if _in_batch:
        raise SystemExit(128 + signum)
    os._exit(128 + signum)


def init_worker(parent: int | None = None, save_traces: str | None = None, *, warm_up: bool = True) -> None:
    """Pool initializer: leave Ctrl-C to the parent, clean exit on SIGTERM, die with ``parent``
    (the sweep's pid), one BLAS thread, freed traces kept for the next batch, then, with
    ``warm_up``, warm up the integrator the sweep's ``save_traces`` flies first (:func:`warm`; a
    forked worker has the parent's, warmed before the fork: 40-70 ms saved per worker)."""
    from .signals import die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and terminates us
    signal.signal(signal.SIGTERM, _on_sigterm)
    if parent is not None:
        die_with_parent(parent)  # a sweep killed by SIGTERM or SIGKILL leaves no idle worker behind
    set_blas_threads(1)  # for the worker's life (a spawned worker inherits no limit)
    keep_freed_memory()
    if warm_up:
        warm(save_traces=save_traces)


def run_batch_in_worker(batch: "Batch") -> list[Row]:
    """:func:`run_batch` in a pool worker: after a SIGTERM has unwound it, the process exits."""
    global _in_batch
    try:
        _in_batch = True
        return run_batch(batch)
    except SystemExit:  # raised by _on_sigterm: the executor would otherwise take the next batch
        os._exit(128 + signal.SIGTERM)
    finally:
        _in_batch = False


def _error(exc: BaseException, *, plain: tuple[type[BaseException], ...] = ()) -> str:
    """One line: the message of an expected error (``plain``), else ``TypeName: message``."""
    text = " ".join(str(exc).split())
    if isinstance(exc, plain):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_batch(batch: Batch) -> list[Row]:
    """Design, simulate (grouped by loop structure and substeps), measure; one Row per task.

    A failing point becomes a row (``design_failed`` or ``simulation_failed`` with the
    error); only :class:`BaseException` outside :class:`Exception` (Ctrl-C, SystemExit)
    leaves the batch.
    """
    from ..control.design import DesignError
    from ..sim.simulate import SimulationError, prepare_many

    rows: dict[str, Row] = {}
    groups: dict[tuple, list] = {}
    plants: dict[Any, Any] = {}  # design plant -> its analysis, shared by the designs on it
    designs: dict[str, Any] = dict(batch.designs)  # points that differ only in the flown plant share one design
    margins: dict[str, tuple] = {}  # and its margins (--margins)
    extra: dict[str, tuple] = {}  # task id -> its design's margin cells
    designed: list[tuple[Task, ExperimentConfig, Any]] = []  # the points whose design succeeded
    for task in batch.tasks:
        try:
            config = validate(task.config, source=f"sweep point {task.id}")
            key = task.design or design_id(config)
            if key not in designs:
                designs[key] = design_point(config, plants=plants)
            d = designs[key]
            if batch.margins:
                if key not in margins:
                    margins[key] = _margins(d)
                extra[task.id] = margins[key]
        except Exception as exc:  # DesignError: the Riccati equation refused; anything else: still this point only
            rows[task.id] = Row(id=task.id, values=task.values, status=DESIGN_FAILED,
                                error=_error(exc, plain=(DesignError,)))
            continue
        designed.append((task, config, d))
    # the loops and their stability pre-checks, those of one structure in one integration
    traces = batch.save_traces == "all"  # what the points fly first (see _simulate_group)
    for (task, _, _), run in zip(designed, prepare_many([(config, d) for _, config, d in designed], traces=traces)):
        if isinstance(run, Exception):
            rows[task.id] = Row(id=task.id, values=task.values, status=SIMULATION_FAILED,
                                error=_error(run, plain=(SimulationError,)))
            continue
        groups.setdefault(run.batch_key, []).append((task, run))
    for members in groups.values():
        _simulate_group(members, batch, rows)
    return [_with(rows[t.id], extra.get(t.id, ())) for t in batch.tasks]


def _margins(d) -> tuple[tuple[str, float], ...]:
    """The design's sweep margins as row cells; NaN where they could not be computed."""
    from ..control.margins import SWEEP_MARGINS, sweep_margins

    try:
        return tuple(sweep_margins(d).items())
    except Exception:  # a margin is information about the point, never a reason to lose its row
        return tuple((name, math.nan) for name in SWEEP_MARGINS)


def _with(row: Row, cells: tuple) -> Row:
    """``row`` with extra metric cells (the design margins)."""
    return dataclasses.replace(row, metrics=row.metrics + cells) if cells else row


def _simulate_group(members: list, batch: Batch, rows: dict[str, Row]) -> None:
    """Integrate one group in one call and measure each member; failures become rows.

    Only ``save_traces="all"`` integrates with traces.  With ``"failed"`` the group integrates
    without them and the members that did not complete are integrated again with traces, for
    their files: a lane's arithmetic does not depend on the lanes beside it, so the second
    integration is the first one bit for bit, and a sweep whose points complete pays for no logs.
    """
    from ..sim.simulate import SimulationError, simulate_prepared

    try:
        runs = [run for _, run in members]
        results = simulate_prepared(runs, traces=batch.save_traces == "all")
        if batch.save_traces == "failed":
            again = [i for i, result in enumerate(results) if result.status != "completed"]
            for i, result in zip(again, simulate_prepared([runs[i] for i in again], traces=True) if again else ()):
                results[i] = result
    except SimulationError as exc:  # a loop too stiff to integrate; same substeps: the whole group
        for task, _ in members:
            rows[task.id] = Row(id=task.id, values=task.values, status=SIMULATION_FAILED,
                                error=_error(exc, plain=(SimulationError,)))
        return
    except Exception as exc:
        if len(members) > 1:  # find the member that fails: each alone integrates exactly as in the group
            for member in members:
                _simulate_group([member], batch, rows)
            return
        task, _ = members[0]
        rows[task.id] = Row(id=task.id, values=task.values, status=SIMULATION_FAILED, error=_error(exc))
        return
    for (task, run), result in zip(members, results):
        rows[task.id] = _measure(task, run, result, batch)


def _measure(task: Task, run, result, batch: Batch) -> Row:
    """The point's row: its metrics, and its trace file when ``save_traces`` asks for it (h5py is
    imported then: 37 ms in each worker that never writes one)."""
    from ..results.metrics import compute_metrics

    try:
        metrics = compute_metrics(result, config=run.config)
    except Exception as exc:
        return Row(id=task.id, values=task.values, status=SIMULATION_FAILED,
                   error=f"computing the metrics: {_error(exc)}")
    error = result.message if result.status != "completed" else None  # why the run stopped
    if batch.save_traces == "all" or (batch.save_traces == "failed" and result.status != "completed"):
        try:
            from ..results.runfile import write_run

            write_run(Path(batch.traces_dir) / f"{task.id}.h5", config=run.config, design=run.design,
                      result=result, metrics=metrics, clean=False)  # the sweep cleaned the folder once
        except Exception as exc:  # the metrics stand; say why the file is missing
            missing = f"trace file not written: {_error(exc)}"
            error = f"{error}; {missing}" if error else missing
    return Row(id=task.id, values=task.values, status=result.status, metrics=tuple(metrics.flat().items()),
               error=error)


def design_key(config: ExperimentConfig, resolved: dict[str, Any] | None = None) -> str:
    """What :func:`~poledrone.control.design.design` reads: the design plant, controller and observer
    (JSON); ``resolved``: :func:`~poledrone.config.loader.resolved_dict` of ``config``, if at hand."""
    return json.dumps(design_parts(config, resolved_dict(config) if resolved is None else resolved), sort_keys=True)


def design_parts(config: ExperimentConfig, resolved: dict[str, Any]) -> list:
    """The parts of a resolved config :func:`design_key` reads (comparable with ==)."""
    return [resolved.get("design_plant", resolved["plant"]), resolved["controller"], resolved.get("observer")]


def design_point(config: ExperimentConfig, *, plants: dict):
    """The :class:`~poledrone.control.design.Design` of a point; ``plants`` caches the design
    plants' analyses (``PlantParams`` -> analysis), shared by the designs on one plant.

    Raises whatever :func:`~poledrone.control.design.design` raises."""
    from ..control.design import analyse_plant, design

    params = config.model_plant.params()
    if params not in plants:
        plants[params] = analyse_plant(params)
    return design(config, plant=plants[params])


def design_id(config: ExperimentConfig, resolved: dict[str, Any] | None = None) -> str:
    """A short label of :func:`design_key` (sha256, 16 hex digits): points with equal labels fly one design."""
    return hashlib.sha256(design_key(config, resolved).encode("utf-8")).hexdigest()[:16]
