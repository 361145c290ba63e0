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

from .jit import BLOCK
from .trig import cos_sin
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
PAR_POLE_LENGTH, PAR_CX, PAR_CY, PAR_TX, PAR_TY, PAR_TZ, PAR_F_MIN, PAR_F_MAX = range(8)
N_PAR = 8
# reference kinds (Tally.kind)
KIND_OTHER, KIND_CIRCLE, KIND_SETPOINT = 0, 1, 2

# the accumulators of a lane (Tally.acc[b]); whole run unless "window"
# (the rows folded are the run's logged rows, RunTally.rows: not counted again here)
(A_ROLL, A_PITCH, A_YAW, A_COSCOS, A_POLE2, A_A, A_B, A_T_MAX, A_T_MIN, A_TORQUE, A_ENERGY, A_DU2, A_T,
 A_W_ROWS, A_W_ERR2, A_W_ERR, A_W_ZERR, A_W_RADIUS, A_W_COS, A_W_SIN, A_W_EST2) = range(21)
# A_W_EST2 .. + 4: window sums of (estimate - state)^2 for a, va, b, vb
A_STEP = A_W_EST2 + N_OBS      # set-point: target - initial position (3), m
A_D0 = A_STEP + 3              # its length, m
A_OVER = A_D0 + 1              # max of (position - target) sign(step) per axis (3), m
A_OUTSIDE, A_OUTSIDE_T, A_LAST_ERR = A_OVER + 3, A_OVER + 4, A_OVER + 5  # last row outside the band, its time, last error
A_ROTOR, A_AT_BOUND, A_FORCE = A_OVER + 6, A_OVER + 7, A_OVER + 8
N_ACC = A_FORCE + 1

SETTLING_FRACTION = 0.05  # settling band: 5 % of the initial distance to the set-point

Tally = namedtuple("Tally", "acc window_row par kind row")
"""The kernel's tally of a batch (:func:`batch_tally`): acc (nb, N_ACC) the accumulators,
window_row (nb,) int the first row of each lane's evaluation window, par (nb, N_PAR) the lanes'
parameters (``PAR_*``), kind the batch's reference kind (``KIND_*``), row (N_V,) scratch: the
values of one lane's row."""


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
    """A lane's parameters (N_PAR,): pole length (m), circle centre or set-point (m),
    rotor thrust bounds (N; zero when ``rotor_bounds`` is None; read only for a run with rotors)."""
    par = np.zeros(N_PAR)
    par[PAR_POLE_LENGTH] = config.plant.pole_length
    ref = config.reference
    if isinstance(ref, CircleReference):
        par[PAR_CX], par[PAR_CY] = ref.center
    elif isinstance(ref, SetpointReference):
        par[PAR_TX:PAR_TZ + 1] = ref.position
    if rotor_bounds is not None:
        par[PAR_F_MIN], par[PAR_F_MAX] = rotor_bounds
    return par


def batch_tally(*, window_rows: list[int], par: list[np.ndarray], kind: int) -> Tally:
    """A fresh :class:`Tally` of a batch: a lane's first window row and parameters (N_PAR,) each."""
    return Tally(acc=fresh(len(par)), window_row=np.asarray(window_rows, np.int64),
                 par=np.ascontiguousarray(np.stack(par)), kind=np.int64(kind), row=np.zeros(N_V))


def fresh(nb: int) -> np.ndarray:
    """The accumulators of ``nb`` lanes before any row, (nb, N_ACC)."""
    acc = np.zeros((nb, N_ACC))
    for k in (A_ROLL, A_PITCH, A_YAW, A_POLE2, A_A, A_B, A_T_MAX, A_TORQUE, A_W_ERR, A_W_ZERR, A_ROTOR, A_FORCE):
        acc[:, k] = -math.inf
    acc[:, A_OVER:A_OVER + 3] = -math.inf
    acc[:, A_COSCOS] = acc[:, A_T_MIN] = math.inf
    acc[:, A_OUTSIDE] = -1.0
    return acc


@numba.njit(**BLOCK)
def _up(m, v):
    """max(m, v), NaN once either is NaN (numpy's rule)."""
    return m if m != m or v <= m else v  # v <= m is False for a NaN v


@numba.njit(**BLOCK)
def _down(m, v):
    """min(m, v), NaN once either is NaN."""
    return m if m != m or v >= m else v


@numba.njit(**BLOCK)
def _hypot(u, v):
    """sqrt(u^2 + v^2) without overflow or underflow, as numpy's hypot: the square root of the sum
    where the sum lies in (1e-290, 1e300), libm's hypot (18 ns a call against 2 ns) elsewhere."""
    s = u * u + v * v
    return math.sqrt(s) if 1e-290 < s < 1e300 else math.hypot(u, v)


@numba.njit(**BLOCK)
def _unit(u, v, norm):
    """(u, v) / norm, and (1, v) where norm is 0 (the direction angle 0; v is then 0)."""
    if norm == 0.0:
        return 1.0, v
    return u / norm, v / norm


@numba.njit(**BLOCK)
def tally_row(acc, k, t, v, window_row, par, kind, estimates, rotors):
    """Fold logged row ``k`` (time ``t``, s; values ``v`` (N_V,), offsets ``V_*``) into one lane's
    accumulators ``acc`` (N_ACC,); rows come in order, from 0.  ``window_row``: the first row of
    the evaluation window; ``par`` (N_PAR,); ``kind``: KIND_*; ``estimates``, ``rotors``: whether
    the row's estimates and rotor values are set."""
    acc[A_ROLL] = _up(acc[A_ROLL], abs(v[V_X + P_ROLL]))
    acc[A_PITCH] = _up(acc[A_PITCH], abs(v[V_X + P_PITCH]))
    acc[A_YAW] = _up(acc[A_YAW], abs(v[V_X + P_YAW]))
    acc[A_COSCOS] = _down(acc[A_COSCOS], v[V_COS] * v[V_COS + 1])  # tilt: arccos of its minimum
    a, b = v[V_X + P_A], v[V_X + P_B]
    acc[A_POLE2] = _up(acc[A_POLE2], a * a + b * b)
    acc[A_A] = _up(acc[A_A], abs(a))
    acc[A_B] = _up(acc[A_B], abs(b))
    acc[A_T_MAX] = _up(acc[A_T_MAX], v[V_U])
    acc[A_T_MIN] = _down(acc[A_T_MIN], v[V_U])
    for r in range(1, N_U):
        acc[A_TORQUE] = _up(acc[A_TORQUE], abs(v[V_U + r]))
    d0, d1, d2, d3 = v[V_DU], v[V_DU + 1], v[V_DU + 2], v[V_DU + 3]
    du2 = d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3
    if k > 0:  # control energy: the trapezoid rule over the logged instants
        acc[A_ENERGY] += 0.5 * (du2 + acc[A_DU2]) * (t - acc[A_T])
    acc[A_DU2], acc[A_T] = du2, t
    x, y, z = v[V_X + P_X], v[V_X + P_Y], v[V_X + P_Z]
    ex, ey, ez = x - v[V_REF], y - v[V_REF + 1], z - v[V_REF + 2]
    err = math.sqrt(ex * ex + ey * ey + ez * ez)
    if k >= window_row:
        acc[A_W_ROWS] += 1.0
        acc[A_W_ERR2] += err * err
        acc[A_W_ERR] = _up(acc[A_W_ERR], err)
        acc[A_W_ZERR] = _up(acc[A_W_ZERR], abs(ez))
        if kind == KIND_CIRCLE:
            # phase lag: the reference's angle ahead of the drone's, atan2(rx, ry) - atan2(dx, dy), as the
            # unit vector e^{j theta_ref} e^{-j theta_drone} (no angle per row); its mean's angle is the lag.
            # A zero vector has the direction (1, 0) (angle 0), as atan2 gives for +0.
            dx, dy = x - par[PAR_CX], y - par[PAR_CY]
            rx, ry = v[V_REF] - par[PAR_CX], v[V_REF + 1] - par[PAR_CY]
            radius = _hypot(dx, dy)  # a diverging run's 1e160 m is no inf radius, nor 1e-170 m a zero one
            cr, sr = _unit(ry, rx, _hypot(rx, ry))
            cd, sd = _unit(dy, dx, radius)
            acc[A_W_RADIUS] += radius
            acc[A_W_COS] += cr * cd + sr * sd
            acc[A_W_SIN] += sr * cd - cr * sd
        if estimates:
            for j in range(N_OBS):
                e = v[V_EST + j] - v[V_X + ESTIMATED[j]]
                acc[A_W_EST2 + j] += e * e
    if kind == KIND_SETPOINT:
        if k == 0:  # the step from the initial position; the settling band is a fraction of its length
            s0, s1, s2 = par[PAR_TX] - x, par[PAR_TY] - y, par[PAR_TZ] - z
            acc[A_STEP], acc[A_STEP + 1], acc[A_STEP + 2] = s0, s1, s2
            acc[A_D0] = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        for i in range(3):
            s = acc[A_STEP + i]
            sign = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else (0.0 if s == 0.0 else s))  # numpy's sign
            acc[A_OVER + i] = _up(acc[A_OVER + i], (v[V_X + POSITION[i]] - par[PAR_TX + i]) * sign)
        if err > SETTLING_FRACTION * acc[A_D0]:
            acc[A_OUTSIDE], acc[A_OUTSIDE_T] = k, t
        acc[A_LAST_ERR] = err
    if rotors:
        bound = False
        for i in range(N_ROTORS):
            acc[A_ROTOR] = _up(acc[A_ROTOR], v[V_ROTOR + i])
            f = v[V_ROTOR_CMD + i]
            bound = bound or f <= par[PAR_F_MIN] or f >= par[PAR_F_MAX]
        if bound:
            acc[A_AT_BOUND] += 1.0
    f0, f1, f2 = v[V_FORCE], v[V_FORCE + 1], v[V_FORCE + 2]
    acc[A_FORCE] = _up(acc[A_FORCE], math.sqrt(f0 * f0 + f1 * f1 + f2 * f2))


@numba.njit(**BLOCK)
def tally_rows(acc, t, V, window_row, par, kind, estimates, rotors):
    """Fold the rows V (n, N_V) of one lane at times t (n,) s into ``acc`` (N_ACC,) with
    :func:`tally_row`; the cosines V[:, V_COS:] are computed here, as the integrator's plant
    computes them (:func:`~poledrone.sim.trig.cos_sin`)."""
    for k in range(V.shape[0]):
        V[k, V_COS] = cos_sin(V[k, V_X + P_ROLL])[0]
        V[k, V_COS + 1] = cos_sin(V[k, V_X + P_PITCH])[0]
        tally_row(acc, k, t[k], V[k], window_row, par, kind, estimates, rotors)
