"""A run's summary metrics as running sums and extremes, updated at every logged row.

This is where the metrics are defined: :func:`tally_row` folds one logged instant into a lane's
accumulators, and :mod:`poledrone.results.metrics` turns the accumulators into
:class:`~poledrone.results.metrics.Metrics`.  The integrator (:mod:`poledrone.sim.kernel`) calls
it at every row it logs, so a run's metrics are ready when it ends and a sweep that keeps no
traces never writes them (a 15-s run's logs are about 7 MB per lane);
:func:`tally_rows` folds the rows of traces that were not integrated here (a result built by
hand) through the same function.

The row (:data:`N_V` values, offsets ``V_*``): the 16 plant states (the model's order), the
observer estimates a, va, b, vb, the thrust and torques the plant receives, those minus the hover
feed-forward (du), the position reference, the rotor thrusts and commands, the disturbance force,
and the cosines of roll and pitch.

Maxima and minima follow numpy's ``max`` and ``min``: NaN once any value is NaN.  Sums run in row
order (a run alone and the same run in a batch sum alike: the lanes never mix).
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numba
import numpy as np

from .blocks import BLOCK, LEAF, U
from ..config.reference import CircleReference, SetpointReference
from ..config.schema import ExperimentConfig
from ..model.names import IDX
from .layout import (
    N_FORCE, N_OBS, N_PLANT, N_ROTORS, N_U, P_A, P_B, P_PITCH, P_ROLL, P_VA, P_VB, P_X, P_Y, P_Z,
)

P_YAW = IDX["yaw"]

# the row
V_X = 0                        # plant states (16), the model's order
V_EST = V_X + N_PLANT          # observer estimates a, va, b, vb (4)
V_U = V_EST + N_OBS            # thrust, torques the plant receives (4), N, N m
V_DU = V_U + N_U               # those minus the hover feed-forward (4)
V_REF = V_DU + N_U             # position reference (3), m
V_ROTOR = V_REF + 3            # rotor thrusts delivered (4), N
V_ROTOR_CMD = V_ROTOR + N_ROTORS  # rotor commands before saturation (4), N
V_FORCE = V_ROTOR_CMD + N_ROTORS  # disturbance force (3), N
V_COS = V_FORCE + N_FORCE      # cos(roll), cos(pitch) (2): the integrator's plant has them at hand
N_V = V_COS + 2
POSITION = (P_X, P_Y, P_Z)
ESTIMATED = (P_A, P_VA, P_B, P_VB)  # the plant states the estimates V_EST.. estimate, in order

# a lane's parameters (Tally.par[b])
PAR_POLE_LENGTH, PAR_CX, PAR_CY, PAR_RADIUS, PAR_TX, PAR_TY, PAR_TZ, PAR_F_MIN, PAR_F_MAX = range(9)
N_PAR = 9
# reference kinds (Tally.kind)
KIND_OTHER, KIND_CIRCLE, KIND_SETPOINT = 0, 1, 2

# the accumulators of a lane (Tally.acc[b]); whole run unless "window"
(A_ROWS, A_ROLL, A_PITCH, A_YAW, A_COSCOS, A_POLE2, A_A, A_B, A_T_MAX, A_T_MIN, A_TORQUE, A_ENERGY, A_DU2, A_T,
 A_W_ROWS, A_W_ERR2, A_W_ERR, A_W_ZERR, A_W_RADIUS, A_W_COS, A_W_SIN, A_W_EST2) = range(22)
# A_W_EST2 .. + 4: window sums of (estimate - state)^2 for a, va, b, vb
A_STEP = A_W_EST2 + N_OBS      # set-point: target - initial position (3), m
A_D0 = A_STEP + 3              # its length, m
A_OVER = A_D0 + 1              # max of (position - target) sign(step) per axis (3), m
A_OUTSIDE, A_OUTSIDE_T, A_LAST_ERR = A_OVER + 3, A_OVER + 4, A_OVER + 5  # last row outside the band, its time, last error
A_ROTOR, A_AT_BOUND, A_FORCE = A_OVER + 6, A_OVER + 7, A_OVER + 8
N_ACC = A_FORCE + 1

SETTLING_FRACTION = 0.05  # settling band: 5 % of the initial distance to the set-point

Tally = namedtuple("Tally", "acc window_row par kind row on win dv")
"""The kernel's tally of a batch (:func:`batch_tally`), lanes last: acc (N_ACC, nb) the
accumulators, window_row (nb,) int the first row of each lane's evaluation window, par (N_PAR, nb)
the lanes' parameters (``PAR_*``), kind the batch's reference kind (``KIND_*``); scratch: row
(N_V, nb) the values of a row, on (nb,) bool the lanes that log it, win (nb,) bool those of them
in their evaluation window, dv (N_D, nb) derived values."""


@dataclass(frozen=True)
class RunTally:
    """One run's accumulators over its logged rows.

    Attributes
    ----------
    sums : (N_ACC,) — the accumulators (offsets ``A_*``)
    rows : rows folded in (the run's logged rows)
    estimates : whether the rows carried observer estimates
    rotors : whether the run flew rotors (the rotor accumulators are its)
    """

    sums: np.ndarray
    rows: int
    estimates: bool
    rotors: bool


def reference_kind(config: ExperimentConfig) -> int:
    """KIND_* of the run's reference."""
    ref = config.reference
    return KIND_CIRCLE if isinstance(ref, CircleReference) else KIND_SETPOINT if isinstance(ref, SetpointReference) \
        else KIND_OTHER


def window_row(config: ExperimentConfig, time: np.ndarray) -> int:
    """The first logged row at or after ``simulation.window_start`` (rows at ``time`` (N,) s, increasing)."""
    return int(np.searchsorted(time, config.simulation.window_start - 1e-12))


def lane_par(config: ExperimentConfig, *, rotor_bounds: tuple[float, float] | None) -> np.ndarray:
    """A lane's parameters (N_PAR,): pole length (m), circle centre and radius or set-point (m),
    rotor thrust bounds (N; unused, zero, without rotors)."""
    par = np.zeros(N_PAR)
    par[PAR_POLE_LENGTH] = config.plant.pole_length
    ref = config.reference
    if isinstance(ref, CircleReference):
        par[PAR_CX], par[PAR_CY] = ref.center
        par[PAR_RADIUS] = ref.radius
    elif isinstance(ref, SetpointReference):
        par[PAR_TX:PAR_TZ + 1] = ref.position
    if rotor_bounds is not None:
        par[PAR_F_MIN], par[PAR_F_MAX] = rotor_bounds
    return par


def batch_tally(*, window_rows: list[int], par: list[np.ndarray], kind: int) -> Tally:
    """A fresh :class:`Tally` of a batch: a lane's first window row and parameters (N_PAR,) each."""
    nb = len(par)
    return Tally(acc=fresh(nb), window_row=np.asarray(window_rows, np.int64),
                 par=np.ascontiguousarray(np.stack(par, axis=-1)), kind=np.int64(kind), row=np.zeros((N_V, nb)),
                 on=np.zeros(nb, np.bool_), win=np.zeros(nb, np.bool_), dv=np.zeros((N_D, nb)))


def fresh(nb: int) -> np.ndarray:
    """The accumulators of ``nb`` lanes before any row, (N_ACC, nb)."""
    acc = np.zeros((N_ACC, nb))
    for k in (A_ROLL, A_PITCH, A_YAW, A_POLE2, A_A, A_B, A_T_MAX, A_TORQUE, A_W_ERR, A_W_ZERR, A_ROTOR, A_FORCE):
        acc[k] = -math.inf
    acc[A_OVER:A_OVER + 3] = -math.inf
    acc[A_COSCOS] = acc[A_T_MIN] = math.inf
    acc[A_OUTSIDE] = -1.0
    return acc


@numba.njit(**LEAF)
def _up(m, v):
    """max(m, v), NaN once either is NaN (numpy's rule)."""
    return v if (v > m or v != v) and m == m else m


@numba.njit(**LEAF)
def _down(m, v):
    """min(m, v), NaN once either is NaN."""
    return v if (v < m or v != v) and m == m else m


@numba.njit(**LEAF)
def _sign(s):
    """numpy's sign: -1, 0 or 1, NaN for NaN."""
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else (0.0 if s == 0.0 else s))


# rows of the tally's scratch of derived values (Tally.dv), one value per lane
(D_ABS_ROLL, D_ABS_PITCH, D_ABS_YAW, D_COSCOS, D_POLE2, D_ABS_A, D_ABS_B, D_TORQUE, D_DU2, D_ENERGY, D_ERR, D_ERR2,
 D_ABS_EZ, D_RADIUS, D_PHASE_COS, D_PHASE_SIN, D_ROTOR, D_AT_BOUND, D_FORCE) = range(19)
D_OVER = D_FORCE + 1           # (position - target) sign(step) per axis (3)
D_EST2 = D_OVER + 3            # (estimate - state)^2 for a, va, b, vb (4)
N_D = D_EST2 + N_OBS


# Each fold below is one short loop over the lanes that reads a row of values and updates one
# row of accumulators, for the lanes whose mask is set: so simple a loop is compiled to SIMD
# instructions across lanes (one loop updating many rows of one array is not: measured 2.6x
# slower per update).
@numba.njit(**LEAF)
def _fold_max(acc, i, x, mask):
    for b in range(U(0), U(x.shape[0])):
        acc[i, b] = _up(acc[i, b], x[b]) if mask[b] else acc[i, b]


@numba.njit(**LEAF)
def _fold_min(acc, i, x, mask):
    for b in range(U(0), U(x.shape[0])):
        acc[i, b] = _down(acc[i, b], x[b]) if mask[b] else acc[i, b]


@numba.njit(**LEAF)
def _fold_add(acc, i, x, mask):
    for b in range(U(0), U(x.shape[0])):
        acc[i, b] = acc[i, b] + x[b] if mask[b] else acc[i, b]


@numba.njit(**LEAF)
def _fold_set(acc, i, x, mask):
    for b in range(U(0), U(x.shape[0])):
        acc[i, b] = x[b] if mask[b] else acc[i, b]


@numba.njit(**LEAF)
def _fold_count(acc, i, mask):
    for b in range(U(0), U(mask.shape[0])):
        acc[i, b] = acc[i, b] + 1.0 if mask[b] else acc[i, b]


@numba.njit(**LEAF)
def _fold_value(acc, i, value, mask):
    for b in range(U(0), U(mask.shape[0])):
        acc[i, b] = value if mask[b] else acc[i, b]


@numba.njit(**BLOCK)
def tally_lanes(acc, k, t, V, T_on, T_win, D, window_row, par, kind, estimates, rotors):
    """Fold logged row ``k`` (time ``t``, s) of the lanes b with T_on[b] into their accumulators
    acc[:, b] (N_ACC, nb); rows come in order, from 0.

    V (N_V, nb) the row's values (offsets ``V_*``); scratch: T_win (nb,) bool, D (N_D, nb);
    window_row (nb,) the first row of each lane's evaluation window, par (N_PAR, nb), kind KIND_*,
    estimates and rotors: whether the rows carry estimates and rotor values.  The derived values
    of every lane are computed, and the lanes that do not log the row keep their accumulators.
    """
    nb = V.shape[1]
    on, win = T_on, T_win
    for b in range(U(0), U(nb)):
        win[b] = on[b] and k >= window_row[b]
    # ---------------------------------------------------------------- derived values
    for b in range(U(0), U(nb)):
        D[D_ABS_ROLL, b] = abs(V[V_X + P_ROLL, b])
        D[D_ABS_PITCH, b] = abs(V[V_X + P_PITCH, b])
        D[D_ABS_YAW, b] = abs(V[V_X + P_YAW, b])
        D[D_COSCOS, b] = V[V_COS, b] * V[V_COS + 1, b]  # tilt: the arccos of its minimum
    for b in range(U(0), U(nb)):
        a, bb = V[V_X + P_A, b], V[V_X + P_B, b]
        D[D_POLE2, b] = a * a + bb * bb
        D[D_ABS_A, b] = abs(a)
        D[D_ABS_B, b] = abs(bb)
    for b in range(U(0), U(nb)):
        D[D_TORQUE, b] = _up(_up(abs(V[V_U + 1, b]), abs(V[V_U + 2, b])), abs(V[V_U + 3, b]))
    for b in range(U(0), U(nb)):  # control energy: the trapezoid rule over the logged instants
        d0, d1, d2, d3 = V[V_DU, b], V[V_DU + 1, b], V[V_DU + 2, b], V[V_DU + 3, b]
        du2 = d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3
        D[D_DU2, b] = du2
        D[D_ENERGY, b] = 0.5 * (du2 + acc[A_DU2, b]) * (t - acc[A_T, b])
    for b in range(U(0), U(nb)):
        ex, ey, ez = V[V_X + P_X, b] - V[V_REF, b], V[V_X + P_Y, b] - V[V_REF + 1, b], V[V_X + P_Z, b] - V[V_REF + 2, b]
        err = math.sqrt(ex * ex + ey * ey + ez * ez)
        D[D_ERR, b] = err
        D[D_ERR2, b] = err * err
        D[D_ABS_EZ, b] = abs(ez)
    for b in range(U(0), U(nb)):
        f0, f1, f2 = V[V_FORCE, b], V[V_FORCE + 1, b], V[V_FORCE + 2, b]
        D[D_FORCE, b] = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    # ---------------------------------------------------------------- whole run
    _fold_max(acc, A_ROLL, D[D_ABS_ROLL], on)
    _fold_max(acc, A_PITCH, D[D_ABS_PITCH], on)
    _fold_max(acc, A_YAW, D[D_ABS_YAW], on)
    _fold_min(acc, A_COSCOS, D[D_COSCOS], on)
    _fold_max(acc, A_POLE2, D[D_POLE2], on)
    _fold_max(acc, A_A, D[D_ABS_A], on)
    _fold_max(acc, A_B, D[D_ABS_B], on)
    _fold_max(acc, A_T_MAX, V[V_U], on)
    _fold_min(acc, A_T_MIN, V[V_U], on)
    _fold_max(acc, A_TORQUE, D[D_TORQUE], on)
    if k > 0:
        _fold_add(acc, A_ENERGY, D[D_ENERGY], on)
    _fold_set(acc, A_DU2, D[D_DU2], on)
    _fold_value(acc, A_T, t, on)
    _fold_max(acc, A_FORCE, D[D_FORCE], on)
    _fold_value(acc, A_ROWS, k + 1.0, on)
    # ---------------------------------------------------------------- the evaluation window
    _fold_count(acc, A_W_ROWS, win)
    _fold_add(acc, A_W_ERR2, D[D_ERR2], win)
    _fold_max(acc, A_W_ERR, D[D_ERR], win)
    _fold_max(acc, A_W_ZERR, D[D_ABS_EZ], win)
    if kind == KIND_CIRCLE:
        # phase lag: the reference's angle ahead of the drone's, atan2(rx, ry) - atan2(dx, dy), as the
        # unit vector e^{j theta_ref} e^{-j theta_drone} (no angle per row); its mean's angle is the lag.
        # A zero vector has the direction (1, 0) (angle 0), as atan2 gives for +0.
        for b in range(U(0), U(nb)):
            dx, dy = V[V_X + P_X, b] - par[PAR_CX, b], V[V_X + P_Y, b] - par[PAR_CY, b]
            rx, ry = V[V_REF, b] - par[PAR_CX, b], V[V_REF + 1, b] - par[PAR_CY, b]
            radius = math.sqrt(dx * dx + dy * dy)
            r_ref = math.sqrt(rx * rx + ry * ry)
            cr = 1.0 if r_ref == 0.0 else ry / r_ref
            sr = rx / (1.0 if r_ref == 0.0 else r_ref)
            cd = 1.0 if radius == 0.0 else dy / radius
            sd = dx / (1.0 if radius == 0.0 else radius)
            D[D_RADIUS, b] = radius
            D[D_PHASE_COS, b] = cr * cd + sr * sd
            D[D_PHASE_SIN, b] = sr * cd - cr * sd
        _fold_add(acc, A_W_RADIUS, D[D_RADIUS], win)
        _fold_add(acc, A_W_COS, D[D_PHASE_COS], win)
        _fold_add(acc, A_W_SIN, D[D_PHASE_SIN], win)
    if estimates:
        for j in range(N_OBS):
            for b in range(U(0), U(nb)):
                e = V[V_EST + j, b] - V[V_X + ESTIMATED[j], b]
                D[D_EST2 + j, b] = e * e
            _fold_add(acc, A_W_EST2 + j, D[D_EST2 + j], win)
    # ---------------------------------------------------------------- set-point
    if kind == KIND_SETPOINT:
        if k == 0:  # the step from the initial position; the settling band is a fraction of its length
            for b in range(U(0), U(nb)):
                s0 = par[PAR_TX, b] - V[V_X + P_X, b]
                s1 = par[PAR_TY, b] - V[V_X + P_Y, b]
                s2 = par[PAR_TZ, b] - V[V_X + P_Z, b]
                if on[b]:
                    acc[A_STEP, b], acc[A_STEP + 1, b], acc[A_STEP + 2, b] = s0, s1, s2
                    acc[A_D0, b] = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        for i in range(3):
            for b in range(U(0), U(nb)):
                D[D_OVER + i, b] = (V[V_X + POSITION[i], b] - par[PAR_TX + i, b]) * _sign(acc[A_STEP + i, b])
            _fold_max(acc, A_OVER + i, D[D_OVER + i], on)
        for b in range(U(0), U(nb)):
            out = on[b] and D[D_ERR, b] > SETTLING_FRACTION * acc[A_D0, b]
            acc[A_OUTSIDE, b] = float(k) if out else acc[A_OUTSIDE, b]
            acc[A_OUTSIDE_T, b] = t if out else acc[A_OUTSIDE_T, b]
        _fold_set(acc, A_LAST_ERR, D[D_ERR], on)
    # ---------------------------------------------------------------- rotors
    if rotors:
        for b in range(U(0), U(nb)):
            D[D_ROTOR, b] = _up(_up(V[V_ROTOR, b], V[V_ROTOR + 1, b]), _up(V[V_ROTOR + 2, b], V[V_ROTOR + 3, b]))
            lo, hi = par[PAR_F_MIN, b], par[PAR_F_MAX, b]
            f0, f1, f2, f3 = V[V_ROTOR_CMD, b], V[V_ROTOR_CMD + 1, b], V[V_ROTOR_CMD + 2, b], V[V_ROTOR_CMD + 3, b]
            bound = (f0 <= lo) | (f0 >= hi) | (f1 <= lo) | (f1 >= hi) | (f2 <= lo) | (f2 >= hi) | (f3 <= lo) | (f3 >= hi)
            D[D_AT_BOUND, b] = 1.0 if bound else 0.0
        _fold_max(acc, A_ROTOR, D[D_ROTOR], on)
        _fold_add(acc, A_AT_BOUND, D[D_AT_BOUND], on)


@numba.njit(**BLOCK)
def tally_rows(T: Tally, t, V, estimates, rotors):
    """Fold the rows V (n, N_V) of one lane at times t (n,) s into a one-lane tally ``T`` (T.on
    set) with :func:`tally_lanes`.  The cosines V[:, V_COS:] are computed here, as the
    integrator's plant computes them."""
    row = T.row
    for k in range(V.shape[0]):
        for i in range(N_V):
            row[i, 0] = V[k, i]
        row[V_COS, 0] = np.cos(V[k, V_X + P_ROLL])
        row[V_COS + 1, 0] = np.cos(V[k, V_X + P_PITCH])
        tally_lanes(T.acc, k, t[k], row, T.on, T.win, T.dv, T.window_row, T.par, T.kind, estimates, rotors)
