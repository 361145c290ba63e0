"""The blocks of the compiled closed loop, one function each, and one evaluation of the loop.

    reference -> sensors (+ noise) -> controller (continuous, or sampled and held)
              -> latency (a buffer of past commands) -> actuators (ideal, or rotors:
                 mixer, saturation, first-order lag) -> plant (+ disturbance force)

:func:`evaluate` chains them into dX/dt; :mod:`poledrone.sim.kernel` integrates it.  Every
function here is compiled by numba (``cache=True``, ``error_model="numpy"``: a blown-up state
gives inf/nan and then the status ``DIVERGED``, never an exception).

Lanes.  A batch of runs integrates side by side: every per-run array the evaluation reads has
the run (the *lane*) as its **last** axis (structure of arrays; the push table and the logged
``states`` and ``signals`` have it first), and every block loops over the lanes innermost, so
the compiler turns the arithmetic of a block into SIMD instructions across runs.  A lane does
the same floating-point operations in a batch as alone (no reassociation, no contraction; the
batch's shared sparsity pattern only adds ``0 * v`` terms, exact for finite v), so a batched run
equals the single run bit for bit.

The controller and the observer are one sparse linear map (:class:`Controller`): the union of
the batch's nonzero entries of ``[dc; du; dxh] = G [c; e; xh; y_obs; du]`` (values per lane, or
once for a batch that flies one design), summed row by row in column order, the command du
first: the input filters read the du just computed (``B_r du``) instead of the four dense rows
``B_r K`` of the folded controller (115 entries instead of 207 for the FS-LQR).  The signals of an
evaluation live in one register array ``R`` (rows ``layout.R_*``, one column per lane), so a
block takes a handful of arrays and the inner loops create no array objects.
"""
from __future__ import annotations

from collections import namedtuple

import numba
import numpy as np

from ..model.pole import N_PARAMS, N_TRIG, rhs_lanes
from . import trig  # noqa: F401 -- registers the compiled trig_lanes that plant_rhs calls
from .jit import BLOCK, LEAF, U
from .layout import (
    ACT_IDEAL, N_FORCE, N_OBS, N_PLANT, N_ROTORS, N_U, OBS_INPUTS, P_A, R_CMD, R_DELAYED, R_F, R_F_CMD, R_HELD,
    R_NOISE, R_U, R_V, R_Y, REF_ROWS, SIG_CMD, SIG_DELAYED, SIG_DU, SIG_FORCE, SIG_ROTOR, SIG_ROTOR_CMD, SIG_U,
)

# The linear map is the one block of an evaluation compiled as a function of its own (``BLOCK``):
# numba's inlining re-types a callee inside its caller, and the map's loops made that the dearest
# part of compiling the evaluation (0.2-0.7 s less compilation without it); it runs once per
# evaluation, so its call costs nothing measurable (the same kernel time, the same bits).
# The model's plain code over lanes (allocates nothing), compiled here; its trig_lanes compiles to
# the vectorized sines and cosines of poledrone.sim.trig.
plant_rhs = numba.njit(**BLOCK)(rhs_lanes)

FEW_LANES = 4  # below this many lanes the linear map runs lane by lane (see linear_map)

Controller = namedtuple("Controller", "ustar cols vals row_start row_out observer_feedback")
"""ustar (4, nb) hover feed-forward, N, N m; the sparse map G: entry k adds vals[k, b] * w[cols[k]]
to its row (entries row by row, columns ascending within a row), w = [v; z]: the input
v = [c (n_c); e (16); xh (n_obs); y_obs (n_obs)] and the output z, rows [dc/dt or c+ (n_c); du (4);
dxh/dt or xh+ (n_obs)]; the rows are evaluated in the order that lets a row read the outputs it
needs (the command du first: the input filters are driven by it), evaluated row i writes z row
row_out[i] and holds the entries row_start[i]:row_start[i + 1]; vals (nnz, nb), or (nnz, 1) when
every lane flies the same design; observer_feedback (nb,) bool."""
Actuators = namedtuple("Actuators", "mix unmix f_min f_max tau")
"""mix (4, 4, nb) rotor thrusts -> (T, tau); unmix its inverse; f_min, f_max (nb,) N; tau (nb,) s."""
Noise = namedtuple("Noise", "values channels sample_times")
"""values (S, K, nb) held samples; channels (K,) state indices; sample_times (K,) s."""
Limits = namedtuple("Limits", "pole_lim2 lo hi")
"""pole_lim2 (nb,) m^2 (a^2 + b^2 at which the pole has dropped); lo, hi (16, nb) state bounds."""
Schedule = namedtuple("Schedule", "nsub nsteps sample_every delay_stages n_ctrl n_obs n_lag actuator")
"""Integers shared by a batch: substeps per dt, logged steps, steps per controller sample (0:
continuous; -1: a sampled controller that never samples, its held command frozen, for
linearizing what RK4 integrates), latency in RK4 evaluations, controller / observer / rotor-lag
state counts, actuator kind (layout.ACT_*)."""


Work = namedtuple("Work", "R buf K Ksum S trig impulse checks")
"""The scratch of an integration, allocated by :func:`work` (in Python: the compiled code allocates
nothing): R the signal registers (layout.R_*; v and z after R_V), buf (max(delay, 1), 4, nb) the
latency buffer, K, Ksum, S (n_tot, nb) RK4's slope, weighted sum and stage state, trig (N_TRIG, nb) the
plant's cosines and sines, impulse a tuple of one lane's scratch for an impulse: state (16,),
parameters (9,), velocity jump (5,) and linear system (5, 6); checks (2, nb) the end-of-step tests
(kernel.check_and_log)."""


def work(*, sz: "Schedule", n_tot: int, nb: int) -> Work:
    """The zeroed scratch of integrating ``nb`` lanes of ``n_tot`` states on schedule ``sz`` (:class:`Work`)."""
    z = np.zeros
    nc, no = sz.n_ctrl, sz.n_obs
    return Work(R=z((R_V + (nc + N_PLANT + 2 * no) + (nc + N_U + no), nb)),
                buf=z((max(sz.delay_stages, 1), N_U, nb)), K=z((n_tot, nb)), Ksum=z((n_tot, nb)), S=z((n_tot, nb)),
                trig=z((N_TRIG, nb)), impulse=(z(N_PLANT), z(N_PARAMS), z(5), z((5, 6))), checks=z((2, nb)))


# --------------------------------------------------------------------------- sensors
@numba.njit(**BLOCK)
def noise_at(t, nz: Noise, R, b0, b1):
    """Held measurement noise on all 16 states at time t (s) into R[R_NOISE:], lanes b0..b1-1."""
    for i in range(N_PLANT):
        for b in range(U(b0), U(b1)):
            R[R_NOISE + i, b] = 0.0
    last = nz.values.shape[0] - 1
    for k in range(nz.channels.shape[0]):
        j = min(int(t / nz.sample_times[k] + 1e-9), last)
        row = R_NOISE + nz.channels[k]
        for b in range(U(b0), U(b1)):
            R[row, b] = nz.values[j, k, b]


@numba.njit(**LEAF)
def sense(X, R, b0, b1):
    """Measured plant state y = x + noise (R[R_Y:])."""
    for i in range(N_PLANT):
        for b in range(U(b0), U(b1)):
            R[R_Y + i, b] = X[i, b] + R[R_NOISE + i, b]


# --------------------------------------------------------------------------- controller
@numba.njit(**LEAF)
def controller_input(X, ref, ref_row, fb, nc, no, R, b0, b1):
    """v = [c; e; xh; y_obs] (R[R_V:]): e is the true state (or, where fb, the measured drone
    states and the estimated pole states) minus the position reference; y_obs the observer's
    measured inputs."""
    e = R_V + nc
    for i in range(nc):
        for b in range(U(b0), U(b1)):
            R[R_V + i, b] = X[N_PLANT + i, b]
    for i in range(N_PLANT):
        for b in range(U(b0), U(b1)):
            R[e + i, b] = X[i, b]
    if no:
        for i in range(P_A):
            for b in range(U(b0), U(b1)):
                R[e + i, b] = R[R_Y + i, b] if fb[b] else X[i, b]
        for k in range(N_OBS):
            for b in range(U(b0), U(b1)):
                R[e + P_A + k, b] = X[N_PLANT + nc + k, b] if fb[b] else X[P_A + k, b]
    for k in range(3):
        r, row = ref[ref_row, k], e + REF_ROWS[k]
        for b in range(U(b0), U(b1)):
            R[row, b] -= r
    at = e + N_PLANT
    for k in range(no):
        for b in range(U(b0), U(b1)):
            R[at + k, b] = X[N_PLANT + nc + k, b]
            R[at + no + k, b] = R[R_Y + OBS_INPUTS[k], b]


@numba.njit(**BLOCK)
def linear_map(ctl: Controller, R, z, nz, b0, b1):
    """z = G [v; z]: R[z:z + nz] from v = R[R_V:z] and the rows of z evaluated before (rows G does
    not touch are zero).

    Each row is summed left to right over its entries in column order, whichever loop runs:
    across the lanes four entries at a time (SIMD; a loop per entry would cost more in loop
    overhead than its arithmetic), or lane by lane for a few lanes; so all paths give the same
    bits.  ``vals`` with one column is one design shared by every lane (a Monte Carlo over the
    flown plant): read once per entry, which keeps a batch's working set in the L1 cache.
    """
    cols, vals, start, out = ctl.cols, ctl.vals, ctl.row_start, ctl.row_out
    shared = vals.shape[1] == 1
    if b1 - b0 < FEW_LANES:
        for b in range(U(b0), U(b1)):
            col = U(0) if shared else b
            for i in range(nz):
                acc = 0.0
                for k in range(start[i], start[i + 1]):
                    acc += vals[k, col] * R[R_V + cols[k], b]
                R[z + out[i], b] = acc
        return
    for i in range(nz):
        r = z + out[i]
        for b in range(U(b0), U(b1)):
            R[r, b] = 0.0
        k, end = start[i], start[i + 1]
        while k + 4 <= end:
            c0, c1, c2, c3 = R_V + cols[k], R_V + cols[k + 1], R_V + cols[k + 2], R_V + cols[k + 3]
            if shared:
                g0, g1, g2, g3 = vals[k, 0], vals[k + 1, 0], vals[k + 2, 0], vals[k + 3, 0]
                for b in range(U(b0), U(b1)):
                    R[r, b] = R[r, b] + g0 * R[c0, b] + g1 * R[c1, b] + g2 * R[c2, b] + g3 * R[c3, b]
            else:
                for b in range(U(b0), U(b1)):
                    R[r, b] = (R[r, b] + vals[k, b] * R[c0, b] + vals[k + 1, b] * R[c1, b]
                               + vals[k + 2, b] * R[c2, b] + vals[k + 3, b] * R[c3, b])
            k += 4
        while k < end:
            c = R_V + cols[k]
            if shared:
                g = vals[k, 0]
                for b in range(U(b0), U(b1)):
                    R[r, b] = R[r, b] + g * R[c, b]
            else:
                for b in range(U(b0), U(b1)):
                    R[r, b] = R[r, b] + vals[k, b] * R[c, b]
            k += 1


@numba.njit(**LEAF)
def controller(X, ref, ref_row, ctl: Controller, nc, no, z, R, b0, b1):
    """The controller's map at state X: v, then z = G v into R[z:] (z: the row after v)."""
    sense(X, R, b0, b1)
    controller_input(X, ref, ref_row, ctl.observer_feedback, nc, no, R, b0, b1)
    linear_map(ctl, R, z, nc + N_U + no, b0, b1)


@numba.njit(**BLOCK)
def step_filters(X, z, nc, no, R, b0, b1):
    """At a sample instant, after :func:`evaluate` sampled: the filter and observer states step to
    their next sample (from R[z:], into X)."""
    for i in range(nc):
        for b in range(U(b0), U(b1)):
            X[N_PLANT + i, b] = R[z + i, b]
    for k in range(no):
        for b in range(U(b0), U(b1)):
            X[N_PLANT + nc + k, b] = R[z + nc + N_U + k, b]


# --------------------------------------------------------------------------- latency
@numba.njit(**LEAF)
def delay(R, buf, stage, n, b0, b1):
    """R[R_DELAYED:] = the command of RK4 evaluation ``stage - n`` (zero before the first one),
    n > 0; then store this evaluation's command R[R_CMD:]."""
    slot = stage % n
    for r in range(N_U):
        for b in range(U(b0), U(b1)):
            R[R_DELAYED + r, b] = buf[slot, r, b] if stage >= n else 0.0
            buf[slot, r, b] = R[R_CMD + r, b]


# --------------------------------------------------------------------------- actuators
@numba.njit(**LEAF)
def rotors(X, ustar, act: Actuators, n_lag, src, R, out, b0, b1):
    """Thrust and torques the rotors deliver (R[R_U:]) for the command u* + R[src:src + 4]:
    mixer inverse, saturation to [f_min, f_max], first-order lag (its derivative in out), mixer."""
    lag_at = X.shape[0] - n_lag
    for i in range(N_ROTORS):
        for b in range(U(b0), U(b1)):
            acc = 0.0
            for r in range(N_U):
                acc += act.unmix[i, r, b] * (ustar[r, b] + R[src + r, b])
            R[R_F_CMD + i, b] = acc
            sat = min(max(acc, act.f_min[b]), act.f_max[b])
            if n_lag:
                out[lag_at + i, b] = (sat - X[lag_at + i, b]) / act.tau[b]
                R[R_F + i, b] = X[lag_at + i, b]
            else:
                R[R_F + i, b] = sat
    for r in range(N_U):
        for b in range(U(b0), U(b1)):
            acc = 0.0
            for i in range(N_ROTORS):
                acc += act.mix[r, i, b] * R[R_F + i, b]
            R[R_U + r, b] = acc


# --------------------------------------------------------------------------- plant
@numba.njit(**LEAF)
def plant(X, R, P, force, force_row, out, trig, b0, b1):
    """dx/dt of the nonlinear model (rows 0..15 of out) for the input R[R_U:], across the lanes."""
    plant_rhs(X, R[R_U:R_U + N_U], P, force[force_row], out, trig, U(b0), U(b1))


# --------------------------------------------------------------------------- one evaluation
@numba.njit(**BLOCK)
def evaluate(X, ref, ref_row, force, force_row, stage, sample_now, P, ctl: Controller, act: Actuators, sz: Schedule, R,
             trig, buf, out, b0, b1):
    """dX/dt (n_tot, nb) of the closed loop at RK4 evaluation ``stage``, lanes b0..b1-1; returns the
    first row of the controller's output z in R.

    R[R_NOISE:] holds the measurement noise.  With a sample time the command is the held one,
    R[R_HELD:]; at a sample instant (``sample_now``, at the state of the instant) the controller
    runs first and its command is held from here on (:func:`step_filters` then steps the filters).
    """
    nc, no = sz.n_ctrl, sz.n_obs
    sampled = sz.sample_every != 0
    z = R_V + nc + N_PLANT + 2 * no  # the controller's output follows its input v
    if not sampled or sample_now:
        controller(X, ref, ref_row, ctl, nc, no, z, R, b0, b1)
    hold = R_HELD if sampled else z + nc  # the command: the held one, or du = z[n_c:n_c + 4] now
    for r in range(N_U):
        for b in range(U(b0), U(b1)):
            if sampled and sample_now:
                R[R_HELD + r, b] = R[z + nc + r, b]
            R[R_CMD + r, b] = R[hold + r, b]
    src = R_CMD
    if sz.delay_stages:  # latency
        delay(R, buf, stage, sz.delay_stages, b0, b1)
        src = R_DELAYED
    if sz.actuator == ACT_IDEAL:  # actuators
        for r in range(N_U):
            for b in range(U(b0), U(b1)):
                R[R_U + r, b] = ctl.ustar[r, b] + R[src + r, b]
    else:
        rotors(X, ctl.ustar, act, sz.n_lag, src, R, out, b0, b1)
    plant(X, R, P, force, force_row, out, trig, b0, b1)
    for i in range(nc):
        for b in range(U(b0), U(b1)):
            out[N_PLANT + i, b] = 0.0 if sampled else R[z + i, b]
    for k in range(no):
        for b in range(U(b0), U(b1)):
            out[N_PLANT + nc + k, b] = 0.0 if sampled else R[z + nc + N_U + k, b]
    return z


@numba.njit(**LEAF)
def log_signals(R, src, ustar, force, force_row, actuator, signals, row, b):
    """The applied signals of lane b into signals[b, row] (layout.SIG_*); src: R's row of the
    command that reached the actuators; ustar (4, nb) the hover feed-forward the commands are
    offset by (logged here, so a result's arrays are views of the log)."""
    for r in range(N_U):
        signals[b, row, SIG_CMD + r] = ustar[r, b] + R[R_CMD + r, b]
        signals[b, row, SIG_DELAYED + r] = ustar[r, b] + R[src + r, b]
        signals[b, row, SIG_U + r] = R[R_U + r, b]
        signals[b, row, SIG_DU + r] = R[R_U + r, b] - ustar[r, b]
    if actuator != ACT_IDEAL:
        for i in range(N_ROTORS):
            signals[b, row, SIG_ROTOR + i] = R[R_F + i, b]
            signals[b, row, SIG_ROTOR_CMD + i] = R[R_F_CMD + i, b]
    for k in range(N_FORCE):
        signals[b, row, SIG_FORCE + k] = force[force_row, k, b]
