"""Figures of a run file, like the thesis's chapter 5 (one per topic).

``run_figures(path)`` builds one matplotlib Figure per topic from an HDF5 run file
(:mod:`poledrone.results.runfile` layout) and ``plot_run`` saves them as ``<run-stem>_<topic>.<fmt>``:

==========  ========================================================  ===================
topic       content                                                   thesis (set-point / circle)
==========  ========================================================  ===================
xy          x and y against x_ref, y_ref                              5.10 / 5.14 (LQR 5.18)
z_roll      z against z_ref; roll                                     5.11 / 5.15
pitch_yaw   pitch; yaw                                                5.12 / 5.16
pole        a and b; pole tilt asin(sqrt(a²+b²)/L) and per axis       5.13 / 5.17
topview     path in the x-y plane against the reference               4.14
inputs      thrust (with the hover thrust); torques                   —
observer    a, va, b, vb: estimate against true state (observer runs) 5.2–5.5
==========  ========================================================  ===================

Angles are drawn in degrees, everything else in the file's units.  Every time axis
shades the evaluation window ``[simulation.window_start, duration]`` (an ``axvspan``
with gid ``"window"``) and, when the run stopped early, marks the stop with a vertical
line (gid ``"early_stop"``).  Each data line's gid is the signal it draws (``"x"``,
``"x_ref"``, ``"a_hat"``, ...), so tests and scripts can find it without pixels.

Figures are built with :mod:`poledrone.figures` (no pyplot state, Agg backend),
under matplotlib's default style, and saved without dates or software stamps (PNGs as
256-colour palette images, a third of the size), so the same input gives the same bytes.
matplotlib is imported only when a figure is made.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import PlotError, check_format, new_figure, save_figures, style
from .rundata import RunData, read_run  # noqa: F401  (importable from here too)

# thesis figure numbers per topic: (set-point, circle); the plain LQR's x/y is Fig. 5.18
_THESIS_FIG = {
    "xy": ("Fig. 5.10", "Fig. 5.14"), "z_roll": ("Fig. 5.11", "Fig. 5.15"), "pitch_yaw": ("Fig. 5.12", "Fig. 5.16"),
    "pole": ("Fig. 5.13", "Fig. 5.17"), "topview": ("Fig. 4.14", "Fig. 4.14"),
    "observer": ("Figs 5.2–5.5", "Figs 5.2–5.5"),
}


def pole_angles_deg(run: RunData) -> dict[str, np.ndarray]:
    """Pole tilt from vertical asin(sqrt(a²+b²)/L) and the per-axis angles asin(a/L), asin(b/L)."""
    a, b, L = run.signals["a"], run.signals["b"], run.pole_length
    return {
        "pole_tilt": np.degrees(np.arcsin(np.clip(np.hypot(a, b) / L, 0.0, 1.0))),
        "pole_axis_a": np.degrees(np.arcsin(np.clip(a / L, -1.0, 1.0))),
        "pole_axis_b": np.degrees(np.arcsin(np.clip(b / L, -1.0, 1.0))),
    }


def stop_label(run: RunData) -> str:
    return f"{run.status.replace('_', ' ')} at t = {run.end_time:.3f} s"


def _time_axis(ax, run: RunData, *, ylabel: str, legend: bool = True) -> None:
    """Shade the evaluation window, mark an early stop, label both axes with units."""
    ax.axvspan(run.window_start, run.duration, color="0.88", lw=0, zorder=0, gid="window",
               label="evaluation window")
    if run.stopped:
        ax.axvline(run.end_time, color="C3", ls="--", lw=1.2, gid="early_stop", label=stop_label(run))
    ax.set_xlim(0.0, run.duration)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(loc="best", fontsize="small")


def draw_line(ax, x, y, *, gid: str, **kw):
    (line,) = ax.plot(x, y, **kw)
    line.set_gid(gid)
    return line


def _title(fig, run: RunData, topic: str, text: str) -> None:
    figs = _THESIS_FIG.get(topic)
    num = None
    if run.controller_kind == "lqr":  # the thesis shows only the plain LQR's x, y on the circle
        num = "Fig. 5.18" if (topic, run.reference_kind) == ("xy", "circle") else None
    elif figs and run.reference_kind in ("setpoint", "circle"):
        num = figs[run.reference_kind == "circle"]
    cite = f" (cf. thesis {num})" if num else ""
    status = "" if not run.stopped else f" — stopped: {stop_label(run)}"
    fig.suptitle(f"{run.name}: {text}{cite}{status}", fontsize="medium")


def _fig_xy(run: RunData):
    fig = new_figure()
    axes = fig.subplots(2, 1)
    t, s = run.time, run.signals
    for ax, p in zip(axes, "xy"):
        draw_line(ax, t, s[f"{p}_ref"], gid=f"{p}_ref", color="k", ls="--", lw=1.0, label=f"{p} reference")
        draw_line(ax, t, s[p], gid=p, color="C0", label=p)
        _time_axis(ax, run, ylabel=f"{p} [m]")
    _title(fig, run, "xy", "x and y against their references")
    return fig


def _fig_z_roll(run: RunData):
    fig = new_figure()
    ax_z, ax_r = fig.subplots(2, 1)
    t, s = run.time, run.signals
    draw_line(ax_z, t, s["z_ref"], gid="z_ref", color="k", ls="--", lw=1.0, label="z reference")
    draw_line(ax_z, t, s["z"], gid="z", color="C0", label="z")
    _time_axis(ax_z, run, ylabel="z [m]")
    draw_line(ax_r, t, np.degrees(s["roll"]), gid="roll", color="C1", label="roll φ")
    _time_axis(ax_r, run, ylabel="roll φ [deg]")
    _title(fig, run, "z_roll", "height and roll")
    return fig


def _fig_pitch_yaw(run: RunData):
    fig = new_figure()
    ax_p, ax_y = fig.subplots(2, 1)
    t, s = run.time, run.signals
    draw_line(ax_p, t, np.degrees(s["pitch"]), gid="pitch", color="C2", label="pitch θ")
    _time_axis(ax_p, run, ylabel="pitch θ [deg]")
    draw_line(ax_y, t, np.degrees(s["yaw"]), gid="yaw", color="C4", label="yaw ψ")
    _time_axis(ax_y, run, ylabel="yaw ψ [deg]")
    _title(fig, run, "pitch_yaw", "pitch and yaw")
    return fig


def _fig_pole(run: RunData):
    fig = new_figure(figsize=(8.0, 7.0))
    ax_a, ax_b, ax_t = fig.subplots(3, 1)
    t, s = run.time, run.signals
    draw_line(ax_a, t, s["a"], gid="a", color="C0", label="a")
    _time_axis(ax_a, run, ylabel="a [m]")
    draw_line(ax_b, t, s["b"], gid="b", color="C1", label="b")
    _time_axis(ax_b, run, ylabel="b [m]")
    ang = pole_angles_deg(run)
    draw_line(ax_t, t, ang["pole_tilt"], gid="pole_tilt", color="k", label="tilt asin(√(a²+b²)/L)")
    draw_line(ax_t, t, ang["pole_axis_a"], gid="pole_axis_a", color="C0", lw=0.9, label="asin(a/L)")
    draw_line(ax_t, t, ang["pole_axis_b"], gid="pole_axis_b", color="C1", lw=0.9, label="asin(b/L) (thesis)")
    _time_axis(ax_t, run, ylabel="pole angle [deg]")
    _title(fig, run, "pole", f"pole offsets a, b and tilt (L = {run.pole_length:g} m)")
    return fig


def _fig_topview(run: RunData):
    fig = new_figure(figsize=(6.5, 6.0))
    ax = fig.subplots()
    t, s = run.time, run.signals
    draw_line(ax, s["x_ref"], s["y_ref"], gid="ref_path", color="k", ls="--", lw=1.0, label="reference")
    draw_line(ax, s["x"], s["y"], gid="path", color="C0", lw=1.0, label="drone path")
    win = t >= run.window_start - 1e-12
    if np.any(win):
        draw_line(ax, s["x"][win], s["y"][win], gid="path_window", color="C0", lw=2.5,
              label=f"path in evaluation window (t ≥ {run.window_start:g} s)")
    if t.size:
        draw_line(ax, s["x"][:1], s["y"][:1], gid="start", ls="none", marker="o", color="C2", label="start")
    if run.stopped and t.size:
        draw_line(ax, s["x"][-1:], s["y"][-1:], gid="early_stop", ls="none", marker="X", ms=10, color="C3",
              label=stop_label(run))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    _title(fig, run, "topview", "top view of the path")
    return fig


def _fig_inputs(run: RunData):
    fig = new_figure()
    ax_t, ax_q = fig.subplots(2, 1)
    t, s = run.time, run.signals
    draw_line(ax_t, t, s["thrust"], gid="thrust", color="C0", label="thrust")
    if "du_thrust" in s and t.size:
        hover = s["thrust"] - s["du_thrust"]
        draw_line(ax_t, t, hover, gid="hover_thrust", color="k", ls=":", lw=1.0, label="hover thrust")
    _time_axis(ax_t, run, ylabel="thrust [N]")
    for k, name in enumerate(("tau_x", "tau_y", "tau_z")):
        draw_line(ax_q, t, s[name], gid=name, color=f"C{k + 1}", label=name.replace("tau_", "τ_"))
    _time_axis(ax_q, run, ylabel="torque [N m]")
    limit = torque_limit(t, [s[n] for n in ("tau_x", "tau_y", "tau_z")])
    if limit is not None:
        ax_q.set_ylim(-limit, limit)
        ax_q.text(0.99, 0.02, f"y range clipped to ±{limit:.3g} N m (the {TORQUE_PERCENTILE:g}th percentile of |τ| "
                  f"after {1000 * TORQUE_SKIP_S:g} ms, x 1.2); peak |τ| {_peak_abs(s):.3g} N m",
                  transform=ax_q.transAxes, ha="right", va="bottom", fontsize="x-small", gid="torque_clip")
    _title(fig, run, "inputs", "thrust and torques")
    return fig


TORQUE_SKIP_S = 0.02  # the lead filters' kick at t = 0 lasts a few ms
TORQUE_PERCENTILE = 99.5


def _peak_abs(s: dict) -> float:
    return float(max(np.max(np.abs(s[n])) for n in ("tau_x", "tau_y", "tau_z")))


def torque_limit(t: np.ndarray, torques: list[np.ndarray]) -> float | None:
    """A symmetric y limit for the torque panel, or None to keep matplotlib's.

    The lead filters on the inputs answer the step of the initial error with a spike of a few
    milliseconds that dwarfs the rest of the flight; the panel is clipped to 1.2 times the
    99.5th percentile of |tau| after the first 20 ms when the spike is more than twice that.
    """
    late = t >= TORQUE_SKIP_S
    if t.size == 0 or np.count_nonzero(late) < 10:
        return None
    mags = np.abs(np.concatenate([np.asarray(q)[late] for q in torques]))
    body = 1.2 * float(np.percentile(mags, TORQUE_PERCENTILE))
    peak = float(max(np.max(np.abs(q)) for q in torques))
    if not (np.isfinite(body) and body > 0) or peak <= 2 * body:
        return None
    return body


OBS_UNITS = {"a": "m", "va": "m/s", "b": "m", "vb": "m/s"}


def _fig_observer(run: RunData):
    fig = new_figure(figsize=(9.0, 6.5))
    axes = fig.subplots(2, 2)
    t, s = run.time, run.signals
    for ax, name in zip(axes.flat, ("a", "va", "b", "vb")):
        draw_line(ax, t, s[name], gid=name, color="k", lw=1.5, label=f"{name} (true)")
        draw_line(ax, t, s[f"{name}_hat"], gid=f"{name}_hat", color="C3", lw=1.0, label=f"{name} estimate")
        _time_axis(ax, run, ylabel=f"{name} [{OBS_UNITS[name]}]")
    _title(fig, run, "observer", f"{run.observer_label()}: estimates against the true state")
    return fig


TOPICS = ("xy", "z_roll", "pitch_yaw", "pole", "topview", "inputs", "observer")
_MAKERS = {"xy": _fig_xy, "z_roll": _fig_z_roll, "pitch_yaw": _fig_pitch_yaw, "pole": _fig_pole,
           "topview": _fig_topview, "inputs": _fig_inputs, "observer": _fig_observer}


def run_figures(path: str | Path, *, topics=None) -> dict:
    """``{topic: Figure}`` for one run file, in :data:`TOPICS` order (``observer`` only when
    an observer ran); ``topics`` picks a subset."""
    run = read_run(path)
    missing = [k for k in ("x", "y", "z", "x_ref", "y_ref", "z_ref", "roll", "pitch", "yaw", "a", "b",
                           "thrust", "tau_x", "tau_y", "tau_z") if k not in run.signals]
    if missing:
        raise PlotError(f"{run.path}: run file lacks traces {', '.join(missing)}")
    unknown = sorted(set(topics or ()) - set(TOPICS))
    if unknown:
        raise PlotError(f"unknown topic {', '.join(unknown)} (topics: {', '.join(TOPICS)})")
    chosen = [t for t in TOPICS if (topics is None or t in topics) and (t != "observer" or run.has_observer)]
    with style():
        return {topic: _MAKERS[topic](run) for topic in chosen}


def plot_run(path: str | Path, *, out_dir: str | Path | None = None, fmt: str = "png") -> list[Path]:
    """Write a run's figures as ``<out_dir>/<run-stem>_<topic>.<fmt>`` (default: beside the file)."""
    check_format(fmt)
    path = Path(path)
    return save_figures(run_figures(path), out_dir=path.parent if out_dir is None else out_dir,
                        stem=path.stem, fmt=fmt)
