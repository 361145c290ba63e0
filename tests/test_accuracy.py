"""Accuracy of poledrone's fixed-step RK4 (dt = 1 ms) against a tight adaptive solution.

The reference integrates the *same* closed loop -- :func:`poledrone.simulate.closed_loop_derivative`
with the position reference of :func:`poledrone.references.reference_positions` and zero noise --
with ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10, atol 1e-12), evaluated on the logged
time grid.  The target is 1e-6 m in the positions x, y, z and the pole offsets a, b
(max abs difference over the grid).

Measured (numpy 2.4.6, scipy 1.17.1, numba 0.68.1; max abs error over the grid):

==========================================  ========  ========  ==========  ==============
case                                        x, y, z   a, b      substeps    reference cost
==========================================  ========  ========  ==========  ==============
FS-LQR circle, 3 s                          4.30e-10  3.03e-11  1           25568 f-evals
FS-LQR set-point (1, 1, 1), 3 s             4.30e-10  6.15e-11  1           10523 f-evals
plain LQR circle, 1 s (abs(lambda) 1.105e4) 3.43e-13  9.92e-14  5 (auto)    ~3.5 s (stiff)
==========================================  ========  ========  ==========  ==============

So the 1e-6 m target is met with a margin of more than 2000x (the largest error is z,
at t = 0.026 s, in the initial transient that excites the fast modes).  The reference is
not the limit: on the full 15-s circle, DOP853 at rtol 1e-10/atol 1e-12 and at rtol
1e-12/atol 1e-14 agree to 8.5e-15 m, while RK4 differs from both by 4.30e-10 m -- the
numbers above are RK4's own error.  The plain LQR is more accurate because it is
integrated with h = 0.2 ms (5 substeps); its explicit reference is slow (stiff loop),
hence the 1-s duration.

Forcing too few substeps on the plain LQR (|lambda| dt = 11.05 at dt = 1 ms, RK4's limit
is 2.785) blows the integrator up within ~6 ms.  Measured outcomes on the circle (1 s):
substeps=1 -> 'pole_dropped' with sqrt(a^2 + b^2) = 2.9e5 m (pole length 1 m!),
substeps=2 -> 'diverged', substeps=3 -> 'pole_dropped' (|(a, b)| = 46 m),
substeps >= 4 -> 'completed'.  On the set-point, substeps=3 raises ZeroDivisionError out of
the numba kernel.  Both are src bugs (see the xfail reasons); the strict xfails turn into
failures once src is fixed, so the markers must then be removed.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from poledrone.design import design
from poledrone.loader import config_from_dict
from poledrone.plant import IDX
from poledrone.references import reference_positions
from poledrone.simulate import STABILITY_LIMIT, closed_loop_derivative, loop_matrices, simulate, simulate_batch

TARGET = 1e-6  # m
POSITIONS = ("x", "y", "z")
POLE = ("a", "b")

CASES = {
    "fslqr_circle": {"simulation": {"duration": 3.0}},
    "fslqr_setpoint": {"simulation": {"duration": 3.0}, "reference": {"kind": "setpoint"}},
    "lqr_circle": {"simulation": {"duration": 1.0}, "controller": {"kind": "lqr"}},
}


def tight_solution(config, dsg, t: np.ndarray) -> np.ndarray:
    """DOP853 (rtol 1e-10, atol 1e-12) of the same closed loop, zero noise; returns (N, n_tot)."""
    m = loop_matrices(config, dsg)
    assert m.noise.channels.size == 0, "the accuracy cases must be noise-free"
    z16 = np.zeros(16)

    def f(time, X):
        ref = reference_positions(config.reference, np.array([time]))[0]
        return closed_loop_derivative(m, X, ref=ref, noise16=z16)

    sol = solve_ivp(f, (t[0], t[-1]), m.x0, method="DOP853", t_eval=t, rtol=1e-10, atol=1e-12)
    assert sol.success, sol.message
    return sol.y.T


def max_errors(result, exact: np.ndarray) -> dict[str, float]:
    return {name: float(np.max(np.abs(result.states[:, IDX[name]] - exact[:, IDX[name]])))
            for name in POSITIONS + POLE}


@pytest.fixture(scope="module")
def runs():
    """Simulate each case once and solve its reference once (the LQR reference is the slow one)."""
    out = {}
    for key, data in CASES.items():
        config = config_from_dict(data)
        dsg = design(config)
        result = simulate(config, dsg)
        exact = tight_solution(config, dsg, result.time)
        out[key] = (config, dsg, result, exact)
    return out


@pytest.mark.parametrize("key", ["fslqr_circle", "fslqr_setpoint"])
def test_fslqr_rk4_matches_tight_solution(runs, key):
    config, _, result, exact = runs[key]
    assert result.status == "completed", result.message
    assert result.substeps == 1  # fastest mode ~720 rad/s: |lambda| dt = 0.72 needs no substeps
    assert result.time.size == config.simulation.n_steps + 1
    np.testing.assert_allclose(result.time[-1], config.simulation.duration)
    err = max_errors(result, exact)
    assert max(err.values()) < TARGET, err


def test_lqr_substeps_automatically_and_stays_accurate(runs):
    config, _, result, exact = runs["lqr_circle"]
    assert result.fastest_mode * config.simulation.dt > STABILITY_LIMIT  # ~11000 rad/s
    assert result.substeps > 1
    assert result.fastest_mode * result.step <= STABILITY_LIMIT
    assert result.status == "completed", result.message
    assert "substeps" in result.message
    err = max_errors(result, exact)
    assert max(err.values()) < TARGET, err


def _lqr(reference: str = "circle"):
    config = config_from_dict({"simulation": {"duration": 1.0}, "controller": {"kind": "lqr"},
                               "reference": {"kind": reference}})
    return config, design(config)


@pytest.mark.xfail(
    strict=True, raises=AssertionError,
    reason="src bug (simulate._integrate): with substeps=1 the RK4 blow-up leaves a finite state "
           "with sqrt(a^2+b^2) = 2.9e5 m >> L = 1 m at t = 0.006 s, and the pole-limit check "
           "reports it as 'pole_dropped' instead of 'diverged'",
)
def test_forced_single_step_on_lqr_is_reported_as_divergence():
    config, dsg = _lqr()
    result = simulate_batch([(config, dsg)], substeps=1)[0]
    assert result.fastest_mode * result.step > STABILITY_LIMIT
    assert result.status != "pole_dropped", result.message
    assert result.status == "diverged", result.message


def test_forced_two_substeps_on_lqr_is_reported_as_divergence():
    """|lambda| h = 5.5: blows up to non-finite values, which is detected."""
    config, dsg = _lqr()
    result = simulate_batch([(config, dsg)], substeps=2)[0]
    assert result.status == "diverged", result.message


@pytest.mark.xfail(
    strict=True, raises=ZeroDivisionError,
    reason="src bug (plant.rhs compiled by numba with the default error_model='python'): "
           "on the blown-up state det = m11 m22 - m12^2 cancels to exactly 0.0 (a ~ -4e15 m) "
           "and ZeroDivisionError escapes simulate_batch instead of status 'diverged'",
)
def test_forced_three_substeps_on_lqr_setpoint_does_not_raise():
    config, dsg = _lqr("setpoint")
    result = simulate_batch([(config, dsg)], substeps=3)[0]
    assert result.status == "diverged", result.message
