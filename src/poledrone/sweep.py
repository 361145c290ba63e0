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
the points already there; a folder of another base config is refused.  Ctrl-C stops the
workers, keeps the table and raises :class:`SweepInterrupted`.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import yaml

from .batch import blas_threads, make_batches
from .config import ExperimentConfig, SweepConfig
from .grid import Axis, Point, build_points, config_id, expand, make_axes
from .loader import ConfigError, resolved_dict, validate
from .progress import reporter_for
from .runners import DaskCluster, InProcess, LocalPool, SweepError, default_workers
from .table import Row, Table, columns, read_rows

SWEEPS_DIR = Path("results/sweeps")
TABLE_NAME = "metrics.csv"
SPEC_NAME = "sweep.yaml"
TRACE_MODES = ("none", "failed", "all")
DEFAULT_RANK = "rms_position_error_m"
NOT_METRICS = ("id", "status", "error")
__all__ = ["SweepError", "SweepInterrupted", "SweepOutcome", "SweepPlan", "plan_sweep", "prepare_folder", "run_sweep"]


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
    points : one per distinct point, grid order
    header : the table's columns
    """

    name: str
    base: ExperimentConfig
    base_id: str
    axes: tuple[Axis, ...]
    zip: bool
    points: tuple[Point, ...]
    header: tuple[str, ...]

    @property
    def metric_columns(self) -> tuple[str, ...]:
        """Columns that hold metrics."""
        swept = {a.key for a in self.axes}
        return tuple(c for c in self.header if c not in NOT_METRICS and c not in swept)


def plan_sweep(config: ExperimentConfig, *, grid: Sequence[str] = (), zip_: bool = False) -> SweepPlan:
    """Expand and validate a sweep: the config's ``sweep`` section plus ``--grid`` options.

    Raises
    ------
    ConfigError : a malformed grid, or any point that does not validate (all listed)
    """
    section = config.sweep or SweepConfig()
    axes = make_axes(section.grid, extra=grid)
    base = config.model_copy(update={"sweep": None})
    points = build_points(base, expand(axes, zip_=zip_ or section.zip))
    header = columns([a.key for a in axes], [p.config for p in points])
    return SweepPlan(name=config.name, base=base, base_id=config_id(base), axes=axes,
                     zip=zip_ or section.zip, points=tuple(points), header=header)


# --------------------------------------------------------------------------- folder
def _write_spec(path: Path, plan: SweepPlan) -> None:
    data = resolved_dict(plan.base)
    data["sweep"] = {"grid": {a.key: list(a.values) for a in plan.axes}, "zip": plan.zip}
    from . import __version__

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


def prepare_folder(plan: SweepPlan, out_dir: Path, *, resume: bool) -> set[str]:
    """Check that ``out_dir`` holds this sweep (or nothing) and return the ids already done.

    Raises
    ------
    SweepError : the folder holds a sweep of another base config or other columns,
        or ``resume`` with nothing to resume
    """
    table, spec = out_dir / TABLE_NAME, out_dir / SPEC_NAME
    if not table.exists():
        if resume:
            raise SweepError([f"--resume: no sweep to resume in {out_dir} (no {TABLE_NAME})"])
        return set()
    stored = _stored_base_id(spec) if spec.exists() else None
    if stored != plan.base_id:
        why = "its base config differs" if spec.exists() else f"it has no readable {SPEC_NAME}"
        raise SweepError([f"{out_dir} holds another sweep ({why}): refusing to mix tables; "
                          f"choose another --out or delete the folder"])
    header, rows = read_rows(table)
    if header and header != plan.header:
        raise SweepError([f"{table}: columns differ from this sweep's (swept paths or metrics changed): "
                          f"choose another --out"])
    return {row["id"] for row in rows}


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

    def counts(self) -> dict[str, int]:
        """Points by status."""
        out: dict[str, int] = {}
        for row in self.rows:
            out[row["status"]] = out.get(row["status"], 0) + 1
        return out

    def top(self, metric: str, *, n: int = 5) -> list[dict[str, str]]:
        """The best ``n`` rows by ``metric`` (its direction from the tolerances file), NaN last out."""
        from .compare import load_tolerances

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
    reporter : progress (``start``/``done``/``stop``); default :func:`reporter_for` stdout

    Raises
    ------
    ConfigError : a bad grid, point, option or output folder (before anything runs)
    SweepInterrupted : Ctrl-C; the table keeps the finished points
    """
    if save_traces not in TRACE_MODES:
        raise ConfigError([f"--save-traces must be one of {', '.join(TRACE_MODES)} (got {save_traces!r})"])
    if workers is not None and workers < 1:
        raise ConfigError([f"--workers must be >= 1 (got {workers})"])
    if batch_size is not None and batch_size < 1:
        raise ConfigError([f"--batch-size must be >= 1 (got {batch_size})"])
    plan = plan_sweep(config, grid=grid, zip_=zip_)
    if rank_by not in plan.metric_columns:
        raise ConfigError([f"--rank-by {rank_by}: not a metric of this sweep (one of {', '.join(plan.metric_columns)})"])
    out_dir = Path(out) if out is not None else SWEEPS_DIR / plan.name
    done = prepare_folder(plan, out_dir, resume=resume)
    todo = [p for p in plan.points if p.id not in done]
    slots = workers or default_workers()
    reporter = reporter or reporter_for(sys.stdout)
    table_path = out_dir / TABLE_NAME
    finished = 0
    t0 = time.perf_counter()
    with ExitStack() as stack:
        stack.enter_context(blas_threads(1))  # tiny matrices: extra BLAS threads only steal cores (restored after)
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
        table = stack.enter_context(Table(table_path, plan.header))

        def on_rows(rows: list[Row]) -> None:
            nonlocal finished
            table.append(rows)
            finished += len(rows)
            reporter.done(rows)

        reporter.start(name=plan.name, total=len(todo), skipped=len(plan.points) - len(todo))
        try:
            runner.run(batches, on_rows)
        except KeyboardInterrupt:
            raise SweepInterrupted(
                f"interrupted: {len(done) + finished} of {len(plan.points)} points are in {table_path}; "
                f"run the same command again to resume") from None
        finally:
            reporter.stop()
    ids = {p.id for p in plan.points}
    _, rows = read_rows(table_path)
    latest = {r["id"]: r for r in rows if r["id"] in ids}
    return SweepOutcome(plan=plan, out_dir=out_dir, table=table_path, ran=finished, skipped=len(done),
                        elapsed_s=time.perf_counter() - t0, rows=tuple(latest.values()))
