"""The effect-ladder figure: for each design and effect, the severity at which it broke.

Severity is the breaking value over a plausible real value (see ``poledrone.report.ladder``):
bars below the dashed line at 1 (gid ``"plausible"``) break at a value a real vehicle has.  An
effect that never broke is drawn up to the largest severity tried, hatched (gid
``"survived"``).  Bars carry gids ``"<design>:<effect>"``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import check_format, new_figure, save_figure, style


def ladder_figure(rows: dict[str, list[tuple[str, float, float]]]):
    """``rows``: design -> [(effect, breaking severity or inf, largest severity tried), ...] (same effects)."""
    designs = list(rows)
    effects = [name for name, _, _ in rows[designs[0]]]
    width = 0.8 / len(designs)
    with style():
        fig = new_figure(figsize=(10.5, 4.8))
        ax = fig.subplots()
        y = np.arange(len(effects))
        for k, design in enumerate(designs):
            for i, (effect, severity, tried) in enumerate(rows[design]):
                broke = np.isfinite(severity)
                value = severity if broke else tried
                bar = ax.barh(y[i] + (k - (len(designs) - 1) / 2) * width, value, height=width,
                              color=f"C{k}", hatch=None if broke else "//", alpha=1.0 if broke else 0.45,
                              label=design if i == 0 else None)
                bar.patches[0].set_gid(f"{design}:{effect}" + ("" if broke else ":survived"))
        ax.axvline(1.0, color="black", ls="--", lw=1.0, gid="plausible")
        ax.set_xscale("log")
        ax.set_yticks(y, [e.split(" (")[0] for e in effects])
        ax.invert_yaxis()
        ax.set_xlabel("breaking value / plausible real value (hatched: did not break up to this)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
        ax.set_title("Which effect breaks each design first (the thesis circle, each effect alone)", fontsize="medium")
    return fig


def plot_ladders(rows: dict[str, list[tuple[str, float, float]]], *, out: str | Path, fmt: str = "png") -> Path:
    """Write :func:`ladder_figure` to ``out``."""
    check_format(fmt)
    return save_figure(ladder_figure(rows), out, fmt=fmt)
