"""Sweep charts from a sweep folder's ``metrics.csv``.

The file has one row per point: ``id``, one column per swept config key path
(``controller.state_weights.x.resonator.gain``), the metrics (names of
:class:`poledrone.metrics.Metrics`, nested ones dotted: ``observer_rms_error.va``),
``status`` and ``error``.  A column is *swept* when it is a dotted path whose first part
is a top-level config section and it is not a metric; only swept columns that take more
than one value matter.

* one key (``x``): the metric against it, one line per combination of the other varying
  keys (gid ``"sweep:<label>"``, completed points only);
* two keys (``x``, ``y``): a heatmap (``ax.images[0]``), one panel per combination of the
  remaining varying keys.

Points whose status is not ``completed`` are marked with a red x (gid ``"failed"``) at
their value, or at the bottom of the axes (gid ``"failed_nometric"``) when they have none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from ..config.schema import ExperimentConfig
from ..results.metrics import Metrics
from ..model.names import STATE_NAMES, STATE_UNITS
from .figures import PlotError, check_format, new_figure, save_figures, style
from .run import OBS_UNITS
from ..results.table import read_rows

META = ("id", "status", "error")
METRIC_NAMES = frozenset(f.name for f in fields(Metrics)) - {"status", "observer_rms_error"}
_SECTIONS = frozenset(ExperimentConfig.model_fields) - {"sweep", "name"}
_SUFFIX_UNITS = {"_deg": "deg", "_m": "m", "_pct": "%", "_Nm": "N m", "_N": "N", "_s": "s"}
_KEY_UNITS = {
    "omega": "rad/s", "radius": "m", "height": "m", "pole_length": "m", "mass": "kg", "gravity": "m/s²",
    "duration": "s", "dt": "s", "metrics_from": "s", "sample_time": "s", "zero_tau": "s", "pole_tau": "s",
    "pole_limit_deg": "deg",
}
MAX_PANELS = 12


def is_metric(column: str) -> bool:
    return column in METRIC_NAMES or column.startswith("observer_rms_error.")


def metric_unit(metric: str) -> str | None:
    if metric.startswith("observer_rms_error."):
        return OBS_UNITS.get(metric.split(".", 1)[1])
    if metric == "control_energy":
        return "∫|δu|² dt, SI"
    for suffix, unit in _SUFFIX_UNITS.items():
        if metric.endswith(suffix):
            return unit
    return None


def key_unit(key: str) -> str | None:
    parts = key.split(".")
    if parts[-1] == "std" and len(parts) >= 2 and parts[-2] in STATE_NAMES:
        return STATE_UNITS[STATE_NAMES.index(parts[-2])]
    return _KEY_UNITS.get(parts[-1])


def _label(name: str, unit: str | None) -> str:
    return f"{name} [{unit}]" if unit else name


def short(key: str) -> str:
    """The last three parts of a key path: ``x.resonator.gain``."""
    return ".".join(key.split(".")[-3:])


@dataclass(frozen=True)
class Sweep:
    """metrics.csv, parsed: swept values (float where numeric), metric columns, status per row."""

    path: Path
    name: str
    rows: list[dict]
    swept: list[str]
    varying: list[str]
    metrics: list[str]

    def values(self, key: str) -> list:
        return [r[key] for r in self.rows]

    def numeric(self, key: str) -> bool:
        return all(isinstance(v, float) for v in self.values(key))

    def levels(self, key: str) -> list:
        """Distinct values: sorted if numeric, else in order of first appearance."""
        vals = self.values(key)
        return sorted(set(vals)) if self.numeric(key) else list(dict.fromkeys(vals))


def _parse(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def read_sweep(sweep_dir: str | Path) -> Sweep:
    """Read ``sweep_dir/metrics.csv``; :class:`PlotError` if it is missing or unusable."""
    sweep_dir = Path(sweep_dir)
    csv_path = sweep_dir / "metrics.csv"
    if not csv_path.is_file():
        raise PlotError(f"{sweep_dir}: no metrics.csv (not a sweep folder)")
    columns, raw = read_rows(csv_path)  # a sweep killed mid-write: its cut-off last line is ignored
    if "status" not in columns:
        raise PlotError(f"{csv_path}: no 'status' column")
    # a swept column is a config key path (a whole section such as `reference` counts too)
    swept = [c for c in columns if c.split(".")[0] in _SECTIONS and not is_metric(c)]
    metrics = [c for c in columns if c not in META and c not in swept]
    rows = []
    for r in raw:
        row = {k: _parse(r[k]) for k in swept}
        row.update({k: _number(r[k]) for k in metrics})
        row.update(id=r.get("id", ""), status=r["status"], error=r.get("error", ""))
        rows.append(row)
    if not rows:
        raise PlotError(f"{csv_path}: no rows")
    varying = [k for k in swept if len({r[k] for r in rows}) > 1]
    return Sweep(path=csv_path, name=sweep_dir.name, rows=rows, swept=swept, varying=varying, metrics=metrics)


def _choose(sweep: Sweep, metric: str, x: str | None, y: str | None) -> tuple[str, str | None]:
    if metric not in sweep.metrics:
        raise PlotError(f"unknown metric '{metric}' (metrics.csv has: {', '.join(sweep.metrics) or 'none'})")
    for key, opt in ((x, "--x"), (y, "--y")):
        if key is not None and key not in sweep.swept:
            raise PlotError(f"{opt} {key}: not a swept key (swept: {', '.join(sweep.swept) or 'none'})")
    if x is None:
        rest = [k for k in (sweep.varying or sweep.swept) if k != y]
        if not rest:
            raise PlotError(f"{sweep.path}: no swept key to put on the x axis")
        x = rest[0]
    if y is not None and y == x:
        raise PlotError("--x and --y must be different keys")
    return x, y


def _groups(sweep: Sweep, keys: list[str]) -> list[tuple[str, list[dict]]]:
    """Rows grouped by the values of ``keys`` (order of first appearance)."""
    out: dict[tuple, list[dict]] = {}
    for r in sweep.rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return [(", ".join(f"{short(k)}={_fmt(v)}" for k, v in zip(keys, vals)), rows) for vals, rows in out.items()]


def _follows(sweep: Sweep, key: str, x: str) -> bool:
    """Whether ``key`` is a function of ``x`` over the rows (zipped with it)."""
    return len({(r[x], r[key]) for r in sweep.rows}) == len({r[x] for r in sweep.rows})


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _failed(row: dict) -> bool:
    return row["status"] != "completed"


_LINE_COLORS = tuple(f"C{k}" for k in range(10) if k != 3)  # C3 (red) is for failed points
MAX_ANNOTATED = 20


def _mark_failed(ax, xs, ys, statuses, *, heat: bool = False) -> None:
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    if not heat and len(statuses) <= MAX_ANNOTATED:
        for xv, yv, st in zip(xs, ys, statuses):
            finite = bool(np.isfinite(yv))
            ax.annotate(st.replace("_", " "), (xv, yv if finite else 0.03), xytext=(5, 5),
                        textcoords="offset points", fontsize="x-small", color="C3",
                        xycoords="data" if finite else ax.get_xaxis_transform())
    label = "failed: " + ", ".join(sorted(set(statuses)))
    ok = np.isfinite(ys)
    if ok.any():
        (line,) = ax.plot(xs[ok], ys[ok], ls="none", marker="x", ms=9, mew=2, color="C3", label=label)
        line.set_gid("failed")
        label = None
    if (~ok).any() and not heat:
        (line,) = ax.plot(xs[~ok], np.full((~ok).sum(), 0.03), ls="none", marker="x", ms=9, mew=2, color="C3",
                          transform=ax.get_xaxis_transform(), clip_on=False,
                          label=label or "_failed (no value)")
        line.set_gid("failed_nometric")


def _line_figure(sweep: Sweep, metric: str, x: str):
    fig = new_figure()
    ax = fig.subplots()
    # keys that vary with x in lockstep (a --zip grid) are not separate lines
    others = [k for k in sweep.varying if k != x and not _follows(sweep, k, x)]
    numeric = sweep.numeric(x)
    levels = sweep.levels(x)
    pos = (lambda v: v) if numeric else (lambda v: float(levels.index(v)))
    failed = []
    for k, (label, rows) in enumerate(_groups(sweep, others)):
        done = sorted((r for r in rows if not _failed(r)), key=lambda r: pos(r[x]))
        (line,) = ax.plot([pos(r[x]) for r in done], [r[metric] for r in done], marker="o", color=_LINE_COLORS[k % len(_LINE_COLORS)],
                          label=label or metric)
        line.set_gid(f"sweep:{label}")
        failed += [r for r in rows if _failed(r)]
    if failed:
        _mark_failed(ax, [pos(r[x]) for r in failed], [r[metric] for r in failed], [r["status"] for r in failed])
    if not numeric:
        ax.set_xticks(range(len(levels)), [_fmt(v) for v in levels], rotation=20, fontsize="small")
    elif levels[0] > 0 and levels[-1] / levels[0] >= 20:  # a gain over decades reads better on a log axis
        ax.set_xscale("log")
    ax.set_xlabel(_label(x, key_unit(x)))
    ax.set_ylabel(_label(metric, metric_unit(metric)))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.suptitle(f"sweep {sweep.name}: {metric} against {short(x)}", fontsize="medium")
    return fig


def _heatmap_figure(sweep: Sweep, metric: str, x: str, y: str):
    others = [k for k in sweep.varying if k not in (x, y)]
    groups = _groups(sweep, others)
    if len(groups) > MAX_PANELS:
        raise PlotError(f"{len(groups)} combinations of the other swept keys ({', '.join(others)}): "
                        f"at most {MAX_PANELS} heatmap panels")
    xl, yl = sweep.levels(x), sweep.levels(y)
    grids = []
    for label, rows in groups:
        grid = np.full((len(yl), len(xl)), np.nan)
        fail = []
        for r in rows:
            i, j = yl.index(r[y]), xl.index(r[x])
            if _failed(r):
                fail.append((j, i, r["status"]))
            elif np.isfinite(grid[i, j]):
                raise PlotError(f"two completed points at {x}={_fmt(r[x])}, {y}={_fmt(r[y])}{' (' + label + ')' if label else ''}")
            else:
                grid[i, j] = r[metric]
        grids.append((label, grid, fail))
    finite = np.concatenate([g[np.isfinite(g)] for _, g, _ in grids])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    ncols = min(3, len(grids))
    nrows = math.ceil(len(grids) / ncols)
    fig = new_figure(figsize=(4.8 * ncols + 1.2, 4.2 * nrows))
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    import matplotlib

    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.85")
    image = None
    for ax, (label, grid, fail) in zip(axes, grids):
        image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax,
                          interpolation="nearest")
        if grid.size <= 144:
            for i in range(len(yl)):
                for j in range(len(xl)):
                    if np.isfinite(grid[i, j]):
                        ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", fontsize="x-small",
                                color="w" if grid[i, j] < (vmin + vmax) / 2 else "k")
        if fail:
            _mark_failed(ax, [f[0] for f in fail], [f[1] for f in fail], [f[2] for f in fail], heat=True)
            ax.legend(loc="upper right", fontsize="x-small")
        ax.set_xticks(range(len(xl)), [_fmt(v) for v in xl], rotation=30, fontsize="small")
        ax.set_yticks(range(len(yl)), [_fmt(v) for v in yl], fontsize="small")
        ax.set_xlabel(_label(short(x), key_unit(x)))
        ax.set_ylabel(_label(short(y), key_unit(y)))
        if label:
            ax.set_title(label, fontsize="small")
    for ax in axes[len(grids):]:
        ax.set_visible(False)
    bar = fig.colorbar(image, ax=list(axes[:len(grids)]))
    bar.set_label(_label(metric, metric_unit(metric)))
    fig.suptitle(f"sweep {sweep.name}: {metric} over {short(x)} × {short(y)}", fontsize="medium")
    return fig


def sweep_figures(sweep_dir: str | Path, *, metric: str, x: str | None = None, y: str | None = None) -> dict:
    """``{topic: Figure}``: ``<metric>_vs_<x>`` (lines) or ``<metric>_<x>_<y>`` (heatmap)."""
    sweep = read_sweep(sweep_dir)
    x, y = _choose(sweep, metric, x, y)
    tag = lambda k: short(k).replace(".", "-")
    with style():
        if y is None:
            return {f"{metric}_vs_{tag(x)}": _line_figure(sweep, metric, x)}
        return {f"{metric}_{tag(x)}_{tag(y)}": _heatmap_figure(sweep, metric, x, y)}


def plot_sweep(sweep_dir: str | Path, *, metric: str, x: str | None = None, y: str | None = None,
               out_dir: str | Path | None = None, fmt: str = "png") -> list[Path]:
    """Write the sweep chart as ``<out_dir>/<sweep-dir-name>_<topic>.<fmt>`` (default: in the sweep folder)."""
    check_format(fmt)
    sweep_dir = Path(sweep_dir)
    figs = sweep_figures(sweep_dir, metric=metric, x=x, y=y)
    return save_figures(figs, out_dir=sweep_dir if out_dir is None else out_dir,
                        stem=sweep_dir.resolve().name, fmt=fmt)
