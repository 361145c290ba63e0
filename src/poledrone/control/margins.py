"""Margins of a design: delay, motor lag, sample time, disk margins and the flown-mass range.

The loop is :mod:`poledrone.control.loop`'s: the design's linearized plant and its controller,
broken at the plant input and closed with ``u = +L u``.  Every margin is "the first loss of
stability": the parameter is scanned away from its nominal value on a grid and the first
unstable grid point is bisected against the last stable one (:func:`~poledrone.control.loop.scan_bisect`).
Stability regions need not be intervals; values beyond the first loss are never reported.  Each
result records its tolerance and method.  Units: seconds, rad/s, kg; gains are ratios (and dB),
phases degrees.

The margins are computed in :mod:`~poledrone.control.time_margins` (delay, motor lag, sample
time), :mod:`~poledrone.control.disk` and :mod:`~poledrone.control.mass`; this module gathers
them in :class:`Margins` for one design, or the sweep's cheap columns, and re-exports them.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..model.plant import PlantParams, linearize
from .disk import DiskMargins, disk_margins
from .mass import MassRange, mass_range
from .time_margins import (DelayMargin, LagMargin, SampleTimeMargin, delay_margin, discrete_delay_stable,
                           lagged_plant, max_sample_time, motor_lag_margin)

__all__ = ["DelayMargin", "LagMargin", "SampleTimeMargin", "MassRange", "Margins", "SWEEP_MARGINS",
           "compute_margins", "delay_margin", "discrete_delay_stable", "lagged_plant", "margins_of_design",
           "mass_range", "max_sample_time", "motor_lag_margin", "sweep_margins"]


# --------------------------------------------------------------------------- all of them
def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)  # "inf", "-inf", "nan": strict JSON has none of them
    return v


@dataclass(frozen=True)
class Margins:
    """All margins of one design, with the wall time (s) of each computation in ``runtime``."""

    delay: DelayMargin
    motor_lag: LagMargin
    sample_time: SampleTimeMargin
    sample_time_one_delay: SampleTimeMargin
    disk: DiskMargins
    mass: MassRange | None
    runtime: dict = field(default_factory=dict)
    sample_time_with_lag: SampleTimeMargin | None = None  # with a first-order lag of ``lag_s`` on every input
    lag_s: float | None = None

    def to_dict(self) -> dict:
        """Plain JSON-able data (non-finite floats as the strings 'inf' / '-inf' / 'nan')."""
        return _jsonable(asdict(self))


def compute_margins(A, B, Ac, Bc, Cc, Dc, *, plant_at=None, design_mass: float | None = None,
                    tol: float = 1e-6, lag_s: float | None = None) -> Margins:
    """Every margin of one loop; ``plant_at`` and ``design_mass`` enable the mass range.

    Parameters
    ----------
    A, B, Ac, Bc, Cc, Dc : plant and controller, shapes as in :func:`delay_margin`
    plant_at : mass kg -> (A, B), optional
    design_mass : kg, optional
    tol : relative tolerance passed to every margin
    lag_s : s, optional: also the largest sample time with a first-order lag of ``lag_s`` on every input
    """
    runtime = {}

    def timed(name, fn, *args, **kw):
        t0 = time.perf_counter()
        out = fn(*args, **kw)
        runtime[name] = time.perf_counter() - t0
        return out

    loop = (A, B, Ac, Bc, Cc, Dc)
    with_lag = None
    if lag_s is not None and lag_s > 0:
        with_lag = timed("sample_time_with_lag", max_sample_time, *lagged_plant(A, B, Ac, Bc, Cc, Dc, tau_m=lag_s),
                         tol=tol)
    return Margins(
        sample_time_with_lag=with_lag, lag_s=lag_s,
        delay=timed("delay", delay_margin, *loop, tol=tol),
        motor_lag=timed("motor_lag", motor_lag_margin, *loop, tol=tol),
        sample_time=timed("sample_time", max_sample_time, *loop, tol=tol),
        sample_time_one_delay=timed("sample_time_one_delay", max_sample_time, *loop, tol=tol,
                                    delay_samples=1.0),
        disk=timed("disk", disk_margins, *loop),
        mass=(timed("mass", mass_range, plant_at, Ac, Bc, Cc, Dc, design_mass=design_mass, tol=tol)
              if plant_at is not None else None),
        runtime=runtime,
    )


def margins_of_design(design, *, design_plant: PlantParams, plant: PlantParams, tol: float = 1e-6,
                      lag_s: float | None = None) -> Margins:
    """Every margin of a designed loop: the design's linearization and controller, and the range
    of flown masses (``plant`` with its mass varied from ``design_plant.mass``, everything else kept).

    Parameters
    ----------
    design : a :class:`~poledrone.control.design.Design`
    design_plant : the plant the design was made on (its mass is the scan's centre)
    plant : the flown plant
    tol : relative tolerance of every margin
    lag_s : s, also the largest sample time with this motor lag on every input
    """

    def plant_at(mass: float):
        lin = linearize(dataclasses.replace(plant, mass=float(mass)))
        return lin.A, lin.B

    return compute_margins(design.linear.A, design.linear.B, *design.controller_ss(), plant_at=plant_at,
                           design_mass=design_plant.mass, tol=tol, lag_s=lag_s)


SWEEP_MARGINS = ("delay_margin_s", "motor_lag_margin_s")  # the columns ``poledrone sweep --margins`` adds


def sweep_margins(design, *, tol: float = 1e-4) -> dict[str, float]:
    """The cheap margins of a design, as sweep table cells (s): delay (exact method, no
    sampled cross-check, 200 frequencies per decade) and motor lag."""
    loop = (design.linear.A, design.linear.B, *design.controller_ss())
    delay = delay_margin(*loop, tol=tol, per_decade=200, check=False)
    lag = motor_lag_margin(*loop, tol=tol)
    return {"delay_margin_s": float(delay.tau), "motor_lag_margin_s": float(lag.tau_m)}
