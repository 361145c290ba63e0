"""Runs that validate but may not mean what they seem: warnings, said on stderr and kept in the run file.

The rule (README, "Meaningless runs"): what cannot give a trajectory at all is refused by the
schema (exit 2: fewer than ``MIN_STEPS`` steps, a reference below the ground); what gives a
trajectory whose numbers deserve suspicion is run, with a warning:

- ``simulation.dt`` coarser than :data:`COARSE_DT_S`: the loop is still integrated finely
  (RK4 substeps), but the traces, the stop checks (pole limit, bounds) and every metric see
  the run only every dt, and noise is held for dt by default;
- an evaluation window holding fewer than :data:`MIN_WINDOW_SAMPLES` samples: its rms,
  radius, phase and final-error metrics rest on a handful of points;
- a ``uniform_rod`` pole of zero mass (flown or designed on): a massless pole is the thesis's
  model, a pendulum of length L whatever the kind, not the limit of a light rod (which swings
  like a pendulum of length 2L/3: the unstable hover pole sqrt(3g/2L), 3.84 rad/s at L = 1 m,
  against sqrt(g/L), 3.13 rad/s), so a pole-mass sweep of a rod jumps at its massless point.
"""

from __future__ import annotations

import math

from .schema import ExperimentConfig

COARSE_DT_S = 0.01  # s
MIN_WINDOW_SAMPLES = 20


def window_samples(config: ExperimentConfig) -> int:
    """Samples (of the N + 1 logged) at or after ``simulation.window_start``."""
    sim = config.simulation
    first = math.ceil(sim.window_start / sim.dt - 1e-9)
    return max(0, sim.n_steps + 1 - first)


def run_warnings(config: ExperimentConfig) -> tuple[str, ...]:
    """One line per suspicious choice of ``config`` (empty: nothing to say)."""
    sim = config.simulation
    out = []
    if sim.dt > COARSE_DT_S:
        out.append(f"simulation.dt = {sim.dt:g} s is coarser than {COARSE_DT_S:g} s: the traces, the pole and "
                   "bounds checks and every metric see the run only every dt")
    n = window_samples(config)
    if n < MIN_WINDOW_SAMPLES:
        out.append(f"the evaluation window [{sim.window_start:g}, {sim.duration:g}] s holds {n} samples "
                   f"(fewer than {MIN_WINDOW_SAMPLES}): its metrics rest on a handful of points")
    for key, plant in (("plant", config.plant), ("design_plant", config.design_plant)):
        if plant is not None and plant.pole_kind == "uniform_rod" and plant.pole_mass == 0.0:
            out.append(f"{key}.pole_kind = uniform_rod with pole_mass = 0: a massless pole is the thesis's "
                       "point-mass model (a pendulum of length L), not the limit of a light rod (length 2L/3); "
                       "give the rod its mass")
    return tuple(out)
