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
from .robustness import INSIDE, OUTSIDE, DesignRobustness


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
    ]


def margins_table(designs: list[DesignRobustness]) -> list[str]:
    """The designs side by side."""
    names = [r.name for r in designs]
    rows = [
        ("delay margin (common, all inputs)", [_ms(r.margins.delay.tau) for r in designs]),
        ("delay crossover", [f"{fmt(r.margins.delay.omega, 4)} rad/s" for r in designs]),
        ("motor-lag margin (first order, all inputs)", [_ms(r.margins.motor_lag.tau_m) for r in designs]),
        ("largest ZOH sample time", [_ms(r.margins.sample_time.Ts) for r in designs]),
        ("largest sample time with one sample of delay", [_ms(r.margins.sample_time_one_delay.Ts) for r in designs]),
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
    return f"{lo} to {hi} kg (design {fmt(m.design_mass)} kg)"


def confirmations_table(r: DesignRobustness) -> list[str]:
    """Each margin flown just inside and just outside."""
    out = ["| margin | linear value | inside: value, status | outside: value, status | verdict |",
           "|---|---|---|---|---|"]
    for c in r.confirmations:
        unit = " kg" if c.margin.endswith("kg") else " s"
        inside = f"{fmt(c.inside.value, 4)}{unit}: {c.inside.status}"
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
    if lad.breaks_at is None:
        return f"flies every value tried (up to {_with_unit(lad.trials[-1].value, lad.effect.unit)})"
    if lad.severity < 1:
        return "**breaks below the plausible value**"
    if lad.severity == 1:
        return "**breaks at the plausible value**"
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
    return (f"{e.name} breaks {r.name} first: at {_with_unit(first.breaks_at, e.unit)}, {fmt(first.severity)}x the "
            f"plausible {_with_unit(e.plausible, e.unit)} ({trial.status} at t = {fmt(trial.end_time_s, 4)} s)"
            + when(first.severity <= 1, ": a real vehicle would not fly this design.", "."))


def render(designs: list[DesignRobustness], *, command: str, figures: list[str] = ()) -> str:
    """The whole report."""
    lines = [f"# Robustness of {', '.join(r.name for r in designs)}", "",
             f"Generated by `{command}` (poledrone {__version__}). Every number below is computed by this run; "
             "every verdict is a comparison of those numbers.", "",
             "## Margins of the linearized loop", "",
             "Each margin is the first loss of stability of the design's linearized loop broken at the plant "
             "input, with the reference at zero. Delay: the exact frequency-domain crossing (the smallest "
             "tau = arg(lambda)/w over the frequencies where an eigenvalue of L(jw) has modulus 1), cross-checked "
             "on the sampled loop. Motor lag and sample time: scan and bisection on the spectrum of the exact "
             "augmented or ZOH-discretized loop (relative tolerance 1e-6). Disk margins: python-control's "
             "`disk_margins`, balanced (skew 0). Mass: the flown plant linearized at its own hover, the "
             "controller unchanged.", "", *margins_table(designs), ""]
    lines += ["## Margins against a real vehicle", "", *render_claims([c for r in designs for c in margin_claims(r)]), ""]
    lines += ["## Nonlinear confirmation", "",
              f"Each finite margin flown with the nonlinear simulator at {INSIDE}x (inside) and {OUTSIDE}x "
              "(outside) the linear value, the effect alone, on the thesis circle; delay and sample time with a "
              "step fine enough to hold them (margin/40, 1-2-5), the lag as an ideal first-order lag on the four "
              "inputs (no rotor saturation), the mass with the design mass fixed.", ""]
    for r in designs:
        n_ok = sum(c.confirmed for c in r.confirmations)
        lines += [f"### {r.name}", "", f"{n_ok} of {len(r.confirmations)} margins confirmed.", "",
                  *confirmations_table(r), ""]
    lines += ["## The effect ladder", "",
              "Each reality effect alone, increased until the thesis circle fails (status other than `completed`). "
              "Severity is the breaking value over a plausible real value (inverted for the thrust limit, which "
              "hurts as it shrinks); the smallest severity is the effect that breaks the design first.", ""]
    for r in designs:
        lines += [f"### {r.name}", "", *ladder_table(r), "", first_to_break(r), ""]
    if figures:
        lines += ["## Figures", "", *[f"![{name}]({name})" for name in figures], ""]
    return "\n".join(lines)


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
