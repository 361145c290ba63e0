"""The kernel's vectorized sines and cosines (poledrone.sim.trig) against the C library's (numpy's).

Known answers: numpy's values (glibc's sin and cos, correctly rounded in practice) to within 1
ulp, also at the angles whose reduction cancels most (409102 and 204551 quarter turns: a sine or
a cosine of 9e-17 and 4e-17); bit for bit where the module hands over to them (past REDUCE_MAX,
inf, nan); exact values at signed zeros.  Then the compiled plant's use of them: its trig rows equal the scalar function lane
by lane, complex states still take numpy's.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numpy.testing import assert_array_equal

from poledrone.model import pole
from poledrone.sim.blocks import plant_rhs
from poledrone.sim.trig import REDUCE_MAX, cos_sin


@numba.njit
def _cos_sin_all(xs, out):
    for i in range(xs.size):
        out[0, i], out[1, i] = cos_sin(xs[i])


def cos_sin_of(xs):
    """(cos, sin) of every angle of ``xs`` through the compiled scalar function."""
    out = np.empty((2, xs.size))
    _cos_sin_all(np.ascontiguousarray(xs, dtype=float), out)
    return out


def ulps(got, want):
    """|got - want| in units of the last place of the larger of the two."""
    return np.abs(got - want) / np.spacing(np.maximum(np.abs(got), np.abs(want)))


RNG = np.random.default_rng(20261215)
QUARTERS = np.arange(-4000, 4001) * (np.pi / 2)
SAMPLES = {
    "attitudes |x| < 4": RNG.uniform(-4, 4, 200_000),
    "yaw windings |x| < 200": RNG.uniform(-200, 200, 200_000),
    "up to REDUCE_MAX": RNG.uniform(-REDUCE_MAX, REDUCE_MAX, 200_000),
    "at and next to multiples of pi/2": np.concatenate(
        [QUARTERS, np.nextafter(QUARTERS, -np.inf), np.nextafter(QUARTERS, np.inf),
         np.arange(-2**19, 2**19, 101) * (np.pi / 2)]),
    "hardest reductions": np.array([642615.9188844458, 321307.9594422229, -642615.9188844458]),
    "tiny": np.concatenate([10.0 ** -RNG.uniform(8, 300, 20_000), -(10.0 ** -RNG.uniform(8, 300, 20_000)),
                            [5e-324, -5e-324]]),
}


@pytest.mark.parametrize("name", SAMPLES)
def test_within_one_ulp_of_the_c_library(name):
    xs = SAMPLES[name]
    got = cos_sin_of(xs)
    assert ulps(got[0], np.cos(xs)).max() <= 1.0
    assert ulps(got[1], np.sin(xs)).max() <= 1.0


def test_most_angles_are_the_c_librarys_bit_for_bit():
    """A wrong coefficient or a missing reduction tail would leave 1-ulp errors on most angles."""
    xs = SAMPLES["attitudes |x| < 4"]
    got = cos_sin_of(xs)
    assert np.mean(got[0] != np.cos(xs)) < 0.05 and np.mean(got[1] != np.sin(xs)) < 0.05


def test_past_the_reduction_and_not_finite_numpy_bit_for_bit():
    xs = np.array([np.nextafter(REDUCE_MAX, np.inf), -np.nextafter(REDUCE_MAX, np.inf), 1e6, -3.3e7, 1e300,
                   np.inf, -np.inf, np.nan])
    got = cos_sin_of(xs)
    with np.errstate(invalid="ignore"):
        assert_array_equal(got, [np.cos(xs), np.sin(xs)])
    assert np.isnan(got[:, -3:]).all()


def test_signed_zeros_and_exact_values():
    got = cos_sin_of(np.array([0.0, -0.0]))
    assert_array_equal(got, [[1.0, 1.0], [0.0, -0.0]])
    assert list(np.signbit(got[1])) == [False, True]  # sin(-0) = -0
    tiny = 1e-20
    assert_array_equal(cos_sin_of(np.array([tiny])), [[1.0], [tiny]])


def _plant(x):
    nb = x.shape[1]
    p = np.tile(np.array([0.5, 3.2e-3, 3.2e-3, 5.5e-3, 1.0, 9.81, 0.0, 1.0, 0.0])[:, None], (1, nb))
    u = np.tile(np.array([4.9, 0.01, -0.02, 0.003])[:, None], (1, nb))
    out = np.zeros((16, nb), dtype=x.dtype)
    trig = np.zeros((pole.N_TRIG, nb), dtype=x.dtype)
    plant_rhs(x, u, p, np.zeros((3, nb)), out, trig, np.uint64(0), np.uint64(nb))
    return out, trig


def test_the_compiled_plants_trig_rows_are_the_scalar_function_lane_by_lane():
    """The vectorized loops (4 lanes at a time, a scalar remainder) and the hand-over past
    REDUCE_MAX give each lane exactly what :func:`cos_sin` gives it alone (so a batched run equals
    the single run, and the tally's fold equals the integrator's)."""
    nb = 67  # not a multiple of the vector width: the remainder loop runs too
    x = np.random.default_rng(3).normal(0.0, 0.5, (16, nb))
    x[12:16] *= 0.1  # the pole above its joint
    x[8, 5], x[7, 9], x[6, 60], x[8, 66] = 2e6, np.inf, np.nan, -1e9  # lanes past the reduction
    _, trig = _plant(x)
    for row in range(3):
        want = cos_sin_of(x[6 + row])
        with np.errstate(invalid="ignore"):
            assert_array_equal(trig[2 * row], want[0], err_msg=f"cos row {row}")
            assert_array_equal(trig[2 * row + 1], want[1], err_msg=f"sin row {row}")


def test_complex_states_take_numpys_functions():
    """The complex step differentiates through the compiled plant too: its trig is numpy's."""
    x = np.random.default_rng(4).normal(0.0, 0.5, (16, 8)).astype(complex)
    x[12:16] *= 0.1
    x[6:9] += 1e-30j
    _, trig = _plant(x)
    assert_array_equal(trig[0], np.cos(x[6]))
    assert_array_equal(trig[5], np.sin(x[8]))
    assert_array_equal(trig[1].imag, 1e-30 * np.cos(x[6].real))  # d sin = cos, exactly at this step
