"""Disturbances on the drone: constant wind, seeded gusts and impulses (pushes).

Gusts are a first-order Gauss-Markov force per axis, stationary from t = 0, with standard
deviation ``std`` (N) and correlation time ``tau`` (s): two-sided spectrum
``S(omega) = 2 std^2 tau / (1 + (omega tau)^2)`` (N^2/Hz: ``std^2 = int S d omega / 2 pi``), autocorrelation
``std^2 exp(-|t| / tau)``.  It is sampled exactly at every logged step
(``g[k+1] = phi g[k] + std sqrt(1 - phi^2) w[k]``, ``phi = exp(-dt / tau)``) and held over the
step like the measurement noise; the draws come from the run's one Generator after the noise.
"""

from __future__ import annotations

import math

import numpy as np

from ..config.reality import DisturbanceConfig
from ..config.simulation import whole_steps
from .layout import N_FORCE, N_PUSH_COLS, PUSH_J, PUSH_STEP, PUSH_TO_POLE


def force_schedule(dist: DisturbanceConfig, *, n_steps: int, dt: float, rng: np.random.Generator) -> np.ndarray:
    """The disturbance force held over each step.

    Returns
    -------
    force : (rows, 3) N — row ``min(step, rows - 1)`` acts during ``step``: one row without gusts,
        ``n_steps + 1`` with them
    """
    wind = np.asarray(dist.wind.force, float)
    if dist.gusts is None:
        return wind.reshape(1, N_FORCE).copy()
    std = np.asarray(dist.gusts.std, float)
    phi = math.exp(-dt / dist.gusts.time_constant)
    draws = rng.standard_normal((n_steps + 1, N_FORCE))
    gust = np.empty((n_steps + 1, N_FORCE))
    scale = std * math.sqrt(1.0 - phi * phi)
    for axis in range(N_FORCE):  # the recursion in plain floats (the same double arithmetic, 10x faster)
        w, s = draws[:, axis].tolist(), float(scale[axis])
        g = [float(std[axis]) * w[0]]
        for k in range(n_steps):
            g.append(phi * g[k] + s * w[k + 1])
        gust[:, axis] = g
    return wind + gust


def push_table(dist: DisturbanceConfig, *, dt: float) -> np.ndarray:
    """Impulses as rows [step, on the pole (0/1), Jx, Jy, Jz N s] (layout.PUSH_*); (n, 5)."""
    table = np.zeros((len(dist.pushes), N_PUSH_COLS))
    for k, push in enumerate(dist.pushes):
        table[k, PUSH_STEP] = whole_steps(push.time, dt)
        table[k, PUSH_TO_POLE] = 1.0 if push.target == "pole" else 0.0
        table[k, PUSH_J:PUSH_J + 3] = push.impulse
    return table
