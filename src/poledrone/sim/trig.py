"""Sines and cosines that the compiler vectorizes across lanes: the plant's roll, pitch and yaw.

Why.  numba compiles ``np.cos`` and ``np.sin`` to calls of the C library's scalar functions, and
the pip builds of llvmlite carry no vector math library (SVML), so a loop of them over a batch's
lanes stays one lane at a time.  The plant's three pairs took about 20 ns per lane and
evaluation, half of the plant's time.  :func:`sincos` is arithmetic and selects only, which the
loop vectorizer turns into 4-wide code: the three pairs take about 6 ns, the whole plant 29-31
instead of 40-44 ns per lane (64 lanes, the benchmark machine).  Its price is about 0.5 s more
compilation on a cold cache.

How.  fdlibm's method, from FreeBSD's msun (``e_rem_pio2.c``, ``k_sin.c``, ``k_cos.c``; Sun
Microsystems, 1993, and Bruce Evans), with its coefficients:

* reduce ``x = n pi/2 + (y + yt)``, ``|y| <= pi/4`` about, ``n`` the nearest integer to
  ``x 2/pi``: pi/2 is split into 33-bit parts so that ``n`` times a part is exact (Cody and
  Waite); fdlibm's first two rounds always (good to about 118 bits for ``|n| < 2^20``), never its
  third (for cancellation past 49 bits): up to :data:`REDUCE_MAX` two rounds stay within 1 ulp of
  the C library even at the doubles nearest to k pi/2, where that cancellation is largest;
* sin and cos of ``y + yt`` by polynomials of degree 13 and 14 (minimax on ``|y| <= pi/4``,
  errors below 2^-58), the tail ``yt`` entering to first order;
* ``n mod 4`` picks and signs them.

Beyond :data:`REDUCE_MAX` rad (2^19 pi/2, the range checked; fdlibm itself reduces this way up to
about 2^20 pi/2), and for inf and nan, the C library's functions give the values, so those are
numpy's bit for bit.

Accuracy.  Within 1 ulp of the C library's values (``tests/test_trig.py``: random angles up to
:data:`REDUCE_MAX`, angles at and next to multiples of pi/2, tiny angles, signed zeros); they
differ in the last bit for about 3 % of the angles.  The compiled kernel and the tally use these
functions, plain Python uses numpy's (:func:`poledrone.model.pole.trig_lanes`): the two paths
agree to rounding, not bit for bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import overload

from ..model import pole
from .jit import BLOCK, LEAF

REDUCE_MAX = 2.0**19 * (math.pi / 2)  # rad (823 550): past it (and for inf, nan) the C library's sin and cos
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (v + _ROUND) - _ROUND rounds v to an integer (|v| < 2^51)
_TWO_OVER_PI = 6.36619772367581382433e-01
# pi/2 = _PIO2_1 + _PIO2_2 + _PIO2_2T: 33-bit leading parts (n * part exact for |n| < 2^20) and tails
_PIO2_1 = 1.57079632673412561417e+00   # 0x3FF921FB54400000
_PIO2_2 = 6.07710050630396597660e-11   # 0x3DD0B4611A600000
_PIO2_2T = 2.02226624879595063154e-21  # pi/2 - _PIO2_1 - _PIO2_2
# sin y = y + S1 y^3 + ... + S6 y^13 and cos y = 1 - y^2/2 + C1 y^4 + ... + C6 y^14 on |y| <= pi/4
S1, S2, S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
S4, S5, S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
C1, C2, C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
C4, C5, C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@numba.njit(**BLOCK)
def sincos(x):
    """cos and sin of a finite ``x`` with ``|x| <= REDUCE_MAX`` rad, without a call or a branch
    (compiled once as a function of its own; LLVM inlines it into the lane loops, which vectorize).

    Parameters
    ----------
    x : float — angle, rad; outside that range (and for inf, nan) the values are meaningless, for a
        caller to replace (:func:`cos_sin` takes any angle)

    Returns
    -------
    (cos x, sin x) : (float, float)
    """
    fn = (x * _TWO_OVER_PI + _ROUND) - _ROUND
    # x - fn pi/2 in two rounds (e_rem_pio2.c): y + yt
    r = x - fn * _PIO2_1
    t = r
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    y = r - w
    yt = (r - y) - w
    z = y * y
    zz = z * z
    # k_sin.c
    v = z * y
    rs = S2 + z * (S3 + z * S4) + z * zz * (S5 + z * S6)
    s = y - ((z * (0.5 * yt - v * rs) - yt) - v * S1)
    # k_cos.c
    rc = z * (C1 + z * (C2 + z * C3)) + zz * zz * (C4 + z * (C5 + z * C6))
    hz = 0.5 * z
    one_hz = 1.0 - hz
    c = one_hz + (((1.0 - one_hz) - hz) + (z * rc - y * yt))
    # quadrant n mod 4 (in floating point: no integer conversion, undefined for nan): sin = s, c, -s,
    # -c and cos = c, -s, -c, s
    q = fn - 4.0 * math.floor(0.25 * fn)
    odd = q == 1.0 or q == 3.0
    sin_abs = c if odd else s
    cos_abs = s if odd else c
    sin_x = -sin_abs if q >= 2.0 else sin_abs
    cos_x = -cos_abs if q == 1.0 or q == 2.0 else cos_abs
    return cos_x, sin_x


@numba.njit(**LEAF)
def cos_sin(x):
    """cos and sin of any ``x`` (rad), one at a time: :func:`sincos`, or the C library's past
    :data:`REDUCE_MAX` and for inf and nan; the values the compiled plant computes."""
    if abs(x) <= REDUCE_MAX:
        return sincos(x)
    return np.cos(x), np.sin(x)


@overload(pole.trig_lanes, jit_options=BLOCK)
def _trig_lanes(x, trig, b0, b1):
    """Compiled :func:`poledrone.model.pole.trig_lanes`: one vectorized loop per angle, then a pass
    for the rare large or non-finite angles.  The loops are separate: one loop over all three
    angles measured 28 against 6 ns per lane at LLVM -O2 (it vectorized poorly).  Other dtypes (the
    complex step's complex states) take numpy's functions: the model's own loop."""
    if not (x.dtype == numba.float64 and trig.dtype == numba.float64):
        return pole.trig_lanes

    def lanes(x, trig, b0, b1):
        for b in range(b0, b1):
            trig[0, b], trig[1, b] = sincos(x[6, b])
        for b in range(b0, b1):
            trig[2, b], trig[3, b] = sincos(x[7, b])
        for b in range(b0, b1):
            trig[4, b], trig[5, b] = sincos(x[8, b])
        for r in range(3):  # the rare large or non-finite angles: the C library's functions
            for b in range(b0, b1):
                v = x[6 + r, b]
                if not abs(v) <= REDUCE_MAX:
                    trig[2 * r, b], trig[2 * r + 1, b] = np.cos(v), np.sin(v)
    return lanes
