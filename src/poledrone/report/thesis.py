"""The thesis report: claims built from the evidence, and the markdown around them.

:func:`build_claims` turns :class:`~poledrone.report.reproduce.Evidence` into
:class:`~poledrone.report.claims.Claim` rows (thesis claims first, then the facts this
project adds: the offset under a constant force, the zero of ``x_ref -> x``);
:func:`render_report` renders them with :func:`~poledrone.report.claims.render_claims` and
appends the sections of :mod:`poledrone.report.sections`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..config.weights import ResonatorWeight
from .claims import Claim, count_verdicts, fmt, render_claims, when
from .evidence import force_offset_gain, mean_window_thrust, reference_response, right_half_plane_real_zero, \
    window_offset, window_stats
from .reproduce import WIND_FORCE_N, WINDOW_S, Evidence
from . import sections

CONVERGED_M = 0.01          # m: "converges" = final error below 1 cm
AROUND_FACTOR = 1.5         # "around 5 %": within a factor 1.5
CONSTANT_BAND = (0.8, 1.25)  # "constant": successive 3-s windows' rms ratio in this band
THRUST_TOL = 0.05           # in units of m g
OFFSET_KEPT_M = 0.01        # m: an offset "kept" under the wind
REJECTED_M = 1e-3           # m: an offset "rejected"
GAIN_ZERO = 1e-9            # m/N: a steady-state gain that is zero to rounding
ZERO_RTOL = 1e-6


def circle_physics(config) -> dict[str, float]:
    """What a steady circle needs: centripetal acceleration R w^2 (m/s^2), tilt (deg), thrust (m g)."""
    ref, g = config.reference, config.plant.gravity
    acc = ref.radius * ref.omega ** 2
    return {"acc": acc, "tilt_deg": math.degrees(math.atan2(acc, g)), "thrust_mg": math.hypot(1.0, acc / g)}


def _setpoint_claims(ev: Evidence) -> list[Claim]:
    o = ev.runs["setpoint"]
    m, ref = o.metrics, o.config.reference
    t0 = reference_response(o.design, 0.0)
    g0 = force_offset_gain(o.design)
    per_axis = max(m.max_abs_roll_deg, m.max_abs_pitch_deg)
    resonator = isinstance(o.config.controller.state_weights.get("x"), ResonatorWeight) if o.design.kind == "fslqr" else False
    name = f"set-point ({', '.join(f'{p:g}' for p in ref.position)})"
    return [
        Claim(name, "converges on x, y (no integrator needed) and z", "final_position_error_m", m.final_position_error_m,
              CONVERGED_M, "<", " m",
              evidence=f"at {fmt(m.end_time_s)} s; settles (5 %) at {fmt(m.settling_time_s)} s, overshoot "
                       f"{fmt(m.overshoot_pct)} %.",
              note=when(m.final_position_error_m < CONVERGED_M and abs(t0 - 1) < 1e-6,
                        f"The linear loop's x_ref -> x gain at s = 0 is {t0.real:.6f}: with nothing pushing the drone "
                        "the plant's own integrators carry x to x_ref.")
              + when(resonator and abs(g0[0, 0]) > GAIN_ZERO,
                     f" The resonators have no pole at s = 0; a constant force leaves {abs(g0[0, 0]):.3g} m per N on x "
                     "(rows below).")),
        Claim(name, "max drone inclination < 11 deg", "max(max_abs_roll_deg, max_abs_pitch_deg)", per_axis, 11.0, "<",
              " deg", evidence=f"roll {fmt(m.max_abs_roll_deg)}, pitch {fmt(m.max_abs_pitch_deg)}, body tilt "
                               f"(max_tilt_deg) {fmt(m.max_tilt_deg)} deg.",
              note=when(per_axis < 11.0 <= m.max_tilt_deg,
                        "The per-axis angle holds but the combined tilt of the body z axis does not: x and y move "
                        "together.")
              + when(m.max_tilt_deg < 11.0, "The combined tilt holds too.")),
        Claim(name, "max pole inclination < 6 deg (asin(b/L), per axis)", "max_pole_axis_deg", m.max_pole_axis_deg,
              6.0, "<", " deg", evidence=f"total asin(sqrt(a^2+b^2)/L) (max_pole_tilt_deg) {fmt(m.max_pole_tilt_deg)} "
                                         f"deg, {fmt(m.max_pole_tilt_deg / m.max_pole_axis_deg)} times the per-axis one.",
              note=when(m.max_pole_axis_deg < 6.0 <= m.max_pole_tilt_deg,
                        "The per-axis angle holds but the total tilt from vertical does not.")),
    ]


def _circle_claims(ev: Evidence) -> list[Claim]:
    o = ev.runs["circle"]
    m, ref, cfg = o.metrics, o.config.reference, o.config
    name = f"circle {ref.radius:g} m, {ref.omega:g} rad/s"
    pct = 100.0 * m.rms_position_error_m / ref.radius
    stats = window_stats(ev.long_circle, window=WINDOW_S)
    k = int(round(cfg.simulation.duration / WINDOW_S)) - 1  # the last window of the thesis's run
    ratio = float(stats.rms_error[k] / stats.rms_error[k - 1])
    phys = circle_physics(cfg)
    per_axis = max(m.max_abs_roll_deg, m.max_abs_pitch_deg)
    thrust = mean_window_thrust(o) / (cfg.plant.mass * cfg.plant.gravity)
    t_max = float(o.result.time[int(np.argmax(o.result.inputs[:, 0]))])
    lo, hi = 5.0 / AROUND_FACTOR, 5.0 * AROUND_FACTOR
    w0, w1 = stats.starts[k - 1], stats.starts[k]
    return [
        Claim(name, "\"a little constant error around 5 % of the amplitude\"",
              "rms_position_error_m / radius", pct, (lo, hi), "in", " %",
              evidence=f"rms {fmt(m.rms_position_error_m)} m from {cfg.simulation.window_start:g} s; mean radius "
                       f"{fmt(m.mean_radius_m, 4)} m ({fmt(m.radius_error_pct)} %), lag {fmt(m.phase_lag_deg)} deg.",
              note=when(pct > hi, f"Larger than {fmt(hi)} %.") + when(pct < lo, f"Smaller than {fmt(lo)} %.")),
        Claim(name, "the error is constant", f"rms error {w1:g}-{w1 + WINDOW_S:g} s / {w0:g}-{w0 + WINDOW_S:g} s",
              ratio, CONSTANT_BAND, "in",
              evidence=f"{fmt(stats.rms_error[k - 1])} m then {fmt(stats.rms_error[k])} m.",
              note=when(ratio < CONSTANT_BAND[0], f"The error falls by {100 * (1 - ratio):.0f} % in {WINDOW_S:g} s: "
                                                  "a slow transient (section below).")),
        Claim(name, "max angle < 30 deg", "max(max_abs_roll_deg, max_abs_pitch_deg)", per_axis, 30.0, "<", " deg",
              evidence=f"roll {fmt(m.max_abs_roll_deg)}, pitch {fmt(m.max_abs_pitch_deg)}, tilt {fmt(m.max_tilt_deg)} deg; "
                       f"a steady circle needs {fmt(phys['tilt_deg'])} deg (R w^2 = {fmt(phys['acc'])} m/s^2)."),
        Claim(name, "max pole angle < 15 deg", "max_pole_axis_deg", m.max_pole_axis_deg, 15.0, "<", " deg",
              evidence=f"total (max_pole_tilt_deg) {fmt(m.max_pole_tilt_deg)} deg.",
              note=when(m.max_pole_axis_deg < 15.0 <= m.max_pole_tilt_deg,
                        "The per-axis angle holds but the total tilt does not.")),
        Claim(name, f"(no number; a steady circle needs {phys['thrust_mg']:.3f} m g)", "mean thrust / (m g) in the window",
              thrust, (phys["thrust_mg"] - THRUST_TOL, phys["thrust_mg"] + THRUST_TOL), "in",
              evidence=f"max {fmt(m.max_thrust_N)} N at t = {t_max:.3g} s, min {fmt(m.min_thrust_N)} N (hover "
                       f"{fmt(cfg.plant.mass * cfg.plant.gravity, 4)} N).",
              note=when(t_max < cfg.simulation.window_start, "The peak is in the climb, before the window.")),
    ]


def _lqr_claims(ev: Evidence) -> list[Claim]:
    o = ev.runs["lqr_circle"]
    m, ref = o.metrics, o.config.reference
    T = reference_response(o.design, 1j * ref.omega)
    lin = f"Linear loop: |T(j{ref.omega:g})| = {abs(T):.3g}, arg {math.degrees(np.angle(T)):+.3g} deg."
    return [
        Claim("plain LQR, circle", "cannot track: large error", "radius_error_pct", m.radius_error_pct, -50.0, "<", " %",
              evidence=f"mean radius {fmt(m.mean_radius_m)} m for {ref.radius:g} m, rms error "
                       f"{fmt(m.rms_position_error_m)} m. {lin}"),
        Claim("plain LQR, circle", "out of phase", "|phase_lag_deg|", abs(m.phase_lag_deg), 30.0, ">", " deg",
              evidence=f"phase_lag_deg {fmt(m.phase_lag_deg)}" + when(m.phase_lag_deg < 0, " (negative: the drone leads)")
                       + "."),
    ]


def _observer_claims(ev: Evidence) -> list[Claim]:
    out = []
    for noisy in (False, True):
        sfx = "_noisy" if noisy else ""
        slow, fast = (ev.runs[f"observer_{k}{sfx}"] for k in ("slow", "fast"))
        es, ef = slow.metrics.observer_rms_error, fast.metrics.observer_rms_error
        out.append(Claim(
            f"observers {_poles(slow)} vs {_poles(fast)}" + (", noise on a, b" if noisy else ""),
            "fast observer's velocity estimates far worse" if noisy else "fast observer converges sooner",
            "observer_rms_error.va fast / slow", ef["va"] / es["va"], 1.0, ">" if noisy else "<",
            evidence=f"from {slow.config.simulation.window_start:g} s: va {fmt(es['va'])} vs {fmt(ef['va'])} m/s, "
                     f"a {fmt(es['a'])} vs {fmt(ef['a'])} m."))
    return out


def _poles(o) -> str:
    return "{" + ", ".join(f"{p.real:g}" for p in o.config.observer.pole_values()) + "}"


def _truth_claims(ev: Evidence) -> list[Claim]:
    thesis_loop, double_loop = ev.wind["thesis"].design, ev.wind["double_filter"].design
    g_thesis, g_double = force_offset_gain(thesis_loop), force_offset_gain(double_loop)
    ki = f"double filter (integral_gain {ev.chosen_gain:g})"
    out = [
        Claim("thesis design, linear loop", "(x, y: converge without an integrator)", "|G_xx(0)|, x offset per N along x",
              abs(g_thesis[0, 0]), GAIN_ZERO, ">", " m/N",
              evidence=f"y: {fmt(abs(g_thesis[1, 1]))} m/N, z: {abs(g_thesis[2, 2]):.2g} m/N."),
        Claim("thesis design, linear loop", "(z: integrator 20/s)", "|G_zz(0)|, z offset per N along z",
              abs(g_thesis[2, 2]), GAIN_ZERO, "<", " m/N"),
        Claim(f"{ki}, linear loop", "(chapter 6: the remedy)", "max |G(0)| over x, y, z", float(np.abs(g_double).max()),
              GAIN_ZERO, "<", " m/N"),
    ]
    force = ", ".join(f"{f:g}" for f in WIND_FORCE_N)
    for key, label in (("thesis", "thesis design"), ("double_filter", ki)):
        w = ev.wind[key]
        off = window_offset(w.outcome) if w.outcome is not None else np.full(3, math.nan)
        measured = (lambda v: None if w.outcome is None else float(v))
        pred = g_thesis if key == "thesis" else g_double
        lin = pred @ np.asarray(WIND_FORCE_N)
        ev_text = (f"linear prediction x {lin[0]:+.3g}, y {lin[1]:+.3g}, z {lin[2]:+.2g} m"
                   + ("" if w.outcome is None else f"; measured x {off[0]:+.3g}, y {off[1]:+.3g}, z {off[2]:+.2g} m")
                   + ".")
        scen = f"{label}, set-point, wind ({force}) N"
        horiz = measured(math.hypot(off[0], off[1]))
        if key == "thesis":
            out.append(Claim(scen, "(not in the thesis)", "window mean |(x, y) - ref|", horiz, OFFSET_KEPT_M, ">", " m",
                             evidence=ev_text, pending=w.pending))
            out.append(Claim(scen, "(not in the thesis)", "window mean |z - z_ref|", measured(abs(off[2])),
                             REJECTED_M, "<", " m", pending=w.pending))
        else:
            out.append(Claim(scen, "(chapter 6 future work)", "window mean |(x, y, z) - ref|",
                             measured(float(np.linalg.norm(off))), REJECTED_M, "<", " m", evidence=ev_text,
                             pending=w.pending))
    L = ev.runs["circle"].config.plant
    root = math.sqrt(L.gravity / L.pole_length)
    for name in ("circle", "lqr_circle"):
        z = right_half_plane_real_zero(ev.runs[name].design)
        out.append(Claim(f"{'FS-LQR' if name == 'circle' else 'plain LQR'}, x_ref -> x", "(not in the thesis)",
                         "|z / sqrt(g/L) - 1|, z the right-half-plane zero", abs(z / root - 1.0), ZERO_RTOL, "<",
                         evidence=f"z = {z:.6g} rad/s, sqrt(g/L) = {root:.6g} rad/s."))
    return out


def build_claims(ev: Evidence) -> list[Claim]:
    """Every claim of the report, in table order."""
    return _setpoint_claims(ev) + _circle_claims(ev) + _lqr_claims(ev) + _observer_claims(ev) + _truth_claims(ev)


def render_report(ev: Evidence, *, out: Path) -> str:
    """The whole markdown report."""
    claims = build_claims(ev)
    n = count_verdicts(claims)
    plant = ev.runs["circle"].config.plant
    lines = [
        "# The thesis's chapter-5 results, reproduced",
        "",
        f"Generated by `poledrone reproduce --out {out}` (poledrone {__version__}) from the configs in "
        f"`{ev.configs_dir}/`. Every number below is measured on the nonlinear closed loop (fixed-step RK4, "
        f"dt = {ev.runs['circle'].config.simulation.dt:g} s) or computed from its hover linearization; the thesis "
        f"gives no plant parameters, so ours are assumptions (m = {plant.mass:g} kg, L = {plant.pole_length:g} m: "
        "see *Where the thesis gives no number*).",
        "",
        f"Verdicts: {n['holds']} hold, {n['fails']} fail" + when(n["pending"] > 0, f", {n['pending']} pending")
        + when(n["no data"] > 0, f", {n['no data']} without data") + ". A verdict is the tested comparison applied "
        "to the measured value, nothing else.",
        "",
        *render_claims(claims),
        "",
    ]
    lines += sections.constant_force(ev)
    lines += sections.integral_gain(ev)
    lines += sections.zero_and_lqr(ev)
    lines += sections.slow_transient(ev)
    lines += sections.assumptions(ev)
    lines += sections.numerics(ev)
    return "\n".join(lines)
