"""The compiled closed loop: one function per block of the diagram, and the RK4 integrator.

    reference -> sensors (+ noise) -> controller (continuous, or sampled and held)
              -> latency (a buffer of past commands) -> actuators (ideal, or rotors:
                 mixer, saturation, first-order lag) -> plant (+ disturbance force)

Every function here is compiled by numba (``cache=True``, ``error_model="numpy"``: a blown-up
state gives inf/nan and then the status ``DIVERGED``, never an exception).  Arguments travel in
named tuples (:class:`Controller`, :class:`Actuators`, ...) whose fields are arrays stacked
over a batch of runs; :func:`integrate` hands each member its own slice.  Indices come from
:mod:`poledrone.sim.layout`.

Timing.  Each logged step of ``dt`` is ``nsub`` RK4 substeps.  Measurement noise and the
disturbance force are held over a step.  With a sample time the controller runs at step
boundaries every ``sample_every`` steps (exact discrete filters, :mod:`poledrone.sim.loop`)
and its command is held.  The latency buffer stores the command of every RK4 evaluation
(``STAGES`` per substep); evaluation ``s`` applies the command of evaluation
``s - delay_stages`` (du = 0, the hover feed-forward, before the first one arrives), so a
delay of whole steps is exact: the delayed trace is the command trace shifted.
"""

from __future__ import annotations

from collections import namedtuple

import numba
import numpy as np

from ..model.pole import impulse_jump, rhs_coupled
from .layout import (
    ACT_IDEAL, COMPLETED, DIVERGED, IMPULSE_ROWS, N_OBS, N_PLANT, N_ROTORS, N_SIG, N_U, OBS_INPUTS,
    OUT_OF_BOUNDS, P_A, P_B, POLE_DROPPED, PUSH_J, PUSH_STEP, PUSH_TO_POLE, REF_ROWS, SIG_CMD,
    SIG_DELAYED, SIG_FORCE, SIG_ROTOR, SIG_ROTOR_CMD, SIG_U, STAGES, W_C_NEXT, W_CMD, W_DELAYED, W_E,
    W_F, W_F_CMD, W_HELD, W_JUMP, W_NOISE, W_SIG, W_U, W_V, W_XH_NEXT, W_Y, W_YO,
)

JIT = dict(cache=True, error_model="numpy")
STAGE = dict(JIT, inline="always")  # the blocks of one evaluation: inlined into it, no call overhead
plant_rhs = numba.njit(**JIT)(rhs_coupled)      # the model's plain scalar code, compiled here
_impulse_jump = numba.njit(**JIT)(impulse_jump)

Controller = namedtuple("Controller", "ustar A B C D observer_feedback")
"""ustar (4,) hover feed-forward; A (n_c, n_c), B (n_c, 16): dc/dt = A c + B e (continuous) or
c+ = A c + B e (sampled); C (4, n_c), D (4, 16): du = C c + D e; observer_feedback: bool."""
Observer = namedtuple("Observer", "A B")
"""A (4, 4), B (4, 4): dxh/dt = A xh + B [roll, pitch, a, b]_measured (or the sampled map)."""
Actuators = namedtuple("Actuators", "mix unmix f_min f_max tau")
"""mix (4, 4) rotor thrusts -> (T, tau); unmix its inverse; bounds N; tau lag time constant, s."""
Disturbances = namedtuple("Disturbances", "force pushes")
"""force (rows, 3) N, row min(step, rows - 1) held over a step; pushes (n, 5) layout.PUSH_*."""
Noise = namedtuple("Noise", "values channels sample_times")
"""values (S, K) held samples; channels (K,) state indices; sample_times (K,) s."""
Limits = namedtuple("Limits", "pole_lim2 lo hi")
"""pole_lim2 m^2 (a^2 + b^2 at which the pole has dropped); lo, hi (16,) state bounds."""
Schedule = namedtuple("Schedule", "nsub nsteps sample_every delay_stages n_ctrl n_obs n_lag actuator")
"""Integers shared by a batch: substeps per dt, logged steps, steps per controller sample (0:
continuous), latency in RK4 evaluations, controller / observer / rotor-lag state counts,
actuator kind (layout.ACT_*)."""


@numba.njit(**JIT)
def work(n_ctrl):
    """The scratch vector of one run (layout.W_*), allocated once and reused by every evaluation."""
    return np.zeros(W_C_NEXT + n_ctrl)


# --------------------------------------------------------------------------- sensors
# Blocks take plain arrays and the one scratch vector ``w``: every array object handed to a block
# costs reference counting on each of the 4 evaluations per step, which is most of an evaluation.
@numba.njit(**STAGE)
def noise_at(t, values, channels, sample_times, w):
    """Held measurement noise on all 16 states at time t (s) into w[W_NOISE:]."""
    for i in range(N_PLANT):
        w[W_NOISE + i] = 0.0
    last = values.shape[0] - 1
    for k in range(channels.shape[0]):
        j = min(int(t / sample_times[k] + 1e-9), last)
        w[W_NOISE + channels[k]] = values[j, k]


@numba.njit(**STAGE)
def sense(X, w):
    """Measured plant state y = x + noise (w[W_Y:])."""
    for i in range(N_PLANT):
        w[W_Y + i] = X[i] + w[W_NOISE + i]


# --------------------------------------------------------------------------- controller
@numba.njit(**STAGE)
def error(X, ref, observer_feedback, n_ctrl, w):
    """The controller's input e (w[W_E:]): the true state (or the measured drone states and the
    estimated pole states) minus the position reference."""
    for i in range(N_PLANT):
        w[W_E + i] = X[i]
    if observer_feedback:
        for i in range(P_A):
            w[W_E + i] = w[W_Y + i]
        for k in range(N_OBS):
            w[W_E + P_A + k] = X[N_PLANT + n_ctrl + k]
    for k in range(3):
        w[W_E + REF_ROWS[k]] -= ref[k]


@numba.njit(**STAGE)
def control_output(X, C, D, n_ctrl, w, at):
    """du = C c + D e into w[at:at + 4]."""
    for r in range(N_U):
        acc = 0.0
        for j in range(n_ctrl):
            acc += C[r, j] * X[N_PLANT + j]
        for j in range(N_PLANT):
            acc += D[r, j] * w[W_E + j]
        w[at + r] = acc


@numba.njit(**STAGE)
def control_map(X, A, B, n_ctrl, w, out, at):
    """out[at:at + n_c] = A c + B e: the filters' derivative (continuous) or next sample (sampled)."""
    for i in range(n_ctrl):
        acc = 0.0
        for j in range(n_ctrl):
            acc += A[i, j] * X[N_PLANT + j]
        for j in range(N_PLANT):
            acc += B[i, j] * w[W_E + j]
        out[at + i] = acc


@numba.njit(**STAGE)
def observer_map(X, A, B, xh_at, w, out, at):
    """out[at:at + 4] = A xh + B [roll, pitch, a, b]_measured: the estimates' derivative or next sample."""
    for k in range(N_OBS):
        w[W_YO + k] = w[W_Y + OBS_INPUTS[k]]
    for i in range(N_OBS):
        acc = 0.0
        for j in range(N_OBS):
            acc += A[i, j] * X[xh_at + j] + B[i, j] * w[W_YO + j]
        out[at + i] = acc


@numba.njit(**JIT)
def sample_controller(X, ref, ctl: Controller, obs: Observer, sz: Schedule, w, update):
    """A sample instant of the digital controller: the new held command (w[W_HELD:]); with
    ``update`` the filter and observer states step to their next sample (written into X)."""
    nc = sz.n_ctrl
    sense(X, w)
    error(X, ref, ctl.observer_feedback, nc, w)
    control_output(X, ctl.C, ctl.D, nc, w, W_HELD)
    if not update:
        return
    at = N_PLANT + nc
    control_map(X, ctl.A, ctl.B, nc, w, w, W_C_NEXT)
    if sz.n_obs:
        observer_map(X, obs.A, obs.B, at, w, w, W_XH_NEXT)
    for i in range(nc):
        X[N_PLANT + i] = w[W_C_NEXT + i]
    for i in range(sz.n_obs):
        X[at + i] = w[W_XH_NEXT + i]


# --------------------------------------------------------------------------- latency
@numba.njit(**STAGE)
def delay(w, buf, stage, n):
    """w[W_DELAYED:] = the command of RK4 evaluation ``stage - n`` (zero before the first one), n > 0;
    then store this evaluation's command w[W_CMD:]."""
    slot = stage % n
    for r in range(N_U):
        w[W_DELAYED + r] = buf[slot, r] if stage >= n else 0.0
        buf[slot, r] = w[W_CMD + r]


# --------------------------------------------------------------------------- actuators
@numba.njit(**STAGE)
def rotors(X, ustar, act: Actuators, n_lag, w, src, out):
    """Thrust and torques the rotors deliver, w[W_U:], for the command u* + w[src:src + 4]: mixer
    inverse, saturation to [f_min, f_max], first-order lag (its derivative in out), mixer."""
    mix, unmix, f_min, f_max, tau = act.mix, act.unmix, act.f_min, act.f_max, act.tau
    for r in range(N_U):
        w[W_V + r] = ustar[r] + w[src + r]
    lag_at = X.shape[0] - n_lag
    for i in range(N_ROTORS):
        acc = 0.0
        for r in range(N_U):
            acc += unmix[i, r] * w[W_V + r]
        w[W_F_CMD + i] = acc
        sat = min(max(acc, f_min), f_max)
        if n_lag:
            out[lag_at + i] = (sat - X[lag_at + i]) / tau
            w[W_F + i] = X[lag_at + i]
        else:
            w[W_F + i] = sat
    for r in range(N_U):
        acc = 0.0
        for i in range(N_ROTORS):
            acc += mix[r, i] * w[W_F + i]
        w[W_U + r] = acc


# --------------------------------------------------------------------------- one evaluation
@numba.njit(**STAGE)
def evaluate(X, ref, force, stage, p, ctl: Controller, obs: Observer, act: Actuators, sz: Schedule,
             w, buf, out):
    """dX/dt of the closed loop at RK4 evaluation ``stage``; its signals land in w[W_SIG:].

    ``w[W_NOISE:]`` holds the measurement noise and, with a sample time, ``w[W_HELD:]`` the command.
    Inlined into the integrator's stage loop (one copy); :func:`derivative` is the callable one.
    """
    nc = sz.n_ctrl
    sampled = sz.sample_every > 0
    if sampled:
        for r in range(N_U):
            w[W_CMD + r] = w[W_HELD + r]
    else:
        sense(X, w)
        error(X, ref, ctl.observer_feedback, nc, w)
        control_output(X, ctl.C, ctl.D, nc, w, W_CMD)
    src = W_CMD
    if sz.delay_stages:  # latency
        delay(w, buf, stage, sz.delay_stages)
        src = W_DELAYED
    ustar = ctl.ustar
    if sz.actuator == ACT_IDEAL:  # actuators
        for r in range(N_U):
            w[W_U + r] = ustar[r] + w[src + r]
    else:
        rotors(X, ustar, act, sz.n_lag, w, src, out)
    plant_rhs(X, w[W_U:W_U + N_U], p, force, out)
    at = N_PLANT + nc
    if sampled:
        for i in range(nc + sz.n_obs):
            out[N_PLANT + i] = 0.0
    else:
        control_map(X, ctl.A, ctl.B, nc, w, out, N_PLANT)
        if sz.n_obs:
            observer_map(X, obs.A, obs.B, at, w, out, at)
    for r in range(N_U):
        w[W_SIG + SIG_CMD + r] = w[W_CMD + r]
        w[W_SIG + SIG_DELAYED + r] = w[src + r]
        w[W_SIG + SIG_U + r] = w[W_U + r]
    if sz.actuator != ACT_IDEAL:
        for i in range(N_ROTORS):
            w[W_SIG + SIG_ROTOR + i] = w[W_F + i]
            w[W_SIG + SIG_ROTOR_CMD + i] = w[W_F_CMD + i]
    for k in range(3):
        w[W_SIG + SIG_FORCE + k] = force[k]


@numba.njit(**JIT)
def derivative(X, ref, force, stage, p, ctl: Controller, obs: Observer, act: Actuators, sz: Schedule,
               w, buf, out):
    """:func:`evaluate` as a function of its own (for Python callers and the last logged row)."""
    evaluate(X, ref, force, stage, p, ctl, obs, act, sz, w, buf, out)


# --------------------------------------------------------------------------- disturbances
@numba.njit(**JIT)
def apply_pushes(X, step, pushes, p, w):
    """Velocity jumps of the impulses due at the boundary of ``step``."""
    for k in range(pushes.shape[0]):
        if int(pushes[k, PUSH_STEP]) == step:
            jump = w[W_JUMP:W_JUMP + 5]
            _impulse_jump(X, p, pushes[k, PUSH_J:PUSH_J + 3], pushes[k, PUSH_TO_POLE] != 0.0, jump)
            for i in range(5):
                X[IMPULSE_ROWS[i]] += jump[i]


# --------------------------------------------------------------------------- integration
@numba.njit(**JIT)
def _member(X, ref, dt, p, ctl, obs, act, dist, nz, lim, sz, states, signals):
    """Integrate one run; returns (status, number of logged rows)."""
    w = work(sz.n_ctrl)
    buf = np.zeros((max(sz.delay_stages, 1), N_U))  # the latency buffer: one command per RK4 evaluation
    sig = w[W_SIG:W_SIG + N_SIG]
    nt = X.shape[0]
    nsub = sz.nsub
    h = dt / nsub
    K = np.empty((STAGES, nt))  # RK4's four slopes
    tmp = np.empty(nt)
    rows = dist.force.shape[0]
    apply_pushes(X, 0, dist.pushes, p, w)
    states[0] = X
    status = COMPLETED
    n_valid = sz.nsteps + 1
    for step in range(sz.nsteps):
        force = dist.force[min(step, rows - 1)]
        if sz.sample_every > 0 and step % sz.sample_every == 0:
            noise_at(step * dt, nz.values, nz.channels, nz.sample_times, w)
            sample_controller(X, ref[2 * step * nsub], ctl, obs, sz, w, True)
        for sub in range(nsub):
            g = step * nsub + sub
            noise_at(g * h, nz.values, nz.channels, nz.sample_times, w)
            for s in range(STAGES):
                # evaluation s at X + a_s h k_(s-1): a = 0, 1/2, 1/2, 1 at t + 0, h/2, h/2, h
                at = X
                if s > 0:
                    a = 0.5 * h if s < 3 else h
                    for i in range(nt):
                        tmp[i] = X[i] + a * K[s - 1, i]
                    at = tmp
                evaluate(at, ref[2 * g + (s + 1) // 2], force, STAGES * g + s, p, ctl, obs, act, sz, w, buf, K[s])
                if s == 0 and sub == 0:
                    signals[step] = sig
            for i in range(nt):
                X[i] += h / 6.0 * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
        finite = True
        for i in range(nt):
            if not np.isfinite(X[i]):
                finite = False
        if not finite:
            return DIVERGED, step + 1
        apply_pushes(X, step + 1, dist.pushes, p, w)
        states[step + 1] = X
        if X[P_A] * X[P_A] + X[P_B] * X[P_B] >= lim.pole_lim2:
            status, n_valid = POLE_DROPPED, step + 2
            break
        out = False
        for i in range(N_PLANT):
            if X[i] < lim.lo[i] or X[i] > lim.hi[i]:
                out = True
        if out:
            status, n_valid = OUT_OF_BOUNDS, step + 2
            break
    # the signals of the last logged row: one more evaluation, nothing integrated
    last = n_valid - 1
    g = last * nsub
    noise_at(g * h, nz.values, nz.channels, nz.sample_times, w)
    if sz.sample_every > 0 and last % sz.sample_every == 0:
        sample_controller(X, ref[2 * g], ctl, obs, sz, w, False)
    derivative(X, ref[2 * g], dist.force[min(last, rows - 1)], STAGES * g, p, ctl, obs, act, sz, w, buf, tmp)
    signals[last] = sig
    return status, n_valid


@numba.njit(**JIT)
def integrate(X0, ref, dt, P, C: Controller, O: Observer, A: Actuators, D: Disturbances, N: Noise,
              L: Limits, sz: Schedule, states, signals, status, n_valid):
    """RK4 over a batch: member b gets row b of every stacked array.

    Parameters
    ----------
    X0 : (nb, n_tot) initial states; ref : (2 nsteps nsub + 1, 3) reference at every half substep, m
    dt : logged step, s; P : (nb, 9) plant parameters
    C, O, A, D, N, L : named tuples of stacked arrays (see their docstrings); sz : :class:`Schedule`
    states : (nb, nsteps + 1, n_tot), signals : (nb, nsteps + 1, N_SIG) — filled up to n_valid[b]
    status, n_valid : (nb,) int — layout status code, logged rows
    """
    for b in range(X0.shape[0]):
        ctl = Controller(C.ustar[b], C.A[b], C.B[b], C.C[b], C.D[b], C.observer_feedback[b])
        obs = Observer(O.A[b], O.B[b])
        act = Actuators(A.mix[b], A.unmix[b], A.f_min[b], A.f_max[b], A.tau[b])
        dist = Disturbances(D.force[b], D.pushes[b])
        nz = Noise(N.values[b], N.channels, N.sample_times)
        lim = Limits(L.pole_lim2[b], L.lo[b], L.hi[b])
        code, rows = _member(X0[b].copy(), ref, dt, P[b], ctl, obs, act, dist, nz, lim, sz, states[b],
                             signals[b])
        status[b] = code
        n_valid[b] = rows
