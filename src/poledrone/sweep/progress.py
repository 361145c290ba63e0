"""Sweep progress: a rich bar on a terminal, one line per finished point otherwise.

A reporter has ``start(name=, total=, skipped=)``, ``done(rows)`` and ``stop()``.  Progress
is never worth stopping a sweep for: a line reporter whose stream fails (a pipe whose reader
left, ``poledrone sweep ... | head``) goes quiet and the sweep runs to the end.
"""

from __future__ import annotations

import errno
import os
import sys
import time

from .grid import label
from ..results.table import Row

SHOWN_METRIC = "rms_position_error_m"


class LineReporter:
    """One line per finished point (for logs and pipes)."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stdout
        self.total = self.n = 0
        self.t0 = time.perf_counter()
        self.quiet = False  # the stream failed: nothing more is written

    def _print(self, line: str) -> None:
        if self.quiet:
            return
        try:
            print(line, file=self.stream, flush=True)
        except OSError as exc:  # BrokenPipeError included: the reader left; the sweep goes on
            self.quiet = True
            if isinstance(exc, BrokenPipeError) or exc.errno == errno.EPIPE:
                _discard(self.stream)

    def start(self, *, name: str, total: int, skipped: int) -> None:
        self.total, self.n, self.t0 = total, 0, time.perf_counter()
        self._print(f"sweep {name}: {total} points to run ({skipped} already in the table)")

    def done(self, rows: list[Row]) -> None:
        for row in rows:
            self.n += 1
            rate = self.n / max(time.perf_counter() - self.t0, 1e-9)
            metric = dict(row.metrics).get(SHOWN_METRIC)
            extra = f" {SHOWN_METRIC}={metric:.6g}" if isinstance(metric, float) else ""
            self._print(f"[{self.n}/{self.total}] {row.id} {label(row.values)}: {row.status}{extra} "
                        f"({rate:.3g} points/s)")

    def stop(self) -> None:
        pass


def _discard(stream) -> None:
    """Point a broken pipe's file descriptor at /dev/null (best effort).

    Its buffered text and later writes (the sweep's summary, the flush at exit) then
    vanish instead of raising again (Python's advice for SIGPIPE; see the signal module).
    """
    try:
        fd = stream.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
    except (AttributeError, OSError, ValueError):
        return
    try:
        os.dup2(null, fd)
    except OSError:
        pass
    finally:
        os.close(null)


class RichReporter:
    """A rich progress bar: points done, rate, elapsed and ETA."""

    def __init__(self, stream=None):
        from rich.console import Console

        self.console = Console(file=stream or sys.stdout)
        self.progress = None
        self.task = None

    def start(self, *, name: str, total: int, skipped: int) -> None:
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                   TimeRemainingColumn)

        self.progress = Progress(
            TextColumn(f"sweep {name}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
            console=self.console,
        )
        self.progress.start()
        if skipped:
            self.console.print(f"{skipped} points already in the table")
        self.task = self.progress.add_task("points", total=total, rate="")

    def done(self, rows: list[Row]) -> None:
        self.progress.advance(self.task, len(rows))
        speed = self.progress.tasks[0].speed
        self.progress.update(self.task, rate=f"{speed:.3g} points/s" if speed else "")

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def reporter_for(stream=None):
    """A progress bar on a terminal, one line per point otherwise."""
    stream = stream or sys.stdout
    return RichReporter(stream) if getattr(stream, "isatty", lambda: False)() else LineReporter(stream)
