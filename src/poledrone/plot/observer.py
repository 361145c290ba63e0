"""Observer comparison: several runs' pole estimates against the true state (thesis Figs 5.2-5.5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import PlotError, check_format, new_figure, save_figure, style
from .run import OBS_UNITS, draw_line, stop_label
from .rundata import RunData, read_run


def observer_comparison_figure(paths, *, labels=None):
    """a, va, b, vb: the true state and each run's estimate on one figure (thesis Figs 5.2–5.5).

    The runs should differ only in their observer (e.g. poles {-1,-2,-5,-12} against
    {-10,-20,-50,-120}); the true state is drawn once (gid ``"a"``) when the runs agree on
    it, else once per run (gid ``"a:<k>"``).  Estimates have gid ``"a_hat:<k>"``.
    """
    runs = [read_run(p) for p in paths]
    if len(runs) < 2:
        raise PlotError("--compare-observers needs two or more run files")
    for r in runs:
        if not r.has_observer:
            raise PlotError(f"{r.path}: the run has no observer estimates")
    labels = list(labels) if labels else [r.observer_label() for r in runs]
    if len(labels) != len(runs):
        raise PlotError(f"{len(labels)} labels for {len(runs)} runs")
    with style():
        return _comparison(runs, labels)


_EST_COLORS = ("C3", "C0", "C2", "C4", "C1")


def _comparison(runs: list[RunData], labels: list[str]):
    first = runs[0]
    fig = new_figure(figsize=(9.0, 6.5))
    axes = fig.subplots(2, 2)
    for ax, name in zip(axes.flat, ("a", "va", "b", "vb")):
        n = min(r.time.size for r in runs)
        same = all(np.allclose(r.signals[name][:n], first.signals[name][:n], rtol=1e-9, atol=1e-12)
                   and r.time.size == first.time.size for r in runs)
        # the true state on top; earlier runs' estimates over later ones (a noisy fast observer
        # would otherwise hide everything)
        if same:
            draw_line(ax, first.time, first.signals[name], gid=name, color="k", lw=1.6, zorder=3, label="true state")
        for k, (r, label) in enumerate(zip(runs, labels)):
            if not same:
                draw_line(ax, r.time, r.signals[name], gid=f"{name}:{k}", color="k", lw=1.6, zorder=3,
                      ls=("-", "--", "-.", ":")[k % 4], label=f"true state, {label}")
            draw_line(ax, r.time, r.signals[f"{name}_hat"], gid=f"{name}_hat:{k}", color=_EST_COLORS[k % len(_EST_COLORS)],
                  lw=1.0, zorder=2.5 - 0.1 * k, label=f"estimate, {label}")
        ax.axvspan(first.window_start, first.duration, color="0.88", lw=0, zorder=0, gid="window",
                   label="evaluation window")
        for r in runs:
            if r.stopped:
                ax.axvline(r.end_time, color="C3", ls="--", lw=1.2, gid="early_stop", label=f"{r.name}: {stop_label(r)}")
        ax.set_xlim(0.0, max(r.duration for r in runs))
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"{name} [{OBS_UNITS[name]}]")
        ax.grid(True, alpha=0.3)
    handles, names = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncols=min(3, len(names)), fontsize="small")
    fig.suptitle("observer comparison: " + " vs ".join(r.name for r in runs) + " (cf. thesis Figs 5.2–5.5)",
                 fontsize="medium")
    return fig


def plot_observer_comparison(paths, *, labels=None, out: str | Path, fmt: str | None = None) -> Path:
    """Write :func:`observer_comparison_figure` to the file ``out`` (format from its suffix)."""
    out = Path(out)
    fmt = check_format(fmt or out.suffix.lstrip(".") or "png")
    return save_figure(observer_comparison_figure(paths, labels=labels), out, fmt=fmt)
