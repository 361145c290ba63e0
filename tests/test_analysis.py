"""Controllability / observability (poledrone.model.analysis): staircase rank, PBH margin, stabilizability."""

from __future__ import annotations

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.linalg import block_diag

from conftest import CONFIGS
from poledrone.model.analysis import (
    RankReport,
    controllability,
    observability,
    pbh_margins,
    staircase_rank,
    unreachable_unstable_modes,
)
from poledrone.config.schema import PlantConfig
from poledrone.control.design import design
from poledrone.config.loader import config_from_dict, load_config
from poledrone.model.plant import linearize


@pytest.fixture(scope="module")
def fslqr():
    return design(config_from_dict({}))


def rotate(A, B, seed=0):
    """(T A T^T, T B) for a random orthogonal T: same controllability, dense matrices."""
    rng = np.random.default_rng(seed)
    T = np.linalg.qr(rng.normal(size=(A.shape[0], A.shape[0])))[0]
    return T @ A @ T.T, T @ B


# --------------------------------------------------------------------------- small known cases
def test_scalar_cases():
    r = controllability(np.array([[-3.0]]), np.array([[2.0]]))
    assert (r.rank, r.n, r.full) == (1, 1, True)
    # sigma_min([lambda - a, b]) = |b| at lambda = a, relative to ||[a, b]|| = sqrt(13)
    assert_allclose(r.margin, 2.0 / np.sqrt(13.0), rtol=1e-12)
    assert_allclose(r.weakest_mode, -3.0, rtol=1e-14)
    r0 = controllability(np.array([[-3.0]]), np.array([[0.0]]))
    assert (r0.rank, r0.full) == (0, False)
    assert r0.margin < 1e-12


def test_chain_is_controllable():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    r = controllability(A, B)
    assert (r.rank, r.n, r.full) == (2, 2, True)
    assert r.margin > 1e-3
    assert staircase_rank(A, B) == 2
    # B entering at the top of the chain only reaches one state
    r_top = controllability(A, np.array([[1.0], [0.0]]))
    assert (r_top.rank, r_top.full) == (1, False)
    assert r_top.margin < 1e-12


def test_decoupled_mode_is_uncontrollable():
    A = np.array([[0.0, 1.0, 0.0], [-2.0, -1.0, 0.0], [0.0, 0.0, -5.0]])
    B = np.array([[0.0], [1.0], [0.0]])
    r = controllability(A, B)
    assert (r.rank, r.n, r.full) == (2, 3, False)
    assert r.margin < 1e-12
    assert_allclose(r.weakest_mode, -5.0, rtol=1e-12)
    # the same in a dense, rotated basis
    A2, B2 = rotate(A, B, seed=3)
    r2 = controllability(A2, B2)
    assert (r2.rank, r2.n) == (2, 3)
    assert r2.margin < 1e-12
    assert_allclose(r2.weakest_mode, -5.0, rtol=1e-10)


def test_two_inputs_and_repeated_eigenvalue():
    # two identical integrators need two inputs (rank of B matters for repeated modes)
    A = np.zeros((2, 2))
    assert controllability(A, np.array([[1.0], [1.0]])).rank == 1
    assert controllability(A, np.eye(2)).rank == 2


def test_pbh_margins_shape_and_values():
    A = np.diag([-1.0, -2.0])
    B = np.array([[1.0], [0.0]])
    lams, margins = pbh_margins(A, B)
    assert lams.shape == (2,) and margins.shape == (2,)
    order = np.argsort(lams.real)
    assert_allclose(lams[order].real, [-2.0, -1.0], rtol=1e-14)
    assert margins[order][0] < 1e-15  # the mode at -2 is not reached
    assert margins[order][1] > 0.1


def test_rank_report_as_dict():
    r = RankReport(rank=3, n=4, margin=1e-17, weakest_mode=complex(-2.0, 1.5))
    assert not r.full
    assert r.as_dict() == {"rank": 3, "n": 4, "margin": 1e-17, "weakest_mode": [-2.0, 1.5]}


def test_observability_is_dual():
    A = np.array([[0.0, 1.0], [-4.0, -0.5]])
    C = np.array([[1.0, 0.0]])
    o = observability(A, C)
    c = controllability(A.T, C.T)
    assert (o.rank, o.n) == (c.rank, c.n) == (2, 2)
    assert_allclose(o.margin, c.margin, rtol=1e-14)


# --------------------------------------------------------------------------- stabilizability
def test_unreachable_unstable_modes():
    A = np.diag([-1.0, 2.0, 0.0])
    B_none = np.zeros((3, 1))
    bad = unreachable_unstable_modes(A, B_none)
    assert_allclose(sorted(m.real for m in bad), [0.0, 2.0], atol=1e-12)
    # reaching the unstable and the marginal mode makes it stabilizable
    B_ok = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert unreachable_unstable_modes(A, B_ok) == []
    # reaching only the stable mode does not
    bad2 = unreachable_unstable_modes(A, np.array([[1.0], [0.0], [0.0]]))
    assert_allclose(sorted(m.real for m in bad2), [0.0, 2.0], atol=1e-12)


def test_unreachable_unstable_complex_pair():
    A = block_diag(np.array([[0.5, 3.0], [-3.0, 0.5]]), [[-1.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    bad = unreachable_unstable_modes(A, B)
    assert len(bad) == 2
    assert_allclose(sorted(m.imag for m in bad), [-3.0, 3.0], rtol=1e-12)
    assert_allclose([m.real for m in bad], [0.5, 0.5], rtol=1e-12)


# --------------------------------------------------------------------------- the project's systems
def test_plant_is_controllable():
    lin = linearize(PlantConfig().params())
    r = controllability(lin.A, lin.B)
    assert (r.rank, r.n, r.full) == (16, 16, True)
    assert r.margin > 1e-8


def test_fslqr_augmented_pair_controllable_despite_ctrb_trap(fslqr):
    A_a, B_a = fslqr.A_a, fslqr.B_a
    assert A_a.shape == (25, 25) and B_a.shape == (25, 4)
    r = controllability(A_a, B_a)
    assert (r.rank, r.n, r.full) == (25, 25, True)
    assert r.margin > 1e-8
    # the numerical trap (SPEC §5): the Kalman matrix loses rank in double precision
    assert np.linalg.matrix_rank(control.ctrb(A_a, B_a)) < 25
    # the design reports the same
    assert fslqr.controllability_augmented.rank == 25
    assert fslqr.controllability_plant.rank == 16


def test_the_augmented_report_is_computed_when_first_read():
    d = design(load_config(CONFIGS / "circle.yaml"))
    assert "controllability_augmented" not in vars(d)  # a sweep's design never pays for it
    want = controllability(d.A_a, d.B_a)
    assert d.controllability_augmented == want and "controllability_augmented" in vars(d)
    lqr = design(load_config(CONFIGS / "lqr_circle.yaml"))
    assert lqr.controllability_augmented is lqr.controllability_plant


def test_fslqr_augmented_with_uncontrollable_extra_state(fslqr):
    A_ext = block_diag(fslqr.A_a, [[-7.0]])
    A_ext[25, 0] = 0.0  # the extra state has its own dynamics only
    B_ext = np.vstack([fslqr.B_a, np.zeros((1, 4))])
    r = controllability(A_ext, B_ext)
    assert (r.rank, r.n, r.full) == (25, 26, False)
    assert r.margin < 1e-12
    assert_allclose(r.weakest_mode, -7.0, rtol=1e-9)
    assert unreachable_unstable_modes(A_ext, B_ext) == []  # stable: still stabilizable


def test_fslqr_augmented_with_uncontrollable_unstable_extra_state(fslqr):
    A_ext = block_diag(fslqr.A_a, [[0.4]])
    B_ext = np.vstack([fslqr.B_a, np.zeros((1, 4))])
    r = controllability(A_ext, B_ext)
    assert (r.rank, r.n) == (25, 26)
    bad = unreachable_unstable_modes(A_ext, B_ext)
    assert len(bad) == 1
    assert_allclose(bad[0], 0.4, rtol=1e-9)


def test_extra_state_driven_by_the_plant_is_still_uncontrollable_if_it_duplicates_a_mode(fslqr):
    """Two copies of the z integrator driven by the same z error: only their sum is reached."""
    A_a, B_a = fslqr.A_a, fslqr.B_a
    iz = fslqr.augmented_states.index("z_int")
    A_ext = np.zeros((26, 26))
    A_ext[:25, :25] = A_a
    A_ext[25, :] = np.append(A_a[iz, :], 0.0)  # identical row: dz2/dt = z error
    B_ext = np.vstack([B_a, B_a[iz:iz + 1]])
    r = controllability(A_ext, B_ext)
    assert (r.rank, r.n) == (25, 26)


def test_pole_observability():
    A_p, B_p, C_p = linearize(PlantConfig().params()).pole_model()
    o = observability(A_p, C_p)
    assert (o.rank, o.n, o.full) == (4, 4, True)
    assert o.margin > 1e-3
    only_a = np.array([[1.0, 0.0, 0.0, 0.0]])
    o_a = observability(A_p, only_a)
    assert (o_a.rank, o_a.n, o_a.full) == (2, 4, False)
    assert o_a.margin < 1e-12
    # the unseen modes are the b-pendulum's +-sqrt(g/L)
    assert_allclose(abs(o_a.weakest_mode.real), np.sqrt(9.81), rtol=1e-9)
    # the pole subsystem is controllable from roll and pitch
    assert controllability(A_p, B_p).rank == 4


def _rotated_marginal_chain(seed=1):
    """A 4-chain of integrators (nilpotent Jordan block) whose top state is not reached,
    in a random orthogonal basis: controllable subspace 3 of 4, an unreached mode at 0."""
    n = 4
    A = np.diag(np.ones(n - 1), -1)  # x1' = 0, x2' = x1, x3' = x2, x4' = x3
    B = np.diag([0.0, 1.0, 1.0, 1.0])  # reaches x2..x4, never x1 (the chain's free end)
    rng = np.random.default_rng(seed)
    T = np.linalg.qr(rng.normal(size=(n, n)))[0]
    return T @ A @ T.T, T @ B


def test_rotated_chain_staircase_rank():
    A, B = _rotated_marginal_chain()
    assert staircase_rank(A, B) == 3
    assert controllability(A, B).rank == 3


def test_rotated_chain_unreached_marginal_mode_is_reported():
    A, B = _rotated_marginal_chain()
    assert unreachable_unstable_modes(A, B) != []


@pytest.mark.parametrize("k", [1.0, 1e3, 1e6])
def test_rank_does_not_depend_on_state_units(k):
    """Two distinct pendulums on one input stay 4 of 4 after a change of units (m -> mm / km)."""
    A = np.zeros((4, 4))
    A[0, 1], A[1, 0], A[2, 3], A[3, 2] = 1.0, 9.81, 1.0, 9.0
    B = np.array([[0.0], [1.0], [0.0], [1.0]])
    T = np.diag([k, k, 1 / k, 1 / k])
    report = controllability(T @ A @ np.linalg.inv(T), T @ B)
    assert report.rank == 4 and report.margin > 1e-9  # the margin still shrinks at 1e6 (balancing is approximate)
    same = A.copy()
    same[3, 2] = 9.81  # identical pendulums: one mode is not reachable, in any units
    assert controllability(T @ same @ np.linalg.inv(T), T @ B).rank == 2
