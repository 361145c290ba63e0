"""``poledrone robustness``: how far a design is from breaking, in numbers.

For each design (a config) this computes

1. its **margins** from the linearized loop (:mod:`poledrone.control.margins`): common input
   delay, first-order motor lag, ZOH sample time, disk margins, and the range of flown masses;
2. a **nonlinear confirmation** of each finite time margin (delay, sample time, lag): the
   config's reference flown just inside (``INSIDE`` x the margin) and just outside (``OUTSIDE`` x)
   it, with that effect alone.  The margin is confirmed when the inside run completes and the
   outside run does not.  The mass margin is flown as a long hover (its instability is slow);
3. the **effect ladder** (:mod:`poledrone.report.ladder`): each reality effect alone, increased
   step by step from below a plausible real value until the run fails;
4. the **vehicle scenarios**: the effects together, as a real vehicle has them (rotors, a sampled
   controller, latency, wind), since effects that each fly alone can fail together.

Every verdict is computed from the runs; the report (:mod:`poledrone.report.robustness_md`)
prints the numbers it is computed from.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
import numpy as np

from ..config.errors import ConfigError
from ..config.loader import resolved_dict
from ..config.schema import ExperimentConfig
from ..control.design import design as make_design
from ..control.loop import open_loop
from ..control.margins import Margins, margins_of_design
from ..model.plant import linearize
from .ladder import EFFECTS, Ladder, Scenario, Trial, climb, fly, fly_vehicle

INSIDE = 0.95   # x margin: expected to complete
OUTSIDE = 1.05  # x margin: expected to fail
STEPS_PER_MARGIN = 40   # a time margin is resolved with dt = margin / STEPS_PER_MARGIN (rounded down to 1-2-5)
DELAY_DURATION_S = 5.0  # confirmations of fast (delay, sample time) instabilities
MAX_CONFIRM_STEPS = 1_000_000  # a very small margin (the plain LQR's: 2 s at 2 us) shortens the run instead
LAG_DURATION_S = 60.0   # the lag's instability grows slowly (about 0.3 1/s just past the thesis margin)
MASS_DURATION_S = 600.0  # the altitude mode just past the mass limit e-folds in about 90 s
MASS_REFERENCE = "{kind: setpoint, position: [0.0, 0.0, 1.0]}"
MASS_BOUNDS = "{x: [-1.0e6, 1.0e6], y: [-1.0e6, 1.0e6], z: [-1.0e6, 1.0e6]}"
PLAUSIBLE_LAG_S = next(e.plausible for e in EFFECTS if e.name.startswith("motor lag"))  # s, the margins' lag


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
    """Margins, confirmations, effect ladders and the vehicle scenarios of one design."""

    name: str
    config: ExperimentConfig
    margins: Margins
    confirmations: tuple[Confirmation, ...]
    ladders: tuple[Ladder, ...]
    vehicle: tuple[tuple[Scenario, Trial], ...] = ()
    mass_growth: float = math.nan  # 1/s, the linear loop's growth rate at OUTSIDE x the heavier mass limit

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
                            "scanned": [m.mass.bracket_lo[0], m.mass.bracket_hi[0]],
                            "growth_rate_outside_1_per_s": self.mass_growth},
                "max_sample_time_with_lag_s": None if m.sample_time_with_lag is None else m.sample_time_with_lag.Ts,
                "lag_s": m.lag_s,
            },
            "confirmations": [{"margin": c.margin, "value": c.value, "inside": c.inside.as_dict(),
                               "outside": c.outside.as_dict(), "confirmed": c.confirmed}
                              for c in self.confirmations],
            "ladder": [lad.as_dict() for lad in self.ladders],
            "vehicle": [{"scenario": sc.name, "overrides": list(sc.overrides), **t.as_dict()} for sc, t in self.vehicle],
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
                       duration: float) -> Confirmation | None:
    """Fly ``key`` at INSIDE and OUTSIDE x a time margin, with dt fine enough to resolve it."""
    if not (math.isfinite(value) and value > 0):
        return None
    dt = fine_step(value)
    duration = min(duration, MAX_CONFIRM_STEPS * dt)
    runs = []
    for factor in (INSIDE, OUTSIDE):
        v = _on_step(factor * value, dt)
        sets = [f"simulation.dt={dt!r}", f"simulation.duration={duration!r}", f"{key}={v!r}"]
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


def mass_growth_rate(config: ExperimentConfig, design, mass: float) -> float:
    """Max real part (1/s) of the linear loop's eigenvalues with the flown mass ``mass`` (kg), the design fixed.

    Just past the heavier mass limit the loop's instability is a slow altitude mode (for the
    thesis design about 0.01 1/s at 1.05 x the limit, an e-fold of some 90 s): the mass
    confirmation (:func:`_mass_confirmation`) flies long enough to show it.
    """
    lin = linearize(dataclasses.replace(config.plant.params(), mass=float(mass)))
    A_ol, B_ol, C_ol = open_loop(lin.A, lin.B, *design.controller_ss())
    return float(np.max(np.linalg.eigvals(A_ol + B_ol @ C_ol).real))


UNSUPPORTED = (
    ("controller.sample_time", lambda c: c.controller.sample_time is not None),
    ("controller.delay", lambda c: c.controller.delay > 0),
    ("controller.feedback: observer", lambda c: c.controller.feedback != "state"),
    ("actuators (rotors or a lag)", lambda c: c.actuators.kind != "ideal" or c.actuators.time_constant > 0),
    ("disturbances", lambda c: c.disturbances.active),
)


def check_supported(config: ExperimentConfig) -> None:
    """The margins are those of the continuous loop with state feedback and ideal actuators: refuse
    a config that already flies another one (its margins would not be the loop it flies)."""
    bad = [key for key, test in UNSUPPORTED if test(config)]
    if bad:
        raise ConfigError([f"{config.name}: robustness measures the continuous, state-feedback loop with ideal "
                           f"actuators and adds each effect itself; remove {', '.join(bad)} from the config"])


def _mass_confirmation(config: ExperimentConfig, margins: Margins) -> Confirmation | None:
    """The heavier end of the mass range, flown as a hover set-point (the feed-forward mismatch excites
    the altitude mode) for :data:`MASS_DURATION_S` with the position bounds opened, so that only the
    loop's own growth or decay decides (the lighter end, when found, is below any real drone)."""
    m = margins.mass
    if not m.hi_found:
        return None
    design_plant = resolved_dict(config).get("design_plant", resolved_dict(config)["plant"])
    sets = [f"design_plant={json.dumps(design_plant)}", f"reference={MASS_REFERENCE}",
            f"simulation.duration={MASS_DURATION_S!r}", f"simulation.bounds={MASS_BOUNDS}"]
    runs = [fly(config, [*sets, f"plant.mass={f * m.m_hi!r}"], value=f * m.m_hi) for f in (INSIDE, OUTSIDE)]
    return Confirmation(margin="max_mass_kg", value=m.m_hi, inside=runs[0], outside=runs[1])


def assess(config: ExperimentConfig, *, nonlinear: bool = True) -> DesignRobustness:
    """Margins (always), confirmations and effect ladders (``nonlinear``) of one config's design.

    Raises
    ------
    DesignError : the design fails
    """
    check_supported(config)
    d = make_design(config)
    margins = margins_of_design(d, design_plant=config.model_plant.params(), plant=config.plant.params(),
                                lag_s=PLAUSIBLE_LAG_S)
    m = margins.mass
    growth = mass_growth_rate(config, d, OUTSIDE * m.m_hi) if m.hi_found else math.nan
    if not nonlinear:
        return DesignRobustness(name=config.name, config=config, margins=margins, confirmations=(), ladders=(),
                                mass_growth=growth)
    return DesignRobustness(name=config.name, config=config, margins=margins, mass_growth=growth,
                            confirmations=confirm(config, margins),
                            ladders=tuple(climb(config, effect) for effect in EFFECTS),
                            vehicle=fly_vehicle(config))


def robustness(configs: list[ExperimentConfig], *, nonlinear: bool = True) -> list[DesignRobustness]:
    """:func:`assess` each config (designs side by side in the report)."""
    return [assess(c, nonlinear=nonlinear) for c in configs]
