"""The compiled RK4 integrator of the closed loop over a batch of lanes (:mod:`poledrone.sim.blocks`).

Every function here is compiled by numba (``cache=True``, ``error_model="numpy"``).  A lane that
has stopped (dropped pole, divergence, bounds) is no longer logged; the batch ends when every
lane has.  The signals of a logged row come from the first RK4 evaluation of the step that starts
there, which a lane that stopped at that row still sees at its own state: after the last step
(or when no lane runs any more) the integrator makes that one evaluation and integrates nothing.
At that evaluation the row is also folded into the lane's tally (:mod:`poledrone.sim.tally`, the
run's metrics); a run that keeps no traces folds its rows and logs none.

Timing.  Each logged step of ``dt`` is ``nsub`` RK4 substeps.  The disturbance force is held
over a step; the measurement noise over each substep (the sample due at the substep's start,
so a noise sample time that is a whole number of steps changes it only at step boundaries).
With a sample time the controller runs at step boundaries every ``sample_every`` steps (exact
discrete filters, :mod:`poledrone.sim.loop`), inside the first RK4 evaluation of the step (which
sees the state of the instant), and its command is held.  The latency buffer stores the command
of every RK4 evaluation (``STAGES`` per substep); evaluation ``s`` applies the command of
evaluation ``s - delay_stages`` (du = 0, the hover feed-forward, before the first one arrives),
so a delay of whole steps is exact: the delayed trace is the command trace shifted.
"""

from __future__ import annotations

import operator

import numba
import numpy as np
from numba.core import types

from ..model.pole import TRIG_COS_PITCH, TRIG_COS_ROLL, impulse_jump
from .blocks import (  # noqa: F401  (the named tuples are the kernel's argument types)
    Actuators, Controller, Limits, Noise, Schedule, Work, evaluate, log_signals, noise_at, plant_rhs, step_filters,
)
from .jit import BLOCK, TWO_CORES, U
from .layout import (
    ACT_IDEAL, COMPLETED, DIVERGED, IMPULSE_ROWS, N_FORCE, N_PLANT, N_ROTORS, N_U, OUT_OF_BOUNDS, P_A, P_B,
    POLE_DROPPED, PUSH_J, PUSH_STEP, PUSH_TO_POLE, R_CMD, R_DELAYED, R_F, R_F_CMD, R_NOISE, R_U, RUNNING, STAGES,
)
from .tally import V_COS, V_DU, V_EST, V_FORCE, V_REF, V_ROTOR, V_ROTOR_CMD, V_U, V_X, Tally, tally_row  # noqa: F401

_impulse_jump = numba.njit(**BLOCK)(impulse_jump)


@numba.njit(**BLOCK)
def derivative(X, ref, force, P, ctl: Controller, act: Actuators, sz: Schedule, noise, w: Work, out):
    """dX/dt of every lane of X (n_tot, nb) at stage 0, for Python callers: ref (1, 3) m, force
    (1, 3, nb) N and noise (16, nb) given, the held command zero, a fresh latency buffer (du = 0 in
    flight); ``w`` a zeroed :class:`Work`."""
    nb = X.shape[1]
    for i in range(N_PLANT):
        for b in range(nb):
            w.R[R_NOISE + i, b] = noise[i, b]
    first = np.int64(0)
    evaluate(X, ref, first, force, first, first, np.bool_(False), P, ctl, act, sz, w.R, w.trig, w.buf, out, first, nb)


# --------------------------------------------------------------------------- disturbances
@numba.njit(**BLOCK)
def apply_pushes(X, step, pushes, P, b, scratch):
    """Velocity jumps of lane b's impulses due at the boundary of ``step`` (``scratch``: Work.impulse)."""
    xb, pb, jump, mq = scratch
    for k in range(pushes.shape[1]):
        if int(pushes[b, k, PUSH_STEP]) == step:
            for i in range(N_PLANT):
                xb[i] = X[i, b]
            for j in range(pb.shape[0]):
                pb[j] = P[j, b]
            _impulse_jump(xb, pb, pushes[b, k, PUSH_J:PUSH_J + 3], pushes[b, k, PUSH_TO_POLE] != 0.0, jump, mq)
            for i in range(5):
                X[IMPULSE_ROWS[i], b] += jump[i]


# --------------------------------------------------------------------------- integration
@numba.njit(**BLOCK)
def check_and_log(X, step, lim: Limits, status, n_valid, outside, states, checks):
    """After logged step ``step``: log row ``step + 1`` of every running lane (unless ``states`` is
    None), and stop those that diverged, dropped the pole or left their bounds (status, rows
    logged; ``outside`` the bit mask 2^i of the states i out of bounds); returns the number still
    running.  ``checks`` (2, nb) float scratch.

    The tests run for every lane at once, across the lanes (SIMD), before a lane's verdict: a sum
    of 0 * x over a lane's states is 0 when every state is finite, NaN otherwise (row 0 of
    ``checks``), and the sum of 2^i over the plant states i out of their bounds is the bit mask
    (row 1, exact in floating point).  Lane by lane, the sum was a chain of dependent additions:
    27.5 against 9 ns per lane and step.  A lane that diverged here has logged ``step + 1`` rows, so
    the row just written is past its end and never read.
    """
    nt, nb = X.shape
    for b in range(U(0), U(nb)):
        checks[0, b] = 0.0
        checks[1, b] = 0.0
    for i in range(nt):
        for b in range(U(0), U(nb)):
            checks[0, b] += 0.0 * X[i, b]
    for i in range(N_PLANT):
        bit = float(1 << i)
        for b in range(U(0), U(nb)):
            v = X[i, b]
            checks[1, b] += bit if v < lim.lo[i, b] or v > lim.hi[i, b] else 0.0
    running = 0
    for b in range(nb):
        if status[b] != RUNNING:
            continue
        if states is not None:
            for i in range(nt):
                states[b, step + 1, i] = X[i, b]
        if not checks[0, b] == 0.0:
            status[b], n_valid[b] = DIVERGED, step + 1
            continue
        if X[P_A, b] * X[P_A, b] + X[P_B, b] * X[P_B, b] >= lim.pole_lim2[b]:
            status[b], n_valid[b] = POLE_DROPPED, step + 2
            continue
        if checks[1, b] != 0.0:
            status[b], n_valid[b] = OUT_OF_BOUNDS, step + 2
            outside[b] |= np.int64(checks[1, b])
            continue
        running += 1
    return running


@numba.njit(**BLOCK)
def tally_lane(X, R, trig, ustar, ref, ref_row, force, force_row, T: Tally, nc, no, actuator, step, dt, b):
    """Fold lane b's logged row ``step`` (at ``step * dt`` s) into its tally T.acc[b]: the state
    X[:, b] of the row (n_tot, nb), the signals of its first evaluation (R, rows ``layout.R_*``)
    and the plant's cosines of it (trig (N_TRIG, nb)), ustar (4, nb) the hover feed-forward (N,
    N m), the reference row ``ref_row`` of ref (rows, 3) m, and the force held over the step,
    row ``force_row`` of force (rows, 3, nb) N; nc, no: controller and observer state counts;
    actuator: layout.ACT_*.

    Lane by lane, in a function of its own: the compiler keeps it scalar (a SIMD fold over the
    lanes measured 0.2 ms a run faster and doubled the first compilation, 10-12 s to 20-26 s).
    """
    v = T.row
    for i in range(N_PLANT):
        v[V_X + i] = X[i, b]
    for j in range(no):
        v[V_EST + j] = X[N_PLANT + nc + j, b]
    for r in range(N_U):
        v[V_U + r] = R[R_U + r, b]
        v[V_DU + r] = R[R_U + r, b] - ustar[r, b]  # as the signal log computes du
    for k in range(3):
        v[V_REF + k] = ref[ref_row, k]
    rotors = actuator != ACT_IDEAL
    if rotors:
        for i in range(N_ROTORS):
            v[V_ROTOR + i] = R[R_F + i, b]
            v[V_ROTOR_CMD + i] = R[R_F_CMD + i, b]
    for k in range(N_FORCE):
        v[V_FORCE + k] = force[force_row, k, b]
    v[V_COS], v[V_COS + 1] = trig[TRIG_COS_ROLL, b], trig[TRIG_COS_PITCH, b]
    tally_row(T.acc[b], step, step * dt, v, T.window_row[b], T.par[b], T.kind, no > 0, rotors)


@numba.njit(**BLOCK)
def integrate(X, ref, dt, P, C: Controller, A: Actuators, force, pushes, N: Noise, L: Limits, sz: Schedule,
              w: Work, T: Tally, states, signals, status, n_valid, outside, slope):
    """RK4 over a batch of lanes.

    Parameters
    ----------
    X : (n_tot, nb) initial states, integrated in place; ref : (2 nsteps nsub + 1, 3) reference at every
        half substep, m
    dt : logged step, s; P : (9, nb) plant parameters
    C, A, N, L : named tuples of lane arrays (see their docstrings); sz : :class:`Schedule`;
    force : (rows, 3, nb) disturbance force, N, row min(step, rows - 1) held over a step
    pushes : (nb, n, 5) impulses (layout.PUSH_*), or None when no lane has one: numba then
        compiles this function without the impulse code (a run without pushes, the common
        case, does not pay for its compilation)
    w : a zeroed :class:`Work` (:func:`~poledrone.sim.blocks.work`)
    T : the batch's :class:`~poledrone.sim.tally.Tally`, every logged row of a lane folded into T.acc[b]
    states : (nb, nsteps + 1, n_tot), signals : (nb, nsteps + 1, N_SIG) — filled up to n_valid[b];
        both None for a run that keeps no traces (numba then compiles the integrator without the
        logs, and only the tally records the rows)
    status, n_valid, outside : (nb,) int — layout status code, logged rows, the bit mask 2^i of the
        states i out of bounds at the last row (zeros on entry)
    slope : (n_tot, nb) — dX/dt at the last logged row of each lane that did not diverge (with
        ``nsteps = 0``: at the initial state); a diverged lane's column is left as it was
    """
    nt, nb = X.shape
    nsub, nc, no = sz.nsub, sz.n_ctrl, sz.n_obs
    h = dt / nsub
    R, buf, trig, impulse, checks = w.R, w.buf, w.trig, w.impulse, w.checks  # registers, latency buffer (a command
    # per RK4 evaluation), the plant's trig, an impulse's scratch, the end-of-step tests
    K, Ksum, S = w.K, w.Ksum, w.S  # the current slope, k1 + 2 k2 + 2 k3 + k4 (summed as they come), stage state
    src = R_DELAYED if sz.delay_stages else R_CMD
    rows = force.shape[0]
    first = np.int64(0)
    for b in range(nb):
        status[b] = RUNNING
        if pushes is not None:
            apply_pushes(X, first, pushes, P, b, impulse)
        if states is not None:
            for i in range(nt):
                states[b, 0, i] = X[i, b]
    running = nb
    for step in range(sz.nsteps + 1):
        final = step == sz.nsteps or running == 0  # nothing more to integrate: evaluate row `step` only
        if final:
            for b in range(nb):
                if status[b] == RUNNING:
                    status[b], n_valid[b] = COMPLETED, step + 1
        frow = min(step, rows - 1)  # the disturbance force held over this step
        sample_step = sz.sample_every > 0 and step % sz.sample_every == 0
        for sub in range(nsub):
            g = step * nsub + sub
            noise_at(g * h, N, R, first, nb)
            for s in range(STAGES):
                # evaluation s at X + a_s h k_(s-1): a = 0, 1/2, 1/2, 1 at t + 0, h/2, h/2, h
                a = 0.0 if s == 0 else (0.5 * h if s < 3 else h)
                for i in range(nt):
                    for b in range(nb):
                        S[i, b] = X[i, b] if s == 0 else X[i, b] + a * K[i, b]
                # a sample instant is the first evaluation of its step: at X, noise and reference of the instant
                sample_now = sample_step and sub == 0 and s == 0
                z = evaluate(S, ref, 2 * g + (s + 1) // 2, force, frow, STAGES * g + s, sample_now, P, C, A, sz, R, trig,
                             buf, K, first, nb)
                if sample_now:  # the filters' next sample; the plant's slopes do not read them
                    step_filters(X, z, nc, no, R, first, nb)
                if s == 0 and sub == 0:  # the signals of row `step`: of every running lane, and the last
                    for b in range(nb):  # row of a lane that ended here (it is still at that row's state)
                        ended = status[b] != RUNNING and status[b] != DIVERGED and n_valid[b] == step + 1
                        if status[b] == RUNNING or ended:
                            if signals is not None:
                                log_signals(R, src, C.ustar, force, frow, sz.actuator, signals, step, b)
                            tally_lane(X, R, trig, C.ustar, ref, 2 * g, force, frow, T, nc, no, sz.actuator, step, dt, b)
                        if ended:
                            for i in range(nt):
                                slope[i, b] = K[i, b]
                    if final:
                        break
                weight = 1.0 if s == 0 or s == 3 else 2.0
                for i in range(nt):
                    for b in range(nb):
                        Ksum[i, b] = K[i, b] if s == 0 else Ksum[i, b] + weight * K[i, b]
            if final:
                break
            for i in range(nt):
                for b in range(nb):
                    X[i, b] += h / 6.0 * Ksum[i, b]
        if final:
            break
        if pushes is not None:
            for b in range(nb):
                if status[b] == RUNNING:
                    apply_pushes(X, step + 1, pushes, P, b, impulse)
        running = check_and_log(X, step, L, status, n_valid, outside, states, checks)


def first_calls(args: tuple) -> tuple[tuple, tuple]:
    """The compiled callees a compilation of :func:`integrate` compiles, with the types integrate
    calls them with, split for two cores (:mod:`poledrone.sim.two_cores`).

    Parameters
    ----------
    args : the numba types of integrate's arguments, in its parameters' order (what numba's
        compile event reports)

    Returns
    -------
    (ahead, here) : each a tuple of (numba dispatcher, tuple of numba argument types). ahead (a
        forked child compiles them): the noise, then the evaluation, about half of the whole
        compilation; here: the plant (first: the child's evaluation reaches it 0.3-0.4 s after it
        is done, on the benchmark machine), the tally, the checks, the filters' sample step and,
        with pushes, the impulses.

    The types mirror integrate's calls above; ``tests/test_two_cores.py`` checks that a cold
    compilation then compiles none of them again, in either process.
    """
    X, ref, dt, P, C, A, force, pushes, N, L, sz, w, T, states, signals, status, n_valid, outside, slope = args
    i64 = types.int64

    def field(tup, name):
        return tup.types[tup.instance_class._fields.index(name)]

    def item(array, index):
        return typing.resolve_function_type(operator.getitem, (array, index), {}).return_type

    typing = evaluate.typingctx
    typing.refresh()
    R, trig, S, K = field(w, "R"), field(w, "trig"), field(w, "S"), field(w, "K")
    nc, no = field(sz, "n_ctrl"), field(sz, "n_obs")
    # the noise before the evaluation: it balances the two shares, and it puts the child's evaluation
    # later at the plant, which this process compiles first for it (the child then loads it from the cache)
    ahead = ((noise_at, (types.float64, N, R, i64, i64)),
             (evaluate, (S, ref, i64, force, i64, i64, types.boolean, P, C, A, sz, R, trig, field(w, "buf"), K,
                         i64, i64)))
    here = [(plant_rhs, (S, item(R, types.slice2_type), P, item(force, types.intp), K, trig, types.uint64,
                         types.uint64)),
            (tally_lane, (X, R, trig, field(C, "ustar"), ref, i64, force, i64, T, nc, no, field(sz, "actuator"),
                          i64, dt, i64)),
            (check_and_log, (X, i64, L, status, n_valid, outside, states, field(w, "checks"))),
            (step_filters, (X, i64, nc, no, R, i64, i64))]
    if pushes != types.none:
        here.append((apply_pushes, (X, i64, pushes, P, i64, field(w, "impulse"))))
    return ahead, tuple(here)


TWO_CORES.watch(integrate, plan=first_calls)
