"""The robustness report as markdown: margins, their confirmations, the effect ladders.

Every verdict is computed: a margin against a plausible real value is a :class:`Claim`; a
confirmation is confirmed when its inside run completed and its outside run did not; "breaks
first" is the ladder with the smallest breaking severity.  Sentences are chosen by computed
conditions (:func:`~poledrone.report.claims.when`) and carry the numbers they rest on.
"""

from __future__ import annotations

import math
from pathlib import Path

from .. import __version__
from .claims import Claim, fmt, render_claims, when
from .ladder import EFFECTS, Effect, Ladder
from .robustness import (DELAY_DURATION_S, INSIDE, LAG_DURATION_S, MASS_DURATION_S, MAX_CONFIRM_STEPS, OUTSIDE,
                         STEPS_PER_MARGIN, DesignRobustness)


def _ms(value: float) -> str:
    return "inf" if math.isinf(value) else f"{value * 1e3:.3g} ms"


def _plausible(effect_name: str) -> Effect:
    return next(e for e in EFFECTS if e.name.startswith(effect_name))


def margin_claims(r: DesignRobustness) -> list[Claim]:
    """Each time margin against the plausible value of its effect: does the design have it?"""
    m = r.margins
    latency, sample, lag = _plausible("latency"), _plausible("sample time"), _plausible("motor lag")
    return [
        Claim(r.name, f"latency of a real vehicle: {fmt(latency.plausible * 1e3)} ms ({latency.source})",
              "delay margin", m.delay.tau * 1e3, latency.plausible * 1e3, ">", " ms",
              evidence=f"crossover {fmt(m.delay.omega, 4)} rad/s"),
        Claim(r.name, f"sample time of a real controller: {fmt(sample.plausible * 1e3)} ms ({sample.source})",
              "largest ZOH sample time", m.sample_time.Ts * 1e3, sample.plausible * 1e3, ">", " ms",
              evidence=f"with one sample of computation delay: {_ms(m.sample_time_one_delay.Ts)}"),
        Claim(r.name, f"motor time constant: {fmt(lag.plausible * 1e3)} ms ({lag.source})",
              "motor-lag margin", m.motor_lag.tau_m * 1e3, lag.plausible * 1e3, ">", " ms"),
    ] + ([] if m.sample_time_with_lag is None else [
        Claim(r.name, f"a {fmt(sample.plausible * 1e3)} ms sample time on motors of {fmt(m.lag_s * 1e3)} ms",
              "largest ZOH sample time with that motor lag", m.sample_time_with_lag.Ts * 1e3,
              sample.plausible * 1e3, ">", " ms"),
    ])


def margins_table(designs: list[DesignRobustness]) -> list[str]:
    """The designs side by side."""
    names = [r.name for r in designs]
    rows = [
        ("delay margin (common, all inputs)", [_ms(r.margins.delay.tau) for r in designs]),
        ("delay crossover", [f"{fmt(r.margins.delay.omega, 4)} rad/s" for r in designs]),
        ("motor-lag margin (first order, all inputs)", [_ms(r.margins.motor_lag.tau_m) for r in designs]),
        ("largest ZOH sample time", [_ms(r.margins.sample_time.Ts) for r in designs]),
        ("largest sample time with one sample of delay", [_ms(r.margins.sample_time_one_delay.Ts) for r in designs]),
        ("largest sample time with the plausible motor lag", [
            "—" if r.margins.sample_time_with_lag is None
            else f"{_ms(r.margins.sample_time_with_lag.Ts)} (lag {_ms(r.margins.lag_s)})" for r in designs]),
        ("disk margin, all loops at once: gain", [f"[{fmt(r.margins.disk.all_loops.gain_range[0])}, "
                                                  f"{fmt(r.margins.disk.all_loops.gain_range[1])}]" for r in designs]),
        ("disk margin, all loops at once: phase", [f"±{fmt(r.margins.disk.all_loops.phase_deg)} deg" for r in designs]),
        ("disk margin, loop at a time (thrust, tau_x, tau_y, tau_z): phase",
         [", ".join(fmt(d.phase_deg) for d in r.margins.disk.per_loop) + " deg" for r in designs]),
        ("flown mass, design mass fixed", [_mass(r) for r in designs]),
    ]
    out = ["| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    out += ["| " + label + " | " + " | ".join(cells) + " |" for label, cells in rows]
    return out


def _mass(r: DesignRobustness) -> str:
    m = r.margins.mass
    lo = f"{fmt(m.m_lo)}" if m.lo_found else f"below {fmt(m.bracket_lo[0])} (none found)"
    hi = f"{fmt(m.m_hi)}" if m.hi_found else f"above {fmt(m.bracket_hi[0])} (none found)"
    growth = when(m.hi_found and math.isfinite(r.mass_growth),
                  f"; at {OUTSIDE}x the heavier limit the loop grows at {fmt(r.mass_growth)} 1/s")
    return f"{lo} to {hi} kg (design {fmt(m.design_mass)} kg{growth})"


def confirmations_table(r: DesignRobustness) -> list[str]:
    """Each margin flown just inside and just outside."""
    out = ["| margin | linear value | inside: value, status | outside: value, status | verdict |",
           "|---|---|---|---|---|"]
    for c in r.confirmations:
        unit = " kg" if c.margin.endswith("kg") else " s"
        inside = f"{fmt(c.inside.value, 4)}{unit}: {c.inside.status}" + when(
            c.inside.status == "completed", f" ({fmt(c.inside.end_time_s, 4)} s flown)")
        outside = f"{fmt(c.outside.value, 4)}{unit}: {c.outside.status}" + when(
            c.outside.status != "completed", f" at {fmt(c.outside.end_time_s, 4)} s")
        verdict = "**confirmed**" if c.confirmed else "**not confirmed**"
        out.append(f"| `{c.margin}` | {fmt(c.value, 5)}{unit} | {inside} | {outside} | {verdict} |")
    return out


def ladder_table(r: DesignRobustness) -> list[str]:
    """Each effect alone: the values flown and where the design broke."""
    out = ["| effect | plausible value | flown (status) | breaks at | severity | verdict |",
           "|---|---|---|---|---|---|"]
    for lad in r.ladders:
        e = lad.effect
        flown = ", ".join(f"{fmt(t.value)} ({t.status})" for t in lad.trials)
        breaks = "—" if lad.breaks_at is None else _with_unit(lad.breaks_at, e.unit)
        sev = "—" if math.isinf(lad.severity) else f"{fmt(lad.severity)}x"
        verdict = _ladder_verdict(lad)
        out.append(f"| {e.name} | {_with_unit(e.plausible, e.unit)} ({e.source}) | {flown} | {breaks} | {sev} | {verdict} |")
    return out


def _ladder_verdict(lad: Ladder) -> str:
    e = lad.effect
    if lad.breaks_at is None:
        return f"flies every value tried (down to {_with_unit(lad.trials[-1].value, e.unit)})" if e.grows_by_shrinking \
            else f"flies every value tried (up to {_with_unit(lad.trials[-1].value, e.unit)})"
    if lad.severity < 1:
        return "**breaks short of the plausible value**"
    if lad.severity == 1:
        return "**breaks at the plausible value**"
    if e.grows_by_shrinking:
        return f"survives the plausible value, breaks at 1/{fmt(lad.severity)} of it"
    return f"survives the plausible value, breaks at {fmt(lad.severity)}x it"


def _with_unit(value: float, unit: str) -> str:
    return f"{fmt(value)} {unit}".strip()


def first_to_break(r: DesignRobustness) -> str:
    """One sentence, computed: which effect breaks the design first, and at what value."""
    first = r.breaks_first
    if first is None:
        return f"No effect on the ladder broke {r.name} at any value tried."
    e = first.effect
    trial = next(t for t in first.trials if t.status != "completed")
    where = (f"1/{fmt(first.severity)} of the plausible" if e.grows_by_shrinking
             else f"{fmt(first.severity)}x the plausible")
    return (f"{e.name} breaks {r.name} first: at {_with_unit(first.breaks_at, e.unit)}, {where} "
            f"{_with_unit(e.plausible, e.unit)} ({trial.status} at t = {fmt(trial.end_time_s, 4)} s)"
            + when(first.severity <= 1, ": a real vehicle would not fly this design.", "."))


def render(designs: list[DesignRobustness], *, command: str, figures: list[str] = ()) -> str:
    """The whole report (the nonlinear sections only for the designs that were flown)."""
    flown = [r for r in designs if r.confirmations or r.ladders]
    reference = ", ".join(sorted({r.config.reference.kind for r in designs}))
    tol = max(max(r.margins.motor_lag.tol, r.margins.sample_time.tol, r.margins.delay.tol / r.margins.delay.tau
                  if math.isfinite(r.margins.delay.tau) and r.margins.delay.tau > 0 else 0.0) for r in designs)
    lines = [f"# Robustness of {', '.join(r.name for r in designs)}", "",
             f"Generated by `{command}` (poledrone {__version__}). Every number below is computed by this run; "
             "every verdict is a comparison of those numbers.", "",
             "## Margins of the linearized loop", "",
             "Each margin is the first loss of stability of the design's linearized loop (continuous controller, "
             "state feedback, ideal actuators) broken at the plant input, with the reference at zero. Delay: the "
             "exact frequency-domain crossing (the smallest tau = arg(lambda)/w over the frequencies where an "
             "eigenvalue of L(jw) has modulus 1), cross-checked on the sampled loop. Motor lag and sample time: "
             "scan and bisection on the spectrum of the exact augmented or ZOH-discretized loop (relative "
             f"tolerance {fmt(tol)}). Disk margins: python-control's `disk_margins`, balanced (skew 0). Mass: the "
             "flown plant linearized at its own hover, the controller unchanged (just past the heavier limit the "
             "loop grows at the rate shown).", "",
             *margins_table(designs), ""]
    lines += ["## Margins against a real vehicle", "", *render_claims([c for r in designs for c in margin_claims(r)]), ""]
    if flown:
        lines += ["## Nonlinear confirmation", "",
                  f"Each finite time margin flown with the nonlinear simulator at {INSIDE}x (inside) and {OUTSIDE}x "
                  f"(outside) the linear value, the effect alone, on the config's reference ({reference}); delay "
                  f"and sample time at a step of margin/{STEPS_PER_MARGIN} rounded down to 1-2-5 (at most 1 ms) so "
                  f"that they are whole steps, for {fmt(DELAY_DURATION_S)} s or {MAX_CONFIRM_STEPS} steps, whichever "
                  f"is shorter; the lag as an ideal first-order lag on the four inputs (no rotor saturation) for "
                  f"{fmt(LAG_DURATION_S)} s; the heavier mass limit as a hover set-point with the design mass "
                  f"fixed, the position bounds opened, for {fmt(MASS_DURATION_S)} s (its instability is a slow "
                  "altitude mode). Each run's overrides are in the JSON output (`--json`).", ""]
        for r in flown:
            n_ok = sum(c.confirmed for c in r.confirmations)
            lines += [f"### {r.name}", "", f"{n_ok} of {len(r.confirmations)} margins confirmed.", "",
                      *confirmations_table(r), ""]
        lines += ["## The effect ladder", "",
                  f"Each reality effect alone, increased until the run ({reference}) fails (status other than "
                  "`completed`). Severity is the breaking value over a plausible real value (for the thrust limit, "
                  "which hurts as it shrinks, the plausible value over the breaking one); the smallest severity is "
                  "the effect that breaks the design first.", ""]
        for r in flown:
            lines += [f"### {r.name}", "", *ladder_table(r), "", first_to_break(r), ""]
    if flown and flown[0].vehicle:
        lines += ["## The effects together", "",
                  "Effects that each fly alone can fail together (a lag on top of saturated rotors, latency on top "
                  f"of a sample-and-hold). Each design flown ({reference}) under a real vehicle's effects at "
                  "once; a cell is the run's status, with the radius error when it completed and the share of "
                  "logged samples with a rotor command at a bound.", "",
                  *vehicle_table(flown), ""]
        lines += [f"A design *tracks* a scenario when its run completes with |radius error| <= {fmt(TRACKS_PCT)} % "
                  f"and its rotors at a bound at most {fmt(100 * TRACKS_SATURATION)} % of the time.", ""]
        for r in flown:
            done = [sc.name for sc, t in r.vehicle if t.status == "completed"]
            tracked = [sc.name for sc, t in r.vehicle if tracks(t)]
            lines.append(f"- {r.name}: completes {len(done)} of {len(r.vehicle)} scenarios and tracks {len(tracked)}"
                         + (f" (the last it tracks: {tracked[-1]})" if tracked else "") + ".")
        lines.append("")
    if figures:
        lines += ["## Figures", "", *[f"![{name}]({name})" for name in figures], ""]
    return "\n".join(lines)


TRACKS_PCT = 20.0  # |radius error| at most this, in %, for a completed run to count as tracking the circle
TRACKS_SATURATION = 0.05  # and rotors at a bound at most this share of the time (else a saturated limit cycle)


def tracks(t) -> bool:
    """A run that completed, kept the circle's radius within :data:`TRACKS_PCT` and did not ride its
    rotors' bounds (a linearly unstable loop can "complete" as a saturated limit cycle)."""
    calm = not math.isfinite(t.saturation_fraction) or t.saturation_fraction <= TRACKS_SATURATION
    return (t.status == "completed" and math.isfinite(t.radius_error_pct) and abs(t.radius_error_pct) <= TRACKS_PCT
            and calm)


def vehicle_table(designs: list[DesignRobustness]) -> list[str]:
    """Scenarios down, designs across; a cell is the status (and the radius error when completed)."""
    out = ["| scenario | " + " | ".join(r.name for r in designs) + " |", "|---" * (len(designs) + 1) + "|"]
    for k, (scenario, _) in enumerate(designs[0].vehicle):
        cells = []
        for r in designs:
            t = r.vehicle[k][1]
            sat = when(math.isfinite(t.saturation_fraction), f", rotors at a bound {fmt(100 * t.saturation_fraction)} % of the time")
            cells.append(f"completed, radius error {fmt(t.radius_error_pct)} %{sat}" if t.status == "completed"
                         else f"**{t.status}** at {fmt(t.end_time_s, 3)} s{sat}")
        out.append(f"| {scenario.name} | " + " | ".join(cells) + " |")
    return out


def ladder_rows(designs: list[DesignRobustness]) -> dict[str, list[tuple[str, float, float]]]:
    """The figure's data: design -> [(effect, breaking severity or inf, largest severity tried)]."""
    return {r.name: [(lad.effect.name, lad.severity, lad.effect.severity(lad.trials[-1].value)) for lad in r.ladders]
            for r in designs}


def write_report(designs: list[DesignRobustness], *, out: Path, command: str, fmt: str = "png") -> list[Path]:
    """Write the markdown report to ``out`` and its figure beside it; returns the paths written."""
    from ..plot.robustness import plot_ladders

    out.parent.mkdir(parents=True, exist_ok=True)
    written = []
    figures = []
    if designs and designs[0].ladders:
        fig = plot_ladders(ladder_rows(designs), out=out.with_name(f"{out.stem}_ladder.{fmt}"), fmt=fmt)
        written.append(fig)
        figures.append(fig.name)
    out.write_text(render(designs, command=command, figures=figures) + "\n", encoding="utf-8")
    return [out, *written]
