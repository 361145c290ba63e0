"""The Riccati solver (poledrone.control.lqr.care): the Hamiltonian's ordered Schur form, and
scipy's pencil where R is poorly conditioned or the Schur route fails."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose

from poledrone.config.loader import config_from_dict
from poledrone.control.design import design
from poledrone.control.lqr import R_COND_SCHUR, _care_schur, care, lqr_gain


def _riccati_residual(A, B, Q, R, N, S):
    return A.T @ S + S @ A - (S @ B + N) @ np.linalg.solve(R, B.T @ S + N.T) + Q


@pytest.mark.parametrize(("a", "b", "q", "r"), [(1.0, 1.0, 1.0, 1.0), (-2.0, 0.5, 3.0, 0.1), (4.0, 2.0, 1e-3, 7.0)])
def test_scalar_riccati_has_the_closed_form(a, b, q, r):
    # 2 a s - s^2 b^2 / r + q = 0, stabilizing root: s = r (a + sqrt(a^2 + b^2 q / r)) / b^2
    S = care(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]), np.zeros((1, 1)))
    assert_allclose(S[0, 0], r * (a + np.sqrt(a * a + b * b * q / r)) / (b * b), rtol=1e-13)


def _random_problem(rng, n, m):
    A = rng.normal(size=(n, n)) * 3.0
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(n + m, n))
    D = rng.normal(size=(n + m, m))
    Q, N, R = C.T @ C, C.T @ D, D.T @ D + 0.1 * np.eye(m)  # a cost |C x + D u|^2 + 0.1 |u|^2: Q_bar >= 0
    return A, B, Q, R, N


@pytest.mark.parametrize("seed", range(6))
def test_random_cross_term_problems_agree_with_scipy(seed):
    rng = np.random.default_rng(seed)
    A, B, Q, R, N = _random_problem(rng, n=8 + seed, m=2 + seed % 3)
    S = care(A, B, Q, R, N)
    S_sp = sla.solve_continuous_are(A, B, Q, R, s=N)
    assert_allclose(S, S_sp, rtol=0, atol=1e-10 * np.abs(S_sp).max())
    # as accurate as scipy's solver: the residual within an order of magnitude of scipy's own
    # (measured 0.4-7.6 times it over these seeds, both 1e-15 to 2e-12 of the equation's terms)
    res, res_sp = (np.abs(_riccati_residual(A, B, Q, R, N, X)).max() for X in (S, S_sp))
    assert res <= 10.0 * res_sp
    assert_allclose(S, S.T, rtol=0, atol=0)
    K = np.linalg.solve(R, B.T @ S + N.T)
    assert np.linalg.eigvals(A - B @ K).real.max() < 0  # the stabilizing solution


@pytest.mark.parametrize("gain", [1.0, 30.0, 300.0, 3000.0])
def test_fslqr_gains_agree_with_scipy_across_resonator_weights(gain):
    cfg = config_from_dict({"name": "c", "controller": {"state_weights": {
        "x": {"resonator": {"gain": gain, "omega": 3.0}}, "y": {"resonator": {"gain": gain, "omega": 3.0}}}}})
    d = design(cfg)
    S_sp = sla.solve_continuous_are(d.A_a, d.B_a, d.Q_a, d.R_a, s=d.N_a)
    K_sp = np.linalg.solve(d.R_a, d.B_a.T @ S_sp + d.N_a.T)
    assert_allclose(d.K, K_sp, rtol=0, atol=1e-11 * np.abs(K_sp).max())


def test_poorly_conditioned_R_is_solved_by_scipy():
    rng = np.random.default_rng(7)
    A, B, Q, R, N = _random_problem(rng, n=6, m=2)
    R = np.diag([1.0, 10.0 * R_COND_SCHUR])
    assert np.linalg.cond(R) > R_COND_SCHUR
    assert_allclose(care(A, B, Q, R, N), sla.solve_continuous_are(A, B, Q, R, s=N), rtol=0, atol=0)
    assert_allclose(lqr_gain(A, B, Q, R, N),
                    np.linalg.solve(R, B.T @ sla.solve_continuous_are(A, B, Q, R, s=N) + N.T), rtol=0, atol=0)


def test_a_failed_schur_route_falls_back_to_scipy():
    # an undamped oscillator that no input reaches and no cost sees: the Hamiltonian's eigenvalues
    # +-i lie on the imaginary axis, so the Schur route does not find 3 stable ones; scipy's solver
    # answers instead (whatever it answers: solve_lqr's checks refuse such a problem before)
    A = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    Q = np.diag([0.0, 0.0, 1.0])
    R, N = np.eye(1), np.zeros((3, 1))
    with pytest.raises(sla.LinAlgError):
        _care_schur(A, B, Q, R, N)
    assert_allclose(care(A, B, Q, R, N), sla.solve_continuous_are(A, B, Q, R, s=N), rtol=0, atol=0)
