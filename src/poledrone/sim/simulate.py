"""Nonlinear closed-loop simulation: fixed-step RK4, compiled with numba, batched.

The loop is the thesis's Simulink scheme (docs/model.md): an error system on the positions,
``e = y - x_ref`` (y the measured state, velocity references zero), the controller
``dc/dt = Ac c + Bc e``, ``du = Cc c + Dc e`` (state filters driven by e, input filters by
du), ``u = u* + du`` with the design plant's hover thrust, and the nonlinear model of the
flown plant.  With an observer, ``dxh/dt = A_p xh + B_p [roll, pitch] + H (C_p xh - [a, b])``
always runs on the measurements (true state + noise).  ``controller.feedback: state`` gives
the controller the true state (the thesis's set-up: noise reaches only the observer);
``controller.feedback: observer`` gives it the measured drone states and the observer's
a, va, b, vb.

Before integrating, the fastest eigenvalue of the linearized closed loop is compared with
RK4's stability limit; if ``|lambda| dt`` exceeds :data:`STABILITY_LIMIT` the run sub-steps
(and says so), so an integrator blow-up is never mistaken for a dropped pole.

Many runs that share their shapes integrate in one compiled call (:func:`simulate_batch`);
a single run is a batch of one, so both paths give identical numbers.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numba
import numpy as np

from ..config.schema import ExperimentConfig
from ..control.design import Design
from .noise import NoiseSchedule, noise_schedule
from ..model.names import IDX, N_STATES, STATE_NAMES
from ..model.plant import hover, plant_vector, rhs
from .references import reference_positions

STABILITY_LIMIT = 2.5  # |lambda| h kept below this (RK4's region reaches 2.6 in every left-half direction)
MAX_SUBSTEPS = 1000     # a loop stiffer than this per dt is refused, not integrated


class SimulationError(Exception):
    """A valid config whose closed loop cannot be integrated (exit code 1)."""
STATUS = ("completed", "pole_dropped", "diverged", "out_of_bounds")
ESTIMATE_NAMES = ("a_hat", "va_hat", "b_hat", "vb_hat")
_POLE = np.array([IDX["a"], IDX["va"], IDX["b"], IDX["vb"]])

# error_model="numpy": a division by zero in a blown-up state gives inf/nan (then "diverged"), not an exception
_rhs = numba.njit(cache=True, error_model="numpy")(rhs)


@numba.njit(cache=True, error_model="numpy")
def _deriv(X, ref, noise, p, ustar, Ac, Bc, Cc, Dc, Ao, Bo, use_obs, nc, no, out, y, e, u, yo):
    for i in range(16):
        y[i] = X[i] + noise[i]
        e[i] = X[i]
    if use_obs:  # measured drone states, estimated pole states
        for i in range(12):
            e[i] = y[i]
        for k in range(4):
            e[12 + k] = X[16 + nc + k]
    e[0] -= ref[0]
    e[2] -= ref[1]
    e[4] -= ref[2]
    for r in range(4):
        acc = 0.0
        for j in range(nc):
            acc += Cc[r, j] * X[16 + j]
        for j in range(16):
            acc += Dc[r, j] * e[j]
        u[r] = ustar[r] + acc
    _rhs(X, u, p, out)
    for i in range(nc):
        acc = 0.0
        for j in range(nc):
            acc += Ac[i, j] * X[16 + j]
        for j in range(16):
            acc += Bc[i, j] * e[j]
        out[16 + i] = acc
    if no:
        yo[0] = y[6]
        yo[1] = y[7]
        yo[2] = y[12]
        yo[3] = y[14]
        for i in range(4):
            acc = 0.0
            for j in range(4):
                acc += Ao[i, j] * X[16 + nc + j] + Bo[i, j] * yo[j]
            out[16 + nc + i] = acc


@numba.njit(cache=True)
def _noise_at(t, vals, ch, ts, out):
    for i in range(16):
        out[i] = 0.0
    for k in range(ch.shape[0]):
        j = int(t / ts[k] + 1e-9)
        if j >= vals.shape[0]:
            j = vals.shape[0] - 1
        out[ch[k]] = vals[j, k]


@numba.njit(cache=True, error_model="numpy")
def _integrate(X0, P, USTAR, AC, BC, CC, DC, AO, BO, USE_OBS, no, ref, NOISE, ch, ts,
               dt, nsub, nsteps, pole_lim2, LO, HI, log, status, n_valid):
    nb, nt = X0.shape
    nc = AC.shape[1]
    h = dt / nsub
    for b in range(nb):
        X = X0[b].copy()
        k1 = np.empty(nt); k2 = np.empty(nt); k3 = np.empty(nt); k4 = np.empty(nt)
        tmp = np.empty(nt)
        y = np.empty(16); e = np.empty(16); u = np.empty(4); yo = np.empty(4); nz = np.empty(16)
        log[b, 0] = X
        status[b] = 0
        n_valid[b] = nsteps + 1
        for step in range(nsteps):
            for sub in range(nsub):
                g = step * nsub + sub
                t = g * h
                _noise_at(t, NOISE[b], ch, ts, nz)  # held over the whole step (zero-order hold)
                _deriv(X, ref[2 * g], nz, P[b], USTAR[b], AC[b], BC[b], CC[b], DC[b], AO[b], BO[b],
                       USE_OBS[b], nc, no, k1, y, e, u, yo)
                for i in range(nt):
                    tmp[i] = X[i] + 0.5 * h * k1[i]
                _deriv(tmp, ref[2 * g + 1], nz, P[b], USTAR[b], AC[b], BC[b], CC[b], DC[b], AO[b], BO[b],
                       USE_OBS[b], nc, no, k2, y, e, u, yo)
                for i in range(nt):
                    tmp[i] = X[i] + 0.5 * h * k2[i]
                _deriv(tmp, ref[2 * g + 1], nz, P[b], USTAR[b], AC[b], BC[b], CC[b], DC[b], AO[b], BO[b],
                       USE_OBS[b], nc, no, k3, y, e, u, yo)
                for i in range(nt):
                    tmp[i] = X[i] + h * k3[i]
                _deriv(tmp, ref[2 * g + 2], nz, P[b], USTAR[b], AC[b], BC[b], CC[b], DC[b], AO[b], BO[b],
                       USE_OBS[b], nc, no, k4, y, e, u, yo)
                for i in range(nt):
                    X[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            finite = True
            for i in range(nt):
                if not np.isfinite(X[i]):
                    finite = False
            if not finite:
                status[b] = 2
                n_valid[b] = step + 1
                break
            log[b, step + 1] = X
            if X[12] * X[12] + X[14] * X[14] >= pole_lim2[b]:
                status[b] = 1
                n_valid[b] = step + 2
                break
            out = False
            for i in range(16):
                if X[i] < LO[b, i] or X[i] > HI[b, i]:
                    out = True
            if out:
                status[b] = 3
                n_valid[b] = step + 2
                break


@dataclass(frozen=True)
class LoopMatrices:
    """Everything the compiled loop needs for one run (flown plant, controller, observer)."""

    x0: np.ndarray            # (n_tot,) initial [x; c; xh]
    p: np.ndarray             # (6,) flown plant
    ustar: np.ndarray         # (4,) hover feed-forward of the design plant
    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    Ao: np.ndarray            # (4, 4) A_p + H C_p, zeros without observer
    Bo: np.ndarray            # (4, 4) [B_p, -H]
    use_obs: bool
    n_obs: int
    pole_lim2: float          # m^2
    noise: NoiseSchedule
    lo: np.ndarray            # (16,)
    hi: np.ndarray            # (16,)


def loop_matrices(config: ExperimentConfig, design: Design) -> LoopMatrices:
    """Assemble the closed loop of ``config`` around ``design``."""
    sim = config.simulation
    Ac, Bc, Cc, Dc = design.controller_ss()
    nc = Ac.shape[0]
    obs = design.observer
    n_obs = 4 if obs is not None else 0
    Ao = np.zeros((4, 4))
    Bo = np.zeros((4, 4))
    if obs is not None:
        Ao = obs.A_p + obs.H @ obs.C_p
        Bo = np.hstack([obs.B_p, -obs.H])
    x_plant, _ = hover(config.plant.params())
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
    L = config.plant.pole_length
    return LoopMatrices(
        x0=np.concatenate([x_plant, np.zeros(nc), xh0]), p=plant_vector(config.plant.params()), ustar=ustar,
        Ac=Ac, Bc=Bc, Cc=Cc, Dc=Dc, Ao=Ao, Bo=Bo,
        use_obs=config.controller.feedback == "observer", n_obs=n_obs,
        pole_lim2=(L * math.sin(math.radians(sim.pole_limit_deg))) ** 2,
        noise=noise_schedule(config.noise, duration=sim.duration, dt=sim.dt), lo=lo, hi=hi,
    )


def closed_loop_derivative(m: LoopMatrices, X: np.ndarray, *, ref: np.ndarray, noise16: np.ndarray) -> np.ndarray:
    """dX/dt of the closed loop at one instant (for reference solvers and linearization).

    Parameters
    ----------
    X : (n_tot,) — [x (16); controller states; observer estimates]
    ref : (3,) — position reference, m
    noise16 : (16,) — measurement noise on each state
    """
    n_tot = X.size
    out = np.empty(n_tot)
    w = [np.empty(16), np.empty(16), np.empty(4), np.empty(4)]
    _deriv(np.ascontiguousarray(X, float), np.asarray(ref, float), np.asarray(noise16, float), m.p, m.ustar,
           m.Ac, m.Bc, m.Cc, m.Dc, m.Ao, m.Bo, m.use_obs, m.Ac.shape[0], m.n_obs, out, *w)
    return out


def fastest_mode(m: LoopMatrices) -> float:
    """|lambda|max of the closed loop linearized (central differences) at the initial state."""
    X0 = m.x0.copy()
    n = X0.size
    J = np.empty((n, n))
    z3, z16 = np.zeros(3), np.zeros(16)
    for k in range(n):
        dx = 1e-6 * max(1.0, abs(X0[k]))
        xp, xm = X0.copy(), X0.copy()
        xp[k] += dx
        xm[k] -= dx
        J[:, k] = (closed_loop_derivative(m, xp, ref=z3, noise16=z16)
                   - closed_loop_derivative(m, xm, ref=z3, noise16=z16)) / (2 * dx)
    if not np.all(np.isfinite(J)):
        return float("inf")
    return float(np.max(np.abs(np.linalg.eigvals(J))))


def substeps_for(lam_max: float, dt: float) -> int:
    """Smallest number of RK4 substeps per dt with |lambda| h <= STABILITY_LIMIT."""
    if not math.isfinite(lam_max):
        return 1
    return max(1, math.ceil(lam_max * dt / STABILITY_LIMIT))


@dataclass(frozen=True)
class SimResult:
    """One run's traces, time first.

    Attributes
    ----------
    time : (N,) s
    states : (N, 16) — m, m/s, rad, rad/s (names ``state_names``)
    inputs : (N, 4) — thrust N (positive up), torques N m
    du : (N, 4) — deviation from the hover feed-forward
    reference : (N, 3) — x_ref, y_ref, z_ref, m
    measurements : (N, 16) — measured state (true + noise)
    estimates : (N, 4) or None — a_hat, va_hat, b_hat, vb_hat (m, m/s)
    filter_states : (N, n_c) — controller states, names ``filter_names``
    status : 'completed' | 'pole_dropped' | 'diverged' | 'out_of_bounds'
    end_time : s, the instant the run stopped
    message : why it stopped, and how it was integrated
    substeps : RK4 substeps per dt; step : RK4 step, s
    fastest_mode : |lambda| max of the linearized closed loop, rad/s
    """

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    du: np.ndarray
    reference: np.ndarray
    measurements: np.ndarray
    estimates: np.ndarray | None
    filter_states: np.ndarray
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


def _group_key(config: ExperimentConfig, m: LoopMatrices) -> tuple:
    return (m.x0.size, m.Ac.shape[0], m.n_obs, m.noise.channels.tobytes(), m.noise.sample_times.tobytes(),
            m.noise.values.shape, config.reference.model_dump_json(), config.simulation.dt,
            config.simulation.duration)


@dataclass(frozen=True)
class PreparedRun:
    """A run ready to integrate: its closed loop, fastest mode (rad/s) and RK4 substeps per dt."""

    config: ExperimentConfig
    design: Design
    loop: LoopMatrices
    fastest_mode: float
    substeps: int

    @property
    def batch_key(self) -> tuple:
        """Runs with equal keys integrate together, each exactly as it would alone."""
        return (_group_key(self.config, self.loop), self.substeps)


def prepare(config: ExperimentConfig, design: Design) -> PreparedRun:
    """Assemble the loop and choose the RK4 substeps (checked against :data:`MAX_SUBSTEPS`)."""
    loop = loop_matrices(config, design)
    lam = fastest_mode(loop)
    return PreparedRun(config=config, design=design, loop=loop, fastest_mode=lam,
                       substeps=substeps_for(lam, config.simulation.dt))


def simulate_prepared(runs: list[PreparedRun], *, substeps: int | None = None) -> list[SimResult]:
    """Integrate prepared runs that share shapes, reference, dt and duration in one compiled RK4 call.

    Parameters
    ----------
    runs : all must share ``_group_key`` (their ``batch_key`` up to the substeps)
    substeps : force a number of substeps (default: the largest any member needs)

    Raises
    ------
    SimulationError : the loop needs more than :data:`MAX_SUBSTEPS` substeps per dt
    """
    t0 = _time.perf_counter()
    config0 = runs[0].config
    mats = [r.loop for r in runs]
    if len({_group_key(r.config, r.loop) for r in runs}) != 1:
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
    stack = lambda name: np.ascontiguousarray(np.stack([getattr(m, name) for m in mats]), dtype=float)
    log = np.full((nb, nsteps + 1, n_tot), np.nan)
    status = np.zeros(nb, np.int64)
    n_valid = np.zeros(nb, np.int64)
    m0 = mats[0]
    _integrate(stack("x0"), stack("p"), stack("ustar"), stack("Ac"), stack("Bc"), stack("Cc"), stack("Dc"),
               stack("Ao"), stack("Bo"), np.array([m.use_obs for m in mats]), m0.n_obs, ref,
               np.ascontiguousarray(np.stack([m.noise.values for m in mats])), m0.noise.channels,
               np.ascontiguousarray(m0.noise.sample_times, float), dt, nsub, nsteps,
               np.array([m.pole_lim2 for m in mats]), stack("lo"), stack("hi"), log, status, n_valid)
    wall = (_time.perf_counter() - t0) / nb
    return [
        _result(r.config, r.design, r.loop, log[b, : n_valid[b]], int(status[b]), r.fastest_mode, nsub, h, wall,
                unstable_step=nsub < r.substeps)
        for b, r in enumerate(runs)
    ]


def simulate_batch(items: list[tuple[ExperimentConfig, Design]], *, substeps: int | None = None) -> list[SimResult]:
    """Simulate (config, design) pairs that share shapes, reference, dt and duration in one call."""
    return simulate_prepared([prepare(c, d) for c, d in items], substeps=substeps)


def _result(config, design, m: LoopMatrices, X, code, lam, nsub, h, wall, *, unstable_step: bool) -> SimResult:
    sim = config.simulation
    n = X.shape[0]
    t = np.arange(n) * sim.dt
    nc = m.Ac.shape[0]
    x, c = X[:, :N_STATES], X[:, N_STATES:N_STATES + nc]
    xh = X[:, N_STATES + nc:] if m.n_obs else None
    r = reference_positions(config.reference, t)
    y = x + m.noise.at(t)
    e = x.copy()
    if m.use_obs:
        e = y.copy()
        e[:, _POLE] = xh
    e[:, [IDX["x"], IDX["y"], IDX["z"]]] -= r
    du = c @ m.Cc.T + e @ m.Dc.T
    # the non-finite state is not logged: the blow-up happened one step after the last sample
    end = n * sim.dt if code == 2 else (float(t[-1]) if n else 0.0)
    if code != 0 and unstable_step:
        code = 2  # the step was unstable for this loop: whatever tripped, the integrator diverged
    status = STATUS[code]
    notes = []
    if code == 0:
        notes.append(f"completed {sim.duration:g} s")
    elif code == 1:
        notes.append(f"pole dropped past {sim.pole_limit_deg:g} deg at t = {end:.3f} s")
    elif code == 2 and unstable_step:
        notes.append(f"the RK4 step {h:.3g} s is unstable for the fastest closed-loop mode "
                     f"(|lambda| h = {lam * h:.3g} > {STABILITY_LIMIT}): the integrator diverged at t = {end:.3f} s; "
                     "this is not a physical failure")
    elif code == 2:
        notes.append(f"a state became non-finite at t = {end:.3f} s (RK4 step {h:.3g} s was stable for the linearized loop)")
    else:
        bad = [s for i, s in enumerate(STATE_NAMES) if x[-1, i] < m.lo[i] or x[-1, i] > m.hi[i]]
        notes.append(f"left simulation.bounds ({', '.join(bad)}) at t = {end:.3f} s")
    if nsub > 1 and not unstable_step:
        notes.append(f"dt = {sim.dt:g} s is unstable for the fastest closed-loop mode (|lambda| = {lam:.4g} rad/s): "
                     f"integrated with {nsub} RK4 substeps of {h:.3g} s")
    noisy = tuple(STATE_NAMES[i] for i in m.noise.channels)
    return SimResult(time=t, states=x, inputs=du + m.ustar, du=du, reference=r, measurements=y, estimates=xh,
                     filter_states=c, filter_names=design.controller_states, status=status, end_time=end,
                     message="; ".join(notes), substeps=nsub, step=h, fastest_mode=lam, noisy_channels=noisy,
                     wall_time=wall)


def simulate(config: ExperimentConfig, design: Design) -> SimResult:
    """Simulate one run (a batch of one)."""
    return simulate_batch([(config, design)])[0]
