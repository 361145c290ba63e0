"""The effect ladder: each reality effect alone, increased until the thesis circle fails.

An :class:`Effect` is one config change with a *plausible* value for a real vehicle (the
number a user would meet first) and an increasing list of values to try.  :func:`climb` flies
the design's config under each value in turn and stops at the first run that does not
complete.  The *severity* at which a ladder breaks is the breaking value over the plausible
one (for an effect that grows by shrinking, such as the rotors' thrust limit, the plausible
value over the breaking one): below 1, the design fails at a value a real vehicle has; the
ladder with the smallest severity is the effect that breaks the design first.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import Callable

from ..config.loader import resolved_dict, with_overrides
from ..config.schema import ExperimentConfig
from ..experiment import run_experiment


@dataclass(frozen=True)
class Trial:
    """One nonlinear run of a design under one effect.

    Attributes
    ----------
    value : the effect's value (its unit)
    overrides : the ``--set`` strings that made the run (reproduce it with ``poledrone run``)
    status, end_time_s, message : how the run ended
    radius_error_pct, max_pole_tilt_deg, max_tilt_deg : tracking and attitude (NaN where not measured)
    max_rotor_thrust_N, saturation_fraction : with rotors, else NaN
    """

    value: float
    overrides: tuple[str, ...]
    status: str
    end_time_s: float
    message: str
    radius_error_pct: float
    max_pole_tilt_deg: float
    max_tilt_deg: float
    max_rotor_thrust_N: float
    saturation_fraction: float

    def as_dict(self) -> dict:
        return asdict(self)


def _num(v) -> float:
    return math.nan if v is None else float(v)


def fly(config: ExperimentConfig, overrides: list[str], *, value: float) -> Trial:
    """Run ``config`` with ``overrides`` (nothing written) and keep what the report needs."""
    flown = with_overrides(config, overrides, source=config.name)
    out = run_experiment(flown, write=False)
    m = out.metrics
    return Trial(value=value, overrides=tuple(overrides), status=out.result.status, end_time_s=out.result.end_time,
                 message=out.result.message, radius_error_pct=_num(m.radius_error_pct),
                 max_pole_tilt_deg=m.max_pole_tilt_deg, max_tilt_deg=m.max_tilt_deg,
                 max_rotor_thrust_N=_num(m.max_rotor_thrust_N), saturation_fraction=_num(m.saturation_fraction))


@dataclass(frozen=True)
class Effect:
    """One reality effect on the ladder.

    Attributes
    ----------
    name : what it is, for the report
    unit : of the values
    plausible : a value a real vehicle has (see ``source``)
    source : where the plausible value comes from
    values : the values tried, in the order of increasing severity
    grows_by_shrinking : severity grows as the value shrinks (a thrust limit)
    overrides : value -> the ``--set`` strings that apply it to a base config
    """

    name: str
    unit: str
    plausible: float
    source: str
    values: tuple[float, ...]
    grows_by_shrinking: bool
    overrides: Callable[[ExperimentConfig, float], list[str]]

    def severity(self, value: float) -> float:
        """``value`` in multiples of the plausible value (inverted for a shrinking effect)."""
        return self.plausible / value if self.grows_by_shrinking else value / self.plausible


@dataclass(frozen=True)
class Ladder:
    """The runs of one effect, up to and including the first that failed."""

    effect: Effect
    trials: tuple[Trial, ...]

    @property
    def breaks_at(self) -> float | None:
        """The first value whose run did not complete (None: every value flew)."""
        failed = [t for t in self.trials if t.status != "completed"]
        return failed[0].value if failed else None

    @property
    def severity(self) -> float:
        """:meth:`Effect.severity` of :attr:`breaks_at` (inf when nothing broke)."""
        return math.inf if self.breaks_at is None else self.effect.severity(self.breaks_at)

    def as_dict(self) -> dict:
        e = self.effect
        return {"effect": e.name, "unit": e.unit, "plausible": e.plausible, "source": e.source,
                "breaks_at": self.breaks_at, "severity": self.severity,
                "trials": [t.as_dict() for t in self.trials]}


def climb(config: ExperimentConfig, effect: Effect) -> Ladder:
    """Fly ``config`` under each of ``effect``'s values until a run fails."""
    trials = []
    for value in effect.values:
        trial = fly(config, effect.overrides(config, value), value=value)
        trials.append(trial)
        if trial.status != "completed":
            break
    return Ladder(effect=effect, trials=tuple(trials))


def _pinned_design(config: ExperimentConfig) -> str:
    """``design_plant=...`` keeping the design where it is while the flown plant changes."""
    data = resolved_dict(config)
    return f"design_plant={json.dumps(data.get('design_plant', data['plant']))}"


HUMMINGBIRD_ROTORS = "kind: rotors, layout: x, arm_length: 0.17, min_rotor_thrust: 0.0"  # the schema's defaults spelled out

EFFECTS: tuple[Effect, ...] = (
    Effect("latency (controller.delay)", "s", 0.010, "motion capture and radio",
           (0.001, 0.002, 0.005, 0.010, 0.020, 0.050), False,
           lambda c, v: [f"controller.delay={v!r}"]),
    Effect("sample time (controller.sample_time)", "s", 0.002, "a 500 Hz flight controller",
           (0.001, 0.002, 0.004, 0.008, 0.016), False,
           lambda c, v: [f"controller.sample_time={v!r}"]),
    Effect("motor lag (actuators.time_constant, rotors unsaturated)", "s", 0.005,
           "AscTec Hummingbird motors, RotorPy's parameter set",
           (0.005, 0.010, 0.020, 0.040, 0.080, 0.160), False,
           lambda c, v: [f"actuators={{kind: ideal, time_constant: {v!r}}}"]),
    Effect("rotor thrust limit (actuators.max_rotor_thrust)", "N", 12.5,
           "AscTec Hummingbird at its 1500 rad/s rotor speed limit", (12.5, 6.0, 4.0, 3.0, 2.0, 1.5, 1.3), True,
           lambda c, v: [f"actuators={{{HUMMINGBIRD_ROTORS}, max_rotor_thrust: {v!r}, time_constant: 0.0}}"]),
    Effect("constant wind (disturbances.wind.force, x)", "N", 0.5, "a light breeze on a small quadrotor",
           (0.25, 0.5, 1.0, 2.0, 4.0, 8.0), False,
           lambda c, v: [f"disturbances.wind.force=[{v!r}, 0.0, 0.0]"]),
    Effect("mass error (plant.mass / design mass - 1)", "", 0.2, "a 20 % payload or battery change",
           (0.1, 0.2, 0.4, 0.8, 1.6, 3.2), False,
           lambda c, v: [_pinned_design(c), f"plant.mass={c.model_plant.mass * (1 + v)!r}"]),
    Effect("pole mass (plant.pole_mass, uniform rod; design massless)", "kg", 0.1, "a light pole",
           (0.05, 0.1, 0.2, 0.4, 0.8, 1.6), False,
           lambda c, v: [_pinned_design(c), f"plant.pole_mass={v!r}", "plant.pole_kind=uniform_rod"]),
)
