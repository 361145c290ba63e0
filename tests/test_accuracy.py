"""Accuracy of poledrone's fixed-step RK4 (dt = 1 ms) against a tight adaptive solution.

The reference integrates the *same* closed loop -- :func:`poledrone.sim.simulate.closed_loop_derivative`
with the position reference of :func:`poledrone.sim.references.reference_positions` and zero noise --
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
is 2.785) blows the integrator up within ~6 ms.  The raw kernel outcome on the circle (1 s)
is 'pole_dropped' for substeps=1 (with sqrt(a^2 + b^2) = 2.9e5 m for a 1-m pole) and for
substeps=3 (46 m), 'diverged' (non-finite) for substeps=2, and 'completed' for substeps >= 4.
simulate_batch relabels any stop on a step that is too long as 'diverged' (src commit
e88397b), and the tests below check that.  On the set-point, substeps=3 used to raise
ZeroDivisionError out of the numba kernel; the kernels now use numba's numpy error model
(a division by zero gives inf/nan, hence 'diverged').
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from poledrone.control.design import design
from poledrone.config.loader import config_from_dict
from poledrone.model.names import IDX
from poledrone.sim.references import reference_positions
from poledrone.sim.simulate import STABILITY_LIMIT, closed_loop_derivative, loop_matrices, simulate, simulate_batch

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


def _assert_reported_as_divergence(result):
    assert result.fastest_mode * result.step > STABILITY_LIMIT
    assert result.status != "pole_dropped", result.message
    assert result.status == "diverged", result.message
    assert "unstable" in result.message, result.message
    assert result.end_time < 0.01  # blows up within milliseconds


def test_forced_single_step_on_lqr_is_reported_as_divergence():
    """The requested case: substeps=1 on the plain LQR circle (|lambda| dt = 11)."""
    config, dsg = _lqr()
    _assert_reported_as_divergence(simulate_batch([(config, dsg)], substeps=1)[0])


@pytest.mark.parametrize("reference, substeps", [
    ("circle", 2), ("circle", 3), ("setpoint", 1), ("setpoint", 2),
    ("setpoint", 3),
])
def test_too_few_forced_substeps_are_reported_as_divergence(reference, substeps):
    config, dsg = _lqr(reference)
    _assert_reported_as_divergence(simulate_batch([(config, dsg)], substeps=substeps)[0])
