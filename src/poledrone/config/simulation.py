"""The run itself: measurement noise and its seed, the simulation's time and stops, the sweep grid.

Durations, sample times, delays and push times are whole numbers of ``simulation.dt``
steps; :func:`exact_steps` checks one and :func:`whole_steps` turns a validated one into its step count.
"""

from __future__ import annotations

from typing import Annotated, Any, Union

from pydantic import Field, model_validator

from .base import Finite, NonNegative, Pair, Positive, StateName, Strict

MIN_STEPS = 100  # a run needs at least this many steps of dt (fewer: no trajectory to speak of)
MAX_STEPS = 2_000_000  # logged steps per run: 2000 s at 1 ms, ~0.7 GB of traces


class NoiseSignal(Strict):
    """Measurement noise on one signal: ``std`` (held every ``sample_time``, default dt)
    or ``psd`` with ``sample_time`` (Simulink band-limited white noise: variance psd/sample_time)."""

    std: NonNegative | None = None
    psd: NonNegative | None = None
    sample_time: Positive | None = None

    @model_validator(mode="after")
    def _one_of(self) -> "NoiseSignal":
        if (self.std is None) == (self.psd is None):
            raise ValueError("give exactly one of std or psd")
        if self.psd is not None and self.sample_time is None:
            raise ValueError("psd needs a sample_time (s)")
        return self


class NoiseConfig(Strict):
    seed: Annotated[int, Field(ge=0)] = 0
    signals: dict[StateName, NoiseSignal] = Field(default_factory=dict)


# --------------------------------------------------------------------------- simulation
class SimulationConfig(Strict):
    duration: Positive = 15.0
    dt: Positive = 1e-3
    pole_limit_deg: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, lt=90)] = 60.0
    bounds: dict[StateName, "Pair"] = Field(
        default_factory=lambda: {"x": (-10.0, 10.0), "y": (-10.0, 10.0), "z": (-10.0, 10.0)}
    )
    metrics_from: NonNegative | None = None
    initial_state: dict[StateName, Finite] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self) -> "SimulationConfig":
        if self.duration < self.dt:
            raise ValueError(f"duration: must be >= dt (got duration={self.duration}, dt={self.dt})")
        steps = self.duration / self.dt
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ValueError(f"duration: must be a whole number of dt steps (got {self.duration} / {self.dt} = {steps:.6g})")
        if steps < MIN_STEPS - 1e-6:
            raise ValueError(f"duration: a run needs at least {MIN_STEPS} steps of dt (got {self.duration} / "
                             f"{self.dt} = {steps:.6g}): lengthen the run or refine dt")
        if steps > MAX_STEPS:
            raise ValueError(f"duration: at most {MAX_STEPS} steps of dt (got {steps:.3g}); raise dt or shorten the run")
        if self.metrics_from is not None and self.metrics_from >= self.duration:
            raise ValueError(f"metrics_from: must be < duration (got {self.metrics_from})")
        for name, (lo, hi) in self.bounds.items():
            if not lo < hi:
                raise ValueError(f"bounds.{name}: lower bound must be < upper bound (got [{lo}, {hi}])")
        return self

    @property
    def window_start(self) -> float:
        """Start of the metrics evaluation window, s (default: the last third)."""
        return self.duration * 2.0 / 3.0 if self.metrics_from is None else self.metrics_from

    @property
    def n_steps(self) -> int:
        """Number of logged steps of length dt."""
        return int(round(self.duration / self.dt))


class SweepConfig(Strict):
    """A grid over config key paths; values are lists, range strings or random forms (see poledrone.sweep.grid)."""

    grid: dict[str, Union[list[Any], str]] = Field(default_factory=dict, strict=False)
    zip: bool = False
    seed: Annotated[int, Field(ge=0)] = 0  # the generator random axes (uniform(...), ...) draw from


def exact_steps(value: float, dt: float) -> int | None:
    """The step count of ``value`` when it is a whole number of steps of ``dt``, else None.

    Parameters
    ----------
    value : float
        s, a duration to check (a sample time, a delay, a push time).
    dt : float
        s, the simulation step.

    Returns
    -------
    int or None
        ``round(value / dt)`` when ``value / dt`` is within 1e-6 max(1, value / dt) of a whole
        number; None otherwise.
    """
    n = value / dt
    return int(round(n)) if abs(n - round(n)) <= 1e-6 * max(1.0, n) else None


def whole_steps(value: float, dt: float) -> int:
    """``value / dt`` of a validated duration (the config checked it is whole)."""
    return int(round(value / dt))
