"""The report's sections after the claims table; every sentence carries computed numbers or is
chosen by a computed condition (:func:`~poledrone.report.claims.when`)."""

from __future__ import annotations

import math

import control
import numpy as np

from ..config.controller import LQRConfig
from ..config.plant import PlantConfig
from ..config.weights import ResonatorWeight
from ..control.design import Design
from ..model.names import STATE_NAMES
from .claims import fmt, when
from .evidence import allpass_phase_deg, force_offset_gain, reference_response, right_half_plane_real_zero, \
    slowest_mode, transmission_zeros, window_offset, window_stats
from .reproduce import WIND_FORCE_N, WIND_KEY, WINDOW_S, Evidence


def _deg(z: complex) -> float:
    return math.degrees(math.atan2(z.imag, z.real))


SPLIT_RTOL = 1e-9  # a pair whose imaginary part is below this share of its size is a double real pole split by rounding


def _c(z: complex, digits: int = 4) -> str:
    """A pole as text: ``re ± imj``, or ``re`` for a real one (or a double real one that the
    eigenvalue solver split into a pair by rounding, |im| <= SPLIT_RTOL |z|)."""
    if abs(z.imag) > SPLIT_RTOL * abs(z):
        return f"{z.real:.{digits}g} ± {abs(z.imag):.{digits}g}j"
    return f"{z.real:.{digits}g}"


def _gain_row(label: str, d: Design) -> str:
    g = force_offset_gain(d)
    return f"| {label} | {g[0, 0]:+.4g} | {g[1, 1]:+.4g} | {g[2, 2]:+.3g} | {np.abs(g - np.diag(np.diag(g))).max():.2g} |"


def constant_force(ev: Evidence) -> list[str]:
    """x and y keep an offset under a constant force; only z (the integrator) rejects it."""
    o = ev.runs["setpoint"]
    w = o.config.controller.state_weights["x"]
    thesis, double = ev.wind["thesis"], ev.wind["double_filter"]
    g_t, g_d = force_offset_gain(thesis.design), force_offset_gain(double.design)
    lines = ["## A constant force: x and y keep an offset, only z rejects it", ""]
    if isinstance(w, ResonatorWeight):
        lines += [
            f"The x and y weights are resonators {w.resonator.gain:g}/(s² + {w.resonator.omega ** 2:g}), with poles at "
            f"±{w.resonator.omega:g}j" + when(w.resonator.omega > 0, " and none at s = 0: they are an internal model of a "
            f"{w.resonator.omega:g} rad/s sinusoid, not of a constant.")
            + when(o.metrics.final_position_error_m < 0.01 and min(abs(g_t[0, 0]), abs(g_t[1, 1])) > 1e-9,
                   f" The set-point converges (final error {o.metrics.final_position_error_m:.2g} m) in the ideal world "
                   "because nothing pushes the drone.")
            + " The steady offset per newton of constant force on the drone, G(0) of the hover linearization, "
            "says what a push does:",
            "",
        ]
    lines += ["| design | x per N along x (m/N) | y per N along y | z per N along z | largest cross term |",
              "|---|---|---|---|---|",
              _gain_row("thesis FS-LQR", thesis.design),
              _gain_row(f"double filter (integral_gain {ev.chosen_gain:g})", double.design), ""]
    kept = min(abs(g_t[0, 0]), abs(g_t[1, 1])) > 1e-9 and abs(g_t[2, 2]) < 1e-9
    lines += [when(kept, f"The thesis design keeps an offset of {abs(g_t[0, 0]):.3g} m per newton on x and "
                         f"{abs(g_t[1, 1]):.3g} m/N on y"
                   + when(g_t[0, 0] < 0 and g_t[1, 1] < 0, " (against the force: the drone settles upwind)")
                   + f", and none on z ({abs(g_t[2, 2]):.1g} m/N: the integrator). ")
              + when(np.abs(g_d).max() < 1e-9, f"The double filter's integrators remove it on every axis "
                                               f"(largest entry {np.abs(g_d).max():.1g} m/N).")]
    lines += ["", f"The nonlinear check: the set-point under a constant wind of ({', '.join(f'{f:g}' for f in WIND_FORCE_N)}) N "
              f"on the drone, {thesis.scenario.overrides[-1].split('=')[1]} s, offsets averaged over the evaluation window:", ""]
    rows = ["| design | command | x offset (m) | y offset (m) | z offset (m) | linear prediction x, y, z (m) |",
            "|---|---|---|---|---|---|"]
    for label, run, g in (("thesis FS-LQR", thesis, g_t), (f"double filter ({ev.chosen_gain:g})", double, g_d)):
        pred = g @ np.asarray(WIND_FORCE_N)
        pred_s = ", ".join(f"{v:+.3g}" for v in pred)
        if run.outcome is None:
            rows.append(f"| {label} | `{run.scenario.command()}` | pending | pending | pending | {pred_s} |")
        else:
            off = window_offset(run.outcome)
            rows.append(f"| {label} | `{run.scenario.command()}` | {off[0]:+.4g} | {off[1]:+.4g} | {off[2]:+.3g} | {pred_s} |")
    lines += rows + [""]
    if thesis.outcome is None or double.outcome is None:
        lines += [f"Pending: {thesis.pending or double.pending}; the rows fill in when `{WIND_KEY}.wind.force` exists "
                  "(run `poledrone reproduce` again).", ""]
    else:
        off_t, off_d = window_offset(thesis.outcome), window_offset(double.outcome)
        pred = g_t @ np.asarray(WIND_FORCE_N)
        lines += [when(math.hypot(off_t[0], off_t[1]) > 0.01 > abs(off_t[2]),
                       f"Flown, the thesis design keeps {math.hypot(off_t[0], off_t[1]):.3g} m of horizontal offset "
                       f"(linear prediction {math.hypot(pred[0], pred[1]):.3g} m) and {abs(off_t[2]):.2g} m on z: x and y "
                       "keep the offset, z rejects it; ",
                       f"Flown, the thesis design keeps {math.hypot(off_t[0], off_t[1]):.3g} m of horizontal offset and "
                       f"{abs(off_t[2]):.2g} m on z, not the predicted pattern; ")
                  + when(float(np.linalg.norm(off_d)) < 1e-3, f"the double filter ends {np.linalg.norm(off_d):.2g} m "
                                                              "from the set-point.",
                         f"the double filter ends {np.linalg.norm(off_d):.3g} m from the set-point."), ""]
    return lines


def integral_gain(ev: Evidence) -> list[str]:
    """The double filter's integral gain, chosen by measurement."""
    base = ev.runs["setpoint"]
    circle = ev.runs["circle"]
    slow = slowest_mode(base.design)
    omega = circle.config.reference.omega
    lines = ["## The double filter's integral gain", "",
             "Resonator + integrator on x and y (`controller.state_weights.x: {resonator_integrator: {gain, omega, "
             "integral_gain}}`), the thesis's resonators kept. Candidates, each designed and flown on the set-point "
             "and the circle:", "",
             f"| integral_gain | integrator mode (1/s) | slowest mode | \\|T(j{omega:g})\\| | set-point overshoot (%) | "
             "set-point max roll (deg) | set-point final error (m) | circle rms error (m) |",
             "|---|---|---|---|---|---|---|---|",
             f"| none (thesis) | — | {_c(slow)} | {abs(reference_response(base.design, 1j * omega)):.6f} | "
             f"{base.metrics.overshoot_pct:.3g} | {base.metrics.max_abs_roll_deg:.3g} | "
             f"{base.metrics.final_position_error_m:.3g} | {circle.metrics.rms_position_error_m:.4g} |"]
    for t in ev.trials:
        m, c = t.setpoint.metrics, t.circle.metrics
        lines.append(f"| {t.integral_gain:g} | {t.integral_mode.real:.4g} | {_c(slowest_mode(t.design))} | "
                     f"{abs(reference_response(t.design, 1j * omega)):.6f} | {m.overshoot_pct:.3g} | "
                     f"{m.max_abs_roll_deg:.3g} | {m.final_position_error_m:.3g} | {c.rms_position_error_m:.4g} |")
    chosen = next(t for t in ev.trials if t.integral_gain == ev.chosen_gain)
    slower = [t for t in ev.trials if t.integral_gain < ev.chosen_gain]
    ok = chosen.integral_mode.real <= slow.real
    lines += ["", when(ok, f"Chosen: **{ev.chosen_gain:g}**, the smallest gain whose integrator mode "
                           f"({chosen.integral_mode.real:.4g} 1/s, time constant {-1 / chosen.integral_mode.real:.3g} s) "
                           f"decays at least as fast as the thesis loop's slowest mode ({slow.real:.4g} 1/s)",
                       f"No candidate's integrator mode is as fast as the thesis loop's slowest mode ({slow.real:.4g} 1/s); "
                       f"chosen: the largest, **{ev.chosen_gain:g}**")
              + when(bool(slower), f"; at {slower[-1].integral_gain:g} it is {slower[-1].integral_mode.real:.3g} 1/s "
                                   f"(time constant {-1 / slower[-1].integral_mode.real:.3g} s), so a push would outlast "
                                   "the thesis's own transient") + ". "
              + f"The cost, measured: set-point overshoot {chosen.setpoint.metrics.overshoot_pct:.3g} % against "
                f"{base.metrics.overshoot_pct:.3g} %, max roll {chosen.setpoint.metrics.max_abs_roll_deg:.3g} deg against "
                f"{base.metrics.max_abs_roll_deg:.3g} deg, circle rms error {chosen.circle.metrics.rms_position_error_m:.3g} m "
                f"against {circle.metrics.rms_position_error_m:.3g} m; \\|T(j{omega:g})\\| stays "
                f"{abs(reference_response(chosen.design, 1j * omega)):.6f}.", ""]
    return lines


def zero_and_lqr(ev: Evidence) -> list[str]:
    """The zero of x_ref -> x at +sqrt(g/L) and the plain LQR's failure."""
    fs, lq = ev.runs["circle"], ev.runs["lqr_circle"]
    ref, plant = fs.config.reference, fs.config.plant
    w, R = ref.omega, ref.radius
    root = math.sqrt(plant.gravity / plant.pole_length)
    T_fs, T_lq = reference_response(fs.design, 1j * w), reference_response(lq.design, 1j * w)
    Tv_lq = reference_response(lq.design, 1j * w, velocity_reference=True)
    z_fs, z_lq = right_half_plane_real_zero(fs.design), right_half_plane_real_zero(lq.design)
    ap = allpass_phase_deg(z_fs, w)
    lines = ["## The zero at +sqrt(g/L) and the plain LQR", "",
             "The zeros of x_ref -> x, from the linear closed loop (reference on the position error, velocity "
             "references zero; conjugate pairs shown once):", "",
             f"- FS-LQR: {', '.join(_c(z) for z in transmission_zeros(fs.design) if z.imag >= 0)}",
             f"- plain LQR: {', '.join(_c(z) for z in transmission_zeros(lq.design) if z.imag >= 0)}", "",
             f"The right-half-plane real zero is {z_fs:.8g} rad/s (FS-LQR) and {z_lq:.8g} rad/s (plain LQR); sqrt(g/L) = "
             f"{root:.8g} rad/s at L = {plant.pole_length:g} m (relative differences {abs(z_fs / root - 1):.1e}, "
             f"{abs(z_lq / root - 1):.1e}): " + when(max(abs(z_fs / root - 1), abs(z_lq / root - 1)) < 1e-6,
                                                       "the same for both controllers, a property of the plant.",
                                                       "the two differ.") + " ",
             ""]
    lines[-2] += (f"It contributes the all-pass factor (z - s)/(z + s), whose phase at {w:g} rad/s is {ap:.1f} deg "
                  f"whatever the controller: tracking the {w:g} rad/s circle without a phase error needs {-ap:.1f} deg of "
                  f"lead from the rest of the loop at exactly that frequency, only {abs(1j * w - z_fs):.3g} rad/s from "
                  "a point where T = 0.")
    rows = [f"| loop | \\|T(j{w:g})\\| | arg T(j{w:g}) (deg) | run | measured radius ratio | measured lead = -phase_lag_deg (deg) |",
            "|---|---|---|---|---|---|"]
    for label, T, run in (("FS-LQR", T_fs, fs), ("FS-LQR", T_fs, ev.long_circle), ("FS-LQR", T_fs, ev.small_circle),
                          ("plain LQR", T_lq, lq)):
        c = run.config
        rows.append(f"| {label} | {abs(T):.4f} | {_deg(T):+.3g} | R = {c.reference.radius:g} m, "
                    f"{c.simulation.duration:g} s (window from {c.simulation.window_start:.3g} s) | "
                    f"{run.metrics.mean_radius_m / c.reference.radius:.4f} | {-run.metrics.phase_lag_deg:+.3g} |")
    rows.append(f"| plain LQR, velocity reference fed too | {abs(Tv_lq):.4f} | {_deg(Tv_lq):+.3g} | (linear only) | | |")
    lines += rows + [""]
    slow = slowest_mode(fs.design)
    m = lq.metrics
    lines += [
        when(abs(T_fs - 1) < 1e-6, f"The FS-LQR supplies that lead with its resonator: T(j{w:g}) = 1 to {abs(T_fs - 1):.0e}, "
                                   f"paid for with a lightly damped pair at {_c(slow)} (damping {-slow.real / abs(slow):.3f}) "
                                   f"next to j{w:g}"
             + when(abs(ev.long_circle.metrics.mean_radius_m / R - 1) < abs(fs.metrics.mean_radius_m / R - 1),
                    f"; the nonlinear runs approach radius ratio 1 as that mode decays ({fs.metrics.mean_radius_m / R:.4f} "
                    f"after {fs.config.simulation.duration:g} s, {ev.long_circle.metrics.mean_radius_m / R:.4f} after "
                    f"{ev.long_circle.config.simulation.duration:g} s)") + ". ")
        + when(abs(T_lq) < 0.5, f"The plain LQR has no internal model at {w:g} rad/s and sees the circle only through "
                                f"the position error: the linear loop predicts a radius of {R * abs(T_lq):.3g} m and a "
                                f"lead of {_deg(T_lq):.3g} deg; the nonlinear run flies {m.mean_radius_m:.3g} m and "
                                f"{-m.phase_lag_deg:.3g} deg. ")
        + when(abs(Tv_lq) > abs(T_lq), f"Feeding the velocity reference as well raises \\|T\\| to {abs(Tv_lq):.3g} but "
                                        f"turns its phase to {_deg(Tv_lq):+.3g} deg, so the tracking error "
                                        f"\\|1 - T\\| goes from {abs(1 - T_lq):.3g} to {abs(1 - Tv_lq):.3g} of the radius")
        + when(abs(Tv_lq) > abs(T_lq) and abs(1 - Tv_lq) > 0.5,
               ": the zero velocity references cost amplitude, but without an internal model the zero's phase is not "
               "made up.", "."),
        "",
    ]
    return lines


def slow_transient(ev: Evidence) -> list[str]:
    """The circle's error over successive windows: a slow transient, not a constant error."""
    stats, small = window_stats(ev.long_circle, window=WINDOW_S), window_stats(ev.small_circle, window=WINDOW_S)
    fs = ev.runs["circle"]
    radius = fs.config.reference.radius
    slow = slowest_mode(fs.design)
    lines = ['## The circle\'s "constant error" is a slow transient', "",
             f"The rms error over successive {WINDOW_S:g}-s windows of a {ev.long_circle.config.simulation.duration:g}-s run:",
             "", "| window (s) | rms error (m) | mean radius (m) | decay rate into next window (1/s) |", "|---|---|---|---|"]
    for k, start in enumerate(stats.starts):
        rate = fmt(stats.decay_rate[k]) if k < len(stats.decay_rate) else ""
        lines.append(f"| {start:g}-{start + WINDOW_S:g} | {stats.rms_error[k]:.3g} | {stats.mean_radius[k]:.4f} | {rate} |")
    tail = stats.decay_rate[-4:]
    level = bool(np.all(np.abs(tail) < 0.02))
    rate_small = float(np.median(small.decay_rate[2:]))
    rate_big = float(np.median(stats.decay_rate[1:8]))
    match = abs(rate_small / slow.real - 1) < 0.05
    lines += ["",
              when(level, f"It levels off near {stats.rms_error[-1] * 1e3:.2g} mm ({100 * stats.rms_error[-1] / radius:.2g} % "
                          "of the radius; the last four decay rates are within ±0.02 1/s): the nonlinear residual. ",
                   f"After {stats.starts[-1] + WINDOW_S:g} s it is {stats.rms_error[-1] * 1e3:.2g} mm and still changing. ")
              + f"The slowest closed-loop eigenvalues of the FS-LQR are {_c(slow)} (damping {-slow.real / abs(slow):.3f}, "
                f"time constant {-1 / slow.real:.2f} s). On a {ev.small_circle.config.reference.radius:g} m circle, where "
                f"the hover linearization holds, the error decays at {rate_small:.3f} 1/s (median over the windows from "
                f"{2 * WINDOW_S:g} s), " + when(match, "matching", "unlike") + f" Re(lambda_slowest) = {slow.real:.4f} 1/s; "
                f"on the {radius:g} m circle it decays at {rate_big:.3f} 1/s (median over {WINDOW_S:g}-{8 * WINDOW_S:g} s)"
              + when(rate_big > rate_small, ", slower: the large-signal loop is not the hover linearization.", "."), ""]
    return lines


def _grouped(values: dict[str, float]) -> str:
    groups: dict[float, list[str]] = {}
    for name in STATE_NAMES:
        if name in values:
            groups.setdefault(values[name], []).append(name)
    return "; ".join(f"{v:g} on {', '.join(names)}" for v, names in groups.items())


def assumptions(ev: Evidence) -> list[str]:
    """Where the thesis gives no number: the values used, read from the scenario configs."""
    plant = ev.runs["circle"].config.plant
    default = PlantConfig()
    lqr = ev.runs["lqr_circle"].config.controller
    noisy = ev.runs["observer_slow_noisy"].config
    dflt = lambda v, d: " (config default)" if v == d else " (set in the config)"  # noqa: E731
    lines = ["## Where the thesis gives no number", "",
             "The thesis gives no plant parameters, no Q for the plain LQR and no sample time for its noise block; "
             "these results depend on the values below (read from the scenario configs; docs/model.md explains "
             "the choices).", "",
             "| quantity | value used | what depends on it |", "|---|---|---|",
             f"| drone mass `plant.mass` | {plant.mass:g} kg{dflt(plant.mass, default.mass)} | hover thrust "
             f"{plant.mass * plant.gravity:.4g} N, thrust extremes |",
             f"| inertia `plant.inertia` | {', '.join(f'{j:g}' for j in plant.inertia)} kg m²"
             f"{dflt(tuple(plant.inertia), tuple(default.inertia))} | attitude loop speed, torques |",
             f"| pole length `plant.pole_length` | {plant.pole_length:g} m{dflt(plant.pole_length, default.pole_length)} | "
             f"pole angles asin(offset/L); the zero sqrt(g/L) = {math.sqrt(plant.gravity / plant.pole_length):.4g} rad/s |",
             f"| gravity `plant.gravity` | {plant.gravity:g} m/s² | everything above |"]
    if isinstance(lqr, LQRConfig):
        lines.append(f"| plain LQR's Q `controller.q` | {_grouped(lqr.q)} | the plain LQR's radius and phase |")
        lines.append(f"| plain LQR's R `controller.r` | {_grouped_inputs(lqr.r)} | (the thesis prints R = 2 I) |")
    sig = noisy.noise.signals.get("a")
    if sig is not None:
        ts = sig.sample_time if sig.sample_time is not None else noisy.simulation.dt
        std = sig.std if sig.std is not None else math.sqrt(sig.psd / ts)
        lines.append(f"| noise sample time `noise.signals.a.sample_time` | {ts:g} s (psd {fmt(sig.psd)}: std "
                     f"{std:.3g} m) | the noisy observers' errors scale with std = sqrt(psd / sample_time) |")
    est = ev.runs["observer_slow"].config.observer.initial_estimate
    lines.append(f"| observer initial estimate | {', '.join(f'{k} = {v:g} m' for k, v in est.items())} | the observers' "
                 "convergence (the thesis's initial error is not given) |")
    lines += [f"| wind force (this report) | ({', '.join(f'{f:g}' for f in WIND_FORCE_N)}) N | the offsets under wind |",
              f"| double filter integral_gain (this report) | {ev.chosen_gain:g} | chosen above by measurement |", ""]
    return lines


def _grouped_inputs(values: dict[str, float]) -> str:
    groups: dict[float, list[str]] = {}
    for name, v in values.items():
        groups.setdefault(v, []).append(name)
    return "; ".join(f"{v:g} on {', '.join(names)}" for v, names in groups.items())


def numerics(ev: Evidence) -> list[str]:
    d = ev.runs["circle"].design
    fs, lq = ev.runs["circle"].result, ev.runs["lqr_circle"].result
    dt = ev.runs["circle"].config.simulation.dt
    naive = int(np.linalg.matrix_rank(control.ctrb(d.A_a, d.B_a)))
    rep = d.controllability_augmented
    return ["## Numerics", "",
            f"- Controllability of the {rep.n}-state augmented pair: rank {rep.rank} of {rep.n} by the orthogonal "
            f"staircase (PBH margin {rep.margin:.2g}); `numpy.linalg.matrix_rank(control.ctrb(A_a, B_a))` says {naive}"
            + when(naive < rep.n, f" (the controllability matrix raises the {np.abs(np.linalg.eigvals(d.A_a)).max():.4g} rad/s "
                                  "filter pole to high powers)") + ".",
            f"- Fastest closed-loop mode: FS-LQR {fs.fastest_mode:.4g} rad/s ({fs.substeps} RK4 step(s) per "
            f"{dt * 1e3:g} ms, |lambda| h = {fs.fastest_mode * fs.step:.2f}); plain LQR {lq.fastest_mode:.4g} rad/s, "
            f"{lq.substeps} substeps per {dt * 1e3:g} ms (|lambda| h = {lq.fastest_mode * lq.step:.2f})"
            + when(lq.substeps > 1, f"; at one step per {dt * 1e3:g} ms |lambda| dt = {lq.fastest_mode * dt:.3g} is "
                                    "past RK4's stability limit, an integrator failure, not a dropped pole") + ".",
            ""]
