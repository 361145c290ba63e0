"""Compare two metric tables against per-metric tolerances (for CI baselines).

Inputs are a run's metrics JSON (as ``poledrone run --json`` prints it; NaN as null),
a JSON object of such runs keyed by name, or a sweep's ``metrics.csv`` (rows matched
by point id).  Tolerances and directions come from the packaged
``poledrone/data/tolerances.yaml``, optionally overridden by a file
(:func:`~.tolerances.load_tolerances`).

A comparison regresses when a metric moves the wrong way beyond its tolerance, a
``direction: equal`` metric changes, a metric disappears or becomes NaN, a status
changes, or a point of the base table is missing from the new one.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config.schema import ExperimentConfig
from .tolerances import (  # noqa: F401  (importable from here too)
    DIRECTIONS, TOLERANCE_KEYS, CompareError, Tolerance, Tolerances, load_tolerances,
)

CONFIG_KEYS = frozenset(ExperimentConfig.model_fields)  # swept columns start with one of these
RUN_ROW = "run"


def _is_nan(value: Any) -> bool:
    return isinstance(value, float) and math.isnan(value)


# --------------------------------------------------------------------------- tables
@dataclass(frozen=True)
class MetricTable:
    """Rows of metrics keyed by point id (or run name); ``kind`` is 'run' or 'sweep'."""

    source: str
    kind: str
    rows: dict[str, dict[str, Any]]


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, f"{name}."))
        elif value is None:
            out[name] = math.nan  # run --json writes NaN as null
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[name] = float(value)
        else:
            out[name] = value
    return out


def _read_json(text: str, source: str) -> MetricTable:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CompareError([f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})"]) from None
    if isinstance(data, dict) and "status" in data:
        return MetricTable(source=source, kind="run", rows={RUN_ROW: _flatten(data)})
    if isinstance(data, dict) and data and all(isinstance(v, dict) and "status" in v for v in data.values()):
        return MetricTable(source=source, kind="runs", rows={str(k): _flatten(v) for k, v in data.items()})
    raise CompareError([f"{source}: expected a run's metrics (an object with 'status') or an object of them"])


def _cell(text: str) -> Any:
    if text == "":
        return None
    try:
        return float(text)
    except ValueError:
        return text


def _read_csv(text: str, source: str) -> MetricTable:
    reader = csv.reader(text.splitlines())
    lines = list(reader)
    if not lines or "id" not in lines[0]:
        raise CompareError([f"{source}: not a sweep table (no 'id' column)"])
    header = lines[0]
    metrics = [c for c in header if c not in ("id", "error") and c.split(".")[0] not in CONFIG_KEYS]
    rows: dict[str, dict[str, Any]] = {}
    for n, cells in enumerate(lines[1:], start=2):
        if len(cells) != len(header):
            raise CompareError([f"{source}:{n}: expected {len(header)} cells, got {len(cells)}"])
        row = dict(zip(header, cells))
        if row["id"] in rows:
            raise CompareError([f"{source}:{n}: duplicate id {row['id']!r}"])
        values = {m: _cell(row[m]) for m in metrics}
        rows[row["id"]] = {k: v for k, v in values.items() if v is not None}
    return MetricTable(source=source, kind="sweep", rows=rows)


def read_metric_table(path: str | Path) -> MetricTable:
    """Read a metrics JSON or a sweep ``metrics.csv`` (told apart by content).

    Raises
    ------
    CompareError : unreadable or malformed
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CompareError([f"{path}: cannot read ({getattr(exc, 'strerror', None) or exc})"]) from None
    if not text.strip():
        raise CompareError([f"{path}: empty file"])
    if text.lstrip().startswith(("{", "[")):
        return _read_json(text, str(path))
    return _read_csv(text, str(path))


# --------------------------------------------------------------------------- comparison
@dataclass(frozen=True)
class Entry:
    """One compared (point, metric)."""

    point: str
    metric: str
    base: Any
    new: Any
    verdict: str
    regression: bool

    @property
    def changed(self) -> bool:
        """Anything but 'ok' (shown without --all)."""
        return self.verdict != "ok"


@dataclass(frozen=True)
class Comparison:
    """All entries of a comparison and what it was made of."""

    base: str
    new: str
    kind: str
    entries: tuple[Entry, ...]
    points: int
    tolerance_sources: tuple[str, ...] = field(default=())

    @property
    def regressions(self) -> tuple[Entry, ...]:
        return tuple(e for e in self.entries if e.regression)

    @property
    def regressed(self) -> bool:
        """Whether CI should fail."""
        return bool(self.regressions)

    def markdown(self, *, all_rows: bool = False) -> str:
        """A markdown table (changed rows only unless ``all_rows``) and a one-line summary."""
        shown = [e for e in self.entries if all_rows or e.changed]
        per_point = self.kind != "run"
        head = (["point"] if per_point else []) + ["metric", "base", "new", "change", "verdict"]
        lines = [f"**poledrone compare** `{self.base}` → `{self.new}`", ""]
        if shown:
            lines.append("| " + " | ".join(head) + " |")
            lines.append("|" + "|".join("---" for _ in head) + "|")
            for e in shown:
                verdict = f"**{e.verdict}**" if e.regression else e.verdict
                cells = ([f"`{e.point}`"] if per_point else []) + [
                    f"`{e.metric}`", _fmt(e.base), _fmt(e.new), _change(e.base, e.new), verdict]
                lines.append("| " + " | ".join(cells) + " |")
            lines.append("")
        improved = sum(e.verdict == "improved" for e in self.entries)
        metrics = len({e.metric for e in self.entries} - {"(point)"})
        n_reg = len(self.regressions)
        summary = (f"{n_reg} regression{'s' if n_reg != 1 else ''}, {improved} improved, "
                   f"{sum(e.changed for e in self.entries)} changed of {len(self.entries)} compared values "
                   f"({self.points} point{'s' if self.points != 1 else ''}, {metrics} metrics; "
                   f"tolerances: {' + '.join(self.tolerance_sources)})")
        lines.append(("**FAIL**: " if n_reg else "OK: ") + summary
                     + ("" if shown else " — nothing changed beyond tolerance"))
        return "\n".join(lines) + "\n"


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return "NaN" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def _change(base: Any, new: Any) -> str:
    if not (isinstance(base, float) and isinstance(new, float)) or not (math.isfinite(base) and math.isfinite(new)):
        return ""
    delta = new - base
    if delta == 0:
        return "0"
    rel = f" ({100 * delta / abs(base):+.3g}%)" if base != 0 else ""
    return f"{delta:+.3g}{rel}"


def _judge(metric: str, base: Any, new: Any, tol: Tolerance) -> tuple[str, bool]:
    """(verdict, regression) of one value."""
    if base is None:
        return "new", False
    if new is None:
        return "disappeared", True
    if metric == "status" or not (isinstance(base, float) and isinstance(new, float)):
        same = base == new or (_is_nan(base) and _is_nan(new))  # null status on both sides
        return ("ok", False) if same else ("changed", True)
    if math.isnan(base) or math.isnan(new):
        if math.isnan(base) and math.isnan(new):
            return "ok", False
        return ("became NaN", True) if math.isnan(new) else ("now finite", False)
    if tol.within(base, new):
        return "ok", False
    if tol.direction == "info":
        return "changed", False  # reported, judged through another metric
    if not (math.isfinite(base) and math.isfinite(new)):
        return "changed", True  # to or from an infinity: no direction makes that an improvement
    if tol.direction == "equal":
        return "changed", True
    if tol.direction == "closer_to_zero":
        better = abs(new) < abs(base)
    elif tol.direction == "higher":
        better = new > base
    else:
        better = new < base
    return ("improved", False) if better else ("regressed", True)


def compare_tables(base: MetricTable, new: MetricTable, *, tolerances: Tolerances) -> Comparison:
    """Compare every metric of every common row; missing rows of ``new`` regress.

    Raises
    ------
    CompareError : the tables are of different kinds or share no row
    """
    if (base.kind == "sweep") != (new.kind == "sweep"):
        raise CompareError([f"cannot compare {base.source} ({base.kind} metrics) with {new.source} ({new.kind} metrics)"])
    if base.kind == "run" and new.kind == "run":
        common = [RUN_ROW]
    else:
        common = [k for k in base.rows if k in new.rows]
    if not common:
        raise CompareError([f"{base.source} and {new.source} have no row in common (point ids differ)"])
    entries: list[Entry] = []
    for point in common:
        b_row, n_row = base.rows[point], new.rows[point]
        for metric in list(b_row) + [m for m in n_row if m not in b_row]:
            b, n = b_row.get(metric), n_row.get(metric)
            verdict, regression = _judge(metric, b, n, tolerances.for_metric(metric))
            entries.append(Entry(point=point, metric=metric, base=b, new=n, verdict=verdict, regression=regression))
    if base.kind != "run":
        for point in base.rows:
            if point not in new.rows:
                entries.append(Entry(point=point, metric="(point)", base="present", new=None,
                                     verdict="missing point", regression=True))
        for point in new.rows:
            if point not in base.rows:
                entries.append(Entry(point=point, metric="(point)", base=None, new="present",
                                     verdict="new point", regression=False))
    return Comparison(base=base.source, new=new.source, kind=base.kind, entries=tuple(entries),
                      points=len(common), tolerance_sources=tolerances.sources)


def compare_files(base: str | Path, new: str | Path, *, tolerances: str | Path | None = None) -> Comparison:
    """Read both tables and the tolerances, and compare them (see :func:`compare_tables`)."""
    tol = load_tolerances(tolerances)
    return compare_tables(read_metric_table(base), read_metric_table(new), tolerances=tol)
