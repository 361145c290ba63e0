"""Parameter sweeps: batched simulation over a grid, resumable, local or on a Dask cluster.

A sweep is a base config plus a grid (:mod:`poledrone.sweep.grid`).  :func:`run_sweep` strings
four steps together, each in its own module:

- planning (:mod:`~poledrone.sweep.plan`): every point validated before anything runs;
- the folder (:mod:`~poledrone.sweep.folder`): owned by this sweep alone (a lock), checked to
  hold this sweep or nothing, ``sweep.yaml`` written, the points already done skipped;
- the runner (:func:`~poledrone.sweep.runners.start_runner`): this process, a local pool, or
  a Dask cluster; points sharing a loop structure are batched (:mod:`~poledrone.sweep.batch`)
  and integrated together without changing any member's integration;
- signals (:mod:`~poledrone.sweep.signals`): Ctrl-C or SIGTERM stops the workers, keeps the
  table and raises :class:`SweepInterrupted`; further signals are ignored during the shutdown.

Finished rows go to ``metrics.csv`` (:mod:`poledrone.results.table`) as they arrive, and the
outcome reads them back from there when asked (:class:`TableRows`): memory stays bounded however
many points a sweep has, since no point's config, batch or row is held longer than needed.  A local
worker that dies raises :class:`~poledrone.sweep.runners.WorkerDied` (a ``SimulationError``:
exit 1), the table kept.
"""

from __future__ import annotations

import heapq
import itertools
import math
import sys
import time
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from ..config.loader import ConfigError
from ..config.schema import ExperimentConfig
from ..results.atomic import remove_dead_temporaries
from ..results.table import Row, Table, iter_rows
from .batch import blas_threads
from .batching import make_batches
from .folder import SWEEP_YAML, TABLE_NAME, Folder, merged_grid, owned_folder, prepare_folder, write_spec
from .options import DEFAULT_RANK, TRACE_MODES, SweepError, SweepOptions
from .plan import NOT_METRICS, SweepPlan, plan_sweep
from .summary import SUMMARY_NAME, MonteCarloSummary, summarize, write_summary
from .progress import reporter_for
from .runners import WorkerDied, start_runner
from .signals import Interrupts

SWEEPS_DIR = Path("results/sweeps")
__all__ = ["DEFAULT_RANK", "NOT_METRICS", "SWEEP_YAML", "TABLE_NAME", "TRACE_MODES", "Folder", "SweepError",
           "SweepInterrupted", "SweepOptions", "SweepOutcome", "SweepPlan", "TableRows", "WorkerDied", "merged_grid",
           "plan_sweep", "prepare_folder", "run_sweep"]


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) during a sweep; the table holds every point finished before it."""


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


class TableRows(Sequence):
    """The latest row of each of a plan's points in a sweep table (cells as strings), read on demand.

    Rows come in the order each point first appears in the table, each with the cells of its
    last row there (what ``{row["id"]: row for row in rows}`` gives).  Only the table's first
    ``end`` bytes are read, as the table stood when the sweep ended (it is only appended to).
    Holds a few numbers per row, never the rows themselves.
    """

    def __init__(self, table: Path, ids: frozenset[str]):
        self.table = table
        self.end = table.stat().st_size
        first: dict[str, int] = {}  # id -> record number of its first row in the table
        last: dict[str, int] = {}  # id -> record number of its last row
        for k, row in enumerate(iter_rows(table, end=self.end)):
            if row["id"] in ids:
                first.setdefault(row["id"], k)
                last[row["id"]] = k
        self._records = [last[pid] for pid in first]  # output order: first appearance

    def __len__(self) -> int:
        return len(self._records)

    def __iter__(self) -> Iterator[dict[str, str]]:
        rows = iter_rows(self.table, end=self.end)
        if all(a < b for a, b in zip(self._records, self._records[1:])):  # the usual case: table order
            wanted = set(self._records)
            yield from (row for k, row in enumerate(rows) if k in wanted)
            return
        wanted = set(self._records)  # a point rerun after others: hold the rows (rare)
        held = {k: row for k, row in enumerate(rows) if k in wanted}
        yield from (held[k] for k in self._records)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return list(itertools.islice(self, *index.indices(len(self))))
        i = range(len(self))[index]
        return next(itertools.islice(self, i, None))


@dataclass(frozen=True)
class SweepOutcome:
    """A finished sweep: where its table is and the rows of its points (cells as strings, read from the table)."""

    plan: SweepPlan
    out_dir: Path
    table: Path
    ran: int
    skipped: int
    elapsed_s: float
    rows: Sequence[dict[str, str]]
    summary: MonteCarloSummary | None = None  # a Monte Carlo sweep's (summary.csv beside the table)

    def counts(self) -> dict[str, int]:
        """Points by status."""
        out: dict[str, int] = {}
        for row in self.rows:
            out[row["status"]] = out.get(row["status"], 0) + 1
        return out

    def top(self, metric: str, *, n: int = 5) -> list[dict[str, str]]:
        """The best ``n`` rows by ``metric`` (its direction from the tolerances file), NaN last out."""
        from ..results.tolerances import load_tolerances

        direction = load_tolerances().for_metric(metric).direction
        scored = ((_float(r.get(metric, "")), r) for r in self.rows)
        scored = ((v, r) for v, r in scored if not math.isnan(v))
        key = {"higher": lambda v: -v, "closer_to_zero": abs}.get(direction, lambda v: v)
        return [r for _, r in heapq.nsmallest(n, scored, key=lambda item: key(item[0]))]  # = sorted(...)[:n]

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
def run_sweep(config: ExperimentConfig, *, options: SweepOptions = SweepOptions(), reporter=None,
              warn: Callable[[str], None] | None = None) -> SweepOutcome:
    """Run (or resume) a sweep and return its outcome.

    Parameters
    ----------
    config : base config; its ``sweep`` section is the grid, extended by ``options.grid``
    options : how to run it (:class:`SweepOptions`)
    reporter : progress (``start``/``done``/``stop``); default :func:`reporter_for` stdout
    warn : called with each line of :meth:`SweepPlan.warning_lines` once the plan is valid, before
        anything runs (the CLI prints them on stderr); they are in the outcome's plan either way

    Raises
    ------
    ConfigError : a bad grid, point or option (before anything runs)
    SweepError : the output folder holds another sweep or is in use by one, or the scheduler is unreachable
    SweepInterrupted : Ctrl-C or SIGTERM; the table keeps the finished points
    WorkerDied : a local worker process died (a ``SimulationError``); the table keeps the finished points
    """
    plan = plan_sweep(config, grid=options.grid, zip_=options.zip, seed=options.seed, margins=options.margins)
    if options.rank_by not in plan.metric_columns:
        raise ConfigError([f"--rank-by {options.rank_by}: not a metric of this sweep "
                           f"(one of {', '.join(plan.metric_columns)})"])
    for line in plan.warning_lines() if warn is not None else ():
        warn(line)
    out_dir = options.out if options.out is not None else SWEEPS_DIR / plan.name
    t0 = time.perf_counter()
    with Interrupts() as interrupts, owned_folder(out_dir):
        folder = prepare_folder(plan, out_dir, resume=options.resume)
        remove_dead_temporaries(out_dir)  # trace files of a worker killed with its sweep
        ids = frozenset(plan.points.ids)
        count = _Count(total=len(plan.points), already=len(ids & folder.done), table=out_dir / TABLE_NAME)
        try:
            with ExitStack() as stack:
                try:
                    _execute(stack, plan, options, folder, out_dir, reporter or reporter_for(sys.stdout), count)
                except KeyboardInterrupt:
                    interrupts.shield()  # a second Ctrl-C must not cut the shutdown (the stack's exit) short
                    raise
        except KeyboardInterrupt:
            raise SweepInterrupted(f"interrupted: {count.where()}") from None
        except WorkerDied as exc:
            raise WorkerDied(f"{exc}: {count.where()}") from None
    rows = TableRows(count.table, ids)
    todo = len(ids - folder.done)
    summary = None
    if plan.monte_carlo:
        summary = summarize(rows, metrics=plan.metric_columns)
        write_summary(summary, out_dir / SUMMARY_NAME)
    return SweepOutcome(plan=plan, out_dir=out_dir, table=count.table, ran=todo, skipped=count.already,
                        elapsed_s=time.perf_counter() - t0, rows=rows, summary=summary)


@dataclass
class _Count:
    """Points of the plan in the table, for the resume hint."""

    total: int
    already: int
    table: Path
    finished: int = 0

    def where(self) -> str:
        return (f"{self.already + self.finished} of {self.total} points are in {self.table}; "
                f"run the same command again to resume")


def _execute(stack: ExitStack, plan: SweepPlan, options: SweepOptions, folder: Folder, out_dir: Path,
             reporter, count: _Count) -> None:
    """Start the runner on ``stack``, write ``sweep.yaml``, and run the points not done into the table."""
    stack.enter_context(blas_threads(1))  # tiny matrices: extra BLAS threads only steal cores
    runner, batches = start_runner(
        stack, scheduler=options.scheduler, workers=options.workers,
        batches_for=lambda slots: make_batches(plan.points, skip=folder.done, workers=slots,
                                               batch_size=options.batch_size, traces_dir=out_dir.resolve(),
                                               save_traces=options.save_traces, margins=options.margins))
    write_spec(out_dir / SWEEP_YAML, plan)
    table = stack.enter_context(Table(count.table, folder.header))

    def on_rows(rows: list[Row]) -> None:
        table.append(rows)
        count.finished += len(rows)
        reporter.done(rows)

    reporter.start(name=plan.name, total=count.total - count.already, skipped=count.already)
    try:
        runner.run(batches, on_rows)
    finally:
        reporter.stop()
