"""Nonlinear closed-loop simulation: fixed-step RK4 compiled with numba, batched.

The loop is assembled by :mod:`poledrone.sim.loop`, integrated by :mod:`poledrone.sim.kernel`
(reference -> sensors -> controller -> latency -> actuators -> plant) and returned as a
:class:`~poledrone.sim.result.SimResult`.  Everything the run applied (commands, rotor thrusts,
disturbance force) is logged from inside the integration, so no second copy of the control law
exists.

Before integrating, the fastest eigenvalue of the linearized loop (what RK4 integrates: with a
sample time the continuous part, plant and rotor lag) is compared with RK4's stability limit;
if ``|lambda| dt`` exceeds :data:`STABILITY_LIMIT` the run sub-steps (and says so), so an
integrator blow-up is never mistaken for a dropped pole.  A loop whose fastest mode cannot be
established is refused (:class:`SimulationError`), never integrated on a guess.

Many runs that share their shapes integrate in one compiled call (:func:`simulate_batch`);
a single run is a batch of one, so both paths give identical numbers.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..config.schema import ExperimentConfig
from ..control.design import Design
from . import kernel
from .blocks import work
from .layout import N_SIG
from .loop import (
    MAX_SUBSTEPS, STABILITY_LIMIT, LoopMatrices, SimulationError, closed_loop_derivative, fastest_mode,
    fastest_modes, lanes, loop_matrices, schedule, substeps_for,
)
from .references import reference_positions
from .result import ESTIMATE_NAMES, SimResult, build_result, log_grid
from .tally import batch_tally, lane_par, reference_kind, window_row

__all__ = ["ESTIMATE_NAMES", "MAX_SUBSTEPS", "STABILITY_LIMIT", "LoopMatrices", "PreparedRun", "SimResult",
           "SimulationError", "closed_loop_derivative", "fastest_mode", "loop_matrices", "prepare", "prepare_many", "simulate",
           "simulate_batch", "simulate_prepared", "substeps_for"]


def _group_key(config: ExperimentConfig, m: LoopMatrices) -> tuple:
    return (m.x0.size, m.n_ctrl, m.n_obs, m.noise.channels.tobytes(), m.noise.sample_times.tobytes(),
            m.noise.values.shape, config.reference.model_dump_json(), config.simulation.dt,
            config.simulation.duration, m.sample_every, m.delay_steps, m.actuator, m.n_lag, m.force.shape,
            m.pushes.shape)


@dataclass(frozen=True)
class PreparedRun:
    """A run ready to integrate: its closed loop, fastest mode (rad/s) and RK4 substeps per dt."""

    config: ExperimentConfig
    design: Design
    loop: LoopMatrices
    fastest_mode: float
    substeps: int

    @cached_property
    def batch_key(self) -> tuple:
        """Runs with equal keys integrate together, each exactly as it would alone (computed once)."""
        return (_group_key(self.config, self.loop), self.substeps)


def prepare(config: ExperimentConfig, design: Design) -> PreparedRun:
    """Assemble the loop and choose the RK4 substeps.

    Raises
    ------
    SimulationError : the loop's fastest mode is not finite (stability cannot be established)
    """
    loop = loop_matrices(config, design)
    return _prepared(config, design, loop, fastest_mode(loop))


def _prepared(config: ExperimentConfig, design: Design, loop: LoopMatrices, lam: float) -> PreparedRun:
    """The run of an assembled loop whose fastest mode ``lam`` (rad/s) is known (SimulationError if
    it is not finite)."""
    return PreparedRun(config=config, design=design, loop=loop, fastest_mode=lam,
                       substeps=substeps_for(lam, config.simulation.dt))


def prepare_many(items: list[tuple[ExperimentConfig, Design]], *, traces: bool = True) -> list[PreparedRun | Exception]:
    """:func:`prepare` of each (config, design), the stability pre-checks of the loops that share a
    structure linearized in one integration (:func:`~poledrone.sim.loop.fastest_modes`: the same
    values); a pair that fails gives, in its place, the exception :func:`prepare` would raise.
    ``traces``: whether the runs will be integrated with traces (the pre-check then uses the same
    compiled integrator: see :func:`~poledrone.sim.loop.fastest_modes`)."""
    out: list[PreparedRun | Exception | None] = [None] * len(items)
    loops: dict[int, LoopMatrices] = {}
    groups: dict[tuple, list[int]] = {}
    for i, (config, design) in enumerate(items):
        try:
            loops[i] = loop_matrices(config, design)
        except Exception as exc:
            out[i] = exc
            continue
        groups.setdefault(_group_key(config, loops[i]), []).append(i)
    for members in groups.values():
        try:
            lams: list[float | None] = list(fastest_modes([loops[i] for i in members], traces=traces))
        except Exception:  # a loop the batched pre-check cannot take: each alone, so that only it fails
            lams = [None] * len(members)
        for i, lam in zip(members, lams):
            config, design = items[i]
            try:
                out[i] = _prepared(config, design, loops[i], fastest_mode(loops[i], traces=traces) if lam is None else lam)
            except Exception as exc:
                out[i] = exc
    return out


def simulate_prepared(runs: list[PreparedRun], *, substeps: int | None = None, traces: bool = True) -> list[SimResult]:
    """Integrate prepared runs that share shapes, reference, dt and duration in one compiled RK4 call.

    Parameters
    ----------
    runs : all must share ``_group_key`` (their ``batch_key`` up to the substeps)
    substeps : force a number of substeps (default: the largest any member needs)
    traces : keep the per-row traces; without them (a sweep that keeps none) the results carry
        the status, message and tally only, and the integrator writes no logs

    Raises
    ------
    SimulationError : the loop needs more than :data:`MAX_SUBSTEPS` substeps per dt
    """
    t0 = _time.perf_counter()
    config0 = runs[0].config
    mats = [r.loop for r in runs]
    if len({r.batch_key[0] for r in runs}) != 1:
        raise ValueError("simulate_prepared: runs differ in shape, reference, dt or duration")
    sim = config0.simulation
    dt, nsteps = sim.dt, sim.n_steps
    lams = [r.fastest_mode for r in runs]
    nsub = substeps or max(r.substeps for r in runs)
    if nsub > MAX_SUBSTEPS:
        raise SimulationError(
            f"the closed loop's fastest mode (|lambda| = {max(lams):.3g} rad/s) needs {nsub} RK4 substeps per "
            f"dt = {dt:g} s (at most {MAX_SUBSTEPS}): move the fastest poles or reduce simulation.dt")
    h = dt / nsub
    ref = reference_positions(config0.reference, np.arange(2 * nsteps * nsub + 1) * (h / 2))
    nb, n_tot = len(mats), mats[0].x0.size
    # rows past n_valid[b] are never read; the kernel writes every column a result reads (rotor ones with rotors)
    states = np.empty((nb, nsteps + 1, n_tot)) if traces else None
    signals = np.empty((nb, nsteps + 1, N_SIG)) if traces else None
    status, n_valid, outside = (np.zeros(nb, np.int64) for _ in range(3))
    grid = log_grid(config0)  # equal for the batch: equal reference, dt and duration
    T = batch_tally(window_rows=[window_row(r.config, grid[0]) for r in runs],
                    par=[lane_par(r.config, rotor_bounds=(float(r.loop.f_min), float(r.loop.f_max))) for r in runs],
                    kind=reference_kind(config0))
    sz = schedule(mats[0], nsub=nsub, nsteps=nsteps)
    kernel.integrate(ref=ref, dt=dt, sz=sz, w=work(sz=sz, n_tot=n_tot, nb=nb), T=T, states=states, signals=signals,
                     status=status, n_valid=n_valid, outside=outside, slope=np.empty((n_tot, nb)), **lanes(mats))
    wall = (_time.perf_counter() - t0) / nb
    return [
        build_result(r.config, r.design, r.loop, states[b, : n_valid[b]] if traces else None,
                     signals[b, : n_valid[b]] if traces else None, rows=int(n_valid[b]), code=int(status[b]),
                     outside=int(outside[b]), sums=T.acc[b].copy(), lam=r.fastest_mode, nsub=nsub, h=h, wall=wall,
                     unstable_step=nsub < r.substeps, grid=grid)
        for b, r in enumerate(runs)
    ]


def simulate_batch(items: list[tuple[ExperimentConfig, Design]], *, substeps: int | None = None) -> list[SimResult]:
    """Simulate (config, design) pairs that share shapes, reference, dt and duration in one call.

    Raises what :func:`prepare` raises for the first pair that cannot be prepared."""
    runs = prepare_many(items)
    for run in runs:
        if isinstance(run, Exception):
            raise run
    return simulate_prepared(runs, substeps=substeps)


def simulate(config: ExperimentConfig, design: Design) -> SimResult:
    """Simulate one run (a batch of one)."""
    return simulate_batch([(config, design)])[0]
