"""Which figures ``poledrone plot`` draws for its paths and options, and its usage checks.

One run file gives the run's figures (:mod:`.run`), a sweep folder a chart of one metric
(:mod:`.sweep`) or, with ``hist``, a Monte Carlo sweep's histograms (:mod:`.histogram`), and two
or more run files with ``compare_observers`` the observer comparison (:mod:`.observer`).  A
combination that does not apply is a :class:`~.figures.PlotError`, like an input that cannot be
plotted: one line, a usage problem.
"""

from __future__ import annotations

from pathlib import Path

from .figures import FORMATS, PlotError
from .histogram import plot_histograms
from .observer import plot_observer_comparison
from .run import plot_run
from .sweep import plot_sweep


def plot_paths(paths: list[Path], *, out: Path | None = None, fmt: str = "png", metric: str | None = None,
               hist: bool = False, x: str | None = None, y: str | None = None, compare_observers: bool = False,
               labels: list[str] | None = None) -> list[Path]:
    """Draw the figures the paths and options ask for; return the written files.

    Parameters
    ----------
    paths : list of Path
        One run file (``.h5``) or sweep folder (holding ``metrics.csv``), or, with
        ``compare_observers``, two or more run files.
    out : Path, optional
        Output folder (default: beside the (first) run file, in the sweep folder).
    fmt : {"png", "svg", "pdf"}
        Figure format.
    metric : str, optional
        Sweep: the metric to chart (required without ``hist``); with ``hist``, only that one.
    hist : bool
        Monte Carlo sweep: histograms of the metrics with the summary's percentiles.
    x, y : str, optional
        Sweep chart: the swept key paths on the x axis and (heatmap) the y axis.
    compare_observers : bool
        Overlay the observer estimates of the run files.
    labels : list of str, optional
        ``compare_observers``: the legend label of each run, in order (default: its poles).

    Returns
    -------
    list of Path
        The figure files written, in order.

    Raises
    ------
    PlotError
        A usage problem (a bad format, options that do not apply to the paths, a missing
        path) or an input that cannot be plotted; the message is one line.
    """
    if fmt not in FORMATS:
        raise PlotError(f"--format {fmt}: choose one of {', '.join(FORMATS)}")
    if compare_observers:
        if len(paths) < 2:
            raise PlotError("--compare-observers needs two or more run files")
        out_dir = out if out is not None else paths[0].parent
        name = "_vs_".join(p.stem for p in paths) + f"_observer.{fmt}"
        return [plot_observer_comparison(paths, labels=labels or None, out=out_dir / name, fmt=fmt)]
    if len(paths) != 1:
        raise PlotError("plot takes one run file or sweep folder (several run files need --compare-observers)")
    path = paths[0]
    if path.is_dir():
        if not (path / "metrics.csv").is_file():
            raise PlotError(f"{path}: no metrics.csv (not a sweep folder)")
        if hist:
            if x or y:
                raise PlotError("--hist draws distributions: --x and --y do not apply")
            return plot_histograms(path, metrics=(metric,) if metric else (), out_dir=out, fmt=fmt)
        if metric is None:
            raise PlotError(f"{path} is a sweep folder: give --metric (or --hist for a Monte Carlo sweep)")
        return plot_sweep(path, metric=metric, x=x, y=y, out_dir=out, fmt=fmt)
    if path.suffix == ".h5" or path.is_file():
        if metric or x or y or hist:
            raise PlotError("--metric, --x, --y and --hist apply to a sweep folder, not a run file")
        return plot_run(path, out_dir=out, fmt=fmt)
    raise PlotError(f"{path}: no such run file or sweep folder")
