"""The summary of a Monte Carlo sweep: success rate with its confidence interval, metric percentiles.

``summary.csv`` beside ``metrics.csv`` has one row per quantity:

- ``success_rate``: the share of points whose status is ``completed``; ``low``/``high`` its
  95 % Wilson score interval (sound also at 0 or n successes, unlike the normal approximation);
- every metric: ``estimate`` the median over the completed points, ``low``/``high`` the 5th and
  95th percentiles (numpy's linear interpolation), ``n`` the completed points with a finite value.
"""

from __future__ import annotations

import csv
import math
import statistics
from array import array
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from ..results.atomic import finish, make_temporary


SUMMARY_NAME = "summary.csv"
CONFIDENCE = 0.95
PERCENTILES = (5.0, 50.0, 95.0)
HEADER = ("quantity", "n", "estimate", "low", "high", "interval")


@dataclass(frozen=True)
class Quantity:
    """One row of the summary.

    Attributes
    ----------
    name : 'success_rate' or a metric column
    n : points it is computed from
    estimate : the rate, or the median
    low, high : the interval's ends
    interval : what ``low``/``high`` are
    """

    name: str
    n: int
    estimate: float
    low: float
    high: float
    interval: str


@dataclass(frozen=True)
class MonteCarloSummary:
    """Success rate and metric percentiles of a sweep's points."""

    total: int
    completed: int
    quantities: tuple[Quantity, ...]

    @property
    def success(self) -> Quantity:
        return self.quantities[0]

    def lines(self) -> list[str]:
        """What ``poledrone sweep`` prints for a Monte Carlo sweep."""
        s = self.success
        out = [f"success rate: {self.completed}/{self.total} completed = {s.estimate:.1%} "
               f"(95% CI {s.low:.1%} to {s.high:.1%})"]
        for q in self.quantities[1:]:
            if q.n:
                out.append(f"  {q.name}: median {q.estimate:.4g}, 5-95% [{q.low:.4g}, {q.high:.4g}] (n={q.n})")
        return out


def wilson_interval(successes: int, n: int, *, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    Returns
    -------
    (low, high) : within [0, 1]; (nan, nan) for n = 0
    """
    if n == 0:
        return math.nan, math.nan
    # the normal quantile from the standard library (Wichura's AS 241, to about 1e-16): importing
    # scipy.special for it cost a Monte Carlo sweep 40-54 ms after its last point
    z = statistics.NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _number(cell: str) -> float:
    try:
        return float(cell)
    except (TypeError, ValueError):
        return math.nan


def summarize(rows: Iterable[dict[str, str]], *, metrics: tuple[str, ...]) -> MonteCarloSummary:
    """Summarize table rows (cells as strings, as :func:`~poledrone.results.table.read_rows` gives them).

    The rows are read once, one at a time; only each metric's values over the completed
    points are kept (8 bytes a point and metric).

    Parameters
    ----------
    rows : one per point (the latest row of each id)
    metrics : the metric columns to summarize
    """
    total = completed = 0
    columns = {name: array("d") for name in metrics}
    for r in rows:
        total += 1
        if r.get("status") != "completed":
            continue
        completed += 1
        for name, column in columns.items():
            column.append(_number(r.get(name, "")))
    low, high = wilson_interval(completed, total)
    rate = completed / total if total else math.nan
    quantities = [Quantity("success_rate", total, rate, low, high, f"{CONFIDENCE:.0%} Wilson score interval")]
    for name in metrics:
        values = np.frombuffer(columns[name], dtype=float) if columns[name] else np.array([])
        values = values[np.isfinite(values)]
        if values.size:
            p5, p50, p95 = np.percentile(values, PERCENTILES)
        else:
            p5 = p50 = p95 = math.nan
        quantities.append(Quantity(name, int(values.size), float(p50), float(p5), float(p95),
                                   "5th to 95th percentile of the completed points"))
    return MonteCarloSummary(total=total, completed=completed, quantities=tuple(quantities))


def write_summary(summary: MonteCarloSummary, path: Path) -> Path:
    """Write ``summary`` as CSV (atomically, mode as the umask allows); returns ``path``."""
    tmp = make_temporary(path)
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(HEADER)
            for q in summary.quantities:
                writer.writerow([q.name, q.n, repr(q.estimate), repr(q.low), repr(q.high), q.interval])
        finish(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_summary(path: Path) -> MonteCarloSummary:
    """Read a ``summary.csv`` written by :func:`write_summary`."""
    with open(path, encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    qs = tuple(Quantity(r["quantity"], int(r["n"]), float(r["estimate"]), float(r["low"]), float(r["high"]),
                        r["interval"]) for r in rows)
    total = qs[0].n if qs else 0
    completed = int(round(qs[0].estimate * total)) if qs and total else 0
    return MonteCarloSummary(total=total, completed=completed, quantities=qs)
