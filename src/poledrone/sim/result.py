"""One run's traces as a frozen result, built from the kernel's state and signal logs."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config.reality import RotorActuators
from ..config.schema import ExperimentConfig
from ..control.design import Design
from ..model.names import N_STATES, STATE_NAMES
from .layout import (
    COMPLETED, DIVERGED, N_FORCE, N_ROTORS, N_U, POLE_DROPPED, SIG_CMD, SIG_DELAYED, SIG_DU, SIG_FORCE,
    SIG_ROTOR, SIG_ROTOR_CMD, SIG_U, STATUS,
)
from .loop import STABILITY_LIMIT, LoopMatrices
from .references import reference_positions
from .tally import RunTally

ESTIMATE_NAMES = ("a_hat", "va_hat", "b_hat", "vb_hat")


@dataclass(frozen=True)
class SimResult:
    """One run's traces, time first, and the tally its metrics are computed from.

    The arrays are views of the batch's logs: ``time`` and ``reference`` are read-only and
    shared by the results of a batch; copy an array before changing it.  A run integrated
    without traces (a sweep that keeps none) has every per-row array None: its status, end time,
    message and ``tally`` stand for it.

    Attributes
    ----------
    time : (N,) s
    states : (N, 16) — m, m/s, rad, rad/s (names ``state_names``)
    inputs : (N, 4) — thrust N (positive up), torques N m, as the plant receives them
    du : (N, 4) — ``inputs`` minus the hover feed-forward
    reference : (N, 3) — x_ref, y_ref, z_ref, m
    measurements : (N, 16) — measured state (true + noise)
    estimates : (N, 4) or None — a_hat, va_hat, b_hat, vb_hat (m, m/s)
    filter_states : (N, n_c) — controller states, names ``filter_names``
    command : (N, 4) — the controller's command u* + du (held between samples with a sample time)
    delayed_command : (N, 4) — the command after the latency, what reaches the actuators
    rotor_thrust : (N, 4) or None — rotor thrusts delivered, N (rotors only)
    rotor_command : (N, 4) or None — rotor thrusts the mixer asks for, before saturation, N
    rotor_bounds : (f_min, f_max) N or None
    disturbance_force : (N, 3) — wind and gusts on the drone, N (inertial)
    status : 'completed' | 'pole_dropped' | 'diverged' | 'out_of_bounds'
    end_time : s, the instant the run stopped
    message : why it stopped, and how it was integrated
    substeps : RK4 substeps per dt; step : RK4 step, s
    fastest_mode : |lambda| max of the linearized closed loop, rad/s
    sampled, delayed, disturbed : which reality effects were on (what the run file records)
    tally : the run's rows folded as its metrics read them (:class:`~poledrone.sim.tally.RunTally`),
        or None for a result built from traces alone (the metrics then fold the traces)
    """

    time: np.ndarray | None
    states: np.ndarray | None
    inputs: np.ndarray | None
    du: np.ndarray | None
    reference: np.ndarray | None
    measurements: np.ndarray | None
    estimates: np.ndarray | None
    filter_states: np.ndarray | None
    filter_names: tuple[str, ...]
    status: str
    end_time: float
    message: str
    substeps: int
    step: float
    fastest_mode: float
    noisy_channels: tuple[str, ...] = ()
    wall_time: float = 0.0
    state_names: tuple[str, ...] = field(default=STATE_NAMES)
    command: np.ndarray | None = None
    delayed_command: np.ndarray | None = None
    rotor_thrust: np.ndarray | None = None
    rotor_command: np.ndarray | None = None
    rotor_bounds: tuple[float, float] | None = None
    disturbance_force: np.ndarray | None = None
    sampled: bool = False
    delayed: bool = False
    disturbed: bool = False
    tally: RunTally | None = None

    @property
    def has_traces(self) -> bool:
        """Whether the per-row arrays were kept."""
        return self.states is not None


def log_grid(config: ExperimentConfig) -> tuple[np.ndarray, np.ndarray]:
    """The logged instants of a run, (n_steps + 1,) s, and the position reference at them,
    (n_steps + 1, 3) m; read-only, shared by the results of a batch (they slice it)."""
    t = np.arange(config.simulation.n_steps + 1) * config.simulation.dt
    r = reference_positions(config.reference, t)
    t.setflags(write=False)
    r.setflags(write=False)
    return t, r


def build_result(config: ExperimentConfig, design: Design, m: LoopMatrices, X: np.ndarray | None,
                 S: np.ndarray | None, *, rows: int, code: int, outside: int, sums: np.ndarray, lam: float, nsub: int,
                 h: float, wall: float, unstable_step: bool, grid: tuple[np.ndarray, np.ndarray]) -> SimResult:
    """A :class:`SimResult` from the kernel's record of one lane.

    Parameters
    ----------
    X, S : the logged rows (rows, n_tot) and signals (rows, N_SIG), or both None (no traces kept)
    rows : rows logged; code : layout status code; outside : bit mask 2^i of the states i out of
        bounds at the last row; sums : (N_ACC,) the lane's tally
    grid : :func:`log_grid` of the run's config (its first ``rows`` rows are the run's)
    """
    sim = config.simulation
    n = rows
    # the non-finite state is not logged: the blow-up happened one step after the last sample
    end = n * sim.dt if code == DIVERGED else (float(grid[0][n - 1]) if n else 0.0)
    if code != COMPLETED and unstable_step:
        code = DIVERGED  # the step was unstable for this loop: whatever tripped, the integrator diverged
    notes = []
    if code == COMPLETED:
        notes.append(f"completed {sim.duration:g} s")
    elif code == POLE_DROPPED:
        notes.append(f"pole dropped past {sim.pole_limit_deg:g} deg at t = {end:.3f} s")
    elif code == DIVERGED and unstable_step:
        notes.append(f"the RK4 step {h:.3g} s is unstable for the fastest closed-loop mode "
                     f"(|lambda| h = {lam * h:.3g} > {STABILITY_LIMIT}): the integrator diverged at t = {end:.3f} s; "
                     "this is not a physical failure")
    elif code == DIVERGED:
        notes.append(f"a state became non-finite at t = {end:.3f} s (RK4 step {h:.3g} s was stable for the linearized loop)")
    else:
        bad = [s for i, s in enumerate(STATE_NAMES) if outside >> i & 1]
        notes.append(f"left simulation.bounds ({', '.join(bad)}) at t = {end:.3f} s")
    if nsub > 1 and not unstable_step:
        notes.append(f"dt = {sim.dt:g} s is unstable for the fastest closed-loop mode (|lambda| = {lam:.4g} rad/s): "
                     f"integrated with {nsub} RK4 substeps of {h:.3g} s")
    rotors = isinstance(config.actuators, RotorActuators)  # an ideal lag runs the same stage, without rotors
    noisy = tuple(STATE_NAMES[i] for i in m.noise.channels)
    common = dict(filter_names=design.controller_states, status=STATUS[code], end_time=end,
                  message="; ".join(notes), substeps=nsub, step=h, fastest_mode=lam, noisy_channels=noisy, wall_time=wall,
                  rotor_bounds=(float(m.f_min), float(m.f_max)) if rotors else None,
                  sampled=m.sample_every > 0, delayed=m.delay_steps > 0, disturbed=config.disturbances.active,
                  tally=RunTally(sums=sums, rows=n, estimates=m.n_obs > 0, rotors=rotors))
    if X is None:
        return SimResult(time=None, states=None, inputs=None, du=None, reference=None, measurements=None,
                         estimates=None, filter_states=None, **common)
    t, r = grid[0][:n], grid[1][:n]
    nc = m.n_ctrl
    x, c = X[:, :N_STATES], X[:, N_STATES:N_STATES + nc]
    xh = X[:, N_STATES + nc:N_STATES + nc + m.n_obs] if m.n_obs else None
    y = x + m.noise.at(t) if m.noise.channels.size else x  # noiseless: the measurements are the states
    return SimResult(
        time=t, states=x, inputs=S[:, SIG_U:SIG_U + N_U], du=S[:, SIG_DU:SIG_DU + N_U],  # du: as the kernel logged it
        reference=r, measurements=y, estimates=xh, filter_states=c,
        command=S[:, SIG_CMD:SIG_CMD + N_U], delayed_command=S[:, SIG_DELAYED:SIG_DELAYED + N_U],
        rotor_thrust=S[:, SIG_ROTOR:SIG_ROTOR + N_ROTORS] if rotors else None,
        rotor_command=S[:, SIG_ROTOR_CMD:SIG_ROTOR_CMD + N_ROTORS] if rotors else None,
        disturbance_force=S[:, SIG_FORCE:SIG_FORCE + N_FORCE], **common,
    )
