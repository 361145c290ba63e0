"""Histograms of a Monte Carlo sweep: the metric distributions over the completed points.

One panel per metric, the completed points' values binned, the 5th, 50th and 95th
percentiles drawn as vertical lines (gids ``"p5"``, ``"p50"``, ``"p95"``), the success rate
with its 95 % interval in the title.  Points that did not complete have no panel value; they
are counted in the title.  Bars, marks and title are of the same points: every point of
``metrics.csv`` (its latest row), summarized as ``summary.csv`` is.  They are ``summary.csv``'s
numbers when the table holds only the last sweep's points; a folder a second sweep extended
(another seed) holds both, and ``summary.csv`` only the last.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..sweep.summary import SUMMARY_NAME, summarize
from .figures import PlotError, check_format, new_figure, save_figures, style
from .sweep import _label, metric_unit, read_sweep

DEFAULT_METRICS = ("rms_position_error_m", "radius_error_pct", "phase_lag_deg", "max_pole_tilt_deg",
                   "final_position_error_m", "max_rotor_thrust_N", "max_tilt_deg")
BINS = 30


def histogram_figures(sweep_dir: str | Path, *, metrics: tuple[str, ...] = ()) -> dict:
    """``{"histograms": Figure}`` for ``metrics`` (default: those of :data:`DEFAULT_METRICS` the table has).

    Raises
    ------
    PlotError : no ``summary.csv`` (not a Monte Carlo sweep) or an unknown metric
    """
    sweep_dir = Path(sweep_dir)
    sweep = read_sweep(sweep_dir)
    if not (sweep_dir / SUMMARY_NAME).is_file():
        raise PlotError(f"{sweep_dir}: no {SUMMARY_NAME} (histograms are for sweeps with random axes)")
    rows = list({r["id"]: r for r in sweep.rows}.values())  # the latest row of each point
    summary = summarize(rows, metrics=tuple(sweep.metrics))
    by_name = {q.name: q for q in summary.quantities}
    unknown = [m for m in metrics if m not in sweep.metrics]
    if unknown:
        raise PlotError(f"unknown metric '{unknown[0]}' (metrics.csv has: {', '.join(sweep.metrics)})")
    chosen = list(metrics) or [m for m in DEFAULT_METRICS if m in sweep.metrics and by_name.get(m) and by_name[m].n]
    if not chosen:
        raise PlotError(f"{sweep_dir}: no metric with completed values to draw")
    done = [r for r in rows if r["status"] == "completed"]
    ncols = min(3, len(chosen))
    nrows = math.ceil(len(chosen) / ncols)
    s = summary.success
    with style():
        fig = new_figure(figsize=(4.0 * ncols, 3.2 * nrows))
        axes = np.atleast_1d(fig.subplots(nrows, ncols)).ravel()
        for ax, metric in zip(axes, chosen):
            values = np.array([r[metric] for r in done], float)
            values = values[np.isfinite(values)]
            if values.size:
                ax.hist(values, bins=BINS, color="tab:blue", alpha=0.8)
            q = by_name.get(metric)
            if q is not None and q.n:
                for value, gid, ls in ((q.low, "p5", ":"), (q.estimate, "p50", "-"), (q.high, "p95", ":")):
                    ax.axvline(value, color="black", ls=ls, lw=1.0, gid=gid)
                ax.set_title(f"median {q.estimate:.4g}, 5-95 % [{q.low:.3g}, {q.high:.3g}]", fontsize="small")
            ax.set_xlabel(_label(metric, metric_unit(metric)))
            ax.set_ylabel("points")
        for ax in axes[len(chosen):]:
            ax.set_visible(False)
        fig.suptitle(f"sweep {sweep.name}: {summary.completed} of {summary.total} completed, success "
                     f"{s.estimate:.1%} (95 % CI {s.low:.1%} to {s.high:.1%})", fontsize="medium")
    return {"histograms": fig}


def plot_histograms(sweep_dir: str | Path, *, metrics: tuple[str, ...] = (), out_dir: str | Path | None = None,
                    fmt: str = "png") -> list[Path]:
    """Write ``<out_dir>/<sweep-dir-name>_histograms.<fmt>`` (default: in the sweep folder)."""
    check_format(fmt)
    sweep_dir = Path(sweep_dir)
    figs = histogram_figures(sweep_dir, metrics=metrics)
    return save_figures(figs, out_dir=sweep_dir if out_dir is None else out_dir,
                        stem=sweep_dir.resolve().name, fmt=fmt)
