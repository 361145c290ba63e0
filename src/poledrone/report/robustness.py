"""``poledrone robustness``: how far a design is from breaking, in numbers.

For each design (a config) this computes

1. its **margins** from the linearized loop (:mod:`poledrone.control.margins`): common input
   delay, first-order motor lag, ZOH sample time, disk margins, and the range of flown masses;
2. a **nonlinear confirmation** of each finite margin: the thesis circle flown just inside
   (``INSIDE`` x the margin) and just outside (``OUTSIDE`` x) it, with that effect alone.  The
   margin is confirmed when the inside run completes and the outside run does not;
3. the **effect ladder** (:mod:`poledrone.report.ladder`): each reality effect alone, increased
   step by step from below a plausible real value until the run fails.

Every verdict is computed from the runs; the report (:mod:`poledrone.report.robustness_md`)
prints the numbers it is computed from.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Callable

from ..config.loader import resolved_dict
from ..config.schema import ExperimentConfig
from ..control.design import design as make_design
from ..control.margins import Margins, margins_of_design
from .ladder import EFFECTS, Ladder, Trial, climb, fly

INSIDE = 0.95   # x margin: expected to complete
OUTSIDE = 1.05  # x margin: expected to fail
STEPS_PER_MARGIN = 40   # a time margin is resolved with dt = margin / STEPS_PER_MARGIN (rounded down to 1-2-5)
DELAY_DURATION_S = 5.0  # confirmations of fast (delay, sample time) instabilities
MAX_CONFIRM_STEPS = 1_000_000  # a very small margin (the plain LQR's: 2 s at 2 us) shortens the run instead
LAG_DURATION_S = 60.0   # the lag's instability grows slowly (about 0.3 1/s just past the thesis margin)
MASS_DURATION_S = 30.0


@dataclass(frozen=True)
class Confirmation:
    """A margin and the two nonlinear runs that test it.

    Attributes
    ----------
    margin : 'delay_s', 'motor_lag_s', 'max_sample_time_s' or 'max_mass_kg'
    value : the linear margin (s or kg)
    inside, outside : the runs at ``INSIDE`` and ``OUTSIDE`` x the margin (rounded to the step)
    """

    margin: str
    value: float
    inside: Trial
    outside: Trial

    @property
    def confirmed(self) -> bool:
        """The inside run completed and the outside run did not."""
        return self.inside.status == "completed" and self.outside.status != "completed"


@dataclass(frozen=True)
class DesignRobustness:
    """Margins, confirmations and effect ladders of one design."""

    name: str
    config: ExperimentConfig
    margins: Margins
    confirmations: tuple[Confirmation, ...]
    ladders: tuple[Ladder, ...]

    @property
    def breaks_first(self) -> Ladder | None:
        """The ladder that breaks at the smallest multiple of its plausible value (None: none broke)."""
        broken = [lad for lad in self.ladders if math.isfinite(lad.severity)]
        return min(broken, key=lambda lad: lad.severity) if broken else None

    def summary(self) -> dict:
        """The headline numbers (``robustness --json``): margins, confirmations, what breaks first."""
        m = self.margins
        first = self.breaks_first
        return {
            "name": self.name,
            "margins": {
                "delay_s": m.delay.tau,
                "delay_crossover_rad_s": m.delay.omega,
                "motor_lag_s": m.motor_lag.tau_m,
                "max_sample_time_s": m.sample_time.Ts,
                "max_sample_time_one_sample_delay_s": m.sample_time_one_delay.Ts,
                "disk": {
                    "all_loops": _disk(m.disk.all_loops),
                    "loop_at_a_time": {loop: _disk(d) for loop, d in zip(("thrust", "tau_x", "tau_y", "tau_z"),
                                                                          m.disk.per_loop)},
                },
                "mass_kg": {"design": m.mass.design_mass, "low": m.mass.m_lo if m.mass.lo_found else None,
                            "high": m.mass.m_hi if m.mass.hi_found else None,
                            "scanned": [m.mass.bracket_lo[0], m.mass.bracket_hi[0]]},
            },
            "confirmations": [{"margin": c.margin, "value": c.value, "inside": c.inside.as_dict(),
                               "outside": c.outside.as_dict(), "confirmed": c.confirmed}
                              for c in self.confirmations],
            "ladder": [lad.as_dict() for lad in self.ladders],
            "breaks_first": None if first is None else {"effect": first.effect.name, "at": first.breaks_at,
                                                        "unit": first.effect.unit, "severity": first.severity},
        }


def _disk(d) -> dict:
    return {"alpha": d.alpha, "gain_low": d.gain_range[0], "gain_high": d.gain_range[1], "gain_db": d.gain_db,
            "phase_deg": d.phase_deg, "omega_rad_s": d.omega}


def fine_step(margin: float) -> float:
    """The largest 1-2-5 step (s) at most ``margin / STEPS_PER_MARGIN``, capped at 1 ms."""
    target = min(margin / STEPS_PER_MARGIN, 1e-3)
    decade = 10.0 ** math.floor(math.log10(target))
    for mult in (5.0, 2.0, 1.0):
        if mult * decade <= target * (1 + 1e-12):
            return mult * decade
    return decade


def _on_step(value: float, step: float) -> float:
    """``value`` rounded to a whole number of ``step`` (at least one)."""
    return max(1, round(value / step)) * step


def _time_confirmation(config: ExperimentConfig, *, margin: str, value: float, key: str,
                       duration: float, extra: Callable[[float], list[str]] = lambda v: []) -> Confirmation | None:
    """Fly ``key`` at INSIDE and OUTSIDE x a time margin, with dt fine enough to resolve it."""
    if not (math.isfinite(value) and value > 0):
        return None
    dt = fine_step(value)
    duration = min(duration, MAX_CONFIRM_STEPS * dt)
    runs = []
    for factor in (INSIDE, OUTSIDE):
        v = _on_step(factor * value, dt)
        sets = [f"simulation.dt={dt!r}", f"simulation.duration={duration!r}", f"{key}={v!r}", *extra(v)]
        runs.append(fly(config, sets, value=v))
    return Confirmation(margin=margin, value=value, inside=runs[0], outside=runs[1])


def confirm(config: ExperimentConfig, margins: Margins) -> tuple[Confirmation, ...]:
    """The nonlinear confirmations of every finite margin of ``config``'s design."""
    out = [
        _time_confirmation(config, margin="delay_s", value=margins.delay.tau, key="controller.delay",
                           duration=DELAY_DURATION_S),
        _time_confirmation(config, margin="max_sample_time_s", value=margins.sample_time.Ts,
                           key="controller.sample_time", duration=DELAY_DURATION_S),
        _lag_confirmation(config, margins.motor_lag.tau_m),
        _mass_confirmation(config, margins),
    ]
    return tuple(c for c in out if c is not None)


def _lag_confirmation(config: ExperimentConfig, tau_m: float) -> Confirmation | None:
    if not (math.isfinite(tau_m) and tau_m > 0):
        return None
    runs = [fly(config, [f"simulation.duration={LAG_DURATION_S!r}",
                         f"actuators={{kind: ideal, time_constant: {f * tau_m!r}}}"], value=f * tau_m)
            for f in (INSIDE, OUTSIDE)]
    return Confirmation(margin="motor_lag_s", value=tau_m, inside=runs[0], outside=runs[1])


def _mass_confirmation(config: ExperimentConfig, margins: Margins) -> Confirmation | None:
    """The heavier end of the mass range (the lighter end, when found, is below any real drone)."""
    m = margins.mass
    if not m.hi_found:
        return None
    design_plant = resolved_dict(config).get("design_plant", resolved_dict(config)["plant"])
    pin = f"design_plant={_flow(design_plant)}"
    runs = [fly(config, [pin, f"plant.mass={f * m.m_hi!r}", f"simulation.duration={MASS_DURATION_S!r}"],
                value=f * m.m_hi) for f in (INSIDE, OUTSIDE)]
    return Confirmation(margin="max_mass_kg", value=m.m_hi, inside=runs[0], outside=runs[1])


def _flow(data: dict) -> str:
    """A mapping as one-line YAML flow (JSON is YAML) for a ``--set`` value."""
    return json.dumps(data)


def assess(config: ExperimentConfig, *, nonlinear: bool = True) -> DesignRobustness:
    """Margins (always), confirmations and effect ladders (``nonlinear``) of one config's design.

    Raises
    ------
    DesignError : the design fails
    """
    d = make_design(config)
    margins = margins_of_design(d, design_plant=config.model_plant.params(), plant=config.plant.params())
    if not nonlinear:
        return DesignRobustness(name=config.name, config=config, margins=margins, confirmations=(), ladders=())
    return DesignRobustness(name=config.name, config=config, margins=margins,
                            confirmations=confirm(config, margins),
                            ladders=tuple(climb(config, effect) for effect in EFFECTS))


def robustness(configs: list[ExperimentConfig], *, nonlinear: bool = True) -> list[DesignRobustness]:
    """:func:`assess` each config (designs side by side in the report)."""
    return [assess(c, nonlinear=nonlinear) for c in configs]
