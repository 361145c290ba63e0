"""The sweep table ``metrics.csv``: fixed columns, appended and flushed row by row.

Columns: ``id``, the swept paths, every metric that applies to the sweep's points
(nested ones dotted, ``observer_rms_error.va``), ``status`` and ``error``.  Cells:
floats as ``repr`` (exact round trip, ``nan``), lists as JSON, absent values empty.

Rows are written as they finish; each write is flushed and fsynced, so a killed sweep
keeps every finished row.  A last line cut off by a kill is ignored by :func:`read_rows`
and dropped when the table is reopened for appending (:class:`Table`), so its point runs
again.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Iterable, Iterator

from ..config.reality import RotorActuators
from ..config.reference import CircleReference, SetpointReference
from ..config.schema import ExperimentConfig
from ..config.loader import format_value
from .metrics import OBSERVED, Metrics

CIRCLE_METRICS = ("mean_radius_m", "radius_error_pct", "phase_lag_deg")
SETPOINT_METRICS = ("final_position_error_m", "settling_time_s", "overshoot_pct")
OBSERVER_METRICS = tuple(f"observer_rms_error.{name}" for name in OBSERVED)
ROTOR_METRICS = ("max_rotor_thrust_N", "saturation_fraction")
DISTURBANCE_METRICS = ("max_disturbance_force_N",)
DESIGN_FAILED = "design_failed"
SIMULATION_FAILED = "simulation_failed"  # the simulator refused the loop (too stiff for dt)


@dataclass(frozen=True)
class Row:
    """One finished point.

    Attributes
    ----------
    id : point id
    values : ((swept key, value), ...)
    status : a run status, ``design_failed`` or ``simulation_failed``
    metrics : flattened metrics (empty when the design failed)
    error : why the design or simulation failed (or why the point's trace file could not
        be written), or None
    """

    id: str
    values: tuple[tuple[str, Any], ...]
    status: str
    metrics: tuple[tuple[str, Any], ...] = ()
    error: str | None = None


def applicable_metrics(config: ExperimentConfig) -> tuple[str, ...]:
    """The metric names a run of ``config`` produces (``status`` excluded), in Metrics order."""
    wanted = set()
    if isinstance(config.reference, CircleReference):
        wanted.update(CIRCLE_METRICS)
    if isinstance(config.reference, SetpointReference):
        wanted.update(SETPOINT_METRICS)
    if isinstance(config.actuators, RotorActuators):
        wanted.update(ROTOR_METRICS)
    if config.disturbances.active:
        wanted.update(DISTURBANCE_METRICS)
    out: list[str] = []
    for f in fields(Metrics):
        if f.name == "status":
            continue
        if f.name == "observer_rms_error":
            if config.observer is not None:
                out.extend(OBSERVER_METRICS)
        elif f.default is not None or f.name in wanted:
            out.append(f.name)
    return tuple(out)


def columns(swept: Iterable[str], configs: Iterable[ExperimentConfig], *, extra: tuple[str, ...] = ()) -> tuple[str, ...]:
    """Header of a sweep table over ``swept`` paths whose points are ``configs``; ``extra``
    columns (the design margins of ``sweep --margins``) follow the metrics."""
    needed: set[str] = set()
    order: list[str] = []
    for config in configs:
        for name in applicable_metrics(config):
            if name not in needed:
                needed.add(name)
                order.append(name)
    # keep Metrics order even when points differ in which metrics apply
    rank = {name: i for i, name in enumerate(all_metrics())}
    order.sort(key=lambda name: rank[name])
    return ("id", *swept, *order, *extra, "status", "error")


def all_metrics() -> tuple[str, ...]:
    """Every metric column a table can have, in Metrics order."""
    out: list[str] = []
    for f in fields(Metrics):
        if f.name == "observer_rms_error":
            out.extend(OBSERVER_METRICS)
        elif f.name != "status":
            out.append(f.name)
    return tuple(out)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    return format_value(value)  # floats as repr: exact, and 'nan' / 'inf' 


def format_row(row: Row, header: tuple[str, ...]) -> list[str]:
    """The row's cells in ``header`` order; a metric without a column is a bug (raises)."""
    data: dict[str, Any] = {"id": row.id, "status": row.status, "error": row.error}
    data.update(dict(row.values))
    for key, value in row.metrics:
        if key == "status":
            continue
        if key not in header:
            raise RuntimeError(f"metric {key!r} has no column in the sweep table")
        data[key] = value
    return [_cell(data.get(name)) for name in header]


def complete_lines(data: bytes) -> bytes:
    """``data`` up to its last newline: a kill can cut a table's last write (even inside a UTF-8 character)."""
    return data if not data or data.endswith(b"\n") else data[: data.rfind(b"\n") + 1]


def read_rows(path: Path) -> tuple[tuple[str, ...], list[dict[str, str]]]:
    """Header and rows (cells as strings) of a table; a cut-off last line is ignored.

    Returns
    -------
    header : the column names, ``()`` for an empty file
    rows : one dict per complete row (column name -> cell)
    """
    text = complete_lines(Path(path).read_bytes()).decode("utf-8")
    reader = csv.reader(io.StringIO(text, newline=""))
    rows = list(reader)
    if not rows:
        return (), []
    header = tuple(rows[0])
    return header, [dict(zip(header, cells)) for cells in rows[1:] if len(cells) == len(header)]


def _lines(path: Path, end: int | None) -> Iterator[str]:
    """The complete lines of a table (up to byte ``end``), one at a time; a cut-off last line is left out."""
    with open(path, "rb") as f:
        read = 0
        for line in f:
            read += len(line)
            if not line.endswith(b"\n") or (end is not None and read > end):
                return
            yield line.decode("utf-8")


def read_header(path: Path) -> tuple[str, ...]:
    """The column names of a table, ``()`` for an empty file."""
    return next((tuple(cells) for cells in csv.reader(_lines(path, None))), ())


def iter_rows(path: Path, *, end: int | None = None) -> Iterator[dict[str, str]]:
    """The rows of a table as :func:`read_rows` gives them, read one at a time (bounded memory).

    ``end`` : read only the first ``end`` bytes (a table is only appended to: its rows as they were
    when it was ``end`` bytes long)
    """
    reader = csv.reader(_lines(path, end))
    header = next(reader, None)
    if header is None:
        return
    header = tuple(header)
    for cells in reader:
        if len(cells) == len(header):
            yield dict(zip(header, cells))


class Table:
    """An open ``metrics.csv`` for appending (use as a context manager).

    Parameters
    ----------
    path : the table
    header : the columns (for an existing table: its own header, which the caller checks)
    """

    def __init__(self, path: Path, header: tuple[str, ...]):
        self.path = path
        self.header = header
        self._file = None

    def __enter__(self) -> "Table":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        existing = self.path.exists() and self.path.stat().st_size > 0
        if existing:
            _drop_partial_line(self.path)
        self._file = open(self.path, "a", encoding="utf-8", newline="")
        if not existing:
            self._write([list(self.header)])
        return self

    def __exit__(self, *exc) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def append(self, rows: list[Row]) -> None:
        """Write ``rows`` in one write, then flush and fsync."""
        self._write([format_row(row, self.header) for row in rows])

    def _write(self, cells: list[list[str]]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(cells)
        self._file.write(buf.getvalue())
        self._file.flush()
        os.fsync(self._file.fileno())


def _drop_partial_line(path: Path) -> None:
    """Truncate a table to its last complete line (see :func:`complete_lines`)."""
    with open(path, "rb+") as f:
        data = f.read()
        f.truncate(len(complete_lines(data)))
