"""Parameter sweeps: batched simulation over a grid, resumable, local or on a Dask cluster.

A sweep is a base config plus a grid (:mod:`poledrone.grid`).  Every point is validated
before anything runs.  Points that share the loop's structure are sent together as a
*batch*; inside a batch each point is designed, and the designed points that share
``simulate.PreparedRun.batch_key`` (loop structure and RK4 substeps) are integrated in one compiled
call (:func:`poledrone.simulate.simulate_prepared`), so a batch never changes a member's
integration and its metrics equal those of ``run_experiment`` on that point.

The worker side is :mod:`poledrone.batch`; batches run in this process (one worker), in
a local process pool, or on an existing Dask distributed cluster (:mod:`poledrone.runners`).
Finished rows go to ``metrics.csv`` (:mod:`poledrone.table`) as they arrive, and the base
config and grid to ``sweep.yaml`` beside it.  Running again into the same folder skips
the points already there and may add values of the same paths (``sweep.yaml`` then holds
the union of the grids); a folder of another base config, other swept paths or metrics the
table has no column for is refused.  Ctrl-C stops the workers, keeps the table and raises
:class:`SweepInterrupted` (further Ctrl-C during the shutdown are ignored).  A local worker
that dies raises :class:`~poledrone.runners.WorkerDied` (a ``SimulationError``: exit 1),
the table kept.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import sys
import tempfile
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import yaml

from .batch import blas_threads, make_batches
from ..config.schema import ExperimentConfig, SweepConfig
from .grid import Axis, Point, build_points, config_id, expand, make_axes
from ..config.loader import ConfigError, resolved_dict, validate
from .progress import reporter_for
from .runners import DaskCluster, InProcess, LocalPool, SweepError, WorkerDied, default_workers
from ..results.table import Row, Table, all_metrics, columns, read_rows
from .summary import SUMMARY_NAME, MonteCarloSummary, summarize, write_summary

SWEEPS_DIR = Path("results/sweeps")
TABLE_NAME = "metrics.csv"
SPEC_NAME = "sweep.yaml"
TRACE_MODES = ("none", "failed", "all")
DEFAULT_RANK = "rms_position_error_m"
NOT_METRICS = ("id", "status", "error")
__all__ = ["SweepError", "SweepInterrupted", "SweepOutcome", "SweepPlan", "WorkerDied", "plan_sweep",
           "prepare_folder", "run_sweep"]


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep; the table holds every point finished before it."""


# --------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class SweepPlan:
    """The validated points of a sweep and the table they fill.

    Attributes
    ----------
    name : sweep name (the base config's)
    base : base config, ``sweep`` section removed
    base_id : :func:`poledrone.grid.config_id` of ``base``
    axes, zip : the grid
    seed : the seed random axes were drawn with
    points : one per distinct point, grid order
    header : the table's columns
    """

    name: str
    base: ExperimentConfig
    base_id: str
    axes: tuple[Axis, ...]
    zip: bool
    seed: int
    points: tuple[Point, ...]
    header: tuple[str, ...]

    @property
    def monte_carlo(self) -> bool:
        """Some axis holds random draws: the sweep ends with a summary."""
        return any(a.drawn for a in self.axes)

    @property
    def metric_columns(self) -> tuple[str, ...]:
        """Columns that hold metrics."""
        swept = {a.key for a in self.axes}
        return tuple(c for c in self.header if c not in NOT_METRICS and c not in swept)


def plan_sweep(config: ExperimentConfig, *, grid: Sequence[str] = (), zip_: bool = False,
               seed: int | None = None) -> SweepPlan:
    """Expand and validate a sweep: the config's ``sweep`` section plus ``--grid`` options.

    ``seed`` (default ``sweep.seed``) seeds the generator random axes draw from.

    Raises
    ------
    ConfigError : a malformed grid, or any point that does not validate (all listed)
    """
    section = config.sweep or SweepConfig()
    seed = section.seed if seed is None else seed
    if seed < 0:
        raise ConfigError([f"--seed must be >= 0 (got {seed})"])
    axes = make_axes(section.grid, extra=grid, seed=seed)
    base = config.model_copy(update={"sweep": None})
    points = build_points(base, expand(axes, zip_=zip_ or section.zip))
    header = columns([a.key for a in axes], [p.config for p in points])
    return SweepPlan(name=config.name, base=base, base_id=config_id(base), axes=axes,
                     zip=zip_ or section.zip, seed=seed, points=tuple(points), header=header)


# --------------------------------------------------------------------------- folder
def _value_key(value: Any) -> Any:
    """Equality of grid values as points see it (1 == 1.0, but True is not 1)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return (type(value).__name__, value)
    if isinstance(value, float) or (isinstance(value, int) and abs(value) <= 2 ** 53):
        return ("number", float(value))
    if isinstance(value, int):  # too large to be a float exactly
        return ("number", value)
    if isinstance(value, (list, tuple)):
        return ("list", tuple(_value_key(v) for v in value))
    return ("other", json.dumps(value, sort_keys=True, default=str))


def _union(first: list, second: list) -> list:
    """``first`` then the items of ``second`` it does not hold (by :func:`_value_key`)."""
    seen = {_value_key(v) for v in first}
    out = list(first)
    for v in second:
        if _value_key(v) not in seen:
            seen.add(_value_key(v))
            out.append(v)
    return out


def _combos(grid: dict[str, list], zip_: bool) -> list[tuple]:
    return list(zip(*grid.values()) if zip_ else itertools.product(*grid.values()))


def _stored_grid(spec: Path) -> tuple[dict[str, list], bool] | None:
    """The grid and zip flag of a ``sweep.yaml`` (values expanded), or None if unreadable."""
    try:
        section = yaml.safe_load(spec.read_text(encoding="utf-8"))["sweep"]
        axes = make_axes(section["grid"])
        return {a.key: list(a.values) for a in axes}, bool(section.get("zip", False))
    except (OSError, yaml.YAMLError, TypeError, KeyError, AttributeError, ConfigError):
        return None


def merged_grid(plan: SweepPlan, stored: tuple[dict[str, list], bool] | None) -> tuple[dict[str, list], bool]:
    """The grid ``sweep.yaml`` records: the union of the stored grid and this plan's, per path.

    Two products: per path, the stored values then the new ones (the product holds every
    point run).  Two zips: the stored tuples then the new ones.  A product and a zip: every
    point of both as zipped tuples.  Without a stored grid of the same paths: this plan's.
    """
    new = {a.key: list(a.values) for a in plan.axes}
    if stored is None or set(stored[0]) != set(new):
        return new, plan.zip
    old, old_zip = stored
    new = {key: new[key] for key in old}  # the stored path order (the table's)
    if not old_zip and not plan.zip:
        return {key: _union(old[key], new[key]) for key in old}, False
    points = _union(_combos(old, old_zip), _combos(new, plan.zip))
    return {key: [p[i] for p in points] for i, key in enumerate(old)}, True


def _write_spec(path: Path, plan: SweepPlan) -> None:
    grid, zip_ = merged_grid(plan, _stored_grid(path) if path.exists() else None)
    data = resolved_dict(plan.base)
    data["sweep"] = {"grid": grid, "zip": zip_}
    if plan.monte_carlo:  # the drawn values are stored; the seed records where they came from
        data["sweep"]["seed"] = plan.seed
    from .. import __version__

    text = (f"# poledrone {__version__} sweep: the base config and grid of metrics.csv beside this file.\n"
            f"# Run it again (poledrone sweep {path} --out {path.parent}) to resume or extend it.\n"
            + yaml.safe_dump(data, sort_keys=False))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)


def _stored_base_id(spec: Path) -> str | None:
    try:
        data = yaml.safe_load(spec.read_text(encoding="utf-8"))
        data.pop("sweep", None)
        return config_id(validate(data, source=str(spec)))
    except (OSError, yaml.YAMLError, AttributeError, ConfigError):
        return None


@dataclass(frozen=True)
class Folder:
    """What :func:`prepare_folder` found: the table's columns and the ids already in it."""

    header: tuple[str, ...]
    done: frozenset[str]


def prepare_folder(plan: SweepPlan, out_dir: Path, *, resume: bool) -> Folder:
    """Check that ``out_dir`` holds this sweep (or nothing); return its columns and the ids done.

    A stored table is kept when it has the same swept paths and a column for every metric
    of this sweep (a point with fewer metrics leaves the others empty).

    Raises
    ------
    SweepError : the folder holds a sweep of another base config, other swept paths or
        fewer metric columns, or ``resume`` with nothing to resume
    """
    table, spec = out_dir / TABLE_NAME, out_dir / SPEC_NAME
    if not table.exists():
        if resume:
            raise SweepError([f"--resume: no sweep to resume in {out_dir} (no {TABLE_NAME})"])
        return Folder(header=plan.header, done=frozenset())
    stored = _stored_base_id(spec) if spec.exists() else None
    if stored != plan.base_id:
        why = "its base config differs" if spec.exists() else f"it has no readable {SPEC_NAME}"
        raise SweepError([f"{out_dir} holds another sweep ({why}): refusing to mix tables; "
                          f"choose another --out or delete the folder"])
    header, rows = read_rows(table)
    if not header:
        return Folder(header=plan.header, done=frozenset())
    metrics = set(all_metrics())
    swept = [c for c in header if c not in NOT_METRICS and c not in metrics]
    if set(swept) != {a.key for a in plan.axes}:
        raise SweepError([f"{table}: columns differ from this sweep's (it sweeps {', '.join(swept) or 'nothing'}, "
                          f"this sweep {', '.join(a.key for a in plan.axes)}): choose another --out"])
    missing = [c for c in plan.header if c not in header]
    if missing:
        raise SweepError([f"{table}: columns differ from this sweep's (no column for {', '.join(missing)}): "
                          f"choose another --out"])
    return Folder(header=header, done=frozenset(row["id"] for row in rows))


# --------------------------------------------------------------------------- outcome
def _float(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _short(text: str) -> str:
    """A number with 6 significant digits; anything else unchanged."""
    try:
        return f"{float(text):.6g}"
    except ValueError:
        return text


@dataclass(frozen=True)
class SweepOutcome:
    """A finished sweep: where its table is and the rows of its points (cells as strings)."""

    plan: SweepPlan
    out_dir: Path
    table: Path
    ran: int
    skipped: int
    elapsed_s: float
    rows: tuple[dict[str, str], ...]
    summary: MonteCarloSummary | None = None  # a Monte Carlo sweep's (summary.csv beside the table)

    def counts(self) -> dict[str, int]:
        """Points by status."""
        out: dict[str, int] = {}
        for row in self.rows:
            out[row["status"]] = out.get(row["status"], 0) + 1
        return out

    def top(self, metric: str, *, n: int = 5) -> list[dict[str, str]]:
        """The best ``n`` rows by ``metric`` (its direction from the tolerances file), NaN last out."""
        from ..results.compare import load_tolerances

        direction = load_tolerances().for_metric(metric).direction
        scored = [(_float(r.get(metric, "")), r) for r in self.rows]
        scored = [(v, r) for v, r in scored if not math.isnan(v)]
        key = {"higher": lambda v: -v, "closer_to_zero": abs}.get(direction, lambda v: v)
        return [r for _, r in sorted(scored, key=lambda item: key(item[0]))][:n]

    def summary_lines(self, *, rank_by: str = DEFAULT_RANK, n: int = 5) -> list[str]:
        """What ``poledrone sweep`` prints at the end."""
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.counts().items()))
        lines = [f"sweep {self.plan.name}: {len(self.rows)} points ({self.ran} run now, {self.skipped} already done) "
                 f"in {self.elapsed_s:.1f} s",
                 f"table: {self.table}", f"status: {counts}"]
        if self.summary is not None:
            lines += [f"summary: {self.out_dir / SUMMARY_NAME}", *self.summary.lines()]
        best = self.top(rank_by, n=n)
        if not best:
            return lines + [f"no point has a value of {rank_by}"]
        cols = ["id", *(a.key for a in self.plan.axes), rank_by, "status"]
        cells = [[_short(r.get(c, "")) if c != "id" else r["id"] for c in cols] for r in best]
        width = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
        lines.append(f"top {len(best)} by {rank_by}:")
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(cols, width)).rstrip())
        for row in cells:
            lines.append("  " + "  ".join(v.ljust(w) for v, w in zip(row, width)).rstrip())
        return lines


# --------------------------------------------------------------------------- run
def run_sweep(
    config: ExperimentConfig,
    *,
    grid: Sequence[str] = (),
    zip_: bool = False,
    out: Path | None = None,
    workers: int | None = None,
    resume: bool = False,
    save_traces: str = "failed",
    rank_by: str = DEFAULT_RANK,
    scheduler: str | None = None,
    batch_size: int | None = None,
    seed: int | None = None,
    reporter=None,
) -> SweepOutcome:
    """Run (or resume) a sweep and return its outcome.

    Parameters
    ----------
    config : base config; its ``sweep`` section is the grid, extended by ``grid``
    grid : ``PATH=VALUES`` strings (they win over the section on the same path)
    zip_ : pair the grid's values instead of their Cartesian product
    out : output folder (default ``results/sweeps/<name>/``)
    workers : local processes (default: all cores; 1 runs in this process); with
        ``scheduler`` only the batch size follows it (default: the cluster's threads)
    resume : require an existing table in ``out`` (running again resumes anyway)
    save_traces : 'none', 'failed' (status other than completed) or 'all' HDF5 files
    rank_by : metric for the summary's ranking (checked before running)
    scheduler : ``tcp://host:port`` of a Dask scheduler; replaces the local pool
    batch_size : points per worker call (default: up to 16, about 4 calls per worker)
    seed : seed of the random axes (default ``sweep.seed``)
    reporter : progress (``start``/``done``/``stop``); default :func:`reporter_for` stdout

    Raises
    ------
    ConfigError : a bad grid, point, option or output folder (before anything runs)
    SweepInterrupted : Ctrl-C; the table keeps the finished points
    WorkerDied : a local worker process died (a ``SimulationError``); the table keeps the finished points
    """
    if save_traces not in TRACE_MODES:
        raise ConfigError([f"--save-traces must be one of {', '.join(TRACE_MODES)} (got {save_traces!r})"])
    if workers is not None and workers < 1:
        raise ConfigError([f"--workers must be >= 1 (got {workers})"])
    if batch_size is not None and batch_size < 1:
        raise ConfigError([f"--batch-size must be >= 1 (got {batch_size})"])
    plan = plan_sweep(config, grid=grid, zip_=zip_, seed=seed)
    if rank_by not in plan.metric_columns:
        raise ConfigError([f"--rank-by {rank_by}: not a metric of this sweep (one of {', '.join(plan.metric_columns)})"])
    out_dir = Path(out) if out is not None else SWEEPS_DIR / plan.name
    folder = prepare_folder(plan, out_dir, resume=resume)
    ids = {p.id for p in plan.points}
    todo = [p for p in plan.points if p.id not in folder.done]
    already = len(ids & folder.done)  # the folder may hold other points too
    slots = workers or default_workers()
    reporter = reporter or reporter_for(sys.stdout)
    table_path = out_dir / TABLE_NAME
    finished = 0
    t0 = time.perf_counter()

    def where() -> str:
        return (f"{already + finished} of {len(plan.points)} points are in {table_path}; "
                f"run the same command again to resume")

    sigint = None  # the Ctrl-C handler while further Ctrl-C are ignored
    try:
        with ExitStack() as stack:
            try:
                stack.enter_context(blas_threads(1))  # tiny matrices: extra BLAS threads only steal cores
                runner = stack.enter_context(DaskCluster(scheduler)) if scheduler else None
                if runner is not None and workers is None:
                    slots = runner.slots()
                batches = make_batches(todo, workers=slots, batch_size=batch_size, traces_dir=out_dir.resolve(),
                                       save_traces=save_traces)
                if runner is None:
                    n_proc = min(slots, len(batches))
                    runner = stack.enter_context(LocalPool(n_proc) if n_proc > 1 else InProcess())
                out_dir.mkdir(parents=True, exist_ok=True)  # only once the workers are there
                _write_spec(out_dir / SPEC_NAME, plan)
                table = stack.enter_context(Table(table_path, folder.header))

                def on_rows(rows: list[Row]) -> None:
                    nonlocal finished
                    table.append(rows)
                    finished += len(rows)
                    reporter.done(rows)

                reporter.start(name=plan.name, total=len(todo), skipped=already)
                try:
                    runner.run(batches, on_rows)
                finally:
                    reporter.stop()
            except KeyboardInterrupt:
                sigint = _ignore_sigint()  # a second Ctrl-C must not cut the shutdown (the with's exit) short
                raise
    except KeyboardInterrupt:
        raise SweepInterrupted(f"interrupted: {where()}") from None
    except WorkerDied as exc:
        raise WorkerDied(f"{exc}: {where()}") from None
    finally:
        if sigint is not None:
            signal.signal(signal.SIGINT, sigint)
    _, rows = read_rows(table_path)
    latest = {r["id"]: r for r in rows if r["id"] in ids}
    summary = None
    if plan.monte_carlo:
        summary = summarize(list(latest.values()), metrics=plan.metric_columns)
        write_summary(summary, out_dir / SUMMARY_NAME)
    return SweepOutcome(plan=plan, out_dir=out_dir, table=table_path, ran=len(todo), skipped=already,
                        elapsed_s=time.perf_counter() - t0, rows=tuple(latest.values()), summary=summary)


def _ignore_sigint():
    """Ignore SIGINT from now on; returns the handler to restore (None: not the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    return previous if previous is not None else signal.default_int_handler
