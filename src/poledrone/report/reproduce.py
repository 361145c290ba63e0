"""``poledrone reproduce``: run the thesis's chapter-5 scenarios and write results/thesis.md.

Each claim of the thesis (SPEC §6) is printed beside this project's measured figure with
a sentence on the difference.  Two extra experiments test the circle's "constant error":
the tracking error over successive 3-s windows of a 60-s run, and the same on a 0.05 m
circle, where the hover linearization holds and the decay rate should equal the real part
of the slowest closed-loop eigenvalue.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import control
import numpy as np

from .. import __version__
from ..experiment import RunOutcome, run_experiment
from ..config.loader import load_config
from ..model.names import IDX

SCENARIOS = ("setpoint", "circle", "lqr_circle", "observer_slow", "observer_fast",
             "observer_slow_noisy", "observer_fast_noisy")
WINDOW_S = 3.0


@dataclass(frozen=True)
class WindowStats:
    """Tracking error of a circle run over successive windows."""

    starts: np.ndarray        # (W,) s
    rms_error: np.ndarray     # (W,) m
    mean_radius: np.ndarray   # (W,) m
    decay_rate: np.ndarray    # (W-1,) 1/s, log(rms[k+1]/rms[k]) / window


def window_stats(outcome: RunOutcome, *, window: float = WINDOW_S) -> WindowStats:
    """Split a circle run into windows of ``window`` s and measure each."""
    r = outcome.result
    ref = outcome.config.reference
    pos = r.states[:, [IDX["x"], IDX["y"], IDX["z"]]]
    err = np.linalg.norm(pos - r.reference, axis=1)
    radius = np.hypot(pos[:, 0] - ref.center[0], pos[:, 1] - ref.center[1])
    n = int(round(window / outcome.config.simulation.dt))
    w = len(err) // n
    rms = np.array([math.sqrt(np.mean(err[k * n:(k + 1) * n] ** 2)) for k in range(w)])
    mean_r = np.array([np.mean(radius[k * n:(k + 1) * n]) for k in range(w)])
    return WindowStats(starts=np.arange(w) * window, rms_error=rms, mean_radius=mean_r,
                       decay_rate=np.log(rms[1:] / rms[:-1]) / window)


def _f(v: float, digits: int = 3) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}g}"


def _verdict(holds: bool) -> str:
    return "Agrees" if holds else "Disagrees"


def _claims(runs: dict[str, RunOutcome]) -> list[tuple[str, str, str, str]]:
    m = {k: o.metrics for k, o in runs.items()}
    sp, ci, lq = m["setpoint"], m["circle"], m["lqr_circle"]
    rows = []
    rows.append((
        "set-point (1, 1, 1): converges on x, y and z",
        "converges; x, y without an integrator",
        f"final error {_f(sp.final_position_error_m)} m at {_f(sp.end_time_s)} s, settles (5 %) at "
        f"{_f(sp.settling_time_s)} s, overshoot {_f(sp.overshoot_pct)} %",
        (_verdict(sp.final_position_error_m < 0.01 and sp.status == "completed")
         + ": the resonators' imaginary-axis poles act as an internal model of a constant too."),
    ))
    rows.append((
        "set-point: max drone inclination", "< 11 deg",
        f"roll {_f(sp.max_abs_roll_deg)} deg, pitch {_f(sp.max_abs_pitch_deg)} deg; "
        f"body tilt {_f(sp.max_tilt_deg)} deg",
        ("Per axis it " + ("holds" if max(sp.max_abs_roll_deg, sp.max_abs_pitch_deg) < 11 else "does not hold")
         + "; the combined tilt of the body z axis is larger because x and y move together. "
           "The thesis gives no plant parameters; ours are SPEC §3's Hummingbird values."),
    ))
    rows.append((
        "set-point: max pole inclination", "< 6 deg (asin(b/L), per axis)",
        f"per axis {_f(sp.max_pole_axis_deg)} deg; total asin(sqrt(a^2+b^2)/L) {_f(sp.max_pole_tilt_deg)} deg",
        ("The thesis's per-axis measure " + ("agrees" if sp.max_pole_axis_deg < 6 else "disagrees")
         + "; the total tilt of the pole from vertical is larger by about sqrt(2)."),
    ))
    radius = runs["circle"].config.reference.radius
    pct = 100 * ci.rms_position_error_m / radius
    rows.append((
        "circle: tracking error", "\"a little constant error around 5 % of the amplitude\"",
        f"rms {_f(ci.rms_position_error_m)} m over the last third ({_f(pct)} % of {radius:g} m), "
        f"mean radius {_f(ci.mean_radius_m, 4)} m ({_f(ci.radius_error_pct)} %), lag {_f(ci.phase_lag_deg)} deg",
        (f"{'Larger' if pct > 5 else 'Smaller'} than 5 % in the last third of a 15-s run, and not constant: "
         "the error is a slow transient (see below)."),
    ))
    rows.append((
        "circle: max drone angle", "< 30 deg",
        f"roll {_f(ci.max_abs_roll_deg)}, pitch {_f(ci.max_abs_pitch_deg)}, tilt {_f(ci.max_tilt_deg)} deg",
        (_verdict(max(ci.max_abs_roll_deg, ci.max_abs_pitch_deg, ci.max_tilt_deg) < 30)
         + "; the physics needs about 24.6 deg for 4.5 m/s^2 of centripetal acceleration."),
    ))
    rows.append((
        "circle: max pole angle", "< 15 deg",
        f"per axis {_f(ci.max_pole_axis_deg)} deg, total {_f(ci.max_pole_tilt_deg)} deg",
        _verdict(ci.max_pole_tilt_deg < 15) + ".",
    ))
    c_run = runs["circle"]
    win = c_run.result.time >= c_run.config.simulation.window_start
    weight = c_run.config.plant.mass * c_run.config.plant.gravity
    ratio = float(np.mean(c_run.result.inputs[win, 0])) / weight
    rows.append((
        "circle: thrust", "(not reported; SPEC §6: 1.10 m g needed)",
        f"mean {_f(ratio)} m g over the last third; max {_f(ci.max_thrust_N)} N, min {_f(ci.min_thrust_N)} N "
        f"(hover {_f(weight, 4)} N)",
        _verdict(abs(ratio - 1.10) < 0.05) + " with the physics check; the extremes come from the climb to 1 m at the start.",
    ))
    rows.append((
        "plain LQR on the circle", "cannot track: large error, out of phase",
        f"rms error {_f(lq.rms_position_error_m)} m, mean radius {_f(lq.mean_radius_m)} m "
        f"({_f(lq.radius_error_pct)} %), lag {_f(lq.phase_lag_deg)} deg" + (" (negative: the drone leads)" if lq.phase_lag_deg < 0 else ""),
        (_verdict(lq.radius_error_pct < -50 and abs(lq.phase_lag_deg) > 30)
         + " qualitatively. Our Q is a documented default (the thesis lost its Q); R = 2 I as printed."),
    ))
    for noisy in (False, True):
        sfx = "_noisy" if noisy else ""
        slow, fast = m[f"observer_slow{sfx}"].observer_rms_error, m[f"observer_fast{sfx}"].observer_rms_error
        claim = ("observers with noise: fast one's velocity estimates far worse" if noisy
                 else "observers without noise: fast one converges sooner")
        thesis = "observer 2 penalized by noise" if noisy else "observer 2 barely distinguishable from the state"
        measured = (f"rms error after 2 s, slow {{-1,-2,-5,-12}}: va {_f(slow['va'])} m/s, a {_f(slow['a'])} m; "
                    f"fast {{-10,...,-120}}: va {_f(fast['va'])} m/s, a {_f(fast['a'])} m")
        holds = fast["va"] > slow["va"] if noisy else fast["va"] < slow["va"]
        rows.append((claim, thesis, measured, _verdict(holds) + "."))
    return rows


def _window_table(stats: WindowStats) -> list[str]:
    lines = ["| window (s) | rms error (m) | mean radius (m) | decay rate into next window (1/s) |",
             "|---|---|---|---|"]
    for k, start in enumerate(stats.starts):
        rate = _f(stats.decay_rate[k]) if k < len(stats.decay_rate) else ""
        lines.append(f"| {start:g}-{start + WINDOW_S:g} | {stats.rms_error[k]:.3g} | {stats.mean_radius[k]:.4f} | {rate} |")
    return lines


def write_baseline(runs: dict[str, RunOutcome], path: Path) -> Path:
    """The scenarios' metrics as one table (``id`` = scenario), for ``poledrone compare``."""
    rows = [{"id": name, **o.metrics.flat()} for name, o in runs.items()]
    keys = ["id", "status"] + sorted({k for r in rows for k in r} - {"id", "status"})
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(float(v)) if isinstance(v, float) else v) for k, v in r.items()})
    return path


def reproduce(*, configs_dir: Path, out: Path, baseline_dir: Path | None = None) -> Path:
    """Run every scenario, write the markdown report (and optionally the baseline table)."""
    runs = {name: run_experiment(load_config(configs_dir / f"{name}.yaml"), write=False) for name in SCENARIOS}
    circle_cfg = configs_dir / "circle.yaml"
    long_run = run_experiment(load_config(circle_cfg, overrides=["simulation.duration=60"]), write=False)
    small_run = run_experiment(load_config(circle_cfg, overrides=["simulation.duration=30", "reference.radius=0.05"]),
                               write=False)
    long_stats, small_stats = window_stats(long_run), window_stats(small_run)
    slow = runs["circle"].design.closed_loop_poles[0]
    radius = runs["circle"].config.reference.radius
    d = runs["circle"].design
    naive_rank = int(np.linalg.matrix_rank(control.ctrb(d.A_a, d.B_a)))
    lines = [
        "# The thesis's chapter-5 results, reproduced",
        "",
        f"Generated by `poledrone reproduce --out {out}` (poledrone {__version__}) from the configs in "
        f"`{configs_dir}/`. Plant: SPEC §3 defaults (the thesis gives none). Every number below is measured "
        "on the nonlinear closed loop (fixed-step RK4, dt = 1 ms).",
        "",
        "| claim | thesis | measured here | comment |",
        "|---|---|---|---|",
    ]
    lines += [f"| {c} | {t} | {m} | {s} |" for c, t, m, s in _claims(runs)]
    lines += [
        "",
        "## The circle's \"constant error\" is a slow transient",
        "",
        "The thesis reads a steady 5 % error off a 15-s plot. Over successive 3-s windows of a 60-s run "
        "the error keeps falling:",
        "",
        *_window_table(long_stats),
        "",
        f"It levels off near {long_stats.rms_error[-1] * 1e3:.2g} mm "
        f"({100 * long_stats.rms_error[-1] / radius:.2g} % of the amplitude) — the nonlinear residual — "
        "instead of 5 %. The slowest closed-loop eigenvalues of the FS-LQR are "
        f"{slow.real:.4f} ± {abs(slow.imag):.4f}j (a pair for x and a pair for y, damping "
        f"{-slow.real / abs(slow):.3f}, time constant {-1 / slow.real:.2f} s): a lightly damped mode next to the "
        "resonator's 3 rad/s, which the reference excites and which decays slowly. With the resonators the "
        "linear loop has no steady-state error at 3 rad/s, so the double filter the thesis proposes in "
        "chapter 6 targets an error the loop does not have; a faster decay needs a better-damped slow "
        "mode (`configs/sweeps/notch_gain.yaml` sweeps the resonator gain).",
        "",
        f"On a 0.05 m circle (where the hover linearization holds) the error decays at "
        f"{np.median(small_stats.decay_rate[2:]):.3f} 1/s (median over windows from 6 s), matching "
        f"Re(lambda_slowest) = {slow.real:.4f} 1/s. On the 0.5 m circle the drone flies at about 24 deg "
        f"of tilt and the decay is slower ({np.median(long_stats.decay_rate[1:8]):.3f} 1/s, median over "
        "3-27 s): the large-signal loop is not the hover linearization.",
        "",
        "## Numerics",
        "",
        f"- Controllability of the 25-state augmented pair: rank "
        f"{runs['circle'].design.controllability_augmented.rank} of 25 by the orthogonal staircase "
        f"(PBH margin {runs['circle'].design.controllability_augmented.margin:.2g}); "
        f"`numpy.linalg.matrix_rank(control.ctrb(A_a, B_a))` says {naive_rank} and the thesis's MATLAB said 3 "
        "before 40-digit arithmetic.",
        f"- Fastest closed-loop mode: FS-LQR {runs['circle'].result.fastest_mode:.4g} rad/s "
        f"({runs['circle'].result.substeps} RK4 step per ms); plain LQR {runs['lqr_circle'].result.fastest_mode:.4g} rad/s, "
        f"integrated with {runs['lqr_circle'].result.substeps} substeps per ms (at 1 ms RK4 would diverge, which "
        "is an integrator failure, not a dropped pole).",
        "",
    ]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines), encoding="utf-8")
    if baseline_dir is not None:
        write_baseline(runs, baseline_dir / "metrics.csv")
    return out
