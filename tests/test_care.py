"""The Riccati solver (poledrone.control.lqr.care): the Hamiltonian's ordered Schur form, and
scipy's pencil where R is poorly conditioned or the Schur route fails."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose

from poledrone.config.loader import config_from_dict
from poledrone.control.design import design
from poledrone.control.lqr import R_COND_SCHUR, RES_RTOL, _care_schur, care, lqr_gain, riccati_residual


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


def _cancelling_cross_term(seed, n=4):
    # a cost whose cross term cancels nearly all of Q: Q_bar = Q - N R^-1 N' = 1e-3 I beneath
    # N R^-1 N' ~ 1e6, A_bar = A - B R^-1 N' with entries ~1e4, S up to 1e9
    rng = np.random.default_rng(seed)
    A, B = rng.normal(size=(n, n)), rng.normal(size=(n, 1))
    N, R = 100.0 * rng.normal(size=(n, 1)), np.array([[1e-2]])
    return A, B, N @ N.T / R[0, 0] + 1e-3 * np.eye(n), R, N


@pytest.mark.parametrize("seed", [1, 7, 14])
def test_a_cancelling_cross_term_is_solved_as_accurately_as_scipy(seed):
    # the Hamiltonian formed with R^-1 loses the solution here: its Schur route's residual was
    # 1e-5 to 3e-4 of the equation's terms against scipy's 5e-11 to 1e-10, without raising
    A, B, Q, R, N = _cancelling_cross_term(seed)
    S_sp = sla.solve_continuous_are(A, B, Q, R, s=N)
    assert riccati_residual(A, B, Q, R, N, _care_schur(A, B, Q, R, N)) > 1e4 * riccati_residual(A, B, Q, R, N, S_sp)
    S = care(A, B, Q, R, N)
    assert riccati_residual(A, B, Q, R, N, S) <= 10.0 * riccati_residual(A, B, Q, R, N, S_sp)
    K = np.linalg.solve(R, B.T @ S + N.T)
    assert np.linalg.eigvals(A - B @ K).real.max() < 0


def test_a_design_on_a_badly_scaled_plant_agrees_with_scipy():
    # a 1-g drone (J = 1e-7 kg m^2, B's torque columns 1e7): the Schur route's gain was 1.6e-7 of
    # its size from scipy's (residual 1.6e-7 against scipy's 1.3e-10); the residual check hands it to scipy
    cfg = config_from_dict({"name": "c", "design_plant": {"mass": 0.001, "inertia": [1e-7, 1e-7, 1e-7],
                                                          "pole_length": 0.01}})
    d = design(cfg)
    S_sp = sla.solve_continuous_are(d.A_a, d.B_a, d.Q_a, d.R_a, s=d.N_a)
    K_sp = np.linalg.solve(d.R_a, d.B_a.T @ S_sp + d.N_a.T)
    assert_allclose(d.K, K_sp, rtol=0, atol=1e-9 * np.abs(K_sp).max())


def test_the_thesis_design_stays_on_the_schur_route():
    # the residual check must not send the project's own designs to scipy's (slower) solver
    d = design(config_from_dict({"name": "c"}))
    S = _care_schur(d.A_a, d.B_a, d.Q_a, d.R_a, d.N_a)
    assert riccati_residual(d.A_a, d.B_a, d.Q_a, d.R_a, d.N_a, S) < 1e-2 * RES_RTOL
    assert_allclose(care(d.A_a, d.B_a, d.Q_a, d.R_a, d.N_a), S, rtol=0, atol=0)


def test_riccati_residual_of_the_scalar_closed_form():
    a, b, q, r = 4.0, 2.0, 1e-3, 7.0
    s = r * (a + np.sqrt(a * a + b * b * q / r)) / (b * b)
    M = [np.array([[v]]) for v in (a, b, q, r, 0.0)]
    assert riccati_residual(*M, np.array([[s]])) < 1e-15
    # s + 1: residual 2 a - (2 s + 1) b^2 / r over the largest term (s + 1)^2 b^2 / r
    expected = abs(2 * a * (s + 1) - (s + 1) ** 2 * b * b / r + q) / ((s + 1) ** 2 * b * b / r)
    assert_allclose(riccati_residual(*M, np.array([[s + 1.0]])), expected, rtol=1e-12)


def test_an_interrupt_during_care_prints_nothing(capfd):
    # SIGTERM in a sweep is a KeyboardInterrupt raised wherever Python code runs; inside a
    # LAPACK callback (schur's sort function, called from gees) f2py printed two lines to
    # stderr ("capi_return is NULL", "Call-back cb_dselect_in_gees__user__routines failed.")
    # on 49 of 60 such interrupts. The ordering runs without calling back into Python.
    import signal

    d = design(config_from_dict({"name": "c"}))
    M = (d.A_a, d.B_a, d.Q_a, d.R_a, d.N_a)

    def interrupt(*_):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    interrupted = 0
    try:
        for k in range(60):  # the alarm at 60 offsets across a few solves
            signal.setitimer(signal.ITIMER_REAL, 3e-4 + 1e-5 * k)
            try:
                for _ in range(50):
                    care(*M)
            except KeyboardInterrupt:
                interrupted += 1
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
    finally:
        signal.signal(signal.SIGALRM, previous)
    assert interrupted == 60
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("seed", range(4))
def test_above_the_residual_threshold_the_smaller_residual_is_kept(seed, monkeypatch):
    # with the threshold at 0 every solve asks scipy too; care must return whichever of the two
    # solutions has the smaller residual (on these problems each route wins some)
    import poledrone.control.lqr as lqr

    monkeypatch.setattr(lqr, "RES_RTOL", 0.0)
    rng = np.random.default_rng(seed)
    A, B, Q, R, N = _random_problem(rng, n=6, m=2)
    S_schur = _care_schur(A, B, Q, R, N)
    S_sp = sla.solve_continuous_are(A, B, Q, R, s=N)
    res_schur, res_sp = (riccati_residual(A, B, Q, R, N, X) for X in (S_schur, S_sp))
    assert res_schur != res_sp
    assert_allclose(care(A, B, Q, R, N), S_schur if res_schur < res_sp else S_sp, rtol=0, atol=0)
