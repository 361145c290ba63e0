"""Assemble the closed loop of one run for the compiled kernel, and check RK4 can integrate it.

The loop (docs/model.md): an error system on the positions, ``e = y - x_ref`` (y the measured
state, velocity references zero), the controller ``dc/dt = Ac c + Bc e``, ``du = Cc c + Dc e``
(state filters driven by e, input filters by du), ``u = u* + du`` with the design plant's
hover thrust, and the nonlinear model of the flown plant.  With an observer,
``dxh/dt = A_p xh + B_p [roll, pitch] + H (C_p xh - [a, b])`` always runs on the measurements.
``controller.feedback: state`` gives the controller the true state (the thesis's set-up);
``observer`` the measured drone states and the observer's a, va, b, vb.

With ``controller.sample_time`` Ts, the controller and the observer are discretized exactly
for an input held over the sample (matrix exponential): ``c+ = Ad c + Bd e``.  With
``controller.delay``, the actuators get the command of ``delay`` s before.  With rotors,
``u`` goes through the mixer, each rotor saturates and lags (the lag states are integrated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..config.reality import IdealActuators, RotorActuators
from ..config.schema import ExperimentConfig
from ..config.simulation import whole_steps
from ..control.design import Design
from ..control.loop import zoh
from ..model.names import IDX, N_STATES
from ..model.plant import hover, plant_vector
from . import kernel
from .actuators import mixer
from .blocks import work
from .disturbances import force_schedule, push_table
from .layout import ACT_IDEAL, ACT_ROTORS, N_OBS, N_ROTORS, N_SIG, N_U, STAGES
from .noise import NoiseSchedule, noise_schedule
from .tally import KIND_OTHER, N_PAR, batch_tally

STABILITY_LIMIT = 2.5  # |lambda| h kept below this (RK4's region reaches 2.6 in every left-half direction)
MAX_SUBSTEPS = 1000     # a loop stiffer than this per dt is refused, not integrated


class SimulationError(Exception):
    """A valid config whose closed loop cannot be integrated (exit code 1)."""


@dataclass(frozen=True)
class LoopMatrices:
    """Everything the compiled loop needs for one run (flown plant, controller, observer, actuators).

    Attributes
    ----------
    x0 : (n_tot,) initial [x; c; xh; rotor thrusts]
    p : (9,) flown plant (:func:`poledrone.model.plant.plant_vector`)
    ustar : (4,) hover feed-forward of the design plant
    Ac, Bc, Ec, Cc, Dc : controller from e (16,) to du (4,): dc/dt = Ac c + Bc e + Ec du,
        du = Cc c + Dc e (the input filters driven by the command, ``Design.controller_parts``);
        with a sample time Ac, Bc are the discrete maps c+ = Ac c + Bc e of the whole controller
        (``Design.controller_ss`` discretized) and Ec is zero
    Ao, Bo : (4, 4) observer, ``A_p + H C_p`` and ``[B_p, -H]`` (discrete maps with a sample time);
        zeros without an observer
    sample_every : controller sample time in steps of dt (0: continuous)
    delay_steps : latency in steps of dt
    actuator : layout.ACT_IDEAL or ACT_ROTORS; mix, unmix (4, 4); f_min, f_max N; tau s; n_lag 0 or 4
    force : (rows, 3) N disturbance force (:func:`poledrone.sim.disturbances.force_schedule`)
    pushes : (n, 5) impulse table
    """

    x0: np.ndarray
    p: np.ndarray
    ustar: np.ndarray
    Ac: np.ndarray
    Bc: np.ndarray
    Ec: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    Ao: np.ndarray
    Bo: np.ndarray
    use_obs: bool
    n_obs: int
    pole_lim2: float          # m^2
    noise: NoiseSchedule
    lo: np.ndarray            # (16,)
    hi: np.ndarray            # (16,)
    sample_every: int = 0
    delay_steps: int = 0
    actuator: int = ACT_IDEAL
    mix: np.ndarray = field(default_factory=lambda: np.eye(4))
    unmix: np.ndarray = field(default_factory=lambda: np.eye(4))
    f_min: float = -np.inf
    f_max: float = np.inf
    tau: float = 0.0
    n_lag: int = 0
    force: np.ndarray = field(default_factory=lambda: np.zeros((1, 3)))
    pushes: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))

    @property
    def n_ctrl(self) -> int:
        return self.Ac.shape[0]

    @cached_property
    def one_lane(self) -> dict:
        """This loop as the kernel's arguments for a batch of one (:func:`lanes`) and its schedule of
        one evaluation (``sz``), built once."""
        return dict(lanes([self]), sz=schedule(self, nsub=1, nsteps=0))


def loop_matrices(config: ExperimentConfig, design: Design) -> LoopMatrices:
    """Assemble the closed loop of ``config`` around ``design``."""
    sim, ctrl = config.simulation, config.controller
    if ctrl.sample_time is None:
        Ac, Bc, Ec, Cc, Dc = design.controller_parts()
    else:  # sampled and held as a whole: the folded controller, discretized below
        Ac, Bc, Cc, Dc = design.controller_ss()
        Ec = np.zeros((Ac.shape[0], N_U))
    nc = Ac.shape[0]
    obs = design.observer
    n_obs = N_OBS if obs is not None else 0
    Ao = np.zeros((N_OBS, N_OBS))
    Bo = np.zeros((N_OBS, N_OBS))
    if obs is not None:
        Ao = obs.A_p + obs.H @ obs.C_p
        Bo = np.hstack([obs.B_p, -obs.H])
    sample_every = 0
    if ctrl.sample_time is not None:
        sample_every = whole_steps(ctrl.sample_time, sim.dt)
        Ts = sample_every * sim.dt
        Ac, Bc = zoh(Ac, Bc, Ts)
        Ao, Bo = zoh(Ao, Bo, Ts)
    plant = config.plant.params()
    x_plant, _ = hover(plant)
    for name, value in sim.initial_state.items():
        x_plant[IDX[name]] = value
    xh0 = np.zeros(n_obs)
    if obs is not None:
        for k, name in enumerate(("a", "va", "b", "vb")):
            xh0[k] = config.observer.initial_estimate.get(name, 0.0)
    _, ustar = hover(config.model_plant.params())
    lo = np.full(N_STATES, -np.inf)
    hi = np.full(N_STATES, np.inf)
    for name, (a, b) in sim.bounds.items():
        lo[IDX[name]], hi[IDX[name]] = a, b
    rotors = {}
    f0 = np.zeros(0)
    act = config.actuators
    if isinstance(act, RotorActuators):
        mix = mixer(act.layout, arm_length=act.arm_length, yaw_moment_coefficient=act.yaw_moment_coefficient)
        unmix = np.linalg.inv(mix)
        n_lag = N_ROTORS if act.time_constant > 0 else 0
        f0 = np.clip(unmix @ ustar, act.min_rotor_thrust, act.max_rotor_thrust)[:n_lag]
        rotors = dict(actuator=ACT_ROTORS, mix=mix, unmix=unmix, f_min=act.min_rotor_thrust,
                      f_max=act.max_rotor_thrust, tau=act.time_constant, n_lag=n_lag)
    elif isinstance(act, IdealActuators) and act.time_constant > 0:
        # a lag on (T, tau) is the rotor stage with an identity mixer and no bounds
        f0 = ustar.copy()
        rotors = dict(actuator=ACT_ROTORS, mix=np.eye(N_ROTORS), unmix=np.eye(N_ROTORS), f_min=-np.inf,
                      f_max=np.inf, tau=act.time_constant, n_lag=N_ROTORS)
    rng = np.random.default_rng(config.noise.seed)
    noise = noise_schedule(config.noise, duration=sim.duration, dt=sim.dt, rng=rng)
    L = config.plant.pole_length
    return LoopMatrices(
        x0=np.concatenate([x_plant, np.zeros(nc), xh0, f0]), p=plant_vector(plant), ustar=ustar,
        Ac=Ac, Bc=Bc, Ec=Ec, Cc=Cc, Dc=Dc, Ao=Ao, Bo=Bo,
        use_obs=ctrl.feedback == "observer", n_obs=n_obs,
        pole_lim2=(L * math.sin(math.radians(sim.pole_limit_deg))) ** 2,
        noise=noise, lo=lo, hi=hi, sample_every=sample_every, delay_steps=whole_steps(ctrl.delay, sim.dt),
        force=force_schedule(config.disturbances, n_steps=sim.n_steps, dt=sim.dt, rng=rng),
        pushes=push_table(config.disturbances, dt=sim.dt), **rotors,
    )


def schedule(m: LoopMatrices, *, nsub: int, nsteps: int) -> kernel.Schedule:
    """The batch-wide integers of the kernel for this loop."""
    return kernel.Schedule(nsub=nsub, nsteps=nsteps, sample_every=m.sample_every,
                           delay_stages=m.delay_steps * nsub * STAGES, n_ctrl=m.n_ctrl, n_obs=m.n_obs,
                           n_lag=m.n_lag, actuator=m.actuator)


def _linear(mats: list[LoopMatrices]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The controller and observer of every lane as one sparse map (the batch's union of nonzeros).

    G (rows [dc; du; dxh], columns [c; e; xh; y_obs] and then [dc; du; dxh] itself) stacks
    Ac, Bc, Ec / Cc, Dc / Ao, Bo.  Its rows are evaluated du first, so the filters' rows read
    the command they are driven by (Ec: columns of du).  Returns cols, vals (nnz, nb) — or
    (nnz, 1) when every lane has the same G — row_start (over the rows in evaluation order) and
    row_out (the row of G, i.e. of the output z, each evaluated row writes).
    """
    m0 = mats[0]
    nc, no = m0.n_ctrl, m0.n_obs
    nv, nz = nc + N_STATES + 2 * no, nc + N_U + no
    G = np.zeros((nz, nv + nz, len(mats)))
    for b, m in enumerate(mats):
        G[:nc, :nc, b], G[:nc, nc:nc + N_STATES, b], G[:nc, nv + nc:nv + nc + N_U, b] = m.Ac, m.Bc, m.Ec
        G[nc:nc + N_U, :nc, b], G[nc:nc + N_U, nc:nc + N_STATES, b] = m.Cc, m.Dc
        if no:
            G[nc + N_U:, nc + N_STATES:nc + N_STATES + no, b] = m.Ao
            G[nc + N_U:, nc + N_STATES + no:nv, b] = m.Bo
    row_out = np.concatenate([np.arange(nc, nc + N_U), np.arange(nc), np.arange(nc + N_U, nz)]).astype(np.int64)
    G = G[row_out]  # du first: the only rows that read z (Ec) read du, computed by then
    rows, cols = np.nonzero(np.any(G != 0.0, axis=2))  # row-major: each row's columns ascending
    start = np.searchsorted(rows, np.arange(G.shape[0] + 1)).astype(np.int64)  # row i: start[i]:start[i + 1]
    vals = G[rows, cols, :]
    if np.array_equal(vals, np.repeat(vals[:, :1], vals.shape[1], axis=1)):  # one design for every lane
        vals = vals[:, :1]
    return cols.astype(np.int64), np.ascontiguousarray(vals), start, row_out


def lanes(mats: list[LoopMatrices]) -> dict:
    """The kernel's arguments for a batch: every array with the run (lane) as its last axis."""
    last = lambda name, dtype=float: np.ascontiguousarray(np.stack([getattr(m, name) for m in mats], axis=-1),
                                                          dtype=dtype)
    m0 = mats[0]
    cols, vals, start, row_out = _linear(mats)
    return dict(
        X=last("x0"), P=last("p"),
        C=kernel.Controller(ustar=last("ustar"), cols=cols, vals=vals, row_start=start, row_out=row_out,
                            observer_feedback=last("use_obs", bool)),
        A=kernel.Actuators(mix=last("mix"), unmix=last("unmix"), f_min=last("f_min"), f_max=last("f_max"),
                           tau=last("tau")),
        force=last("force"),
        pushes=(np.ascontiguousarray(np.stack([m.pushes for m in mats]), dtype=float) if m0.pushes.size else None),
        N=kernel.Noise(values=np.ascontiguousarray(np.stack([m.noise.values for m in mats], axis=-1), dtype=float),
                       channels=np.ascontiguousarray(m0.noise.channels, dtype=np.int64),
                       sample_times=np.ascontiguousarray(m0.noise.sample_times, float)),
        L=kernel.Limits(pole_lim2=last("pole_lim2"), lo=last("lo"), hi=last("hi")),
    )


def _repeated(a: dict, k: int) -> dict:
    """A batch's kernel arguments (:func:`lanes`) with each lane repeated k times (lane b becomes lanes
    b k .. b k + k - 1): plant, controller, actuators, limits and a push table with no push (the
    run's type of table, so both use one compiled integrator); the caller supplies the states, noise
    and force."""
    rep = lambda x: np.ascontiguousarray(np.repeat(x, k, axis=-1))
    C = a["C"]
    vals = C.vals if C.vals.shape[1] == 1 else rep(C.vals)  # one column: every lane flies the same design
    pushes = None if a["pushes"] is None else np.zeros((k * a["P"].shape[1], 0, a["pushes"].shape[2]))
    return dict(P=rep(a["P"]), C=C._replace(ustar=rep(C.ustar), vals=vals, observer_feedback=rep(C.observer_feedback)),
                A=kernel.Actuators(*(rep(x) for x in a["A"])), L=kernel.Limits(*(rep(x) for x in a["L"])),
                pushes=pushes)


def closed_loop_derivative(m: LoopMatrices, X: np.ndarray, *, ref: np.ndarray, noise16: np.ndarray,
                           force: np.ndarray | None = None) -> np.ndarray:
    """dX/dt of the closed loop at one instant (for reference solvers and linearization).

    With a sample time the command is the held du = 0 and the controller's states do not move
    (the continuous part: plant and rotor lag); with a delay the actuators get du = 0 (the
    command in flight, frozen): the instantaneous dynamics RK4 integrates.

    Parameters
    ----------
    X : (n_tot,) — [x (16); controller states; observer estimates; rotor thrusts]
    ref : (3,) — position reference, m
    noise16 : (16,) — measurement noise on each state
    force : (3,) — disturbance force, N (default: the loop's force at t = 0)
    """
    f = m.force[0] if force is None else force
    a = m.one_lane
    out = np.empty((X.size, 1))
    kernel.derivative(np.ascontiguousarray(X, dtype=float).reshape(-1, 1), np.ascontiguousarray(ref, dtype=float).reshape(1, 3),
                      np.ascontiguousarray(f, dtype=float).reshape(1, 3, 1), a["P"], a["C"], a["A"], a["sz"],
                      np.ascontiguousarray(noise16, dtype=float).reshape(-1, 1), work(sz=a["sz"], n_tot=X.size, nb=1), out)
    return out[:, 0]


def slopes(m: LoopMatrices, X: np.ndarray, *, noise16: np.ndarray, force: np.ndarray) -> np.ndarray:
    """dX/dt at every column of X (n_tot, k), reference zero, through the integrator itself.

    The kernel's integration of zero steps evaluates its last (here: first) row, so the run
    path compiles one entry point.  The same instantaneous dynamics as
    :func:`closed_loop_derivative`: a sampled controller's command frozen at du = 0 (the
    schedule's sample_every = -1), the command in flight of a delay du = 0.
    """
    k = X.shape[1]
    return _slopes(m, _repeated(m.one_lane, k), X, noise16=noise16,
                   force=np.repeat(np.asarray(force, float)[:, None], k, axis=1))


def _slopes(m: LoopMatrices, a: dict, X: np.ndarray, *, noise16: np.ndarray, force: np.ndarray,
            traces: bool = True) -> np.ndarray:
    """:func:`slopes` for lanes ``a`` (k of them, loops of ``m``'s structure): force (3, k) N per lane;
    ``traces``: through the integrator that logs (a run's) or the one that does not (a sweep's that
    keeps no traces), so a process compiles only the one it flies (the slopes are the same)."""
    n, k = X.shape
    a = dict(a, X=np.array(X, dtype=float, order="C"),  # integrated in place (zero steps: unchanged)
             force=np.ascontiguousarray(np.asarray(force, float)[None, :, :]),
             N=kernel.Noise(values=np.ascontiguousarray(np.repeat(np.asarray(noise16, float)[None, :, None], k, axis=2)),
                            channels=np.arange(N_STATES, dtype=np.int64), sample_times=np.ones(N_STATES)))
    sz = schedule(m, nsub=1, nsteps=0)._replace(sample_every=-1 if m.sample_every > 0 else 0)
    out = np.empty((n, k))
    kernel.integrate(ref=np.zeros((1, 3)), dt=1.0, sz=sz, w=work(sz=sz, n_tot=n, nb=k),
                     T=batch_tally(window_rows=[0] * k, par=[np.zeros(N_PAR)] * k, kind=KIND_OTHER),
                     states=np.empty((k, 1, n)) if traces else None, signals=np.zeros((k, 1, N_SIG)) if traces else None,
                     status=np.zeros(k, np.int64),
                     n_valid=np.zeros(k, np.int64), outside=np.zeros(k, np.int64), slope=out, **a)
    return out


def fastest_mode(m: LoopMatrices, *, traces: bool = True) -> float:
    """|lambda|max of the loop RK4 integrates (as :func:`closed_loop_derivative` defines it), linearized
    by central differences at the initial state, reference and noise zero (``traces``: see :func:`fastest_modes`).

    Returns inf when the linearization is not finite (the caller refuses such a loop).
    """
    return fastest_modes([m], traces=traces)[0]


def fastest_modes(mats: list[LoopMatrices], *, traces: bool = True) -> list[float]:
    """:func:`fastest_mode` (rad/s, inf when not finite) of each of one or more loops, all linearized
    in one integration of zero steps (2 n_tot lanes per loop) and their eigenvalues in one stacked
    call; the loops share their structure (:func:`lanes` takes them as one batch).  Each value is
    the one the loop alone gives, bit for bit (a lane's arithmetic does not depend on the others').
    ``traces=False`` linearizes through the integrator without logs (the same values; a sweep that
    keeps no traces then compiles only that integrator)."""
    n = mats[0].x0.size
    k = 2 * n
    X = np.empty((n, k * len(mats)))
    steps = []
    for j, m in enumerate(mats):
        X0 = m.x0
        dx = 1e-6 * np.maximum(1.0, np.abs(X0))
        cols = X[:, j * k:(j + 1) * k]
        cols[:] = X0[:, None]
        cols[np.arange(n), np.arange(n)] += dx       # columns 0..n-1: X0 + dx_k e_k
        cols[np.arange(n), n + np.arange(n)] -= dx   # columns n..2n-1: X0 - dx_k e_k
        steps.append(dx)
    force = np.repeat(np.stack([m.force[0] for m in mats], axis=1), k, axis=1)
    f = _slopes(mats[0], _repeated(mats[0].one_lane if len(mats) == 1 else lanes(mats), k), X,
                noise16=np.zeros(N_STATES), force=force, traces=traces)
    J = np.stack([(f[:, j * k:j * k + n] - f[:, j * k + n:(j + 1) * k]) / (2 * dx) for j, dx in enumerate(steps)])
    lam_max = np.full(len(mats), np.inf)
    finite = np.flatnonzero(np.all(np.isfinite(J), axis=(1, 2)))
    if finite.size:
        lams = np.linalg.eigvals(J[finite])
        ok = np.all(np.isfinite(lams), axis=1)
        lam_max[finite[ok]] = np.max(np.abs(lams[ok]), axis=1)
    return [float(v) for v in lam_max]


def substeps_for(lam_max: float, dt: float) -> int:
    """Smallest number of RK4 substeps per dt with |lambda| h <= STABILITY_LIMIT.

    Raises
    ------
    SimulationError : the fastest mode is not finite (stability cannot be established)
    """
    if not math.isfinite(lam_max):
        raise SimulationError("the closed loop's linearization at the initial state is not finite: "
                              "RK4's stability cannot be established, so the run is refused")
    return max(1, math.ceil(lam_max * dt / STABILITY_LIMIT))


__all__ = ["LoopMatrices", "MAX_SUBSTEPS", "STABILITY_LIMIT", "SimulationError",
           "closed_loop_derivative", "fastest_mode", "fastest_modes", "lanes", "loop_matrices", "schedule", "slopes", "substeps_for", "zoh"]
